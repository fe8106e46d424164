"""The main job (``clothcap run``): measure (if needed), acquire, mesh, export and report.

A composition of the stages (``clothcap.stages``) and the report
(``clothcap.analysis.capture_report``), so it sits above both: nothing below imports it.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path

from clothcap.analysis.capture_report import report_capture
from clothcap.correspond.tracking import TrackParams
from clothcap.export import check_export_options
from clothcap.io.atomic import write_text_atomic
from clothcap.progress import progress_bar
from clothcap.stages.acquire import acquire_capture
from clothcap.stages.defaults import ACQUIRE_WORKERS, MESH_WINDOW_FRAMES
from clothcap.stages.export import export_capture
from clothcap.stages.measure import measure_capture
from clothcap.stages.mesh import mesh_capture
from clothcap.store.capture import Capture, open_capture
from clothcap.store.layout import mesh_path, timings_path
from clothcap.store.results import load_json

#: The stages of ``run_capture``, in order.
RUN_STAGES = ("measure", "acquire", "mesh", "export", "report")


def run_capture(
    capture: Capture,
    *,
    workers: int = ACQUIRE_WORKERS,
    scheduler: str | None = None,
    export_format: str = "usd",
    mesh_window: int | None = MESH_WINDOW_FRAMES,
    force: bool = False,
    progress: bool = True,
    export_name: str | None = None,
    tracking: TrackParams | None = None,
) -> Iterator[str]:
    """The main job: measure (if needed), acquire, mesh, export and report.

    Acquisition and meshing recompute only what their recorded input fingerprints say is
    out of date (frame by frame, window by window), so an interrupted run resumes. Stage
    wall times are merged into ``timings.json``.

    Parameters
    ----------
    capture : Capture
    workers, scheduler : as ``clothcap.stages.acquire.acquire_capture``'s
    export_format, export_name : as ``clothcap.stages.export.export_capture``'s ``fmt`` and
        ``name``, checked before any stage runs
    mesh_window : as ``clothcap.stages.mesh.mesh_capture``'s ``window_frames``
    force : recompute everything
    progress : show progress (``clothcap.progress.progress_bar``)
    tracking : as ``clothcap.stages.acquire.acquire_capture``'s

    Yields
    ------
    str
        One line per stage.
    """
    check_export_options(export_format, capture.info.name if export_name is None else export_name)
    root = capture.root
    timings = load_json(timings_path(root))
    # One display across the stages; each stage's own bar (frames, windows) runs below it.
    overall = progress_bar(
        len(RUN_STAGES), "run", "stage", enabled=progress, in_logs=False, position=0
    )

    def timed(stage: str, fn):
        overall.set_description(f"run: {stage}")
        t0 = time.perf_counter()
        value = fn()
        timings[stage] = time.perf_counter() - t0
        write_text_atomic(timings_path(root), json.dumps(timings, indent=1))
        overall.update(1)
        return value

    try:
        yield from _run_stages(
            capture,
            timed,
            overall,
            workers,
            scheduler,
            export_format,
            mesh_window,
            force,
            progress,
            export_name=export_name,
            tracking=tracking,
        )
    finally:
        overall.close()


def _run_stages(
    capture,
    timed,
    overall,
    workers,
    scheduler,
    export_format,
    mesh_window,
    force,
    progress,
    *,
    export_name=None,
    tracking=None,
):
    root = capture.root
    if capture.pattern.colour_sigma is None or force:
        res = timed("measure", lambda: measure_capture(capture))
        capture = open_capture(root)
        yield (
            f"measure: reference colours measured; colour sigma {res.sigma:.4f} "
            f"(flat images alone: {res.sigma_flat:.4f})"
        )
    else:
        overall.update(1)
        yield "measure: up to date"
    summary = timed(
        "acquire",
        lambda: acquire_capture(
            capture,
            workers=workers,
            scheduler=scheduler,
            force=force,
            progress=progress,
            tracking=tracking,
        ),
    )
    done = len(summary.frames) - len(summary.computed)
    yield f"acquire: {len(summary.computed)} frame(s) computed, {done} up to date"
    for warning in summary.warnings:
        yield f"acquire: warning: {warning}"

    def stamp(path: Path):
        return path.stat().st_mtime_ns if path.exists() else None

    before = stamp(mesh_path(root))
    seq = timed(
        "mesh",
        lambda: mesh_capture(capture, window_frames=mesh_window, force=force, progress=progress),
    )
    if before is not None and stamp(mesh_path(root)) == before:
        yield "mesh: up to date"
    else:
        yield f"mesh: {seq.n_frames} frames meshed and filled"
    out = timed("export", lambda: export_capture(capture, export_format, name=export_name))
    yield f"export: {out}"
    report = timed("report", lambda: report_capture(capture))
    yield f"report: {report}"


__all__ = ["RUN_STAGES", "run_capture"]
