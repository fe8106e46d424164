"""The mesh benchmark (``clothcap bench mesh``): seconds per frame of meshing, hole filling
and smoothing on acquired frames of the benchmark scenes."""

from __future__ import annotations

import time
from pathlib import Path

from clothcap.bench.defaults import MESH_FRAMES
from clothcap.bench.scenes import MESH_SCENES, peak_rss_mb, prepare_scene
from clothcap.mesh import MeshParams, process_sequence
from clothcap.progress import RecordedProgress
from clothcap.stages.acquire import acquire_capture
from clothcap.store.results import load_results


def bench_mesh(cache: Path, n_frames: int = MESH_FRAMES) -> dict:
    """Per-frame mesh processing time (meshing, filling, smoothing) on acquired frames.

    Parameters
    ----------
    cache : folder of the benchmark captures (``prepare_scene``)
    n_frames : frames per scene

    Returns
    -------
    dict
        Per scene: markers, frames, wall and CPU seconds per frame (and by stage) and the
        mean hole fraction; and ``peak_rss_mb``.
    """
    out = {}
    for name in MESH_SCENES:
        capture = prepare_scene(name, cache, n_frames)
        acquire_capture(capture, workers=2, progress=False)
        results = load_results(capture)
        frames = sorted(results)
        ids = [results[f].marker_ids for f in frames]
        pts = [results[f].points for f in frames]
        phases = RecordedProgress()
        c0 = time.process_time()
        t0 = time.perf_counter()
        seq = process_sequence(capture.pattern, ids, pts, params=MeshParams(), progress=phases)
        total = time.perf_counter() - t0
        cpu = time.process_time() - c0
        per_stage: dict[str, float] = {}
        prev = t0
        for phase, _, t, _ in phases.records:
            stage = phase.removeprefix("mesh: ")
            per_stage[stage] = per_stage.get(stage, 0.0) + (t - prev)
            prev = t
        out[name] = {
            "markers": capture.pattern.n_markers,
            "frames": len(frames),
            "seconds_per_frame": total / len(frames),
            # CPU seconds of this process (all its threads): less sensitive to other load.
            "cpu_seconds_per_frame": cpu / len(frames),
            "seconds_per_frame_by_stage": {k: v / len(frames) for k, v in per_stage.items()},
            "hole_fraction_mean": float(1.0 - seq.observed.mean()),
        }
    out["peak_rss_mb"] = peak_rss_mb()
    return out


__all__ = ["bench_mesh"]
