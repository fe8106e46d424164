"""The report of a capture (``clothcap report``): what every stage left in the capture
folder, with the ground-truth scores of a synthetic capture, as one self-contained HTML page
(``clothcap.analysis.report.build_report``).

It reads the store (``clothcap.store``) and the stages' outputs; it sits above the stages.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from clothcap.analysis.evaluate import (
    evaluate_acquisition,
    load_truth,
    score_frame,
    visible_markers,
)
from clothcap.analysis.overlay import draw_overlay
from clothcap.analysis.report import TEXTURE_DPI, build_report
from clothcap.detect.blur import BLURRED_PX, blur_warnings
from clothcap.errors import ClothcapError
from clothcap.mesh import load_mesh_sequence
from clothcap.pattern.texture import pattern_texture
from clothcap.stages.export import export_flags, hold_previous
from clothcap.store.capture import Capture
from clothcap.store.layout import (
    acquire_summary_path,
    detections_path,
    mesh_path,
    report_path,
    timings_path,
)
from clothcap.store.results import (
    check_mesh_current,
    check_results_current,
    load_json,
    load_results,
    load_stage_detections,
)


def report_capture(
    capture: Capture,
    out: str | os.PathLike | None = None,
    n_overlays: int = 2,
    compare: Sequence[Capture] = (),
) -> Path:
    """Write the capture's self-contained HTML report (``report.html`` by default).

    Only results that derive from the capture's current inputs are reported (stale ones
    are refused, naming the stage to rerun).

    Parameters
    ----------
    capture : Capture
    out : the HTML file to write (``CAPTURE/report.html`` by default)
    n_overlays : frames whose detections are drawn over the first two cameras' images
    compare : other captures of the same footage and pattern with their own results (e.g. the
        capture copied and acquired with ``--tracking off``): their per-frame recovery is
        plotted beside this capture's ("Runs compared")

    Returns
    -------
    Path
        The report written.
    """
    root = capture.root
    out = Path(out) if out is not None else report_path(root)
    # Only results that derive from the current inputs are reported.
    if mesh_path(root).exists():
        check_mesh_current(capture)  # (its results too)
    else:
        check_results_current(capture)
    results = load_results(capture)
    frames = sorted(results)
    m = capture.pattern.n_markers
    summary: dict = {"total_markers": m, "fps": capture.info.fps}
    per_frame: dict = {}
    if results:
        recovered = np.array([len(results[f].marker_ids) for f in frames], dtype=float)
        budgets = [results[f].budget for f in frames if results[f].budget is not None]
        summary["recovered"] = float(recovered.mean())
        if budgets:
            summary["colour_bits"] = float(np.mean([b.colour_bits for b in budgets]))
            summary["strain_bits"] = float(np.mean([b.strain_bits for b in budgets]))
        per_frame["recovered_percentage"] = 100 * recovered / m
        tracked = [results[f].iterations[0] for f in frames if results[f].iterations]
        if any(it.tracked for it in tracked):
            # Where a sequence was hard: what tracking alone carried into each frame.
            per_frame["tracked_percentage"] = np.array(
                [
                    100 * it[0].reconstructed / m if it and it[0].tracked else np.nan
                    for it in (results[f].iterations for f in frames)
                ]
            )
    try:
        scores = evaluate_acquisition(capture, results) if results else None
    except ClothcapError:
        scores = None
    if scores is not None:
        per_frame["recovered_of_visible_percentage"] = _recovered_of_visible(
            capture, results, frames
        )
        summary["ground_truth"] = {
            "recovered of visible (%)": 100 * scores["recovered_fraction_of_visible"],
            "mislabelled (%)": 100 * scores["mislabeled_fraction"],
            "3D RMSE (mm)": scores["rmse_mm"],
        }
    mesh = None
    if mesh_path(root).exists():
        seq = load_mesh_sequence(mesh_path(root))
        per_frame["hole_fraction"] = 1.0 - seq.observed.mean(axis=1)
        vertices = seq.vertices
        if np.isnan(vertices).any():
            vertices = hold_previous(vertices)
        mesh = {
            "vertices": vertices.astype(np.float32),
            "faces": seq.faces,
            "flags": export_flags(seq),
            "fps": capture.info.fps,
        }
        if np.array_equal(seq.faces, capture.pattern.garment.faces):
            # The print on the cloth, with the exports' UVs (the panels' flat layout).
            texture = pattern_texture(capture.pattern, TEXTURE_DPI)
            mesh.update(texture=texture.image, face_uvs=texture.face_uvs)
    per_camera: dict = {}
    for cam in capture.camera_names:
        counts = []
        for f in frames:
            p = detections_path(root, cam, f)
            counts.append(len(load_stage_detections(p, root).centres) if p.exists() else 0)
        if counts:
            per_camera[cam] = np.array(counts)
    overlays = []
    chosen = frames[:: max(1, len(frames) // max(n_overlays, 1))][:n_overlays] if frames else []
    for f in chosen:
        for c, cam in enumerate(capture.camera_names[:2]):
            p = detections_path(root, cam, f)
            if not p.exists():
                continue
            det = load_stage_detections(p, root)
            labels = results[f].labels[c] if c < len(results[f].labels) else None
            guided = results[f].guided[c] if c < len(results[f].guided) else np.zeros((0, 2))
            image = capture.read_frame(cam, f)
            rgb = draw_overlay(image, np.concatenate([det.centres, guided]), det.links, labels)
            # JPEG: a noisy camera image compresses ten times better than as PNG.
            ok, jpg = cv2.imencode(".jpg", rgb[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 88])
            overlays.append((f"{cam}, frame {f}: {len(det.centres)} markers", jpg.tobytes()))
    iterations = []
    if results:
        mid = results[frames[len(frames) // 2]]
        colour = mid.budget.colour_bits if mid.budget is not None else 0.0
        for it in mid.iterations:
            iterations.append(
                {
                    "n_neighbours": it.n_neighbours,
                    "colour_bits": colour,
                    "strain_bits": it.strain_bits,
                    "information_bits": it.information_bits,
                    "label": "tracked"
                    if it.tracked
                    else f"N = {it.n_neighbours}" + (", proximity" if it.proximity else ""),
                }
            )
    reprojection = np.concatenate([results[f].reprojection_px for f in frames]) if results else None
    timings = load_json(timings_path(root))
    blur = _motion_blur(capture, frames)
    own_visible = per_frame.get("recovered_of_visible_percentage")
    own_visible = dict(zip(frames, own_visible, strict=True)) if own_visible is not None else None
    runs = _runs(capture, results, list(compare), own_visible) if compare else None
    return build_report(
        out,
        title=f"clothcap capture: {capture.info.name}",
        summary=summary,
        per_frame=per_frame or None,
        per_camera=per_camera or None,
        reprojection_px=reprojection,
        budget_iterations=iterations or None,
        stage_seconds=timings or None,
        overlays=overlays or None,
        mesh=mesh,
        cameras=capture.cameras,
        motion_blur=blur,
        runs=runs,
    )


def _motion_blur(capture: Capture, frames: list[int]) -> dict | None:
    """The report's motion-blur section: per camera over the frames, and the warnings."""
    summary = load_json(acquire_summary_path(capture.root)) or {}
    table = summary.get("motion_blur") or {}
    if not table or not frames:
        return None
    blur_px = {
        cam: np.array([table[cam].get(str(f), {}).get("median_px", np.nan) for f in frames])
        for cam in capture.camera_names
        if cam in table
    }
    lengths = {
        cam: {int(f): (c["median_px"], c["p90_px"]) for f, c in cells.items()}
        for cam, cells in table.items()
    }
    speed = {
        cam: {
            int(f): c["speed_px_per_frame"] for f, c in cells.items() if c.get("speed_px_per_frame")
        }
        for cam, cells in table.items()
    }
    return {
        "frames": frames,
        "blur_px": blur_px,
        "blurred_px": BLURRED_PX,
        "warnings": blur_warnings(lengths, speed, capture.info.fps),
    }


def _run_mode(results: dict) -> str:
    """Whether a run's identities were tracked: ``tracked`` or ``per frame``."""
    tracked = any(r.iterations and r.iterations[0].tracked for r in results.values())
    return "tracked" if tracked else "per frame"


def _runs(capture: Capture, results: dict, others: list[Capture], own_visible: dict | None) -> dict:
    """The "Runs compared" data: this capture's and each other's per-frame recovery (the
    recovered of visible too where every run has the ground truth), over the frames of any;
    ``own_visible`` is this capture's recovered of visible per frame, when already scored."""
    m = capture.pattern.n_markers
    if not results:
        raise ClothcapError(f"{capture.root}: no acquisition results to compare (run acquire)")
    runs = [(capture, results)]
    for other in others:
        if other.pattern.n_markers != m or not np.array_equal(
            other.pattern.neighbours, capture.pattern.neighbours
        ):
            raise ClothcapError(
                f"{other.root}: its pattern ({other.pattern.n_markers} markers) is not "
                f"{capture.root}'s ({m}): --compare takes runs of the same footage"
            )
        check_results_current(other)
        other_results = load_results(other)
        if not other_results:
            raise ClothcapError(f"{other.root}: no acquisition results to compare (run acquire)")
        if not set(other_results) & set(results):
            raise ClothcapError(f"{other.root}: its results share no frame with {capture.root}'s")
        runs.append((other, other_results))
    frames = sorted(set().union(*(res.keys() for _, res in runs)))
    truth = all((c.root / "truth").is_dir() for c, _ in runs)
    series: dict[str, dict[str, np.ndarray]] = {}
    for cap, res in runs:
        label = f"{cap.root.name} ({_run_mode(res)})"
        if label in series:  # two folders of the same name
            label = f"{cap.root} ({_run_mode(res)})"
        recovered = np.array([len(res[f].marker_ids) if f in res else np.nan for f in frames])
        one = {"recovered_percentage": 100 * recovered / m}
        if truth:
            have = [f for f in frames if f in res]
            if cap is capture and own_visible is not None:
                scores = own_visible
            else:
                scores = dict(zip(have, _recovered_of_visible(cap, res, have), strict=True))
            one["recovered_of_visible_percentage"] = np.array(
                [scores.get(f, np.nan) for f in frames]
            )
        series[label] = one
    return {"frames": frames, "series": series}


def _recovered_of_visible(capture: Capture, results: dict, frames: list[int]) -> np.ndarray:
    """(T,) per frame, the visible markers recovered with their true identity, percent."""
    truth = load_truth(capture)
    index = {int(f): i for i, f in enumerate(truth["frames"])}
    visible = visible_markers(truth["visible_fraction"])
    out = []
    for f in frames:
        t = index[f]
        s = score_frame(results[f], truth["marker_centres"][t], visible[t])
        out.append(100 * s["visible_recovered"] / max(s["visible"], 1))
    return np.asarray(out)


__all__ = ["report_capture"]
