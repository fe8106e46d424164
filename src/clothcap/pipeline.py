"""Stage runners: each pipeline stage applied to a capture folder, frame by frame.

The stages themselves are functions over arrays in their subpackages; this module reads
their inputs from the capture folder, writes their outputs back (docs/formats.md) and
skips what is already complete, so an interrupted run resumes where it stopped.

    measure   flat/CAM.png           -> pattern.json (reference colours, colour sigma)
    acquire   footage/               -> detect/CAM/NNNNNN.npz, correspond/NNNNNN.npz,
                                        correspond/summary.json
    mesh      correspond/            -> mesh/meshes.npz
    export    mesh/meshes.npz        -> export/NAME.EXT (USD, Alembic, PC2, MDD, OBJ, PLY, glTF)
    report    all of the above       -> report.html
    run       all stages in order, each skipped when its output is newer than its inputs;
              stage wall times in timings.json
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.io.atomic import write_text_atomic
from clothcap.io.capture import Capture, open_capture


# --------------------------------------------------------------------------- measure
@dataclass(frozen=True)
class Measurement:
    """What ``measure_capture`` found.

    reference : ReferenceMeasurement from the flat images (reference colours, flat sigma)
    sigma : the colour-model sigma written to the pattern (colour-plane units)
    sigma_flat : sigma of the flat images alone (camera noise only)
    sigma_frames : per bootstrap frame, the sigma of its final matches
    """

    reference: object
    sigma: float
    sigma_flat: float
    sigma_frames: tuple[float, ...]


def measure_capture(capture: Capture, *, bootstrap_frames: int = 3) -> Measurement:
    """Measure the pattern's reference colours and the colour model's sigma.

    Reference colours come from ``flat/`` images (the printed cloth laid flat, seen by the
    capture cameras). The flat images only show camera noise; the worn cloth adds shading,
    inter-reflection and tilt, so sigma is then estimated from the matches of a few
    capture frames, corresponded with a generous sigma (the paper's "variance computed
    empirically for each recording set-up"). Updates ``pattern.json`` atomically.
    """
    from clothcap.correspond.iterate import correspond_frame
    from clothcap.correspond.reference import measure_reference_colours
    from clothcap.detect import detect_frame
    from clothcap.pattern.patternfile import save_pattern

    cams, images = [], []
    for cam in capture.calibration:
        img = capture.read_flat(cam.name)
        if img is not None:
            cams.append(cam)
            images.append(img)
    if not images:
        raise ClothcapError(
            f"{capture.root / 'flat'}: no images of the flat cloth (flat/CAM.png): photograph "
            "the printed cloth laid flat with the capture cameras first"
        )
    ref = measure_reference_colours(capture.pattern, cams, images)
    pattern = capture.pattern.with_reference(ref.reference_plane, ref.sigma)
    frames = list(capture.info.frames)
    if bootstrap_frames > 0 and frames:
        picks = sorted({frames[int(i)] for i in np.linspace(0, len(frames) - 1, bootstrap_frames)})
    else:
        picks = []
    generous = max(4.0 * ref.sigma, 0.03)
    sigmas = []
    for frame in picks:
        markers = []
        for cam in capture.calibration:
            try:
                markers.append(detect_frame(capture.read_frame(cam.name, frame)))
            except ClothcapError:
                markers.append(None)
        res = correspond_frame(pattern, capture.calibration, markers, sigma=generous, frame=frame)
        if res.budget is not None and np.isfinite(res.budget.sigma_measured):
            sigmas.append(float(res.budget.sigma_measured))
    sigma = max(float(np.median(sigmas)), ref.sigma) if sigmas else ref.sigma
    save_pattern(pattern.with_reference(ref.reference_plane, sigma), capture.root / "pattern.json")
    return Measurement(ref, sigma, ref.sigma, tuple(sigmas))


# --------------------------------------------------------------------------- acquire
@dataclass(frozen=True)
class AcquireSummary:
    """What ``acquire_capture`` did.

    frames : list of int, the frames asked for
    computed : list of int, frames processed in this run (the rest were already complete)
    problems : dict frame -> list of str, cameras that were missing or unreadable
    seconds_per_frame : dict frame -> float, wall time of each processed frame
    """

    frames: list[int]
    computed: list[int]
    problems: dict[int, list[str]] = field(default_factory=dict)
    seconds_per_frame: dict[int, float] = field(default_factory=dict)


def frame_result_path(root: str | os.PathLike, frame: int) -> Path:
    """``CAPTURE/correspond/NNNNNN.npz``, the result of one frame."""
    return Path(root) / "correspond" / f"{int(frame):06d}.npz"


def parse_frames(spec: str | None, capture: Capture) -> list[int]:
    """Frames named by ``A:B`` (absolute, B exclusive), ``A:``, ``:B`` or ``N``; all if None."""
    frames = capture.info.frames
    if spec is None or spec == "":
        return list(frames)
    try:
        if ":" in spec:
            a, b = spec.split(":", 1)
            lo = int(a) if a.strip() else frames.start
            hi = int(b) if b.strip() else frames.stop
            chosen = list(range(lo, hi))
        else:
            chosen = [int(spec)]
    except ValueError:
        raise ClothcapError(
            f"--frames {spec!r}: expected A:B, A:, :B or N (frame numbers)"
        ) from None
    outside = [f for f in chosen if f not in frames]
    if not chosen or outside:
        raise ClothcapError(
            f"--frames {spec!r}: the capture has frames {frames.start}..{frames.stop - 1}"
        )
    return chosen


def _result_complete(path: Path) -> bool:
    from clothcap.correspond.iterate import load_frame_result

    if not path.exists():
        return False
    try:
        load_frame_result(path)
    except ClothcapError:
        return False
    return True


# Per-process state of pool workers: the opened capture and its rest distances, loaded once
# by the initializer rather than once per frame.
_WORKER: dict = {}


def _init_worker(root: str, sigma: float, detect_params, correspond_params) -> None:
    import cv2

    from clothcap.correspond.strain import rest_distances

    cv2.setNumThreads(1)
    capture = open_capture(root, check_footage=False)
    edge = capture.pattern.garment.marker_edge_m
    _WORKER.update(
        capture=capture,
        sigma=sigma,
        detect_params=detect_params,
        correspond_params=correspond_params,
        rest=rest_distances(capture.pattern, correspond_params.strain_radius_edges * edge),
    )


def _acquire_frame(frame: int) -> tuple[int, list[str], float]:
    """Detect, correspond and reconstruct one frame in a worker; write its files."""
    from clothcap.correspond.iterate import correspond_frame, save_frame_result
    from clothcap.detect import detect_frame, detections_path, save_detections

    t0 = time.perf_counter()
    w = _WORKER
    capture: Capture = w["capture"]
    markers, problems = [], []
    for cam in capture.calibration:
        try:
            image = capture.read_frame(cam.name, frame)
            if image.shape[:2] != (cam.size[1], cam.size[0]):
                raise ClothcapError(
                    f"camera {cam.name} frame {frame}: image is {image.shape[1]}x"
                    f"{image.shape[0]}, calibration says {cam.size[0]}x{cam.size[1]}"
                )
        except ClothcapError as exc:
            problems.append(str(exc))
            markers.append(None)
            continue
        det = detect_frame(image, w["detect_params"])
        save_detections(detections_path(capture.root, cam.name, frame), det)
        markers.append(det)
    result = correspond_frame(
        capture.pattern,
        capture.calibration,
        markers,
        sigma=w["sigma"],
        params=w["correspond_params"],
        rest=w["rest"],
        frame=frame,
    )
    save_frame_result(result, frame_result_path(capture.root, frame))
    return frame, problems, time.perf_counter() - t0


def acquire_capture(
    capture: Capture,
    frames: Iterable[int] | None = None,
    *,
    workers: int = 1,
    sigma: float | None = None,
    detect_params=None,
    correspond_params=None,
    force: bool = False,
    progress: bool = True,
) -> AcquireSummary:
    """Run acquisition (detect, correspond, reconstruct) over frames of a capture.

    capture : Capture
    frames : absolute frame numbers (all if None)
    workers : processes working on frames in parallel (frames are independent)
    sigma : colour-model sigma; the measured ``pattern.colour_sigma`` if None
    force : recompute frames whose results already exist
    returns : AcquireSummary; results are in ``correspond/`` and ``detect/``
    """
    from tqdm import tqdm

    from clothcap.correspond.iterate import CorrespondParams
    from clothcap.detect import DetectParams

    frames = list(capture.info.frames if frames is None else frames)
    if sigma is None:
        sigma = capture.pattern.colour_sigma
    if sigma is None:
        raise ClothcapError(
            f"{capture.root / 'pattern.json'}: the colour model is not measured yet; run "
            f"'clothcap pattern measure {capture.root}' (or give --sigma)"
        )
    if workers < 1:
        raise ClothcapError(f"--workers must be at least 1, got {workers}")
    detect_params = detect_params or DetectParams()
    correspond_params = correspond_params or CorrespondParams()
    todo = [f for f in frames if force or not _result_complete(frame_result_path(capture.root, f))]
    summary = AcquireSummary(frames, todo)
    init = (str(capture.root), float(sigma), detect_params, correspond_params)
    bar = tqdm(total=len(todo), desc="acquire", unit="frame", disable=not progress or None)
    try:
        if workers == 1 or len(todo) <= 1:
            _init_worker(*init)
            results = (_acquire_frame(f) for f in todo)
            for frame, problems, secs in results:
                _record(summary, frame, problems, secs, bar)
        else:
            with ProcessPoolExecutor(workers, initializer=_init_worker, initargs=init) as pool:
                futures = [pool.submit(_acquire_frame, f) for f in todo]
                for fut in as_completed(futures):
                    _record(summary, *fut.result(), bar)
    finally:
        bar.close()
        _WORKER.clear()
    _write_summary(capture, summary)
    return summary


def _record(summary: AcquireSummary, frame, problems, secs, bar) -> None:
    if problems:
        summary.problems[frame] = problems
        for p in problems:
            bar.write(f"clothcap: frame {frame}: {p} (processed with the other cameras)")
    summary.seconds_per_frame[frame] = secs
    bar.update(1)


def _write_summary(capture: Capture, summary: AcquireSummary) -> None:
    """Merge this run into ``correspond/summary.json`` (timings and problems per frame)."""
    path = capture.root / "correspond" / "summary.json"
    old = {}
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError):
            old = {}
    secs = {
        **old.get("seconds_per_frame", {}),
        **{str(k): v for k, v in summary.seconds_per_frame.items()},
    }
    probs = {**old.get("problems", {}), **{str(k): v for k, v in summary.problems.items()}}
    for f in summary.computed:
        if f not in summary.problems:
            probs.pop(str(f), None)
    doc = {
        "format": "clothcap.acquire-summary",
        "version": 1,
        "seconds_per_frame": secs,
        "problems": probs,
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(doc, indent=1, sort_keys=True))


def load_results(capture: Capture, frames: Iterable[int] | None = None) -> dict:
    """The frame results present in ``correspond/`` (frame -> FrameResult)."""
    from clothcap.correspond.iterate import load_frame_result

    frames = capture.info.frames if frames is None else frames
    out = {}
    for f in frames:
        p = frame_result_path(capture.root, f)
        if p.exists():
            out[f] = load_frame_result(p)
    return out


# --------------------------------------------------------------------------- mesh
def mesh_path(root: str | os.PathLike) -> Path:
    """``CAPTURE/mesh/meshes.npz``, the mesh sequence of a capture."""
    return Path(root) / "mesh" / "meshes.npz"


def mesh_capture(capture: Capture, *, params=None, progress: bool = True):
    """Mesh, hole-fill and smooth the acquired frames into ``mesh/meshes.npz``.

    Every frame of the capture takes part; a frame without an acquisition result counts as
    a frame with no recovered markers (filled from the others). Returns the MeshSequence.
    """
    from tqdm import tqdm

    from clothcap.mesh import MeshParams, process_sequence, save_mesh_sequence

    results = load_results(capture)
    if not results:
        raise ClothcapError(
            f"{capture.root / 'correspond'}: no acquisition results; run "
            f"'clothcap acquire {capture.root}' first"
        )
    frames = list(capture.info.frames)
    empty_ids, empty_pts = np.zeros(0, np.int64), np.zeros((0, 3))
    ids = [results[f].marker_ids if f in results else empty_ids for f in frames]
    pts = [results[f].points if f in results else empty_pts for f in frames]
    bar: list = [None, None]  # the current stage's name and tqdm bar: one bar at a time

    def report(stage: str, done: int, total: int) -> None:
        if not progress:
            return
        if bar[0] != stage:
            if bar[1] is not None:
                bar[1].close()
            bar[0], bar[1] = stage, tqdm(total=total, desc=f"mesh: {stage}", unit="frame")
        bar[1].n = done
        bar[1].refresh()

    try:
        seq = process_sequence(
            capture.pattern, ids, pts, params=params or MeshParams(), progress=report
        )
    finally:
        if bar[1] is not None:
            bar[1].close()
    save_mesh_sequence(seq, mesh_path(capture.root))
    return seq


def export_flags(seq) -> np.ndarray:
    """(T, V) uint8 per-vertex export flags: 1 observed, 2 linear fill, 3 MeshIK fill, 0 none."""
    from clothcap.io.export import (
        FLAG_FILLED_LINEAR,
        FLAG_FILLED_MESHIK,
        FLAG_OBSERVED,
        FLAG_UNKNOWN,
    )
    from clothcap.mesh.holes import FILL_LINEAR, FILL_MESHIK

    flags = np.full(seq.observed.shape, FLAG_UNKNOWN, dtype=np.uint8)
    flags[seq.observed] = FLAG_OBSERVED
    flags[seq.filled_by == FILL_LINEAR] = FLAG_FILLED_LINEAR
    flags[seq.filled_by == FILL_MESHIK] = FLAG_FILLED_MESHIK
    return flags


def export_capture(
    capture: Capture, fmt: str = "usd", out: str | os.PathLike | None = None
) -> Path:
    """Write the capture's mesh sequence for other tools; returns the path written.

    fmt : a key of ``clothcap.io.export.FORMATS`` (usd, abc, pc2, mdd, obj, ply, glb)
    out : file (or folder, for obj/ply) to write; ``export/<name>.<fmt>`` by default
    """
    from clothcap.io.export import _ALIASES, FORMATS, export_mesh_sequence
    from clothcap.mesh import load_mesh_sequence

    path = mesh_path(capture.root)
    if not path.exists():
        raise ClothcapError(f"{path}: no mesh sequence; run 'clothcap mesh {capture.root}' first")
    seq = load_mesh_sequence(path)
    key = _ALIASES.get(fmt.lower(), fmt.lower())
    if key not in FORMATS:
        raise ClothcapError(f"unknown export format {fmt!r}; choose from {sorted(FORMATS)}")
    if out is None:
        suffix = "" if key in ("obj", "ply") else f".{key}"
        out = capture.root / "export" / f"{capture.info.name}{suffix}"
    vertices = seq.vertices
    if np.isnan(vertices).any():
        # Skipped frames have no shape: hold the previous complete frame (documented).
        vertices = _hold_previous(vertices)
    return export_mesh_sequence(
        out,
        key,
        vertices,
        seq.faces,
        capture.info.fps,
        export_flags(seq),
        name=capture.info.name,
        start_frame=capture.info.first_frame,
    )


def _hold_previous(vertices: np.ndarray) -> np.ndarray:
    v = vertices.copy()
    bad = np.isnan(v).any(axis=(1, 2))
    if bad.all():
        raise ClothcapError("every frame of the mesh sequence was skipped: nothing to export")
    good = np.flatnonzero(~bad)
    src = good[np.clip(np.searchsorted(good, np.arange(len(v)), side="right") - 1, 0, None)]
    return v[src]


# --------------------------------------------------------------------------- report
def report_capture(
    capture: Capture, out: str | os.PathLike | None = None, n_overlays: int = 2
) -> Path:
    """Write the capture's self-contained HTML report (``report.html`` by default)."""
    import cv2

    from clothcap.analysis.overlay import draw_overlay
    from clothcap.analysis.report import build_report
    from clothcap.detect import detections_path, load_detections
    from clothcap.mesh import load_mesh_sequence

    root = capture.root
    out = Path(out) if out is not None else root / "report.html"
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
    try:
        from clothcap.analysis.evaluate import evaluate_acquisition

        scores = evaluate_acquisition(capture, results) if results else None
    except ClothcapError:
        scores = None
    if scores is not None:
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
            vertices = _hold_previous(vertices)
        mesh = {
            "vertices": vertices.astype(np.float32),
            "faces": seq.faces,
            "flags": export_flags(seq),
            "fps": capture.info.fps,
        }
    per_camera: dict = {}
    for cam in capture.cameras:
        counts = []
        for f in frames:
            p = detections_path(root, cam, f)
            counts.append(len(load_detections(p).centres) if p.exists() else 0)
        if counts:
            per_camera[cam] = np.array(counts)
    overlays = []
    chosen = frames[:: max(1, len(frames) // max(n_overlays, 1))][:n_overlays] if frames else []
    for f in chosen:
        for c, cam in enumerate(capture.cameras[:2]):
            p = detections_path(root, cam, f)
            if not p.exists():
                continue
            det = load_detections(p)
            labels = results[f].labels[c] if c < len(results[f].labels) else None
            image = capture.read_frame(cam, f)
            rgb = draw_overlay(image, det.centres, det.links, labels)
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
                    "label": f"N = {it.n_neighbours}",
                }
            )
    reprojection = np.concatenate([results[f].reprojection_px for f in frames]) if results else None
    timings = _load_json(root / "timings.json")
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
        cameras=capture.calibration,
    )


def _load_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


# --------------------------------------------------------------------------- run
RUN_STAGES = ("measure", "acquire", "mesh", "export", "report")


def run_capture(
    capture: Capture,
    *,
    workers: int = 1,
    export_format: str = "usd",
    force: bool = False,
    progress: bool = True,
):
    """The main job: measure (if needed), acquire, mesh, export and report.

    Each stage is skipped when its output is newer than its inputs (acquisition resumes
    frame by frame on its own). Yields one line per stage; stage wall times are merged
    into ``timings.json``.
    """
    root = capture.root
    timings = _load_json(root / "timings.json")

    def newer(output: Path, *inputs: Path) -> bool:
        if force or not output.exists():
            return False
        t = output.stat().st_mtime
        return all(not i.exists() or i.stat().st_mtime <= t for i in inputs)

    def timed(stage: str, fn):
        t0 = time.perf_counter()
        value = fn()
        timings[stage] = time.perf_counter() - t0
        write_text_atomic(root / "timings.json", json.dumps(timings, indent=1))
        return value

    if capture.pattern.colour_sigma is None or force:
        res = timed("measure", lambda: measure_capture(capture))
        capture = open_capture(root)
        yield (
            f"measure: reference colours measured; colour sigma {res.sigma:.4f} "
            f"(flat images alone: {res.sigma_flat:.4f})"
        )
    else:
        yield "measure: up to date"
    summary = timed(
        "acquire", lambda: acquire_capture(capture, workers=workers, force=force, progress=progress)
    )
    done = len(summary.frames) - len(summary.computed)
    yield f"acquire: {len(summary.computed)} frame(s) computed, {done} up to date"
    results = sorted((root / "correspond").glob("[0-9]*.npz"))
    newest_result = max(results, key=lambda p: p.stat().st_mtime) if results else root
    if newer(mesh_path(root), newest_result):
        yield "mesh: up to date"
    else:
        seq = timed("mesh", lambda: mesh_capture(capture, progress=progress))
        yield f"mesh: {seq.n_frames} frames meshed and filled"
    out = timed("export", lambda: export_capture(capture, export_format))
    yield f"export: {out}"
    report = timed("report", lambda: report_capture(capture))
    yield f"report: {report}"


# --------------------------------------------------------------------------- demo
def run_demo(out: str | os.PathLike, *, n_frames: int | None = None, workers: int = 2):
    """The demo: synth drop, then ``run_capture`` and the ground-truth scores. Yields lines."""
    from clothcap.analysis.evaluate import evaluate_acquisition
    from clothcap.synth.scenes import make_scene

    out = Path(out)
    root = out / "drop"
    try:
        capture = open_capture(root)
        if n_frames is not None and capture.info.n_frames != n_frames:
            raise ClothcapError("different length")
        yield f"{root}: using the existing drop capture"
    except ClothcapError:
        make_scene("drop", root, n_frames=n_frames, workers=workers, force=True)
        capture = open_capture(root)
        yield f"{root}: synthetic drop capture, {capture.info.n_frames} frames"
    yield from run_capture(capture, workers=workers, progress=True)
    capture = open_capture(root)
    scores = evaluate_acquisition(capture, load_results(capture))
    write_text_atomic(root / "evaluation.json", json.dumps(scores, indent=1))
    yield (
        f"{root / 'correspond'}: {scores['markers_recovered']:.0f} of {scores['markers_total']} "
        f"markers recovered per frame ({100 * scores['recovered_fraction_of_visible']:.1f}% of "
        f"the visible ones), {100 * scores['mislabeled_fraction']:.2f}% mislabelled, "
        f"RMSE {scores['rmse_mm']:.2f} mm"
    )
    yield f"{root / 'evaluation.json'}: all scores"


__all__ = [
    "AcquireSummary",
    "Measurement",
    "acquire_capture",
    "frame_result_path",
    "load_results",
    "measure_capture",
    "parse_frames",
    "report_capture",
    "run_capture",
    "mesh_capture",
    "mesh_path",
    "export_capture",
    "run_demo",
]
