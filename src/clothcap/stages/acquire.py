"""The acquire stage: ``footage/`` -> ``detect/CAM/NNNNNN.npz``, ``correspond/NNNNNN.npz``
and ``correspond/summary.json``.

Each frame is detected, corresponded and reconstructed (``_acquire_frame``, a task that
writes its own files, in this process or on Dask workers: ``clothcap.stages.scaleout``); a
frame whose result records the inputs it would be made from now is skipped
(``clothcap.store.fingerprints``), and detections whose images and parameters did not change
are reused, so an interrupted run resumes.

With tracking (``TrackParams``, ``clothcap.correspond.tracking``) frames depend on the ones
before: the sequence is cut into chunks (``track_chunks``), each started by a full per-frame
solve and tracked in order by one task (``_acquire_chunk``); a tracked frame's result
records the results it was tracked from (``run.tracked_from``) and its fingerprint covers
theirs (``clothcap.store.fingerprints.tracked_inputs``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field, replace

import cv2
import numpy as np
from threadpoolctl import threadpool_limits

from clothcap.correspond.framefile import load_frame_meta, load_frame_result, save_frame_result
from clothcap.correspond.iterate import CorrespondParams, correspond_frame
from clothcap.correspond.strain import rest_distances
from clothcap.correspond.tracking import (
    TrackParams,
    backward_gain,
    forward_labels,
    marker_speeds,
    merge_labels,
    predict_centres,
    search_schedule,
    track_labels,
    tracking_failed,
)
from clothcap.detect import (
    COMPRESSED_DENOISE_PX,
    COMPRESSED_UNMIX_PX,
    DetectParams,
    MotionBlur,
    detect_frame,
    detections_path,
    is_greyscale,
    load_detections,
    prepare_image,
    save_detections,
)
from clothcap.detect.blur import blur_warnings
from clothcap.errors import ClothcapError
from clothcap.io.atomic import write_text_atomic
from clothcap.io.footage import GREYSCALE
from clothcap.progress import progress_bar
from clothcap.stages.defaults import ACQUIRE_METHOD, ACQUIRE_TRACKING, ACQUIRE_WORKERS
from clothcap.stages.scaleout import run_frames, scheduler_address
from clothcap.store.capture import Capture, open_capture
from clothcap.store.fingerprints import (
    acquire_inputs,
    default_acquire_settings,
    detection_inputs,
    footage_stamp,
    frame_inputs,
    tracked_inputs,
)
from clothcap.store.layout import acquire_summary_path, frame_result_path
from clothcap.store.lock import capture_lock, remove_stale_temporaries
from clothcap.store.results import frame_complete, matching_detections


@dataclass(frozen=True)
class AcquireSummary:
    """What ``acquire_capture`` did.

    Attributes
    ----------
    frames : list of int
        The frames asked for.
    computed : list of int
        Frames processed in this run (the rest were already complete).
    problems : dict of int to list of str
        Frame -> the cameras that were missing, unreadable or blank.
    seconds_per_frame : dict of int to float, seconds
        Wall time of each processed frame.
    warnings : list of str
        Doubts about the whole run (e.g. a pattern that does not match).
    """

    frames: list[int]
    computed: list[int]
    problems: dict[int, list[str]] = field(default_factory=dict)
    seconds_per_frame: dict[int, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


def parse_frames(spec: str | None, capture: Capture) -> list[int]:
    """Frames named by ``A:B`` (absolute, B exclusive), ``A:``, ``:B``, any of those with a
    step ``:S`` (``0:48:2``: every second frame) or ``N``; all if None.

    Parameters
    ----------
    spec : str or None
        The ``--frames`` option.
    capture : Capture

    Returns
    -------
    list of int
        Absolute frame numbers.

    Raises
    ------
    ClothcapError
        When ``spec`` is malformed or names frames outside the capture.
    """
    frames = capture.info.frames
    if spec is None or spec == "":
        return list(frames)
    try:
        if ":" in spec:
            parts = spec.split(":")
            if len(parts) > 3:
                raise ValueError(spec)
            a, b = parts[0], parts[1]
            step = int(parts[2]) if len(parts) == 3 and parts[2].strip() else 1
            if step < 1:
                raise ValueError(spec)
            lo = int(a) if a.strip() else frames.start
            hi = int(b) if b.strip() else frames.stop
            chosen = list(range(lo, hi, step))
        else:
            chosen = [int(spec)]
    except ValueError:
        raise ClothcapError(
            f"--frames {spec!r}: expected A:B, A:, :B (optionally :S, a step of S >= 1 frames) "
            "or N (frame numbers)"
        ) from None
    outside = [f for f in chosen if f not in frames]
    if not chosen or outside:
        raise ClothcapError(
            f"--frames {spec!r}: the capture {capture.root} has frames "
            f"{frames.start}..{frames.stop - 1}"
        )
    return chosen


@dataclass(frozen=True)
class AcquireJob:
    """What every acquisition task of a run shares (hashable: the key of its worker cache).

    Parameters
    ----------
    root : str
        The capture folder (resolved).
    sigma : float
        Colour-model sigma.
    detect_params : DetectParams
    correspond_params : CorrespondParams
    inputs : str
        ``clothcap.store.acquire_inputs`` of the above.
    reuse_detections : bool
        Reuse detection files whose images and parameters did not change.
    """

    root: str
    sigma: float
    detect_params: DetectParams
    correspond_params: CorrespondParams
    inputs: str
    reuse_detections: bool = True


def acquire_job(
    capture: Capture,
    sigma: float,
    detect_params: DetectParams | None = None,
    correspond_params: CorrespondParams | None = None,
    *,
    reuse_detections: bool = True,
) -> AcquireJob:
    """The job of an acquisition run on ``capture`` with these settings.

    Parameters
    ----------
    capture : Capture
    sigma : colour-model sigma
    detect_params, correspond_params : the defaults if None
    reuse_detections : as ``AcquireJob``'s

    Returns
    -------
    AcquireJob
    """
    detect_params = footage_detect_params(capture, detect_params or DetectParams())
    correspond_params = correspond_params or CorrespondParams()
    return AcquireJob(
        str(capture.root.resolve()),
        float(sigma),
        detect_params,
        correspond_params,
        acquire_inputs(capture, sigma, detect_params, correspond_params),
        reuse_detections=reuse_detections,
    )


def footage_detect_params(capture: Capture, params: DetectParams) -> DetectParams:
    """``params`` with ``denoise_px``, ``luma_cells`` and ``unmix_sigma_px`` chosen for the
    capture's footage where None.

    Parameters
    ----------
    capture : Capture
    params : DetectParams

    Returns
    -------
    DetectParams
        ``denoise_px`` ``COMPRESSED_DENOISE_PX`` when the footage is JPEG images, 0 when it
        is video or lossless; as given when not None. ``luma_cells`` on and
        ``unmix_sigma_px`` ``COMPRESSED_UNMIX_PX`` for JPEG images (4:2:0 chroma smears
        small markers), off for video and lossless footage. The measure stage and
        both acquisition methods prepare images alike, so the reference colours are
        measured as every method sees them.
    """
    jpeg = capture.compressed and capture.info.footage != "video"
    if params.luma_cells is None:
        params = dataclasses.replace(params, luma_cells=jpeg)
    if params.unmix_sigma_px is None:
        params = dataclasses.replace(params, unmix_sigma_px=COMPRESSED_UNMIX_PX if jpeg else 0.0)
    if params.denoise_px is not None:
        return params
    # JPEG images only: H.264's in-loop deblocking leaves no block edges or ringing for the
    # filter to remove, and the filter blends small markers into their neighbours (the
    # real-camera drop at the wide framing, 23 px markers, as H.264: 0.52 of markers of 8+ px
    # detected at colour errors of 0.109 filtered, 0.67 at 0.074 unfiltered).
    return dataclasses.replace(params, denoise_px=COMPRESSED_DENOISE_PX if jpeg else 0)


@functools.lru_cache(maxsize=2)
def _job_context(job: AcquireJob):
    """The opened capture and its rest distances, once per worker process and job."""
    capture = open_capture(job.root, check_footage=False)
    seen = acquire_inputs(capture, job.sigma, job.detect_params, job.correspond_params)
    if seen != job.inputs:
        raise ClothcapError(
            f"{job.root}: calibration.toml or pattern.json changed during acquisition; run it again"
        )
    edge = capture.pattern.garment.marker_edge_m
    rest = rest_distances(capture.pattern, job.correspond_params.strain_radius_edges * edge)
    return capture, rest


def plan_frame(capture: Capture, job: AcquireJob, frame: int) -> tuple[str, tuple]:
    """The fingerprints a frame's files get from this job.

    Parameters
    ----------
    capture : Capture
    job : AcquireJob
    frame : absolute frame number

    Returns
    -------
    inputs : str
        The frame result's (``clothcap.store.frame_inputs``).
    detect_inputs : tuple of (str or None)
        Each camera's detection file's, in calibration order (None: no image).
    """
    stamps = [footage_stamp(capture, c, frame) for c in capture.camera_names]
    detect = repr(job.detect_params)
    return (
        frame_inputs(job.inputs, frame, stamps),
        tuple(detection_inputs(detect, s) for s in stamps),
    )


def _acquire_frame(
    job: AcquireJob, frame: int, inputs: str, detect_inputs: tuple
) -> tuple[int, list[str], float, int, int]:
    """Detect, correspond and reconstruct one frame on its own; write its files. Runs in a
    worker.

    Detections whose images and parameters are unchanged are reused.
    returns : (frame, problems, seconds, markers identified, most markers detected in a view)
    """
    t0 = time.perf_counter()
    capture, rest = _job_context(job)
    markers, problems, views, images = _frame_markers(job, capture, frame, detect_inputs)
    result, _ = _solve(job, capture, rest, frame, markers, images)
    secs = time.perf_counter() - t0
    run = {
        "inputs": inputs,
        "settings": acquire_settings(job),
        "views": views,
        "problems": problems,
        "seconds": round(secs, 4),
    }
    save_frame_result(result, frame_result_path(capture.root, frame), run=run)
    return _counts(frame, problems, secs, result, markers)


def _counts(frame, problems, secs, result, markers) -> tuple[int, list[str], float, int, int]:
    """What a task returns of a frame: (frame, problems, seconds, markers identified, most
    markers detected in a view)."""
    detected = max((len(m.centres) for m in markers if m is not None), default=0)
    return (frame, problems, secs, len(result.marker_ids), detected)


def _solve(
    job: AcquireJob,
    capture: Capture,
    rest,
    frame: int,
    markers: list,
    images: list,
    tracking: TrackParams | None = None,
    previous: list | None = None,
    *,
    seeds: list | None = None,
):
    """``solve_frame`` with the job's settings."""
    guided = job.correspond_params.guided is not None
    return solve_frame(
        capture.pattern,
        capture.cameras,
        markers,
        images if guided else None,
        sigma=job.sigma,
        params=job.correspond_params,
        rest=rest,
        frame=frame,
        tracking=tracking,
        previous=previous,
        seeds=seeds,
    )


def solve_frame(
    pattern,
    cameras,
    markers: list,
    images: list | None,
    *,
    sigma: float,
    params: CorrespondParams,
    rest,
    frame: int,
    tracking: TrackParams | None = None,
    previous: list | None = None,
    seeds: list | None = None,
):
    """Correspond and reconstruct one frame as the acquire stage does: on its own, tracked
    from the results before it, or from given labels (the backward pass's).

    Parameters
    ----------
    pattern : Pattern
    cameras : CameraGroup
    markers : list
        Each camera's ImageMarkers (None: no view).
    images : list or None
        The images guided detection looks at (None: no guided detection).
    sigma : float
        Colour-model sigma.
    params : CorrespondParams
    rest : RestDistances
    frame : int
        Its number.
    tracking : TrackParams or None
        None: the frame on its own (the paper).
    previous : list of (ids, points) or None
        The results it is tracked from, the latest first (the backward pass: the ones after
        it, the nearest first).
    seeds : list of np.ndarray or None
        Labels per camera to start from instead of tracking ``previous``.

    Returns
    -------
    result : FrameResult
    failed : bool
        The tracking pass kept too few identities (``tracking_failed``) and the frame's own
        solve, which recovered more, was kept instead.
    """
    full = params
    if tracking is not None and previous and seeds is None:
        predicted = predict_centres(pattern.n_markers, previous, tracking.prediction)
        speeds = marker_speeds(pattern.n_markers, previous)
        seeds = track_frame(pattern, cameras, markers, predicted, sigma, tracking, speeds)
    if seeds is not None:
        n_previous = len(previous[0][0]) if previous else 0
        schedule = search_schedule(seeds, n_previous, params.schedule, tracking)
        params = replace(params, schedule=schedule)
    kw = {"sigma": sigma, "rest": rest, "frame": frame, "images": images}
    result = correspond_frame(pattern, cameras, markers, params=params, tracked=seeds, **kw)
    failed = seeds is not None and tracking_failed(result, seeds, tracking)
    if failed:  # the prediction missed: also the frame on its own; the one recovering more
        alone = correspond_frame(pattern, cameras, markers, params=full, **kw)
        failed = len(alone.marker_ids) > len(result.marker_ids)
        if failed:
            result = alone
    return result, failed


def track_frame(pattern, cameras, markers: list, predicted, sigma: float, tracking, speeds):
    """``track_labels`` of a frame's detections for the predicted centres.

    Parameters
    ----------
    pattern : Pattern
    cameras : CameraGroup
    markers : list
        Each camera's ImageMarkers (None: no view).
    predicted : np.ndarray
        (M, 3) metres, ``predict_centres``'s.
    sigma : float
        Colour-model sigma.
    tracking : TrackParams
    speeds : np.ndarray
        (M,) metres per frame, ``marker_speeds``'s.

    Returns
    -------
    list of np.ndarray
        Per camera, the identities of its image markers (-1 none).
    """
    return track_labels(
        cameras,
        markers,
        predicted,
        pattern.reference_plane,
        pattern.neighbours,
        sigma=sigma,
        marker_edge_m=pattern.garment.marker_edge_m,
        params=tracking,
        speeds=speeds,
    )


def backward_step(
    pattern,
    cameras,
    markers: list,
    images: list | None,
    forward,
    after: list,
    *,
    sigma: float,
    params: CorrespondParams,
    rest,
    tracking: TrackParams,
):
    """The backward pass on one frame: tracked from the final results after it and solved
    again from the merged labels when that gains (``TrackParams.backward_min_gain``).

    Parameters
    ----------
    pattern, cameras, markers, images, sigma, params, rest : as ``solve_frame``'s
    forward : FrameResult
        The frame's forward result.
    after : list of (ids, points)
        The final results of the frames after it, the nearest first.
    tracking : TrackParams

    Returns
    -------
    result : FrameResult
        The frame's final result: ``forward`` when not solved again or when solving again
        (from the forward labels and the backward ones they leave room for,
        ``merge_labels``) recovered no more markers.
    resolved : bool
        Whether it is the new solve.
    """
    predicted = predict_centres(pattern.n_markers, after, tracking.prediction)
    speeds = marker_speeds(pattern.n_markers, after)
    labels = track_frame(pattern, cameras, markers, predicted, sigma, tracking, speeds)
    new, _conflicts = backward_gain(forward, labels)
    if new < tracking.backward_min_gain:
        return forward, False
    seeds = merge_labels(forward_labels(forward, labels), labels)
    result, _ = solve_frame(
        pattern,
        cameras,
        markers,
        images,
        sigma=sigma,
        params=params,
        rest=rest,
        frame=forward.frame,
        tracking=tracking,
        previous=after,
        seeds=seeds,
    )
    if len(result.marker_ids) > len(forward.marker_ids):
        return result, True
    return forward, False


def _frame_markers(job: AcquireJob, capture: Capture, frame: int, detect_inputs: tuple):
    """Each camera's detections of a frame (reused or made and saved), the problems met, the
    cameras seen and the images guided detection needs (None where not needed)."""
    markers, problems, views, images = [], [], [], []
    # Guided detection (CorrespondParams.guided) looks at the images again.
    guided = job.correspond_params.guided is not None
    for cam, dfp in zip(capture.cameras, detect_inputs, strict=True):
        path = detections_path(capture.root, cam.name, frame)
        det = matching_detections(path, dfp) if job.reuse_detections else None
        image = None
        if det is None or guided:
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
                images.append(None)
                path.unlink(missing_ok=True)  # a stale view must not look like this run's
                continue
        if det is None:
            det = detect_frame(image, job.detect_params)
            save_detections(path, det, inputs=dfp)
        if len(det.centres) == 0 and image is not None and is_greyscale(image):
            where = capture.frame_path(cam.name, frame) or capture.video_path(cam.name)
            problems.append(f"{where}: {GREYSCALE} (camera {cam.name} frame {frame})")
        elif len(det.centres) == 0:
            problems.append(f"camera {cam.name} frame {frame}: no markers detected (blank image?)")
        markers.append(det)
        if guided and image is not None:
            image = prepare_image(image, job.detect_params)  # guided: colours as detected
        images.append(image if guided else None)
        views.append(cam.name)
    return markers, problems, views, images


def _acquire_one(job: AcquireJob, frame: int, inputs: str, detect_inputs: tuple):
    """The per-frame task: ``_acquire_frame``'s counts."""
    return [_acquire_frame(job, frame, inputs, detect_inputs)]


def _acquire_chunk(job: AcquireJob, tracking: TrackParams, window: list) -> list:
    """Acquire a chunk's window of frames: forward, each frame tracked from the two before it
    (the first solved on its own), then backward from the last frame to the chunk's first,
    each frame tracked from the two after it and solved again from the merged labels where
    that gains identities (``TrackParams.backward``); write the frames asked for.

    window : (frame, own inputs, inputs, detect_inputs, write) per frame, in order; ``own
        inputs`` is the frame's per-frame fingerprint, ``inputs`` the one its result records,
        ``write`` whether to write it (the chunk's own frames that are not complete)
    returns : the written frames' counts, as ``_acquire_frame``'s
    """
    capture, rest = _job_context(job)
    first_own = next(k for k, step in enumerate(window) if step[4])
    forward, frames_markers, frames_images, records, secs = [], [], [], [], []
    for k, (frame, _own, _inputs, detect_inputs, _write) in enumerate(window):
        t0 = time.perf_counter()
        markers, problems, views, images = _frame_markers(job, capture, frame, detect_inputs)
        previous = [(r.marker_ids, r.points) for r in forward[max(0, k - 2) : k][::-1]]
        result, failed = _solve(job, capture, rest, frame, markers, images, tracking, previous)
        forward.append(result)
        frames_markers.append(markers)
        # Kept for the backward pass's solves (guided detection looks at the images again).
        frames_images.append(images)
        records.append({"views": views, "problems": problems, "tracking_failed": failed})
        secs.append(time.perf_counter() - t0)
    final = list(forward)
    resolved = [False] * len(window)
    guided = job.correspond_params.guided is not None
    for k in range(len(window) - 2, first_own - 1, -1) if tracking.backward else ():
        t0 = time.perf_counter()
        final[k], resolved[k] = backward_step(
            capture.pattern,
            capture.cameras,
            frames_markers[k],
            frames_images[k] if guided else None,
            forward[k],
            [(r.marker_ids, r.points) for r in final[k + 1 : k + 3]],
            sigma=job.sigma,
            params=job.correspond_params,
            rest=rest,
            tracking=tracking,
        )
        secs[k] += time.perf_counter() - t0
    sources = [[int(step[0]), step[1]] for step in window]
    out = []
    for k, (frame, _own, inputs, _detect_inputs, write) in enumerate(window):
        if not write:
            continue
        run = {
            "inputs": inputs,
            "settings": acquire_settings(job, tracking),
            "views": records[k]["views"],
            "problems": records[k]["problems"],
            "seconds": round(secs[k], 4),
        }
        if len(window) > 1:
            run["tracked_window"] = sources
            run["tracking_failed"] = records[k]["tracking_failed"]
            run["backward_resolved"] = resolved[k]
        save_frame_result(final[k], frame_result_path(capture.root, frame), run=run)
        out.append(_counts(frame, records[k]["problems"], secs[k], final[k], frames_markers[k]))
    return out


def track_chunks(frames: list[int], chunk_frames: int) -> list[list[int]]:
    """The chunks a tracked run cuts ``frames`` into.

    A chunk is a run of frames at one step (``--frames`` in order; a new chunk where the step
    changes) of at most ``chunk_frames`` frames.

    Parameters
    ----------
    frames : absolute frame numbers, in the order asked
    chunk_frames : most frames per chunk

    Returns
    -------
    list of list of int
    """
    return [own for _window, own in track_windows(frames, chunk_frames, 0)]


def track_windows(
    frames: list[int], chunk_frames: int, overlap_frames: int
) -> list[tuple[list[int], list[int]]]:
    """The chunks of a tracked run and the windows they are tracked over.

    ``frames`` is cut into runs at one step (a new run where the step changes or the frames
    go back), each run into chunks of at most ``chunk_frames`` frames; a chunk's window
    reaches ``overlap_frames`` frames into the chunks before and after it in its run.

    Parameters
    ----------
    frames : absolute frame numbers, in the order asked
    chunk_frames : most frames per chunk
    overlap_frames : frames of the neighbouring chunks in a window, each side

    Returns
    -------
    list of (window, chunk)
        Lists of frame numbers: the window tracked (forward from its first frame, a
        per-frame solve, and backward from its last) and the chunk's own frames in it.
    """
    runs: list[list[int]] = []
    for f in frames:
        r = runs[-1] if runs else None
        if r is None or f <= r[-1] or (len(r) > 1 and f - r[-1] != r[1] - r[0]):
            runs.append([f])
        else:
            r.append(f)
    out = []
    for r in runs:
        for a in range(0, len(r), chunk_frames):
            b = min(a + chunk_frames, len(r))
            lo, hi = max(0, a - overlap_frames), min(len(r), b + overlap_frames)
            out.append((r[lo:hi], r[a:b]))
    return out


def _tracked_plans(capture: Capture, job: AcquireJob, tracking: TrackParams, frames: list[int]):
    """Each frame's fingerprints in a tracked run and the chunks' windows (frame, own
    inputs, inputs, detect_inputs, own), in order."""
    plans, windows, own_plans = {}, [], {}
    for f in frames:
        if f not in own_plans:
            own_plans[f] = plan_frame(capture, job, f)
    for window, chunk in track_windows(frames, tracking.chunk_frames, tracking.overlap_frames):
        sources = [(g, own_plans[g][0]) for g in window]
        steps = []
        for g in window:
            own, detect_inputs = own_plans[g]
            inputs = own if len(window) == 1 else tracked_inputs(own, repr(tracking), sources)
            if g in chunk:
                plans[g] = (inputs, detect_inputs)
            steps.append((g, own, inputs, detect_inputs, g in chunk))
        windows.append(steps)
    return plans, windows


def acquire_settings(job: AcquireJob, tracking: TrackParams | None = None) -> dict:
    """What a frame result records of its run's settings, to recompute its fingerprint.

    Parameters
    ----------
    job : AcquireJob
    tracking : TrackParams of a tracked run, None without tracking

    Returns
    -------
    dict
        ``sigma``, ``detect`` and ``correspond`` (the parameters' reprs), and ``tracking``
        (its repr) in a tracked run.
    """
    out = {
        "sigma": job.sigma,
        "detect": repr(job.detect_params),
        "correspond": repr(job.correspond_params),
    }
    if tracking is not None:
        out["tracking"] = repr(tracking)
    return out


#: Acquisition methods (``acquire_params``): ``extended``, the default, is the paper's with
#: three passes of ours (small-marker detection, proximity correspondence, guided detection)
#: and grey-seed rejection; ``paper`` is appendix A and sections 3-4 alone, to compare with.
ACQUIRE_METHODS = ("extended", "paper")


def acquire_params(method: str = ACQUIRE_METHOD):
    """The detection and correspondence parameters of an acquisition method.

    Parameters
    ----------
    method : str
        One of ``ACQUIRE_METHODS``.

    Returns
    -------
    (DetectParams, CorrespondParams)
    """
    if method == "extended":
        return DetectParams(), CorrespondParams()
    if method == "paper":
        return (
            DetectParams(
                small_min_area=None, seed_saturation_floor=0.0, luma_cells=False, unmix_sigma_px=0
            ),
            CorrespondParams(proximity_radius_edges=None, guided=None, two_view_shift_edges=None),
        )
    raise ClothcapError(f"unknown acquisition method {method!r}; choose from {ACQUIRE_METHODS}")


#: ``--tracking``: ``on`` carries identities from frame to frame (``TrackParams``), ``off``
#: identifies every frame on its own as the paper does, ``auto`` is ``on`` for lossy footage
#: (JPEG images or video) and ``off`` for lossless.
TRACKING_CHOICES = ("auto", "on", "off")
#: What ``--tracking`` is when not given (with ``--method extended``; ``paper`` is per frame):
#: ``clothcap.stages.defaults.ACQUIRE_TRACKING``.
DEFAULT_TRACKING = ACQUIRE_TRACKING


def tracking_params(
    choice: str | None = None, method: str = "extended", compressed: bool = False
) -> TrackParams | None:
    """The tracking of a ``--tracking`` choice.

    Parameters
    ----------
    choice : str or None
        One of ``TRACKING_CHOICES``; None: ``DEFAULT_TRACKING`` with the extended method,
        ``off`` with the paper's (which identifies every frame on its own).
    method : str
        One of ``ACQUIRE_METHODS``.
    compressed : bool
        Whether the capture's footage is lossy (``Capture.compressed``), for ``auto``.

    Returns
    -------
    TrackParams or None
        None for per-frame identification.

    Raises
    ------
    ClothcapError
        When ``choice`` is not one of ``TRACKING_CHOICES``.
    """
    if choice is None:
        choice = "off" if method == "paper" else DEFAULT_TRACKING
    if choice not in TRACKING_CHOICES:
        raise ClothcapError(f"unknown --tracking {choice!r}; choose from {TRACKING_CHOICES}")
    if choice == "auto":
        choice = "on" if compressed else "off"
    return TrackParams() if choice == "on" else None


def acquire_capture(
    capture: Capture,
    frames: Iterable[int] | None = None,
    *,
    workers: int = ACQUIRE_WORKERS,
    scheduler: str | None = None,
    sigma: float | None = None,
    detect_params: DetectParams | None = None,
    correspond_params: CorrespondParams | None = None,
    force: bool = False,
    progress: bool = True,
    tracking: TrackParams | None = None,
) -> AcquireSummary:
    """Run acquisition (detect, correspond, reconstruct) over frames of a capture.

    A frame is skipped when its result loads and was made from the same inputs
    (``acquire_inputs`` and its images' names, sizes and times); detections whose images
    and parameters did not change are reused.

    Parameters
    ----------
    capture : Capture
    frames : absolute frame numbers (all if None)
    workers : local worker processes (1: in this process; ``clothcap.stages.scaleout``)
    scheduler : ``tcp://HOST:PORT`` of a Dask scheduler to run the frames on (default
        ``$DASK_SCHEDULER_ADDRESS``); its workers must see the capture at the same path
    sigma : colour-model sigma; the measured ``pattern.colour_sigma`` if None
    detect_params, correspond_params : the defaults if None (``acquire_params``)
    force : recompute frames whose results are complete and current
    progress : show progress (``clothcap.progress.progress_bar``)
    tracking : TrackParams to carry identities from frame to frame (chunks of frames in
        order, ``track_chunks``); None identifies every frame on its own (the paper)

    Returns
    -------
    AcquireSummary
        The results are in ``correspond/`` and ``detect/``.
    """
    frames = list(capture.info.frames if frames is None else frames)
    outside = [f for f in frames if f not in capture.info.frames]
    if outside:
        raise ClothcapError(f"{capture.root}: frames {outside[:5]} are outside the capture")
    if sigma is None:
        sigma = capture.pattern.colour_sigma
    if sigma is None:
        raise ClothcapError(
            f"{capture.root / 'pattern.json'}: the colour model is not measured yet; run "
            f"'clothcap pattern measure {capture.root}' (or give --sigma)"
        )
    if workers < 1:
        raise ClothcapError(f"--workers must be at least 1, got {workers}")
    scheduler = scheduler_address(scheduler)
    root = capture.root.resolve()
    job = acquire_job(capture, sigma, detect_params, correspond_params, reuse_detections=not force)
    with capture_lock(root):
        remove_stale_temporaries(root / "correspond", root / "detect")
        if tracking is None:
            plans = {f: plan_frame(capture, job, f) for f in frames}
        else:
            plans, windows = _tracked_plans(capture, job, tracking, frames)
        settings = acquire_settings(job, tracking)
        default = default_acquire_settings(capture)
        todo = [
            f
            for f in frames
            if force or not frame_complete(root, f, plans[f][0], settings, default)
        ]
        summary = AcquireSummary(frames, todo)
        bar = progress_bar(len(todo), "acquire", "frame", enabled=progress)

        counts = []

        def done(outs) -> None:
            for frame, problems, _secs, identified, detected in outs:
                counts.append((identified, detected))
                for p in problems:
                    msg = f"clothcap: frame {frame}: {p} (processed with the other cameras)"
                    bar.write(msg, file=sys.stderr)
                bar.update(1)

        if tracking is None:
            task, calls = _acquire_one, [(job, f, *plans[f]) for f in todo]
        else:
            wanted = set(todo)
            task = _acquire_chunk
            calls = [
                (job, tracking, [(*s[:4], s[4] and s[0] in wanted) for s in w]) for w in windows
            ]
            calls = [call for call in calls if any(s[4] for s in call[2])]
        try:
            # One thread here too: in this process's frames, or in the local worker
            # processes forked from it (they start with these limits).
            with _one_thread():
                run_frames(task, calls, done, workers=workers, scheduler=scheduler, label="acquire")
        finally:
            bar.close()
            _job_context.cache_clear()
        _collect_summary(capture, summary)
        blur, speed = _write_summary(capture)
    summary.warnings.extend(_pattern_warnings(capture, counts))
    summary.warnings.extend(
        f"motion blur: {w}" for w in blur_warnings(blur, speed, capture.info.fps)
    )
    return summary


def _pattern_warnings(capture: Capture, counts: list[tuple[int, int]]) -> list[str]:
    """A warning when the cameras see plenty of markers but few get identified.

    Occlusion hides markers from every camera at once; a pattern file that is not the
    printed one (another seed) lets detection find them all and identification almost none.
    """
    counts = [(i, d) for i, d in counts if d >= 20]
    if not counts:
        return []
    identified, detected = np.median(np.asarray(counts, dtype=float), axis=0)
    if identified >= 0.2 * detected:
        return []
    return [
        f"{capture.root / 'pattern.json'}: the cameras detect {detected:.0f} markers per "
        f"frame but only {identified:.0f} are identified (median over {len(counts)} frames): "
        "is this the pattern printed on the cloth (template, seed)?"
    ]


@contextlib.contextmanager
def _one_thread():
    """OpenCV and BLAS on one thread for the duration (as in the Dask workers)."""
    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(1):
            yield
    finally:
        cv2.setNumThreads(n)


def _collect_summary(capture: Capture, summary: AcquireSummary) -> None:
    """Fill the summary's problems and timings from the frame results' ``run`` records."""
    for f in summary.frames:
        try:
            run = load_frame_meta(frame_result_path(capture.root, f)).get("run") or {}
        except ClothcapError:
            continue
        if run.get("problems"):
            summary.problems[f] = list(run["problems"])
        if f in summary.computed and "seconds" in run:
            summary.seconds_per_frame[f] = float(run["seconds"])


def _write_summary(capture: Capture) -> tuple[dict, dict]:
    """``correspond/summary.json``: timings, problems and motion blur of every frame with a
    result; returns the blur and image speed tables (``blur_table``).

    Rebuilt from the results' own records and the detection files, so a killed run loses
    nothing of it.
    """
    secs, probs = {}, {}
    for f in capture.info.frames:
        path = frame_result_path(capture.root, f)
        if not path.exists():
            continue
        try:
            run = load_frame_meta(path).get("run") or {}
        except ClothcapError:
            continue
        if "seconds" in run:
            secs[str(f)] = run["seconds"]
        if run.get("problems"):
            probs[str(f)] = run["problems"]
    blurs, speed = blur_table(capture)
    doc = {
        "format": "clothcap.acquire-summary",
        "version": 1,
        "seconds_per_frame": secs,
        "problems": probs,
        "motion_blur": {
            cam: {
                str(f): {
                    "median_px": b.length_px,
                    "p90_px": b.length_p90_px,
                    "direction_deg": None if np.isnan(b.direction_deg) else b.direction_deg,
                    "speed_px_per_frame": speed.get(cam, {}).get(f),
                }
                for f, b in sorted(frames.items())
            }
            for cam, frames in blurs.items()
        },
    }
    path = acquire_summary_path(capture.root)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(path, json.dumps(doc, indent=1, sort_keys=True))
    lengths = {
        c: {f: (b.length_px, b.length_p90_px) for f, b in fr.items()} for c, fr in blurs.items()
    }
    return lengths, speed


def blur_table(capture: Capture) -> tuple[dict, dict]:
    """Each image's motion blur (from its detection file) and its markers' image speed.

    Parameters
    ----------
    capture : Capture

    Returns
    -------
    blur : dict camera -> frame -> MotionBlur
        Every frame with a result and a detection file that measured blur.
    speed : dict camera -> frame -> float, pixels per frame
        The median image motion of the markers recovered both in the frame and in the next
        or the previous one (whichever shares more, at least 10).
    """
    blur: dict[str, dict[int, MotionBlur]] = {}
    results = {}
    for f in capture.info.frames:
        path = frame_result_path(capture.root, f)
        if not path.exists():
            continue
        try:
            results[f] = load_frame_result(path)
        except ClothcapError:
            continue
        for cam in capture.camera_names:
            try:
                det = load_detections(detections_path(capture.root, cam, f))
            except ClothcapError:
                continue
            if det.blur is not None and det.blur.n_tiles > 0:
                blur.setdefault(cam, {})[f] = det.blur
    speed: dict[str, dict[int, float]] = {}
    for f, res in results.items():
        pairs = [
            np.intersect1d(res.marker_ids, results[g].marker_ids, return_indices=True)[1:]
            + (results[g],)
            for g in (f + 1, f - 1)
            if g in results
        ]
        if not pairs:
            continue
        ia, ib, other = max(pairs, key=lambda p: len(p[0]))
        if len(ia) < 10:
            continue
        for cam in capture.cameras:
            d = np.linalg.norm(cam.project(res.points[ia]) - cam.project(other.points[ib]), axis=1)
            speed.setdefault(cam.name, {})[f] = round(float(np.median(d)), 3)
    return blur, speed


__all__ = [
    "ACQUIRE_METHODS",
    "DEFAULT_TRACKING",
    "TRACKING_CHOICES",
    "AcquireJob",
    "AcquireSummary",
    "acquire_capture",
    "acquire_job",
    "acquire_params",
    "acquire_settings",
    "backward_step",
    "blur_table",
    "parse_frames",
    "plan_frame",
    "solve_frame",
    "track_chunks",
    "track_frame",
    "track_windows",
    "tracking_params",
]
