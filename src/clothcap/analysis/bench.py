"""Benchmarks (``clothcap bench``): time and memory, reported, never asserted in tests.

Each benchmark prepares its synthetic captures once under a cache folder (default
``.cache/bench``), then times the stage frame by frame in this process and reports medians.
"""

from __future__ import annotations

import resource
import time
from pathlib import Path

import numpy as np

#: The acquisition benchmark's scenes: the paper's drop, and a sheet at the pants' scale
#: (about 3000 markers, 8 cameras at 640x480; paper section 6.1).
ACQUIRE_SCENES = {
    "drop": dict(scene="drop", marker_edge_m=None, n_cameras=None),
    "pants_scale_sheet": dict(scene="drop", marker_edge_m=0.016, n_cameras=8),
}


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def prepare_scene(name: str, cache: Path, n_frames: int, workers: int = 2):
    """The benchmark capture ``name`` (made once, cached), measured, opened."""
    from clothcap.io.capture import open_capture
    from clothcap.pipeline import measure_capture
    from clothcap.synth.scenes import make_scene

    spec = ACQUIRE_SCENES[name]
    root = cache / f"{name}-{n_frames}"
    try:
        capture = open_capture(root)
    except Exception:  # noqa: BLE001 - anything wrong with the cache: rebuild it
        make_scene(
            spec["scene"],
            root,
            n_frames=n_frames,
            n_cameras=spec["n_cameras"],
            marker_edge_m=spec["marker_edge_m"],
            workers=workers,
            force=True,
            progress=False,
        )
        capture = open_capture(root)
    if capture.pattern.colour_sigma is None:
        measure_capture(capture)
        capture = open_capture(root)
    return capture


def bench_acquire(cache: Path, n_frames: int = 6, repeats: int = 1) -> dict:
    """Seconds per frame (median) of detection + correspondence + reconstruction, one core."""
    import cv2

    from clothcap.correspond.iterate import CorrespondParams, correspond_frame
    from clothcap.correspond.strain import rest_distances
    from clothcap.detect import detect_frame

    cv2.setNumThreads(1)
    out = {}
    for name in ACQUIRE_SCENES:
        capture = prepare_scene(name, cache, n_frames)
        params = CorrespondParams()
        rest = rest_distances(
            capture.pattern, params.strain_radius_edges * capture.pattern.garment.marker_edge_m
        )
        detect_s, correspond_s, total_s = [], [], []
        for _ in range(repeats):
            for frame in capture.info.frames:
                images = [capture.read_frame(c, frame) for c in capture.cameras]
                t0 = time.perf_counter()
                markers = [detect_frame(img) for img in images]
                t1 = time.perf_counter()
                correspond_frame(
                    capture.pattern,
                    capture.calibration,
                    markers,
                    sigma=capture.pattern.colour_sigma,
                    params=params,
                    rest=rest,
                    frame=frame,
                )
                t2 = time.perf_counter()
                detect_s.append(t1 - t0)
                correspond_s.append(t2 - t1)
                total_s.append(t2 - t0)
        out[name] = {
            "markers": capture.pattern.n_markers,
            "cameras": len(capture.cameras),
            "frames_timed": len(total_s),
            "seconds_per_frame_median": float(np.median(total_s)),
            "detect_seconds_median": float(np.median(detect_s)),
            "correspond_seconds_median": float(np.median(correspond_s)),
            "detect_ms_per_image_median": 1000 * float(np.median(detect_s)) / len(capture.cameras),
        }
    out["peak_rss_mb"] = _peak_rss_mb()
    return out
