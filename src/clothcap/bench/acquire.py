"""The acquisition benchmark (``clothcap bench acquire``): seconds per frame of detection,
correspondence and reconstruction on one core, medians over the benchmark scenes
(``ACQUIRE_SCENES``, the ``real`` row the pants under the studio's real camera); per frame
and tracked (identities carried from the frames before, ``clothcap.correspond.tracking``)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from clothcap.bench.defaults import ACQUIRE_FRAMES
from clothcap.bench.scenes import ACQUIRE_SCENES, peak_rss_mb, prepare_scene
from clothcap.correspond.iterate import CorrespondParams, correspond_frame
from clothcap.correspond.strain import rest_distances
from clothcap.correspond.tracking import (
    TrackParams,
    predict_centres,
    search_schedule,
    track_labels,
)
from clothcap.detect import DetectParams, detect_frame
from clothcap.errors import ClothcapError
from clothcap.stages.acquire import footage_detect_params


def bench_acquire(
    cache: Path,
    n_frames: int = ACQUIRE_FRAMES,
    repeats: int = 1,
    scenes: Sequence[str] | None = None,
) -> dict:
    """Seconds per frame (median) of detection + correspondence + reconstruction, one core.

    Parameters
    ----------
    cache : folder of the benchmark captures (``prepare_scene``)
    n_frames : frames per scene
    repeats : passes over the frames
    scenes : keys of ``ACQUIRE_SCENES`` to time (None: all of them, in its order)

    Returns
    -------
    dict
        Per scene: markers, cameras, frames timed and the median wall and CPU seconds per
        frame (detection, correspondence, total); ``tracked_*``: the CPU seconds of
        correspondence with tracking (every frame but the first tracked from the results
        before it, as ``clothcap acquire --tracking on``) and of the whole frame with it
        (the same detection); and ``peak_rss_mb``.
    """
    names = list(ACQUIRE_SCENES) if scenes is None else list(scenes)
    unknown = sorted(set(names) - set(ACQUIRE_SCENES))
    if unknown:
        raise ClothcapError(
            f"unknown benchmark scene(s) {', '.join(unknown)}; choose from "
            f"{', '.join(ACQUIRE_SCENES)}"
        )
    cv2.setNumThreads(1)
    out = {}
    for name in names:
        capture = prepare_scene(name, cache, n_frames)
        detect_params = footage_detect_params(capture, DetectParams())  # as the acquire stage
        params = CorrespondParams()
        rest = rest_distances(
            capture.pattern, params.strain_radius_edges * capture.pattern.garment.marker_edge_m
        )
        detect_s, correspond_s, total_s, cpu_s, detect_cpu_s = [], [], [], [], []
        tracked_cpu_s = []
        for _ in range(repeats):
            previous = []
            for frame in capture.info.frames:
                images = [capture.read_frame(c, frame) for c in capture.camera_names]
                c0 = time.process_time()
                t0 = time.perf_counter()
                markers = [detect_frame(img, detect_params) for img in images]
                t1 = time.perf_counter()
                c1 = time.process_time()
                res = correspond_frame(
                    capture.pattern,
                    capture.cameras,
                    markers,
                    sigma=capture.pattern.colour_sigma,
                    params=params,
                    rest=rest,
                    frame=frame,
                    images=images,
                )
                t2 = time.perf_counter()
                c2 = time.process_time()
                if previous:  # the tracked run's chain: each frame from the tracked ones
                    res, secs = _tracked_correspond(
                        capture, markers, images, previous, params, rest
                    )
                    tracked_cpu_s.append(secs)
                previous = [(res.marker_ids, res.points)] + previous[:1]
                cpu_s.append(c2 - c0)
                detect_cpu_s.append(c1 - c0)
                detect_s.append(t1 - t0)
                correspond_s.append(t2 - t1)
                total_s.append(t2 - t0)
        out[name] = {
            "markers": capture.pattern.n_markers,
            "cameras": len(capture.camera_names),
            "frames_timed": len(total_s),
            "seconds_per_frame_median": float(np.median(total_s)),
            # CPU seconds of this (single-threaded) process: the figure to quote on a busy machine
            "cpu_seconds_per_frame_median": float(np.median(cpu_s)),
            "detect_cpu_seconds_median": float(np.median(detect_cpu_s)),
            "correspond_cpu_seconds_median": float(np.median(np.subtract(cpu_s, detect_cpu_s))),
            "detect_seconds_median": float(np.median(detect_s)),
            "correspond_seconds_median": float(np.median(correspond_s)),
            "detect_ms_per_image_median": 1000
            * float(np.median(detect_s))
            / len(capture.camera_names),
            "tracked_frames_timed": len(tracked_cpu_s),
            "tracked_correspond_cpu_seconds_median": float(np.median(tracked_cpu_s))
            if tracked_cpu_s
            else None,
            "tracked_cpu_seconds_per_frame_median": float(
                np.median(detect_cpu_s) + np.median(tracked_cpu_s)
            )
            if tracked_cpu_s
            else None,
        }
    out["peak_rss_mb"] = peak_rss_mb()
    return out


def _tracked_correspond(capture, markers, images, previous, params, rest):
    """The tracked result of one frame from ``previous`` [(ids, points), the latest first]
    and the CPU seconds of tracking and correspondence."""
    pattern = capture.pattern
    track = TrackParams()
    c0 = time.process_time()
    tracked = track_labels(
        capture.cameras,
        markers,
        predict_centres(pattern.n_markers, previous, track.prediction),
        pattern.reference_plane,
        pattern.neighbours,
        sigma=pattern.colour_sigma,
        marker_edge_m=pattern.garment.marker_edge_m,
        params=track,
    )
    schedule = search_schedule(tracked, len(previous[0][0]), params.schedule, track)
    res = correspond_frame(
        pattern,
        capture.cameras,
        markers,
        sigma=pattern.colour_sigma,
        params=replace(params, schedule=schedule),
        rest=rest,
        images=images,
        tracked=tracked,
    )
    return res, time.process_time() - c0


__all__ = ["bench_acquire"]
