"""Mesh processing on the synthetic studio's drop and sleeve, against their ground truth
(issue 4's targets: MeshIK fill error at most half the linear fill's on the same holes; a
frame with 70% of the mesh unobserved still filled; smoothing lowers rigid-region jitter at
least 2x while flexible-region error does not grow).

The clips use seed 1 (the targets were measured on the seed-0 demo captures) and frames
other than the ones the defaults were chosen on. Acquisition runs once per clip and is
cached next to the studio capture (``.cache/tests/KEY-acquired``); a cached result made from
other acquisition inputs is recomputed.
"""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest

from clothcap.analysis.evaluate import evaluate_mesh, load_truth
from clothcap.stages.acquire import acquire_capture
from clothcap.stages.measure import measure_capture
from clothcap.store.capture import open_capture
from clothcap.store.results import load_results
from tests._studio import fresh_copy, studio_capture

pytestmark = pytest.mark.slow


def _acquired(scene: str, frames: range, seed: int):
    """The studio clip with its acquisition results, cached."""
    src = studio_capture(scene, frames, seed=seed)
    root = src.with_name(src.name + "-acquired")
    if not root.exists():
        tmp = root.with_name(root.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        fresh_copy(src, tmp)
        measure_capture(open_capture(tmp))
        acquire_capture(open_capture(tmp), workers=2, progress=False)  # both cores
        tmp.rename(root)
    capture = open_capture(root)
    acquire_capture(capture, progress=False)  # only frames made from other inputs
    return capture


def _rest_centres(capture) -> np.ndarray:
    g = capture.pattern.garment
    return g.rest_vertices[g.faces].mean(axis=1)


def _hide(result, hidden: np.ndarray):
    """The frame result without the recovered markers flagged in ``hidden`` (M,) bool."""
    keep = ~hidden[result.marker_ids]
    return dataclasses.replace(
        result,
        marker_ids=result.marker_ids[keep],
        points=result.points[keep],
        reprojection_px=result.reprojection_px[keep],
        observations=result.observations[keep],
    )


def _occluded(capture, results: dict, radius_m: float, seed: int) -> dict:
    """Every other frame loses the markers within ``radius_m`` (rest layout) of a random
    marker: an occluder passing in front of the cloth."""
    centres = _rest_centres(capture)
    rng = np.random.default_rng(seed)
    out = dict(results)
    for f in sorted(results)[::2]:
        d = np.linalg.norm(centres - centres[rng.integers(len(centres))], axis=1)
        out[f] = _hide(results[f], d < radius_m)
    return out


def _rim_markers(capture) -> np.ndarray:
    """Markers with an edge on the garment's boundary."""
    faces = capture.pattern.garment.faces
    edges = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2), axis=2)
    unique, inverse, count = np.unique(
        edges.reshape(-1, 2), axis=0, return_inverse=True, return_counts=True
    )
    return np.flatnonzero((count[inverse.reshape(-1, 3)] == 1).any(axis=1))


def _persistent_rim_hole(capture, results: dict, radius_m: float, seed: int) -> dict:
    """A patch at the garment's edge seen only in the clip's first two frames (a rim marker
    the cameras lose for good, as in the seed-0 drop)."""
    centres = _rest_centres(capture)
    rim = _rim_markers(capture)
    d = np.linalg.norm(
        centres - centres[rim[np.random.default_rng(seed).integers(len(rim))]], axis=1
    )
    out = dict(results)
    for f in sorted(results)[2:]:
        out[f] = _hide(results[f], d < radius_m)
    return out


def _mostly_hidden(capture, result, fraction: float):
    """The frame without a contiguous region of markers around the garment's first vertex
    (rest layout), grown until ``fraction`` of the vertices are unobserved; and the mask of
    hidden vertices (n,) bool."""
    g = capture.pattern.garment
    d = np.linalg.norm(_rest_centres(capture) - g.rest_vertices[0], axis=1)
    n_adjacent = np.bincount(g.faces.ravel(), minlength=g.n_vertices)
    for radius in np.sort(d):
        hidden = d <= radius
        kept = np.zeros(len(d), dtype=bool)
        kept[result.marker_ids] = ~hidden[result.marker_ids]
        n_kept = np.bincount(g.faces[kept].ravel(), minlength=g.n_vertices)
        unobserved = (n_kept < np.minimum(3, n_adjacent)) | (n_kept == 0)
        if unobserved.mean() >= fraction:
            return _hide(result, hidden), unobserved
    raise AssertionError("cannot hide that much")


def _fill_rmse_mm(capture, results: dict, frame: int, hidden: np.ndarray) -> dict:
    """RMSE (mm) of one frame's hidden vertices, linear fill alone and after MeshIK."""
    from clothcap.mesh import MeshParams, process_sequence

    frames = sorted(results)
    truth = load_truth(capture)
    t = list(truth["frames"]).index(frame)
    ids = [results[f].marker_ids for f in frames]
    pts = [results[f].points for f in frames]
    out = {}
    for name, params in (
        ("linear", MeshParams(meshik_passes=0, smooth=False)),
        ("meshik", MeshParams(smooth=False)),
    ):
        seq = process_sequence(capture.pattern, ids, pts, params=params)
        k = frames.index(frame)
        assert np.array_equal(~seq.observed[k], hidden)
        err = seq.vertices[k, hidden] - truth["vertices"][t, hidden]
        out[name] = 1000 * float(np.sqrt(np.mean(np.sum(err**2, axis=1))))
    return out


@pytest.fixture(scope="module")
def drop():
    return _acquired("drop", range(6, 18), seed=1)


@pytest.fixture(scope="module")
def sleeve():
    # The whole 48-frame clip: over 12 frames a fifth of the sleeve is never seen, which no
    # example-based fill can know (see test_meshik_fill_halves_...sleeve).
    return _acquired("sleeve", range(0, 48), seed=1)


def test_meshik_fill_halves_linear_fill_error_on_studio_drop(drop):
    # This clip recovers every marker; an occluder passes in front of the sheet every other
    # frame, and a patch at the sheet's edge is lost after the first two frames (the seed-0
    # drop's own holes), where linear fill extrapolates and MeshIK needs the two frames that
    # saw it as examples.
    results = _persistent_rim_hole(drop, _occluded(drop, load_results(drop), 0.08, 0), 0.04, 0)
    s = evaluate_mesh(drop, results)
    assert s["hole_fraction_mean"] > 0.02, s
    assert s["fill_rmse_mm_meshik"] <= 0.5 * s["fill_rmse_mm_linear"], s
    assert s["fill_rmse_mm_meshik"] < 4.0, s


def test_frame_with_70_percent_unobserved_is_filled_by_meshik_on_studio_drop(drop):
    results = load_results(drop)
    frame = sorted(results)[6]
    results[frame], hidden = _mostly_hidden(drop, results[frame], 0.70)
    assert 0.70 <= hidden.mean() < 0.72
    rmse = _fill_rmse_mm(drop, results, frame, hidden)
    # The paper's figure 10: 73% unobserved. Measured here: MeshIK 8.4 mm, linear 98 mm.
    assert rmse["meshik"] < 15.0, rmse
    assert rmse["meshik"] <= 0.25 * rmse["linear"], rmse


def test_smoothing_halves_rigid_jitter_without_blurring_flexible_cloth_on_studio_drop(drop):
    s = evaluate_mesh(drop, load_results(drop))
    assert s["jitter_rigid_after"] <= 0.5 * s["jitter_rigid_before"], s
    assert s["rmse_flexible_after_mm"] <= s["rmse_flexible_before_mm"], s


def test_smoothing_never_adds_rigid_jitter_on_short_clips_of_studio_drop(drop):
    # On the seed-0 drop's first 6 frames (2 falling, 4 folding) smoothing once raised
    # rigid-region jitter 0.33 -> 0.61 mm per frame^2; clips shorter than the Gaussian's
    # window (11 frames) are now left unsmoothed and listed, longer ones still gain.
    results = load_results(drop)
    frames = sorted(results)
    for a, b in ((0, 6), (6, 12), (0, 11), (1, 12)):
        s = evaluate_mesh(drop, {f: results[f] for f in frames[a:b]})
        assert s["jitter_rigid_after"] <= s["jitter_rigid_before"], (a, b, s)
        if b - a >= 11:  # measured: 0.522 -> 0.103 and 0.505 -> 0.099
            assert s["jitter_rigid_after"] <= 0.5 * s["jitter_rigid_before"], (a, b, s)


@pytest.fixture(scope="module")
def sleeve_scores(sleeve):
    return evaluate_mesh(sleeve, load_results(sleeve))


def test_meshik_fill_halves_linear_fill_error_on_studio_sleeve(sleeve_scores):
    # The sleeve's own holes: the cameras miss a quarter of it, a strip along its underside
    # that linear fill bridges flat and MeshIK bends round from the frames and rest pose.
    s = sleeve_scores
    assert s["hole_fraction_mean"] > 0.1, s
    assert s["fill_rmse_mm_meshik"] <= 0.5 * s["fill_rmse_mm_linear"], s
    assert s["fill_rmse_mm_meshik"] < 10.0, s


def test_smoothing_halves_rigid_jitter_without_blurring_flexible_cloth_on_studio_sleeve(
    sleeve_scores,
):
    # A third of the most rigid vertex-frames are MeshIK fills of the unseen underside, whose
    # fill changes from frame to frame; they are smoothed in the motion of the measured cloth
    # nearest them (aligned on their fills instead: 2.43 -> 2.30 mm per frame^2 on seed 0).
    # Regions reaching a hole move as the nearest wholly measured one (the measured vertices
    # beside a hole are placed worse): seed 1 2.36 -> 0.54, seed 2 (CLOTHCAP_STUDIO_SEED_SHIFT
    # =1) 2.01 -> 0.77; aligned on half-measured regions, 0.95 and 1.17 (0.58x, failed).
    s = sleeve_scores
    assert s["jitter_rigid_after"] <= 0.5 * s["jitter_rigid_before"], s
    assert s["rmse_flexible_after_mm"] <= s["rmse_flexible_before_mm"], s


def test_frame_with_70_percent_unobserved_is_filled_by_meshik_on_studio_sleeve(sleeve):
    results = load_results(sleeve)
    results = {f: results[f] for f in sorted(results)[20:32]}
    frame = sorted(results)[6]
    results[frame], hidden = _mostly_hidden(sleeve, results[frame], 0.70)
    assert 0.70 <= hidden.mean() < 0.72
    rmse = _fill_rmse_mm(sleeve, results, frame, hidden)
    assert rmse["meshik"] < 15.0, rmse
    assert rmse["meshik"] <= 0.25 * rmse["linear"], rmse
