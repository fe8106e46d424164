"""Stage runners: each pipeline stage applied to a capture folder, frame by frame.

The stages themselves are functions over arrays in their subpackages; this module reads
their inputs from the capture folder, writes their outputs back (docs/formats.md) and
skips what is already complete, so an interrupted run resumes where it stopped.

    measure   flat/CAM.png           -> pattern.json (reference colours, colour sigma)
    acquire   footage/               -> detect/CAM/NNNNNN.npz, correspond/NNNNNN.npz,
                                        correspond/summary.json
    mesh      correspond/            -> mesh/meshes.npz (via mesh/parts/, one per window)
    export    mesh/meshes.npz        -> export/NAME.EXT, export/NAME_obj/, export/NAME_ply/
    report    all of the above       -> report.html
    run       all stages in order; acquire and mesh recompute only what their recorded
              input fingerprints show out of date; stage wall times in timings.json
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import sys
import time
import zipfile
import zlib
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.io.atomic import write_text_atomic
from clothcap.io.capture import GREYSCALE, Capture, open_capture

# --------------------------------------------------------------------------- progress
#: Progress in a log (stderr not a terminal): a line every PROGRESS_SECONDS at most apart,
#: at every PROGRESS_STEP of the total and at the end.
PROGRESS_SECONDS = 10.0
PROGRESS_STEP = 0.1


class PlainProgress:
    """A tqdm stand-in for logs: plain lines like ``acquire: 24/120 frames (20%), 0.9
    s/frame, ETA 1m26s`` on stderr (``update``, ``n``, ``refresh``, ``write``, ``close``).

    Parameters
    ----------
    total : int or None
        Units of work; None if unknown.
    desc, unit : str
        What is counted, e.g. "acquire" and "frame".
    silent : bool
        Print nothing but ``write`` (progress turned off).
    """

    def __init__(self, total: int | None, desc: str, unit: str, *, silent: bool = False):
        self.total, self.desc, self.unit, self.n = total, desc, unit, 0
        self.silent = silent
        self._start = self._last = time.monotonic()
        self._step, self._shown = 0, 0

    def update(self, n: int = 1) -> None:
        """Count ``n`` more units done."""
        self.n += n
        self.refresh()

    def refresh(self) -> None:
        """Print a line if one is due (after ``n`` was set directly)."""
        if self.silent or self.n <= self._shown:
            return
        now = time.monotonic()
        step = int(self.n / (self.total * PROGRESS_STEP)) if self.total else 0
        if step > self._step or now - self._last >= PROGRESS_SECONDS or self.n == self.total:
            self._step, self._last, self._shown = step, now, self.n
            self.write(self.line(now - self._start))

    def line(self, elapsed: float) -> str:
        """The progress line after ``elapsed`` seconds."""
        unit = self.unit if (self.total or self.n) == 1 else f"{self.unit}s"
        if self.total:
            done = f"{self.n}/{self.total} {unit} ({100 * self.n // self.total}%)"
        else:
            done = f"{self.n} {unit}"
        rate = elapsed / self.n
        text = f"{self.desc}: {done}, {rate:.{2 if rate < 1 else 1}f} s/{self.unit}"
        if self.total and self.n < self.total:
            text += f", ETA {_duration(rate * (self.total - self.n))}"
        return text

    def set_description(self, desc: str) -> None:
        """Name what is counted from now on."""
        self.desc = desc

    def write(self, message: str, file=None) -> None:
        """Print ``message`` on its own line (stderr by default)."""
        print(message, file=file or sys.stderr, flush=True)

    def close(self) -> None:
        """Print the final count if not shown yet."""
        if not self.silent and self.n > self._shown:
            self._shown = self.n
            self.write(self.line(time.monotonic() - self._start))

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _duration(seconds: float) -> str:
    """``1m26s``, ``45s``, ``2h03m``."""
    s = int(round(seconds))
    if s < 60:
        return f"{s}s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{s % 3600 // 60:02d}m"


def progress_bar(
    total: int | None,
    desc: str,
    unit: str,
    *,
    enabled: bool = True,
    in_logs: bool = True,
    **tqdm_options,
):
    """A progress display: a tqdm bar on a terminal, plain lines (``PlainProgress``) in a log.

    Parameters
    ----------
    total : int or None
        Units of work.
    desc, unit : str
        What is counted.
    enabled : bool
        False: show nothing.
    in_logs : bool
        False: show nothing when stderr is not a terminal (for a display that only
        summarises other ones).
    **tqdm_options
        Passed to tqdm on a terminal (e.g. ``position``).

    Returns
    -------
    tqdm or PlainProgress
    """
    try:
        tty = sys.stderr.isatty()
    except (AttributeError, ValueError):
        tty = False
    if enabled and tty:
        from tqdm import tqdm  # heavy-ish import, only for a terminal

        return tqdm(total=total, desc=desc, unit=unit, **tqdm_options)
    return PlainProgress(total, desc, unit, silent=not enabled or not in_logs)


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
    empirically for each recording set-up"). Updates ``pattern.json`` atomically, holding
    the capture lock (so it never rewrites the pattern under a running stage).
    """
    with capture_lock(capture.root):
        return _measure(capture, bootstrap_frames)


def _measure(capture: Capture, bootstrap_frames: int) -> Measurement:
    from clothcap.correspond.iterate import correspond_frame
    from clothcap.correspond.reference import measure_reference_colours
    from clothcap.detect import detect_frame
    from clothcap.pattern.patternfile import save_pattern

    cams, images = [], []
    for cam in capture.calibration:
        for img in capture.read_flat(cam.name):
            cams.append(cam)
            images.append(img)
    if not images:
        raise ClothcapError(
            f"{capture.root / 'flat'}: no images of the flat cloth (flat/CAM.png): photograph "
            "the printed cloth laid flat with the capture cameras first"
        )
    try:
        ref = measure_reference_colours(capture.pattern, cams, images)
    except ClothcapError as exc:
        raise ClothcapError(f"{capture.root / 'flat'}: {exc}") from None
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
        # The colour errors of the reconstructed (strain- and reprojection-checked) matches.
        d = [
            np.hypot(*(det.colours[lab >= 0] - ref.reference_plane[lab[lab >= 0]]).T)
            for det, lab in zip(markers, res.labels, strict=True)
            if det is not None
        ]
        d = np.concatenate(d) if d else np.zeros(0)
        if len(d) >= 20:
            # The plain maximum-likelihood sigma of the Gaussian model, sqrt(E[d^2] / 2): it
            # covers the heavy tail of shaded and foreshortened markers, where a core-only
            # (truncated) estimate would gate them out. On the studio's sleeve: 0.91 -> 0.94
            # of visible markers recovered, no mislabels either way.
            sigmas.append(float(np.sqrt(np.mean(d**2) / 2.0)))
    sigma = max(float(np.median(sigmas)), ref.sigma) if sigmas else ref.sigma
    save_pattern(pattern.with_reference(ref.reference_plane, sigma), capture.root / "pattern.json")
    return Measurement(ref, sigma, ref.sigma, tuple(sigmas))


# --------------------------------------------------------------------------- acquire
@dataclass(frozen=True)
class AcquireSummary:
    """What ``acquire_capture`` did.

    frames : list of int, the frames asked for
    computed : list of int, frames processed in this run (the rest were already complete)
    problems : dict frame -> list of str, cameras that were missing, unreadable or blank
    seconds_per_frame : dict frame -> float, wall time of each processed frame
    warnings : list of str, doubts about the whole run (e.g. a pattern that does not match)
    """

    frames: list[int]
    computed: list[int]
    problems: dict[int, list[str]] = field(default_factory=dict)
    seconds_per_frame: dict[int, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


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
            f"--frames {spec!r}: the capture {capture.root} has frames "
            f"{frames.start}..{frames.stop - 1}"
        )
    return chosen


def _digest(*parts) -> str:
    """Hex SHA-256 of numbers, strings, arrays and nested lists, tuples and dicts."""
    h = hashlib.sha256()

    def feed(x) -> None:
        if isinstance(x, np.ndarray):
            a = np.ascontiguousarray(x)
            h.update(f"a{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        elif isinstance(x, dict):
            h.update(b"{")
            for k in sorted(x, key=str):
                feed(str(k))
                feed(x[k])
            h.update(b"}")
        elif isinstance(x, (list, tuple)):
            h.update(f"[{len(x)}".encode())
            for v in x:
                feed(v)
            h.update(b"]")
        else:
            h.update(f"{type(x).__name__}:{x!r};".encode())

    feed(parts)
    return h.hexdigest()[:32]


def acquire_inputs(
    capture: Capture, sigma: float, detect_params=None, correspond_params=None
) -> str:
    """Fingerprint of everything a frame's correspondence depends on besides its images.

    The calibration, the pattern (geometry, neighbours, reference colours), sigma, the
    detection and correspondence parameters and the clothcap version: a frame result
    recorded with another fingerprint is recomputed.
    """
    from clothcap.correspond.iterate import CorrespondParams
    from clothcap.detect import DetectParams

    return _acquire_inputs(
        capture,
        float(sigma),
        repr(detect_params or DetectParams()),
        repr(correspond_params or CorrespondParams()),
    )


def _acquire_inputs(capture: Capture, sigma: float, detect: str, correspond: str) -> str:
    """``acquire_inputs`` from the parameters' reprs (as a frame result records them)."""
    from clothcap import __version__

    p, g = capture.pattern, capture.pattern.garment
    cameras = [
        (c.name, tuple(c.size), c.matrix, c.distortions, c.rotation, c.translation)
        for c in capture.calibration
    ]
    pattern = (g.faces, g.face_uv, g.face_panel, g.panel_period_m, g.rest_vertices)
    pattern += (float(g.marker_edge_m), p.neighbours, p.reference_plane, p.printed_rgb)
    return _digest("acquire", __version__, cameras, pattern, float(sigma), detect, correspond)


def _footage_stamp(capture: Capture, camera: str, frame: int):
    """What identifies a camera's image of a frame: file name, size and mtime (or None)."""
    if capture.info.footage == "images":
        path = capture.frame_path(camera, frame)
    else:
        path = capture.video_path(camera)
    if path is None:
        return None
    try:
        st = path.stat()
    except OSError:
        return None
    return (path.name, st.st_size, st.st_mtime_ns)


@dataclass(frozen=True)
class _AcquireJob:
    """What every acquisition task of a run shares (hashable: the key of its worker cache)."""

    root: str
    sigma: float
    detect_params: object
    correspond_params: object
    inputs: str
    reuse_detections: bool = True


@functools.lru_cache(maxsize=2)
def _job_context(job: _AcquireJob):
    """The opened capture and its rest distances, once per worker process and job."""
    from clothcap.correspond.strain import rest_distances

    capture = open_capture(job.root, check_footage=False)
    seen = acquire_inputs(capture, job.sigma, job.detect_params, job.correspond_params)
    if seen != job.inputs:
        raise ClothcapError(
            f"{job.root}: calibration.toml or pattern.json changed during acquisition; run it again"
        )
    edge = capture.pattern.garment.marker_edge_m
    rest = rest_distances(capture.pattern, job.correspond_params.strain_radius_edges * edge)
    return capture, rest


def _plan_frame(capture: Capture, job: _AcquireJob, frame: int) -> tuple[str, tuple]:
    """The fingerprints of a frame's result and of each camera's detections."""
    stamps = [_footage_stamp(capture, c, frame) for c in capture.cameras]
    detect = repr(job.detect_params)
    return (
        _digest(job.inputs, int(frame), stamps),
        tuple(None if s is None else _digest("detect", detect, s) for s in stamps),
    )


def _matching_detections(path: Path, inputs: str | None):
    """The detections in ``path`` if they load and were made from ``inputs``, else None."""
    from clothcap.detect import load_detections

    if inputs is None or not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            stored = str(z["inputs"]) if "inputs" in z.files else None
        if stored != inputs:
            return None
        return load_detections(path)
    except (ClothcapError, OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error):
        return None


def _acquire_frame(
    job: _AcquireJob, frame: int, inputs: str, detect_inputs: tuple
) -> tuple[int, list[str], float, int, int]:
    """Detect, correspond and reconstruct one frame; write its files. Runs in a worker.

    Detections whose images and parameters are unchanged are reused.
    returns : frame, problems, seconds, markers identified, most markers detected in a view
    """
    from clothcap.correspond.iterate import correspond_frame, save_frame_result
    from clothcap.detect import detect_frame, detections_path, is_greyscale, save_detections

    t0 = time.perf_counter()
    capture, rest = _job_context(job)
    markers, problems, views, images = [], [], [], []
    # Guided detection (CorrespondParams.guided) looks at the images again.
    guided = job.correspond_params.guided is not None
    for cam, dfp in zip(capture.calibration, detect_inputs, strict=True):
        path = detections_path(capture.root, cam.name, frame)
        det = _matching_detections(path, dfp) if job.reuse_detections else None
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
        images.append(image if guided else None)
        views.append(cam.name)
    result = correspond_frame(
        capture.pattern,
        capture.calibration,
        markers,
        sigma=job.sigma,
        params=job.correspond_params,
        rest=rest,
        frame=frame,
        images=images if guided else None,
    )
    secs = time.perf_counter() - t0
    run = {
        "inputs": inputs,
        "settings": _settings(job),
        "views": views,
        "problems": problems,
        "seconds": round(secs, 4),
    }
    save_frame_result(result, frame_result_path(capture.root, frame), run=run)
    detected = max((len(m.centres) for m in markers if m is not None), default=0)
    return frame, problems, secs, len(result.marker_ids), detected


def _settings(job: _AcquireJob) -> dict:
    """What a frame result records of its run's settings, to recompute its fingerprint."""
    return {
        "sigma": job.sigma,
        "detect": repr(job.detect_params),
        "correspond": repr(job.correspond_params),
    }


def _default_settings(capture: Capture) -> dict | None:
    """The settings of a plain ``acquire`` (what a result made before they were recorded
    is taken to have been made with)."""
    from clothcap.correspond.iterate import CorrespondParams
    from clothcap.detect import DetectParams

    if capture.pattern.colour_sigma is None:
        return None
    return {
        "sigma": float(capture.pattern.colour_sigma),
        "detect": repr(DetectParams()),
        "correspond": repr(CorrespondParams()),
    }


def _frame_complete(
    root: Path, frame: int, inputs: str, settings: dict, default: dict | None = None
) -> bool:
    """The frame's result loads and was made from ``inputs`` with ``settings`` (recorded, or
    ``default`` if it records none), and its detection files load."""
    from clothcap.correspond.iterate import load_frame_meta, load_frame_result
    from clothcap.detect import detections_path

    path = frame_result_path(root, frame)
    if not path.exists():
        return False
    try:
        load_frame_result(path)
        run = load_frame_meta(path).get("run") or {}
    except ClothcapError:
        return False
    if not isinstance(run, dict) or run.get("inputs") != inputs:
        return False
    if run.get("settings", default) != settings:
        return False
    # A detection file that does not load is not complete either (the report reads them).
    return all(_detections_load(detections_path(root, c, frame)) for c in run.get("views", ()))


def _detections_load(path: Path) -> bool:
    from clothcap.detect import load_detections

    try:
        load_detections(path)
    except ClothcapError:
        return False
    return True


@contextlib.contextmanager
def capture_lock(root: str | os.PathLike):
    """Hold ``CAPTURE/.clothcap.lock`` (an advisory ``flock``) while a stage writes.

    A second run on the same capture fails at once with a one-line error instead of
    racing the first; the lock goes with its process, even on SIGKILL.
    """
    import fcntl

    path = Path(root) / ".clothcap.lock"
    try:
        fh = open(path, "a+")  # noqa: SIM115 - held for the duration of the context
    except OSError as exc:
        raise ClothcapError(f"{path}: cannot write into the capture ({exc.strerror})") from None
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ClothcapError(
                f"{root}: another clothcap run is writing this capture (lock {path.name})"
            ) from None
        yield path
    finally:
        fh.close()


def remove_stale_temporaries(*folders: Path) -> int:
    """Delete temporary files (``.NAME.tmp-*``) an interrupted writer left in ``folders``
    and their sub-folders; returns how many. Call it holding ``capture_lock``."""
    n = 0
    for folder in folders:
        if folder.is_dir():
            for tmp in folder.rglob(".*.tmp-*"):
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
                    n += 1
    return n


#: Acquisition methods (``acquire_params``): ``extended``, the default, is the paper's with
#: three passes of ours (small-marker detection, proximity correspondence, guided detection)
#: and grey-seed rejection; ``paper`` is appendix A and sections 3-4 alone, to compare with.
ACQUIRE_METHODS = ("extended", "paper")


def acquire_params(method: str = "extended"):
    """The detection and correspondence parameters of an acquisition method.

    method : one of ``ACQUIRE_METHODS``
    returns : (DetectParams, CorrespondParams)
    """
    from clothcap.correspond.iterate import CorrespondParams
    from clothcap.detect import DetectParams

    if method == "extended":
        return DetectParams(), CorrespondParams()
    if method == "paper":
        return (
            DetectParams(small_min_area=None, seed_saturation_floor=0.0),
            CorrespondParams(proximity_radius_edges=None, guided=None),
        )
    raise ClothcapError(f"unknown acquisition method {method!r}; choose from {ACQUIRE_METHODS}")


def acquire_capture(
    capture: Capture,
    frames: Iterable[int] | None = None,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    sigma: float | None = None,
    detect_params=None,
    correspond_params=None,
    force: bool = False,
    progress: bool = True,
) -> AcquireSummary:
    """Run acquisition (detect, correspond, reconstruct) over frames of a capture.

    capture : Capture
    frames : absolute frame numbers (all if None)
    workers : worker processes of a local Dask cluster (1: in this process, without Dask)
    scheduler : ``tcp://HOST:PORT`` of a Dask scheduler to run the frames on (default
        ``$DASK_SCHEDULER_ADDRESS``); its workers must see the capture at the same path
    sigma : colour-model sigma; the measured ``pattern.colour_sigma`` if None
    force : recompute frames whose results are complete and current
    returns : AcquireSummary; results are in ``correspond/`` and ``detect/``

    A frame is skipped when its result loads and was made from the same inputs
    (``acquire_inputs`` and its images' names, sizes and times); detections whose images
    and parameters did not change are reused.
    """
    from clothcap.correspond.iterate import CorrespondParams
    from clothcap.detect import DetectParams
    from clothcap.scaleout import run_frames, scheduler_address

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
    detect_params = detect_params or DetectParams()
    correspond_params = correspond_params or CorrespondParams()
    root = capture.root.resolve()
    job = _AcquireJob(
        str(root),
        float(sigma),
        detect_params,
        correspond_params,
        acquire_inputs(capture, sigma, detect_params, correspond_params),
        reuse_detections=not force,
    )
    with capture_lock(root):
        remove_stale_temporaries(root / "correspond", root / "detect")
        plans = {f: _plan_frame(capture, job, f) for f in frames}
        settings = _settings(job)
        default = _default_settings(capture)
        todo = [
            f
            for f in frames
            if force or not _frame_complete(root, f, plans[f][0], settings, default)
        ]
        summary = AcquireSummary(frames, todo)
        bar = progress_bar(len(todo), "acquire", "frame", enabled=progress)

        counts = []

        def done(out) -> None:
            frame, problems, secs, identified, detected = out
            counts.append((identified, detected))
            for p in problems:
                msg = f"clothcap: frame {frame}: {p} (processed with the other cameras)"
                bar.write(msg, file=sys.stderr)
            bar.update(1)

        calls = [(job, f, *plans[f]) for f in todo]
        try:
            if scheduler is None and workers == 1:
                with _one_thread():
                    run_frames(_acquire_frame, calls, done)
            else:
                run_frames(
                    _acquire_frame,
                    calls,
                    done,
                    workers=workers,
                    scheduler=scheduler,
                    label="acquire",
                )
        finally:
            bar.close()
            _job_context.cache_clear()
        _collect_summary(capture, summary)
        _write_summary(capture)
    summary.warnings.extend(_pattern_warnings(capture, counts))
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
    import cv2
    from threadpoolctl import threadpool_limits

    n = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with threadpool_limits(1):
            yield
    finally:
        cv2.setNumThreads(n)


def _collect_summary(capture: Capture, summary: AcquireSummary) -> None:
    """Fill the summary's problems and timings from the frame results' ``run`` records."""
    from clothcap.correspond.iterate import load_frame_meta

    for f in summary.frames:
        try:
            run = load_frame_meta(frame_result_path(capture.root, f)).get("run") or {}
        except ClothcapError:
            continue
        if run.get("problems"):
            summary.problems[f] = list(run["problems"])
        if f in summary.computed and "seconds" in run:
            summary.seconds_per_frame[f] = float(run["seconds"])


def _write_summary(capture: Capture) -> None:
    """``correspond/summary.json``: timings and problems of every frame with a result.

    Rebuilt from the results' own records, so a killed run loses nothing of it.
    """
    from clothcap.correspond.iterate import load_frame_meta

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
    doc = {
        "format": "clothcap.acquire-summary",
        "version": 1,
        "seconds_per_frame": secs,
        "problems": probs,
    }
    path = capture.root / "correspond" / "summary.json"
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


def _result_inputs(capture: Capture, frame: int, run: dict, cache: dict) -> str | None:
    """The fingerprint a frame result would carry if made now with its recorded settings."""
    settings = run.get("settings") or _default_settings(capture)
    if not isinstance(settings, dict):
        return None
    try:
        key = (float(settings["sigma"]), str(settings["detect"]), str(settings["correspond"]))
    except (KeyError, TypeError, ValueError):
        return None
    if key not in cache:
        cache[key] = _acquire_inputs(capture, *key)
    stamps = [_footage_stamp(capture, c, frame) for c in capture.cameras]
    return _digest(cache[key], int(frame), stamps)


def check_results_current(capture: Capture, frames: Iterable[int] | None = None) -> list[int]:
    """Refuse acquisition results that do not derive from the capture's current inputs.

    Every frame result in ``correspond/`` records the fingerprint of what it was made from
    (calibration, pattern, sigma, parameters, its images; see ``acquire_inputs``) and the
    settings it was made with; a result whose fingerprint is not what those settings give
    now is stale: its calibration, pattern or footage changed since. A result without a
    run record (not written by the acquire stage) is taken as it is.

    Parameters
    ----------
    capture : Capture
    frames : iterable of int, optional
        Frames to check (all of the capture's by default).

    Returns
    -------
    list of int
        The frames that have a result (all current).

    Raises
    ------
    ClothcapError
        Naming the unreadable result, or the stale frames and the stage to rerun.
    """
    from clothcap.correspond.iterate import load_frame_meta

    root = capture.root
    frames = capture.info.frames if frames is None else frames
    present, stale, cache = [], [], {}
    for f in frames:
        path = frame_result_path(root, f)
        if not path.exists():
            continue
        try:
            run = load_frame_meta(path).get("run")
        except ClothcapError as exc:
            raise ClothcapError(f"{exc}; run 'clothcap acquire {root}' to recompute it") from None
        present.append(f)
        if run is None:
            continue  # not made by the acquire stage (written through the API): no record
        if not isinstance(run, dict) or run.get("inputs") != _result_inputs(capture, f, run, cache):
            stale.append(f)
    if stale:
        shown = ", ".join(str(f) for f in stale[:8]) + (" ..." if len(stale) > 8 else "")
        where = frame_result_path(root, stale[0]) if len(stale) == 1 else root / "correspond"
        raise ClothcapError(
            f"{where}: the results of {len(stale)} frame(s) ({shown}) were made from another "
            "calibration, pattern or footage than the capture's now; run "
            f"'clothcap acquire {root}' again"
        )
    return present


def _mesh_inputs(capture: Capture, keys: list[str], settings: str) -> str:
    """The mesh file's fingerprint: ``FRAMES.PATTERN.SETTINGS`` digests.

    A reader checks the first two (what the mesh derives from); the settings part (mesh
    parameters, windows) only decides whether ``mesh`` must rerun.
    """
    g = capture.pattern.garment
    garment = (g.faces, g.rest_vertices, g.face_panel, g.seam_vertices, g.panel_period_m)
    return ".".join((_digest("mesh-frames", keys), _digest("mesh-pattern", garment), settings))


def _frame_keys(capture: Capture) -> list[str]:
    """Each frame's ``_frame_key`` from its current result (``check_results_current``)."""
    from clothcap.correspond.iterate import load_frame_result

    check_results_current(capture)
    keys = []
    for f in capture.info.frames:
        path = frame_result_path(capture.root, f)
        keys.append(_frame_key(load_frame_result(path) if path.exists() else None))
    return keys


def check_mesh_current(capture: Capture) -> Path:
    """Refuse a mesh file that does not derive from the current acquisition results.

    ``mesh/meshes.npz`` records the fingerprint of the frame results (marker ids and
    points) and the pattern it was made from; a reader (export, report, retarget) calls
    this first. A mesh file without a fingerprint (not written by the mesh stage, e.g. an
    imported one) is taken as it is.

    Parameters
    ----------
    capture : Capture

    Returns
    -------
    Path
        The mesh file (present and current).

    Raises
    ------
    ClothcapError
        When it is missing, stale (naming the stage to rerun), or its results are stale.
    """
    root = capture.root
    path = mesh_path(root)
    if not path.exists():
        raise ClothcapError(f"{path}: no mesh sequence; run 'clothcap mesh {root}' first")
    stored = _stored_inputs(path)
    if stored is None:
        from clothcap.mesh import load_mesh_sequence

        load_mesh_sequence(path)  # a file that does not load says so
        return path  # one not made by the mesh stage (written through the API): no record
    stored = stored.split(".")
    current = _mesh_inputs(capture, _frame_keys(capture), "").split(".")
    if stored[:2] != current[:2]:
        raise ClothcapError(
            f"{path}: made from other acquisition results or another pattern than the "
            f"capture's now; run 'clothcap mesh {root}' again"
        )
    return path


# --------------------------------------------------------------------------- mesh
def mesh_path(root: str | os.PathLike) -> Path:
    """``CAPTURE/mesh/meshes.npz``, the mesh sequence of a capture."""
    return Path(root) / "mesh" / "meshes.npz"


#: Default mesh windows: 48 frames (2 s at 24 fps) with 24 frames of examples either side.
MESH_WINDOW_FRAMES = 48
MESH_MARGIN_FRAMES = 24


class _FolderStore:
    """Window parts as ``mesh/parts/KIND-AAAAAA-BBBBBB.npz``, each with its ``inputs``."""

    def __init__(self, folder: Path, force: bool = False) -> None:
        self.folder, self.force = folder, force
        self.names: set[str] = set()  # parts of this layout
        self.written: set[str] = set()  # parts written by this run

    def get(self, name: str, inputs: str) -> dict | None:
        self.names.add(name)
        path = self.folder / f"{name}.npz"
        if (self.force and name not in self.written) or not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                if "inputs" not in z.files or str(z["inputs"]) != inputs:
                    return None
                return {k: z[k] for k in z.files if k != "inputs"}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error):
            return None

    def put(self, name: str, inputs: str, arrays: dict) -> None:
        from clothcap.io.atomic import atomic_path

        self.names.add(name)
        with atomic_path(self.folder / f"{name}.npz") as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, inputs=np.array(inputs), **arrays)
        self.written.add(name)

    def prune(self) -> None:
        """Remove parts of other window layouts (left by runs with other settings)."""
        for path in self.folder.glob("*.npz"):
            if path.stem not in self.names:
                path.unlink(missing_ok=True)


def _frame_key(result) -> str:
    """Fingerprint of what meshing takes from a frame: its marker ids and points."""
    if result is None:
        return "none"
    return _digest(np.asarray(result.marker_ids), np.asarray(result.points))


def mesh_capture(
    capture: Capture,
    *,
    params=None,
    window_frames: int | None = MESH_WINDOW_FRAMES,
    margin_frames: int = MESH_MARGIN_FRAMES,
    force: bool = False,
    progress: bool = True,
):
    """Mesh, hole-fill and smooth the acquired frames into ``mesh/meshes.npz``.

    Every frame of the capture takes part; a frame without an acquisition result counts as
    a frame with no recovered markers (filled from the others). The work runs in windows of
    ``window_frames`` (``clothcap.mesh.windows``; None: the whole sequence at once) whose
    parts are kept in ``mesh/parts/``, so memory does not grow with the capture and an
    interrupted run resumes. Nothing is recomputed when the frames, the pattern and the
    settings are those the existing mesh file was made from (unless ``force``).
    returns : the MeshSequence
    """
    from clothcap.correspond.iterate import load_frame_result
    from clothcap.mesh import MeshParams, load_mesh_sequence, save_mesh_sequence
    from clothcap.mesh.windows import process_windows

    params = params or MeshParams()
    root = capture.root
    frames = list(capture.info.frames)
    with capture_lock(root):
        remove_stale_temporaries(root / "mesh")
        check_results_current(capture)
        keys, found = [], 0
        for f in frames:
            path = frame_result_path(root, f)
            result = load_frame_result(path) if path.exists() else None
            found += result is not None
            keys.append(_frame_key(result))
        if not found:
            raise ClothcapError(
                f"{root / 'correspond'}: no acquisition results; run "
                f"'clothcap acquire {root}' first"
            )
        settings = _digest("mesh", repr(params), window_frames, margin_frames)
        seq_inputs = _mesh_inputs(capture, keys, settings)
        out = mesh_path(root)
        if not force and _stored_inputs(out) == seq_inputs:
            with contextlib.suppress(ClothcapError):
                return load_mesh_sequence(out)

        def load_frames(lo: int, hi: int):
            ids, pts = [], []
            for f in frames[lo:hi]:
                path = frame_result_path(root, f)
                if path.exists():
                    r = load_frame_result(path)
                    ids.append(r.marker_ids)
                    pts.append(r.points)
                else:
                    ids.append(np.zeros(0, np.int64))
                    pts.append(np.zeros((0, 3)))
            return ids, pts

        bar: list = [None, None]  # the current stage's name and tqdm bar: one bar at a time

        def report(stage: str, done: int, total: int) -> None:
            if not progress:
                return
            if bar[0] != stage:
                if bar[1] is not None:
                    bar[1].close()
                bar[0] = stage
                bar[1] = progress_bar(total, f"mesh: {stage}", "window")
            bar[1].n = done
            bar[1].refresh()

        store = _FolderStore(root / "mesh" / "parts", force=force)
        try:
            seq, _ = process_windows(
                capture.pattern,
                load_frames,
                keys,
                params=params,
                window_frames=window_frames,
                margin_frames=margin_frames,
                store=store,
                progress=report,
            )
        finally:
            if bar[1] is not None:
                bar[1].close()
        save_mesh_sequence(seq, out, inputs=seq_inputs)
        store.prune()
    return seq


def _stored_inputs(path: Path) -> str | None:
    """The ``inputs`` fingerprint stored in an .npz file, or None."""
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["inputs"]) if "inputs" in z.files else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error):
        return None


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
    capture: Capture,
    fmt: str = "usd",
    out: str | os.PathLike | None = None,
    *,
    name: str | None = None,
) -> Path:
    """Write the capture's mesh sequence for other tools; returns the path written.

    Parameters
    ----------
    capture : Capture with ``mesh/meshes.npz``
    fmt : a key of ``clothcap.io.export.FORMATS`` (usd, abc, pc2, mdd, obj, ply, glb)
    out : file (or folder, for obj/ply) to write; by default
        ``clothcap.io.export.default_export_path(export/, fmt, name)``: ``export/STEM.EXT``,
        and ``export/STEM_obj/``, ``export/STEM_ply/`` for the sequences
    name : the export's name (any text); the capture's name by default

    Returns
    -------
    Path written. The formats that carry UVs get the pattern's flat layout as the UV map, and
    those that carry a texture get the printed pattern (``clothcap.pattern.texture``).
    """
    from clothcap.io.export import (
        TEXTURE_FORMATS,
        UV_FORMATS,
        check_export_options,
        default_export_path,
        export_mesh_sequence,
    )
    from clothcap.mesh import load_mesh_sequence
    from clothcap.pattern.printing import layout_pattern
    from clothcap.pattern.texture import DEFAULT_TEXTURE_DPI, pattern_texture, texture_uvs

    name = capture.info.name if name is None else name
    key, name = check_export_options(fmt, name, out)
    path = check_mesh_current(capture)
    seq = load_mesh_sequence(path)
    if out is None:
        out = default_export_path(capture.root / "export", key, name)
    vertices = seq.vertices
    if np.isnan(vertices).any():
        # Skipped frames have no shape: hold the previous complete frame (documented).
        vertices = _hold_previous(vertices)
    uvs = texture = None
    if key in UV_FORMATS:
        if not np.array_equal(seq.faces, capture.pattern.garment.faces):
            raise ClothcapError(
                f"{path}: the mesh's faces are not the pattern's garment faces; "
                f"run 'clothcap mesh {capture.root} --force'"
            )
        if key in TEXTURE_FORMATS:
            tex = pattern_texture(capture.pattern)
            uvs, texture = tex.face_uvs, tex.image
        else:  # the UVs alone: no need to render the print
            uvs = texture_uvs(layout_pattern(capture.pattern), DEFAULT_TEXTURE_DPI)
    return export_mesh_sequence(
        out,
        key,
        vertices,
        seq.faces,
        capture.info.fps,
        export_flags(seq),
        name=name,
        start_frame=capture.info.first_frame,
        uvs=uvs,
        texture=texture,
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
    from clothcap.analysis.report import TEXTURE_DPI, build_report
    from clothcap.detect import detections_path
    from clothcap.mesh import load_mesh_sequence
    from clothcap.pattern.texture import pattern_texture

    root = capture.root
    out = Path(out) if out is not None else root / "report.html"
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
        if np.array_equal(seq.faces, capture.pattern.garment.faces):
            # The print on the cloth, with the exports' UVs (the panels' flat layout).
            texture = pattern_texture(capture.pattern, TEXTURE_DPI)
            mesh.update(texture=texture.image, face_uvs=texture.face_uvs)
    per_camera: dict = {}
    for cam in capture.cameras:
        counts = []
        for f in frames:
            p = detections_path(root, cam, f)
            counts.append(len(_detections(p, root).centres) if p.exists() else 0)
        if counts:
            per_camera[cam] = np.array(counts)
    overlays = []
    chosen = frames[:: max(1, len(frames) // max(n_overlays, 1))][:n_overlays] if frames else []
    for f in chosen:
        for c, cam in enumerate(capture.cameras[:2]):
            p = detections_path(root, cam, f)
            if not p.exists():
                continue
            det = _detections(p, root)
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
                    "label": f"N = {it.n_neighbours}" + (", proximity" if it.proximity else ""),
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


def _detections(path: Path, root: Path):
    """The detections in ``path``; a file that does not load names the stage to rerun."""
    from clothcap.detect import load_detections

    try:
        return load_detections(path)
    except ClothcapError as exc:
        raise ClothcapError(f"{exc}; run 'clothcap acquire {root}' to recompute it") from None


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
    scheduler: str | None = None,
    export_format: str = "usd",
    mesh_window: int | None = MESH_WINDOW_FRAMES,
    force: bool = False,
    progress: bool = True,
    export_name: str | None = None,
):
    """The main job: measure (if needed), acquire, mesh, export and report.

    Acquisition and meshing recompute only what their recorded input fingerprints say is
    out of date (frame by frame, window by window), so an interrupted run resumes.
    workers, scheduler : as ``acquire_capture``; mesh_window : as ``mesh_capture``'s
    ``window_frames``. Yields one line per stage; stage wall times are merged into
    ``timings.json``. export_format, export_name : as ``export_capture``'s ``fmt`` and
    ``name``, checked before any stage runs.
    """
    from clothcap.io.export import check_export_options

    check_export_options(export_format, capture.info.name if export_name is None else export_name)
    root = capture.root
    timings = _load_json(root / "timings.json")
    # One display across the stages; each stage's own bar (frames, windows) runs below it.
    overall = progress_bar(
        len(RUN_STAGES), "run", "stage", enabled=progress, in_logs=False, position=0
    )

    def timed(stage: str, fn):
        overall.set_description(f"run: {stage}")
        t0 = time.perf_counter()
        value = fn()
        timings[stage] = time.perf_counter() - t0
        write_text_atomic(root / "timings.json", json.dumps(timings, indent=1))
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
            capture, workers=workers, scheduler=scheduler, force=force, progress=progress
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
    "ACQUIRE_METHODS",
    "MESH_MARGIN_FRAMES",
    "MESH_WINDOW_FRAMES",
    "AcquireSummary",
    "acquire_inputs",
    "capture_lock",
    "check_mesh_current",
    "check_results_current",
    "PlainProgress",
    "progress_bar",
    "remove_stale_temporaries",
    "Measurement",
    "acquire_capture",
    "acquire_params",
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
