"""The acquisition benchmark (``clothcap bench acquire``): seconds per frame of detection,
correspondence and reconstruction on one core, medians over the benchmark scenes
(``ACQUIRE_SCENES``, the ``real`` row the pants under the studio's real camera); per frame
and tracked (identities carried from the frames before, ``clothcap.correspond.tracking``)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from clothcap.bench.defaults import ACQUIRE_FRAMES
from clothcap.bench.scenes import ACQUIRE_SCENES, peak_rss_mb, prepare_scene
from clothcap.correspond.iterate import CorrespondParams, correspond_frame
from clothcap.correspond.strain import rest_distances
from clothcap.correspond.tracking import TrackParams
from clothcap.detect import DetectParams, detect_frame
from clothcap.errors import ClothcapError
from clothcap.stages.acquire import backward_step, footage_detect_params, solve_frame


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
        correspondence with tracking (as ``clothcap acquire --tracking on`` on one chunk:
        every frame but the first tracked from the results before it, with the fallback to
        a frame's own solve, then the backward pass from the last frame, each frame's CPU
        the sum of both) and of the whole frame with it (the same detection); and
        ``peak_rss_mb``.
    """
    names = list(ACQUIRE_SCENES) if scenes is None else list(scenes)
    unknown = sorted(set(names) - set(ACQUIRE_SCENES))
    if unknown:
        raise ClothcapError(
            f"unknown benchmark scene(s) {', '.join(unknown)}; choose from "
            f"{', '.join(ACQUIRE_SCENES)}"
        )
    cv2.setNumThreads(1)
    # One core: BLAS too (the blur fit and the reconstruction use it), as in the workers.
    with threadpool_limits(1):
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
                forward, frame_cpu, inputs = [], [], []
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
                    if forward:  # the tracked run's chain: each frame from the tracked ones
                        res, secs = _tracked_correspond(
                            capture, markers, images, forward, params, rest, frame
                        )
                    forward.append(res)
                    frame_cpu.append(secs if len(forward) > 1 else 0.0)
                    inputs.append((markers, images))
                    cpu_s.append(c2 - c0)
                    detect_cpu_s.append(c1 - c0)
                    detect_s.append(t1 - t0)
                    correspond_s.append(t2 - t1)
                    total_s.append(t2 - t0)
                tracked_cpu_s += _backward(capture, forward, frame_cpu, inputs, params, rest)[1:]
            out[name] = {
                "markers": capture.pattern.n_markers,
                "cameras": len(capture.camera_names),
                "frames_timed": len(total_s),
                "seconds_per_frame_median": float(np.median(total_s)),
                # CPU seconds of this single-threaded process: the figure on a busy machine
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


def _tracked_correspond(capture, markers, images, forward, params, rest, frame):
    """The forward tracked result of one frame from the results before it and the CPU
    seconds of tracking and correspondence."""
    c0 = time.process_time()
    res, _ = solve_frame(
        capture.pattern,
        capture.cameras,
        markers,
        images,
        sigma=capture.pattern.colour_sigma,
        params=params,
        rest=rest,
        frame=frame,
        tracking=TrackParams(),
        previous=[(r.marker_ids, r.points) for r in forward[-2:][::-1]],
    )
    return res, time.process_time() - c0


def _backward(capture, forward, frame_cpu, inputs, params, rest) -> list[float]:
    """The backward pass over the forward results; each frame's forward CPU seconds plus its
    backward pass's."""
    final, out = list(forward), list(frame_cpu)
    for k in range(len(final) - 2, -1, -1):
        c0 = time.process_time()
        final[k], _ = backward_step(
            capture.pattern,
            capture.cameras,
            *inputs[k],
            forward[k],
            [(r.marker_ids, r.points) for r in final[k + 1 : k + 3]],
            sigma=capture.pattern.colour_sigma,
            params=params,
            rest=rest,
            tracking=TrackParams(),
        )
        out[k] += time.process_time() - c0
    return out


__all__ = ["bench_acquire"]
