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

``evaluate_mesh`` scores the mesh stage (``clothcap evaluate``), ``evaluate_retarget`` the
retargeted garment (``clothcap retarget evaluate``).
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from clothcap.correspond.budget import bits_needed, markers_per_megapixel
from clothcap.errors import ClothcapError
from clothcap.mesh import MeshParams, process_sequence
from clothcap.mesh.smooth import neighbourhoods, non_rigidity
from clothcap.retarget.basis import load_basis
from clothcap.retarget.bvh import REQUIRED_JOINTS
from clothcap.retarget.retarget import POSE_PRIOR, retarget
from clothcap.stages.retarget import basis_path, basis_retargeter, capture_skeleton
from clothcap.store.capture import Capture

#: A recovered marker further than this from its true centre counts as mislabelled (1 cm).
MISLABEL_DISTANCE_M = 0.01
#: A camera "sees" a marker when at least this fraction of its printed area is visible.
VISIBLE_FRACTION = 0.5


def load_truth(capture: Capture) -> dict:
    """The arrays of ``truth/markers.npz`` and ``truth/visibility.npz``.

    Parameters
    ----------
    capture : Capture
        A synthetic capture (written by the studio).

    Returns
    -------
    dict of str to ndarray
        Both files' arrays by name (``frames``, ``marker_centres``, ``vertices``,
        ``visible_fraction``, ...).

    Raises
    ------
    ClothcapError
        When either file is missing: evaluation needs a synthetic capture.
    """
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
    """Markers that ``min_cameras`` cameras each see at least half of.

    Parameters
    ----------
    visible_fraction : (T, C, M) float
        Visible fraction of each marker in each camera and frame.
    min_cameras : int
        Cameras that must each see ``VISIBLE_FRACTION`` of a marker.

    Returns
    -------
    (T, M) bool
        The visible markers.
    """
    return (np.asarray(visible_fraction) >= VISIBLE_FRACTION).sum(axis=1) >= min_cameras


def score_frame(result, true_centres: np.ndarray, visible: np.ndarray) -> dict:
    """Per-frame counts of one FrameResult against the truth.

    A recovered marker further than ``MISLABEL_DISTANCE_M`` from its true centre counts as
    mislabeled.

    Parameters
    ----------
    result : FrameResult
        One frame's identified markers.
    true_centres : (M, 3) float, metres
        The frame's true marker centres.
    visible : (M,) bool
        The frame's visible markers (``visible_markers``).

    Returns
    -------
    dict
        Counts and sums: recovered, mislabeled, visible, visible_recovered, sq_error_m2,
        n_correct, reprojection_sum.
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
    """The acquisition scores over the frames in ``results``.

    Parameters
    ----------
    capture : Capture
        A synthetic capture.
    results : dict of int to FrameResult
        Frame number -> its correspondence result.

    Returns
    -------
    dict
        frames_evaluated, markers_total, markers_recovered (mean per frame),
        recovered_fraction, visible_markers, recovered_fraction_of_visible,
        mislabeled_fraction, rmse_mm, reprojection_px_mean, markers_per_megapixel,
        bits_needed, color_bits, strain_bits (None without budgets), seconds_per_frame.

    Raises
    ------
    ClothcapError
        When ``results`` is empty or the capture has no ground truth.
    """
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
    sizes = [cam.size for cam in capture.cameras]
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

    Parameters
    ----------
    capture : Capture
        A synthetic capture.
    results : dict of int to FrameResult
        Frame number -> its correspondence result.
    params : MeshParams, optional
        The mesh stage's settings (defaults if None).

    Returns
    -------
    dict
        The scores above, with mesh_frames and hole_fraction_per_frame; the jitter and
        flexible-region scores need 3 or more frames.

    Raises
    ------
    ClothcapError
        When ``results`` is empty or the capture has no ground truth.
    """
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


def evaluate_retarget(
    capture: Capture,
    *,
    basis_file: str | os.PathLike | None = None,
    max_frames: int | None = None,
    pose_prior: float = POSE_PRIOR,
) -> dict:
    """Retarget a synthetic capture's own skeleton motion and score it against the truth.

    The frames not in the basis are driven by the capture's skeleton (``truth/skeleton.npz``;
    the basis frames' poses only give the motion before them) and compared with the
    simulated cloth (``truth/markers.npz`` vertices).

    Parameters
    ----------
    capture : Capture
        With ``retarget/basis.npz`` and ground truth.
    basis_file : str or path, optional
        The basis (default ``CAPTURE/retarget/basis.npz``).
    max_frames : int, optional
        Score at most this many of those frames (evenly spread).
    pose_prior : float
        The pose-space prior's weight (``Retargeter``; 0: the paper's MeshIK).

    Returns
    -------
    dict
        ``retarget_rmse_mm`` (over all scored vertices and frames),
        ``retarget_frame_rmse_mm_median`` and ``_max``, ``basis_rmse_mm`` (the basis meshes
        against the truth at their own frames: the capture's error), ``frames_scored``,
        ``basis_poses``, ``ms_per_frame_median``, ``pose_prior``;
        ``retarget_rmse_mm_with_history`` over the ``frames_with_history`` (those with the
        basis's whole motion history, 1/3 s, inside the capture); where the error lies:
        ``retarget_rmse_mm_by_height`` (the vertices in quarters by their mean height over the
        scored frames, ``top`` to ``bottom``: on pants the hems swing most) and
        ``retarget_rmse_mm_by_panel`` (the pattern's panels, when the mesh is the garment's);
        and per scored frame, ``frames`` and ``retarget_frame_rmse_mm``.

    Raises
    ------
    ClothcapError
        When the ground truth is unreadable or does not match the capture's frames or vertices,
        or every frame of the capture is in the basis (nothing left to score).
    """
    path = Path(basis_file) if basis_file is not None else basis_path(capture.root)
    basis = load_basis(path)
    truth_path = Path(capture.root) / "truth" / "markers.npz"
    try:
        with np.load(truth_path) as data:
            truth = data["vertices"].astype(np.float64)
            truth_frames = data["frames"].astype(np.int64)
    except (OSError, KeyError, ValueError) as exc:
        raise ClothcapError(f"{truth_path}: no readable ground truth ({exc})") from None
    skeleton = capture_skeleton(capture)
    frames = np.asarray(list(capture.info.frames))
    if not np.array_equal(truth_frames, frames) or truth.shape[1] != basis.meshes.shape[1]:
        raise ClothcapError(f"{truth_path}: its frames or vertices do not match the capture")
    rows = np.flatnonzero(~np.isin(frames, basis.frames))
    if max_frames is not None and len(rows) > max_frames:
        rows = rows[np.unique(np.linspace(0, len(rows) - 1, int(max_frames)).round().astype(int))]
    if len(rows) == 0:
        raise ClothcapError(f"{path}: every frame of the capture is in the basis")
    j = len(REQUIRED_JOINTS)
    solve = np.zeros(len(frames), bool)
    solve[rows] = True
    result = retarget(
        basis,
        skeleton.positions[:, :j],
        skeleton.root_rotation,
        fps=capture.info.fps,
        retargeter=basis_retargeter(basis, path, pose_prior),
        solve_frames=solve,
    )
    err = np.sum((result.vertices - truth[rows]) ** 2, axis=2)  # (T, V) m^2
    basis_rows = np.searchsorted(frames, basis.frames)
    basis_err = np.sum((basis.world_meshes() - truth[basis_rows]) ** 2, axis=2)
    per_frame = 1000 * np.sqrt(err.mean(axis=1))
    lags = basis.history_lags
    with_history = rows >= (int(np.max(lags)) if lags is not None and len(lags) else 0)
    return {
        "retarget_rmse_mm": 1000 * float(np.sqrt(err.mean())),
        "retarget_frame_rmse_mm_median": float(np.median(per_frame)),
        "retarget_frame_rmse_mm_max": float(per_frame.max()),
        "basis_rmse_mm": 1000 * float(np.sqrt(basis_err.mean())),
        "frames_scored": int(len(rows)),
        # The first frames of a take have no motion history for the prior (clamped at the
        # first frame) and, on the studio's pants, cloth still settling from its rest shape.
        "retarget_rmse_mm_with_history": 1000 * float(np.sqrt(err[with_history].mean()))
        if with_history.any()
        else float("nan"),
        "frames_with_history": int(with_history.sum()),
        "basis_poses": basis.n_poses,
        "ms_per_frame_median": 1000 * float(np.median(result.seconds)),
        "pose_prior": float(pose_prior),
        "retarget_rmse_mm_by_height": _rmse_by_height(err, truth[rows, :, 2].mean(axis=0)),
        "retarget_rmse_mm_by_panel": _rmse_by_panel(err, capture),
        "frames": frames[rows].tolist(),
        "retarget_frame_rmse_mm": per_frame.tolist(),
    }


def _rmse_by_height(err: np.ndarray, height: np.ndarray) -> dict:
    """RMSE (mm) of the vertices in quarters by height (V,) metres: top, upper, lower, bottom.
    err : (T, V) squared errors, m^2."""
    quarter = np.digitize(height, np.quantile(height, [0.25, 0.5, 0.75]))  # 0 lowest
    names = ("bottom", "lower", "upper", "top")
    return {
        names[q]: 1000 * float(np.sqrt(err[:, quarter == q].mean()))
        for q in (3, 2, 1, 0)
        if np.any(quarter == q)
    }


def _rmse_by_panel(err: np.ndarray, capture: Capture) -> dict:
    """RMSE (mm) per pattern panel, each vertex in the panel of a triangle using it; empty
    when the mesh's vertices are not the garment's."""
    garment = capture.pattern.garment
    if garment.n_vertices != err.shape[1]:
        return {}
    panel = np.full(garment.n_vertices, -1)
    panel[garment.faces.ravel()] = np.repeat(garment.face_panel, 3)
    return {
        name: 1000 * float(np.sqrt(err[:, panel == i].mean()))
        for i, name in enumerate(garment.panel_names)
        if np.any(panel == i)
    }
