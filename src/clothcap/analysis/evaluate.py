"""Scores of every stage against the synthetic studio's ground truth (``truth/``).

``evaluate_acquisition`` gives the acquisition keys of ``clothcap evaluate --json``:

    markers_total                 M
    markers_recovered             mean recovered markers per frame
    recovered_fraction            markers_recovered / M
    recovered_fraction_of_visible correctly recovered visible markers / visible markers, where
                                  visible = at least two cameras each see at least half of the
                                  marker's printed area (truth/visibility.npz)
    mislabeled_fraction           recovered markers with the wrong identity or more than 1 cm
                                  from their true centre, over recovered markers
    rmse_mm                       RMS 3D error of the correctly labelled markers, millimetres
    reprojection_px_mean          mean reprojection error of recovered markers, pixels
    markers_per_megapixel         markers_recovered / megapixels of all cameras (paper fig. 3)
    bits_needed, color_bits, strain_bits   the information budget (paper section 6.1)
    seconds_per_frame             median wall time of acquisition per frame
"""

from __future__ import annotations

import json

import numpy as np

from clothcap.analysis.budget import bits_needed, markers_per_megapixel
from clothcap.errors import ClothcapError
from clothcap.io.capture import Capture

#: A recovered marker further than this from its true centre counts as mislabelled (1 cm).
MISLABEL_DISTANCE_M = 0.01
#: A camera "sees" a marker when at least this fraction of its printed area is visible.
VISIBLE_FRACTION = 0.5


def load_truth(capture: Capture) -> dict:
    """The arrays of ``truth/markers.npz`` and ``truth/visibility.npz``."""
    root = capture.root / "truth"
    out = {}
    for name in ("markers.npz", "visibility.npz"):
        path = root / name
        if not path.exists():
            raise ClothcapError(f"{path}: no ground truth: evaluate needs a synthetic capture")
        with np.load(path) as z:
            out.update({k: z[k] for k in z.files})
    return out


def visible_markers(visible_fraction: np.ndarray, min_cameras: int = 2) -> np.ndarray:
    """(T, M) bool: markers that ``min_cameras`` cameras each see at least half of.

    visible_fraction : (T, C, M) float
    """
    return (np.asarray(visible_fraction) >= VISIBLE_FRACTION).sum(axis=1) >= min_cameras


def score_frame(result, true_centres: np.ndarray, visible: np.ndarray) -> dict:
    """Per-frame counts of one FrameResult against the truth.

    true_centres : (M, 3) float, metres
    visible : (M,) bool
    returns : dict of counts and sums (recovered, mislabeled, visible, visible_recovered,
        sq_error_m2, n_correct, reprojection_sum)
    """
    ids = result.marker_ids
    err = np.linalg.norm(result.points - true_centres[ids], axis=1)
    wrong = err > MISLABEL_DISTANCE_M
    correct = ids[~wrong]
    return {
        "recovered": len(ids),
        "mislabeled": int(wrong.sum()),
        "visible": int(visible.sum()),
        "visible_recovered": int(visible[correct].sum()),
        "sq_error_m2": float((err[~wrong] ** 2).sum()),
        "n_correct": int(len(correct)),
        "reprojection_sum": float(result.reprojection_px.sum()),
    }


def evaluate_acquisition(capture: Capture, results: dict) -> dict:
    """The acquisition scores over the frames in ``results`` (frame -> FrameResult)."""
    if not results:
        raise ClothcapError(f"{capture.root / 'correspond'}: no acquisition results to evaluate")
    truth = load_truth(capture)
    frame_index = {int(f): i for i, f in enumerate(truth["frames"])}
    visible = visible_markers(truth["visible_fraction"])
    m = capture.pattern.n_markers
    totals: dict[str, float] = {}
    colour_bits, strain = [], []
    for frame, res in sorted(results.items()):
        t = frame_index[frame]
        for k, v in score_frame(res, truth["marker_centres"][t], visible[t]).items():
            totals[k] = totals.get(k, 0) + v
        if res.budget is not None:
            colour_bits.append(res.budget.colour_bits)
            strain.append(res.budget.strain_bits)
    n_frames = len(results)
    recovered = totals["recovered"] / n_frames
    secs = _seconds_per_frame(capture)
    sizes = [cam.size for cam in capture.calibration]
    return {
        "frames_evaluated": n_frames,
        "markers_total": m,
        "markers_recovered": recovered,
        "recovered_fraction": recovered / m,
        "visible_markers": totals["visible"] / n_frames,
        "recovered_fraction_of_visible": totals["visible_recovered"] / max(totals["visible"], 1),
        "mislabeled_fraction": totals["mislabeled"] / max(totals["recovered"], 1),
        "rmse_mm": 1000 * float(np.sqrt(totals["sq_error_m2"] / max(totals["n_correct"], 1))),
        "reprojection_px_mean": totals["reprojection_sum"] / max(totals["recovered"], 1),
        "markers_per_megapixel": markers_per_megapixel(recovered, sizes),
        "bits_needed": bits_needed(m),
        "color_bits": float(np.mean(colour_bits)) if colour_bits else None,
        "strain_bits": float(np.mean(strain)) if strain else None,
        "seconds_per_frame": secs,
    }


def _seconds_per_frame(capture: Capture) -> float | None:
    path = capture.root / "correspond" / "summary.json"
    try:
        secs = json.loads(path.read_text()).get("seconds_per_frame", {})
    except (OSError, json.JSONDecodeError):
        return None
    return float(np.median(list(secs.values()))) if secs else None


def evaluate_mesh(capture: Capture, results: dict, params=None) -> dict:
    """The mesh-processing scores (``clothcap evaluate`` adds them to the same object).

    Meshes the acquired frames three ways with the same meshing and holes: linear fill only,
    MeshIK fill (unsmoothed), and the full stage (MeshIK + smoothing), and compares each with
    the simulated vertices:

        observed_rmse_mm          vertices placed from recovered markers (final output)
        fill_rmse_mm_linear       filled vertices, linear fill (paper 5.2's first pass)
        fill_rmse_mm_meshik       the same vertices, MeshIK fill
        hole_fraction_mean/max    unobserved vertices per frame
        jitter_rigid_before/after RMS frame-to-frame acceleration error (mm per frame^2) of
                                  the most rigid half of the vertex-frames, before and after
                                  smoothing
        rmse_flexible_before_mm/after_mm   error of the most flexible quarter
    """
    import dataclasses

    from clothcap.mesh import MeshParams, process_sequence
    from clothcap.mesh.smooth import neighbourhoods, non_rigidity

    if not results:
        raise ClothcapError(f"{capture.root / 'correspond'}: no acquisition results to evaluate")
    params = params or MeshParams()
    truth = load_truth(capture)
    index = {int(f): i for i, f in enumerate(truth["frames"])}
    frames = sorted(results)
    true_v = truth["vertices"][[index[f] for f in frames]]
    ids = [results[f].marker_ids for f in frames]
    pts = [results[f].points for f in frames]
    runs = {
        "linear": dataclasses.replace(params, meshik_passes=0, smooth=False),
        "meshik": dataclasses.replace(params, smooth=False),
        "final": params,
    }
    seqs = {k: process_sequence(capture.pattern, ids, pts, params=p) for k, p in runs.items()}
    observed = seqs["final"].observed
    valid = ~np.isnan(seqs["final"].vertices).any(axis=2)
    filled = ~observed & valid

    def rmse_mm(v, mask):
        err = np.linalg.norm(v - true_v, axis=2)[mask]
        return 1000 * float(np.sqrt(np.mean(err**2))) if err.size else None

    out = {
        "mesh_frames": len(frames),
        "observed_rmse_mm": rmse_mm(seqs["final"].vertices, observed & valid),
        "fill_rmse_mm_linear": rmse_mm(seqs["linear"].vertices, filled),
        "fill_rmse_mm_meshik": rmse_mm(seqs["meshik"].vertices, filled),
        "hole_fraction_mean": float((~observed).mean()),
        "hole_fraction_max": float((~observed).mean(axis=1).max()),
        "hole_fraction_per_frame": [float(x) for x in (~observed).mean(axis=1)],
    }
    if len(frames) >= 3:
        g = capture.pattern.garment
        rigidity = non_rigidity(true_v, neighbourhoods(g.faces, g.rest_vertices))[1:-1]
        rigid = rigidity <= np.quantile(rigidity, 0.5)
        flexible = rigidity >= np.quantile(rigidity, 0.75)
        ok = valid[1:-1] & valid[:-2] & valid[2:]

        def accel(v):
            return v[2:] - 2 * v[1:-1] + v[:-2]

        def jitter_mm(v):
            err = np.linalg.norm(accel(v) - accel(true_v), axis=2)[rigid & ok]
            return 1000 * float(np.sqrt(np.mean(err**2)))

        def flex_mm(v):
            err = np.linalg.norm(v[1:-1] - true_v[1:-1], axis=2)[flexible & ok]
            return 1000 * float(np.sqrt(np.mean(err**2)))

        out.update(
            jitter_rigid_before=jitter_mm(seqs["meshik"].vertices),
            jitter_rigid_after=jitter_mm(seqs["final"].vertices),
            rmse_flexible_before_mm=flex_mm(seqs["meshik"].vertices),
            rmse_flexible_after_mm=flex_mm(seqs["final"].vertices),
        )
    return out
