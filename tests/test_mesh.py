"""Mesh processing (paper section 5): meshing, hole filling, flexibility-preserving smoothing."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from clothcap.bench.shapes import bend_tube, drape_sheet
from clothcap.bench.shapes import occlude as _occlude
from clothcap.bench.shapes import rigid_and_waving_sheet as _rigid_and_waving_sheet
from clothcap.bench.shapes import rmse_mm as _rmse_mm
from clothcap.errors import ClothcapError
from clothcap.mesh import (
    FILL_LINEAR,
    FILL_MESHIK,
    FILL_NONE,
    MeshParams,
    fill_sequence,
    flexibility_preserving_smooth,
    load_mesh_sequence,
    neighbourhoods,
    process_sequence,
    save_mesh_sequence,
    vertices_from_centres,
)
from clothcap.mesh.meshing import (
    centroid_operator,
    fully_recovered_vertices,
    vertices_from_centres_sequence,
)
from clothcap.mesh.sequence import smoothing_note
from clothcap.mesh.smooth import non_rigidity, smoothing_window, unsmoothed_frames
from clothcap.pattern import new_pattern
from clothcap.progress import RecordedProgress


@pytest.fixture(scope="module")
def tube():
    return new_pattern("tube", circumference_m=0.3, length_m=0.5, marker_edge_m=0.02)


@pytest.fixture(scope="module")
def sheet():
    return new_pattern("sheet", width_m=0.6, height_m=0.57, marker_edge_m=0.03)


def _fill_errors(garment, truth, observed, **options):
    """Hole RMSE (mm) of the linear fill alone and after the MeshIK passes."""
    x = np.where(observed[..., None], truth, np.nan)
    holes = ~observed
    linear, by_lin, _ = fill_sequence(garment, x, observed, meshik_passes=0, **options)
    filled, by, skipped = fill_sequence(garment, x, observed, **options)
    assert np.all(by_lin[holes] == FILL_LINEAR) and np.all(by[holes] == FILL_MESHIK)
    assert len(skipped) == 0 and np.isfinite(filled).all()
    assert np.array_equal(filled[observed], truth[observed])
    return _rmse_mm(linear[holes], truth[holes]), _rmse_mm(filled[holes], truth[holes]), filled


# ----------------------------------------------------------------------------- meshing


def test_vertices_from_recovered_centres_match_ground_truth_where_averaging_does_not(tube, sheet):
    for pattern, truth in (
        (tube, bend_tube(tube.garment.rest_vertices, np.radians(90))),
        (sheet, drape_sheet(sheet.garment.rest_vertices, np.radians(100))),
    ):
        g = pattern.garment
        centres = truth[g.faces].mean(axis=1)
        vertices, observed = vertices_from_centres(
            g.faces, g.rest_vertices, np.arange(g.n_markers), centres
        )
        assert observed.all()
        c = centroid_operator(g.faces, g.n_vertices)
        average = (c.T @ centres) / np.asarray(c.sum(axis=0)).T
        assert _rmse_mm(vertices, truth) < 0.5
        assert _rmse_mm(vertices, truth) < 0.2 * _rmse_mm(average, truth)
        # Seam vertices (the tube's sewn edge) are placed from the markers on both sides.
        seam = g.seam_vertices
        if seam.any():
            assert _rmse_mm(vertices[seam], truth[seam]) < 0.5


def test_meshing_does_not_amplify_marker_noise(tube):
    g = tube.garment
    truth = bend_tube(g.rest_vertices, np.radians(60))
    rng = np.random.default_rng(0)
    centres = truth[g.faces].mean(axis=1)
    noise = rng.normal(0.0, 0.001, centres.shape)
    vertices, observed = vertices_from_centres(
        g.faces, g.rest_vertices, np.arange(g.n_markers), centres + noise
    )
    interior = np.bincount(g.faces.ravel(), minlength=g.n_vertices) == 6
    # Centroid equations alone would leave the three-colouring mode to the noise (3.5 mm here).
    assert _rmse_mm(vertices[interior], truth[interior]) < _rmse_mm(noise, 0)


def test_vertex_with_too_few_recovered_markers_is_a_hole_vertex(tube):
    g = tube.garment
    truth = bend_tube(g.rest_vertices, np.radians(45))
    centres = truth[g.faces].mean(axis=1)
    v = int(np.flatnonzero(np.bincount(g.faces.ravel()) == 6)[100])
    around = np.flatnonzero((g.faces == v).any(axis=1))
    for kept, expect in ((2, False), (3, True)):
        ids = np.setdiff1d(np.arange(g.n_markers), around[kept:])
        vertices, observed = vertices_from_centres(g.faces, g.rest_vertices, ids, centres[ids])
        assert observed[v] == expect
        assert np.isnan(vertices[v]).all() != expect
    vertices, observed = vertices_from_centres(
        g.faces, g.rest_vertices, np.array([], dtype=int), np.zeros((0, 3))
    )
    assert not observed.any() and np.isnan(vertices).all()


def test_sequence_meshing_of_frames_missing_few_markers_equals_solving_each_frame(tube):
    # Frames missing up to 64 markers reuse the all-recovered factor (a Woodbury correction);
    # the others are factored on their own. Both must give each frame's own least squares.
    g = tube.garment
    rng = np.random.default_rng(3)
    ids, pts = [], []
    for k, n_missing in enumerate((0, 1, 7, 40, 300)):
        centres = bend_tube(g.rest_vertices, np.radians(10 * k))[g.faces].mean(axis=1)
        keep = np.sort(rng.choice(g.n_markers, g.n_markers - n_missing, replace=False))
        ids.append(keep)
        pts.append(centres[keep] + rng.normal(0.0, 0.0005, (len(keep), 3)))
    vertices, observed = vertices_from_centres_sequence(g.faces, g.rest_vertices, ids, pts)
    for t in range(len(ids)):
        one, seen = vertices_from_centres(g.faces, g.rest_vertices, ids[t], pts[t])
        assert np.array_equal(seen, observed[t])
        np.testing.assert_allclose(vertices[t][seen], one[seen], rtol=0, atol=1e-10)
    full = fully_recovered_vertices(g.faces, g.n_vertices, ids, pts)
    assert full[0].all() and not full[4].all() and (full <= observed).all()


# ----------------------------------------------------------------------------- hole filling


def test_meshik_fill_halves_the_linear_fill_error_on_a_bending_sleeve(tube):
    g = tube.garment
    angles = np.radians(np.linspace(0, 100, 16))
    truth = np.stack([bend_tube(g.rest_vertices, a) for a in angles])
    # Holes on the elbow, where the shape changes with the angle (elsewhere it is rigid).
    observed = _occlude(g.rest_vertices, 1, len(angles), 0.07, z_band=(0.18, 0.32))
    linear, meshik, _ = _fill_errors(g, truth, observed, n_examples=6)
    assert meshik <= 0.5 * linear
    assert meshik < 2.0


def test_second_meshik_pass_refines_fills_whose_examples_were_filled_linearly(tube):
    g = tube.garment
    truth = np.stack([bend_tube(g.rest_vertices, a) for a in np.radians(np.linspace(0, 100, 16))])
    observed = _occlude(g.rest_vertices, 1, len(truth), 0.07, z_band=(0.18, 0.32))
    x = np.where(observed[..., None], truth, np.nan)
    holes = ~observed
    errors = []
    for passes in (1, 2):
        filled, _, _ = fill_sequence(g, x, observed, meshik_passes=passes, n_examples=6)
        errors.append(_rmse_mm(filled[holes], truth[holes]))
    assert errors[1] < 0.5 * errors[0]


def test_frame_with_70_percent_unobserved_is_still_filled(sheet):
    g = sheet.garment
    rest = g.rest_vertices
    angles = np.radians(np.linspace(20, 140, 12))
    truth = np.stack([drape_sheet(rest, a) for a in angles])
    observed = _occlude(rest, seed=3, count=len(angles), radius_m=0.1)
    big = len(angles) // 2
    d = np.linalg.norm(rest[:, :2] - [0.05, 0.0], axis=1)
    observed[big] = d > np.quantile(d, 0.70)
    assert 0.69 < 1 - observed[big].mean() < 0.72
    _, _, filled = _fill_errors(g, truth, observed, n_examples=6)
    hidden = ~observed[big]
    linear, _, _ = fill_sequence(
        g, np.where(observed[..., None], truth, np.nan), observed, meshik_passes=0
    )
    meshik_mm = _rmse_mm(filled[big, hidden], truth[big, hidden])
    assert meshik_mm < 2.0
    assert meshik_mm <= 0.5 * _rmse_mm(linear[big, hidden], truth[big, hidden])


def test_explicit_basis_of_extreme_poses_fills_holes(tube):
    g = tube.garment
    rest = g.rest_vertices
    basis = np.stack(
        [rest]
        + [
            bend_tube(rest, np.radians(a), direction_rad=d)
            for a in (45, 110)
            for d in (0, 2.1, 4.2)
        ]
    )
    truth = np.stack([bend_tube(rest, np.radians(a), direction_rad=0.4) for a in (30, 70, 95)])
    observed = _occlude(rest, seed=5, count=3, radius_m=0.08)
    linear, meshik, _ = _fill_errors(g, truth, observed, basis=basis)
    assert meshik <= 0.5 * linear


def test_frame_with_no_recovered_markers_is_filled_entirely_from_examples(tube):
    g = tube.garment
    angles = np.radians([40, 50, 60])
    truth = np.stack([bend_tube(g.rest_vertices, a) for a in angles])
    observed = np.ones(truth.shape[:2], dtype=bool)
    observed[1] = False
    x = np.where(observed[..., None], truth, np.nan)
    filled, by, skipped = fill_sequence(g, x, observed)
    assert len(skipped) == 0 and np.all(by[1] == FILL_MESHIK)
    # Halfway between its neighbours' shapes, blended non-linearly: the true 50-degree shape
    # (its position, unobservable, is put at the neighbours' mean).
    assert _rmse_mm(filled[1], truth[1]) < 1.0

    def shape(x):
        return x - x.mean(axis=0)

    linear = 0.5 * (truth[0] + truth[2])
    assert _rmse_mm(shape(filled[1]), shape(truth[1])) < 0.1 * _rmse_mm(
        shape(linear), shape(truth[1])
    )


def test_frame_with_no_markers_and_no_examples_is_reported_and_skipped(tube):
    seq = process_sequence(tube, [np.array([], dtype=int)], [np.zeros((0, 3))])
    assert seq.skipped_frames.tolist() == [0]
    assert np.isnan(seq.vertices).all() and not seq.observed.any()
    assert np.all(seq.filled_by == FILL_NONE)


# ----------------------------------------------------------------------------- smoothing


def test_smoothing_lowers_rigid_jitter_twice_without_growing_flexible_error(sheet):
    truth, rigid, flexible = _rigid_and_waving_sheet(sheet, 30)
    noisy = truth + np.random.default_rng(0).normal(0.0, 0.001, truth.shape)
    nbr = neighbourhoods(sheet.garment.faces, sheet.garment.rest_vertices)
    smoothed = flexibility_preserving_smooth(noisy, nbr)
    assert _rmse_mm(smoothed[:, rigid], truth[:, rigid]) <= 0.5 * _rmse_mm(
        noisy[:, rigid], truth[:, rigid]
    )
    assert _rmse_mm(smoothed[:, flexible], truth[:, flexible]) <= _rmse_mm(
        noisy[:, flexible], truth[:, flexible]
    )
    # The same Gaussian applied everywhere blurs the waving part (the test can tell them apart).
    plain = gaussian_filter1d(noisy, 3.0, axis=0, mode="nearest")
    assert _rmse_mm(plain[:, flexible], truth[:, flexible]) > 3 * _rmse_mm(
        noisy[:, flexible], truth[:, flexible]
    )


def test_clip_shorter_than_the_smoothing_window_is_left_as_it_is(sheet):
    truth, _, _ = _rigid_and_waving_sheet(sheet, 3)  # three frames of near-rigid motion
    rest = sheet.garment.rest_vertices
    left = rest[:, 0] < 0.0
    noisy = truth + np.random.default_rng(1).normal(0.0, 0.001, truth.shape)
    nbr = neighbourhoods(sheet.garment.faces, rest)
    assert smoothing_window(3.0) == 19 and smoothing_window(1.5) == 11
    np.testing.assert_array_equal(flexibility_preserving_smooth(noisy, nbr), noisy)
    # Asked to, it smooths them with the window they have.
    smoothed = flexibility_preserving_smooth(noisy, nbr, sigma_frames=3.0, min_run_frames=2)
    assert np.isfinite(smoothed).all()
    assert _rmse_mm(smoothed[:, left], truth[:, left]) < 0.8 * _rmse_mm(
        noisy[:, left], truth[:, left]
    )
    one = flexibility_preserving_smooth(noisy[:1], nbr, min_run_frames=1)
    np.testing.assert_array_equal(one, noisy[:1])
    # Runs are judged apart: a short run between skipped frames is left, a long one smoothed.
    long, _, _ = _rigid_and_waving_sheet(sheet, 30)
    noisy = long + np.random.default_rng(2).normal(0.0, 0.001, long.shape)
    valid = np.ones(30, bool)
    valid[[5, 6]] = False
    out = flexibility_preserving_smooth(noisy, nbr, valid=valid)
    np.testing.assert_array_equal(out[:7], noisy[:7])
    assert np.abs(out[7:] - noisy[7:]).max() > 1e-4
    assert unsmoothed_frames(valid, 11).tolist() == [0, 1, 2, 3, 4]


# The mesh stage's smoothing settings (MeshParams).
_STAGE = {"sigma_frames": MeshParams.sigma_frames, "rigidity_scale_m": MeshParams.rigidity_scale_m}


def _waving_sheet(sheet, frames: int, amplitude_m: float) -> np.ndarray:
    """A sheet turning and drifting, all of it waving a little (period 6 frames): cloth
    flexing everywhere at about 0.8 mm per frame, as in the folds of the studio drop."""
    rest = sheet.garment.rest_vertices
    out = []
    for k in range(frames):
        rot = Rotation.from_rotvec([0.0, 0.01 * k, 0.02 * k]).as_matrix()
        wave = amplitude_m * np.sin(2 * np.pi * (k / 6.0 - rest[:, 0] / 0.3))
        out.append(rest @ rot.T + [0.005 * k, 0.0, 0.002 * k] + wave[:, None] * rot[:, 2])
    return np.stack(out)


def _rigid_jitter_mm(v, truth, nbr) -> float:
    """RMS second-difference error (mm per frame^2) over the most rigid half of the
    vertex-frames (as ``clothcap evaluate`` measures it)."""
    rigidity = non_rigidity(truth, nbr)[1:-1]
    rigid = rigidity <= np.quantile(rigidity, 0.5)
    err = np.linalg.norm(np.diff(v, 2, axis=0) - np.diff(truth, 2, axis=0), axis=2)[rigid]
    return 1000 * float(np.sqrt(np.mean(err**2)))


def test_smoothing_never_adds_rigid_jitter_on_a_short_clip(sheet):
    nbr = neighbourhoods(sheet.garment.faces, sheet.garment.rest_vertices)
    truth = _waving_sheet(sheet, 6, 0.004)
    noisy = truth + np.random.default_rng(0).normal(0.0, 7e-5, truth.shape)
    before = _rigid_jitter_mm(noisy, truth, nbr)
    after = _rigid_jitter_mm(flexibility_preserving_smooth(noisy, nbr, **_STAGE), truth, nbr)
    assert after <= before, (before, after)
    # Smoothed all the same, six frames of it gain jitter (measured: 0.30 -> 0.48 mm per
    # frame^2, 0.64 before a frame took the narrowest width on its way to a neighbour).
    forced = flexibility_preserving_smooth(noisy, nbr, min_run_frames=2, **_STAGE)
    assert _rigid_jitter_mm(forced, truth, nbr) > before


def test_rigid_frames_next_to_a_fold_keep_their_shape(sheet):
    """A sheet falling rigidly for three frames, then folding: smoothing the rigid frames
    must not pull the fold's shape into them (each frame once gathered its neighbours with
    its own, wide, width: frame 1's error went from 0.12 to 0.22 mm)."""
    rest = sheet.garment.rest_vertices
    nbr = neighbourhoods(sheet.garment.faces, rest)
    truth = np.stack(
        [
            rest
            + [0.0, 0.0, 1.0 - 0.5 * 9.81 * (k / 24) ** 2]
            + np.outer(0.004 * max(k - 2, 0) * np.sin(rest[:, 0] / 0.05), [0.0, 0.0, 1.0])
            for k in range(6)
        ]
    )
    noisy = truth + np.random.default_rng(0).normal(0.0, 7e-5, truth.shape)
    smoothed = flexibility_preserving_smooth(noisy, nbr, min_run_frames=2, **_STAGE)
    for k in (0, 1):  # measured: 0.12 -> 0.12 and 0.12 -> 0.074 mm
        assert _rmse_mm(smoothed[k], truth[k]) <= _rmse_mm(noisy[k], truth[k]), k


def test_mesh_sequence_lists_the_frames_it_left_unsmoothed(sheet):
    truth, _, _ = _rigid_and_waving_sheet(sheet, 4)
    g = sheet.garment
    centres = truth[:, g.faces].mean(axis=2)
    ids = [np.arange(len(g.faces))] * 4
    seq = process_sequence(sheet, ids, list(centres))
    assert seq.unsmoothed_frames.tolist() == [0, 1, 2, 3]
    note = smoothing_note(seq, first_frame=10)
    assert note.startswith("smoothing skipped on 4 frame(s) (10-13): runs of fewer than 11")
    assert (
        smoothing_note(
            process_sequence(sheet, ids, list(centres), params=MeshParams(min_smooth_frames=2))
        )
        is None
    )


def test_neighbourhoods_are_the_25_nearest_points_over_the_mesh(sheet):
    g = sheet.garment
    nbr = neighbourhoods(g.faces, g.rest_vertices)
    assert nbr.shape == (g.n_vertices, 25)
    assert np.array_equal(nbr[:, 0], np.arange(g.n_vertices))
    assert all(len(np.unique(row)) == 25 for row in nbr)
    # Deep inside the flat sheet, hops and rest distance agree: the 25 nearest points.
    centre = int(np.argmin(np.linalg.norm(g.rest_vertices, axis=1)))
    dist = np.linalg.norm(g.rest_vertices - g.rest_vertices[centre], axis=1)
    np.testing.assert_allclose(np.sort(dist[nbr[centre]]), np.sort(dist)[:25])


# ----------------------------------------------------------------------------- the sequence


def test_process_sequence_meshes_fills_and_smooths_a_sleeve(tube, tmp_path):
    g = tube.garment
    angles = np.radians(np.linspace(0, 90, 12))
    truth = np.stack([bend_tube(g.rest_vertices, a) for a in angles])
    centres = truth[:, g.faces].mean(axis=2)
    rng = np.random.default_rng(2)
    hidden = _occlude(
        g.rest_vertices[g.faces].mean(axis=1), seed=7, count=len(angles), radius_m=0.06
    )
    ids = [np.flatnonzero(h) for h in hidden]
    pts = [c[i] + rng.normal(0, 0.0005, (len(i), 3)) for c, i in zip(centres, ids, strict=True)]
    phases = RecordedProgress()
    seq = process_sequence(tube, ids, pts, params=MeshParams(), progress=phases)
    assert seq.vertices.shape == truth.shape and np.isfinite(seq.vertices).all()
    assert {"mesh: meshing", "mesh: linear fill", "mesh: smoothing"} <= {
        phase for phase, *_ in phases.records
    }
    holes = ~seq.observed
    assert holes.any() and np.all(seq.filled_by[holes] == FILL_MESHIK)
    assert np.all(seq.filled_by[seq.observed] == FILL_NONE)
    assert _rmse_mm(seq.vertices[seq.observed], truth[seq.observed]) < 1.0
    assert _rmse_mm(seq.vertices[holes], truth[holes]) < 2.0

    path = save_mesh_sequence(seq, tmp_path / "mesh" / "meshes.npz")
    back = load_mesh_sequence(path)
    for name in ("faces", "vertices", "observed", "filled_by", "skipped_frames"):
        np.testing.assert_array_equal(getattr(back, name), getattr(seq, name))


def test_bad_mesh_file_is_reported_with_its_name(tmp_path):
    bad = tmp_path / "meshes.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ClothcapError, match="meshes.npz"):
        load_mesh_sequence(bad)
    np.savez(bad, format=np.array("clothcap.meshes"), version=np.array(1))
    with pytest.raises(ClothcapError, match="meshes.npz.*missing"):
        load_mesh_sequence(bad)
    with pytest.raises(ClothcapError, match="not found"):
        load_mesh_sequence(tmp_path / "absent.npz")
    with pytest.raises(ClothcapError, match="frames"):
        process_sequence(new_pattern("sheet"), [np.arange(3)], [])


def test_region_no_frame_observed_is_filled_from_the_rest_pose(tube):
    g = tube.garment
    rest = g.rest_vertices
    truth = np.stack([bend_tube(rest, a) for a in np.radians(np.linspace(20, 90, 8))])
    # A quarter of the tube round the elbow that no camera ever sees (as on the studio
    # sleeve), and passing holes. The frames hold only fills of it; the rest pose bends
    # round where linear fill bridges flat (strip: linear 12.4 mm, MeshIK 7.5; picking
    # examples among fills alone gave 11.6).
    angle = np.abs(np.arctan2(rest[:, 1], rest[:, 0]))
    strip = (angle > 0.75 * np.pi) & (np.abs(rest[:, 2] - 0.25) < 0.1)
    observed = _occlude(rest, 2, len(truth), 0.05) & ~strip
    x = np.where(observed[..., None], truth, np.nan)
    linear, _, _ = fill_sequence(g, x, observed, meshik_passes=0, n_examples=6)
    filled, by, _ = fill_sequence(g, x, observed, n_examples=6)
    assert np.all(by[:, strip] == FILL_MESHIK)
    meshik_mm = _rmse_mm(filled[:, strip], truth[:, strip])
    assert meshik_mm <= 0.7 * _rmse_mm(linear[:, strip], truth[:, strip])


def test_fills_of_rigidly_moving_cloth_are_smoothed_as_rigid(sheet):
    truth, rigid, _ = _rigid_and_waving_sheet(sheet, 30)
    rng = np.random.default_rng(2)
    noisy = truth + rng.normal(0.0, 0.0005, truth.shape)
    # A filled patch in the rigid part whose fill wobbles from frame to frame (3 mm).
    rest = sheet.garment.rest_vertices
    patch = rigid & (np.linalg.norm(rest[:, :2] - rest[rigid, :2].mean(axis=0), axis=1) < 0.05)
    noisy[:, patch] += rng.normal(0.0, 0.003, (len(truth), int(patch.sum()), 3))
    nbr = neighbourhoods(sheet.garment.faces, rest)
    measured = np.broadcast_to(~patch, truth.shape[:2])
    as_fills = flexibility_preserving_smooth(noisy, nbr, measured=measured)
    as_cloth = flexibility_preserving_smooth(noisy, nbr)
    # Its wobble read as flexible cloth is kept; read as a fill's, smoothed (1.7 vs 4.1 mm).
    assert _rmse_mm(as_fills[:, patch], truth[:, patch]) < 0.85 * _rmse_mm(
        as_cloth[:, patch], truth[:, patch]
    )
    # Regions are aligned on their measured points: the wobbling fills no longer shake the
    # measured cloth around them (0.34 vs 0.53 mm).
    near = ~patch & np.isin(np.arange(len(rest)), nbr[patch])
    assert _rmse_mm(as_fills[:, near], truth[:, near]) < 0.9 * _rmse_mm(
        as_cloth[:, near], truth[:, near]
    )
