"""The long-capture benchmark (``clothcap bench long``): throughput and peak memory of
``clothcap acquire`` and ``clothcap mesh`` on a long pants-scale capture whose footage cycles
through a few rendered frames."""

from __future__ import annotations

import dataclasses
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil

from clothcap.bench.defaults import LONG_FRAMES, LONG_RENDERED, LONG_TIMED_FRAMES, LONG_WORKERS
from clothcap.bench.scenes import prepare_scene
from clothcap.correspond.framefile import load_frame_meta, load_frame_result, save_frame_result
from clothcap.detect import load_detections, save_detections
from clothcap.errors import ClothcapError
from clothcap.io.captureinfo import CaptureInfo, save_capture_info
from clothcap.stages.acquire import acquire_job, acquire_settings, plan_frame
from clothcap.stages.defaults import MESH_WINDOW_FRAMES
from clothcap.store.capture import Capture, open_capture
from clothcap.store.fingerprints import default_acquire_settings
from clothcap.store.layout import detections_path, frame_result_path
from clothcap.store.results import frame_complete


def long_capture(source: Capture, root: Path, n_frames: int) -> Capture:
    """A capture of ``n_frames`` frames whose footage cycles through ``source``'s frames.

    Footage files are symbolic links to the source's images (frame i shows source frame
    i mod n); calibration, pattern (measured) and flat images are copied. Made once.

    Parameters
    ----------
    source : Capture with footage as images
    root : folder of the long capture
    n_frames : its frames

    Returns
    -------
    Capture
    """
    try:
        capture = open_capture(root)
        if capture.info.n_frames == n_frames:
            return capture
    except ClothcapError:
        pass
    shutil.rmtree(root, ignore_errors=True)
    tmp = root.with_name(root.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    for name in ("calibration.toml", "pattern.json"):
        shutil.copy2(source.root / name, tmp / name)
    shutil.copytree(source.root / "flat", tmp / "flat")
    src = list(source.info.frames)
    for cam in source.camera_names:
        (tmp / "footage" / cam).mkdir(parents=True)
        for i in range(n_frames):
            image = source.frame_path(cam, src[i % len(src)]).resolve()
            (tmp / "footage" / cam / f"{i:06d}{image.suffix}").symlink_to(image)
    info = source.info
    save_capture_info(
        CaptureInfo(f"{info.name}-long", info.fps, 0, n_frames, info.camera_names, "images"), tmp
    )
    tmp.rename(root)
    return open_capture(root)


def _reuse_results(capture: Capture, computed: range) -> int:
    """Give every frame not in ``computed`` the results of the computed frame showing the
    same images (its files copied under its own frame number and input fingerprints);
    returns how many frames were filled in this way."""
    sigma = capture.pattern.colour_sigma
    job = acquire_job(capture, sigma)
    settings, default = acquire_settings(job), default_acquire_settings(capture)
    period = len(
        {p.resolve() for p in (capture.root / "footage" / capture.camera_names[0]).iterdir()}
    )
    n = 0
    for f in capture.info.frames:
        if f in computed:
            continue
        inputs, detect_inputs = plan_frame(capture, job, f)
        if frame_complete(capture.root, f, inputs, settings, default):
            continue
        twin = computed.start + (f - computed.start) % period
        for cam, dfp in zip(capture.camera_names, detect_inputs, strict=True):
            det = load_detections(detections_path(capture.root, cam, twin))
            save_detections(detections_path(capture.root, cam, f), det, inputs=dfp)
        path = frame_result_path(capture.root, twin)
        result = dataclasses.replace(load_frame_result(path), frame=f)
        run = {**load_frame_meta(path)["run"], "inputs": inputs, "reused_from": twin}
        save_frame_result(result, frame_result_path(capture.root, f), run=run)
        n += 1
    return n


def _measured_run(args: list[str]) -> dict:
    """Run ``python -m clothcap ARGS``: its wall time, the CPU time of its process tree (the
    processes it waited for), the load average as it started, the largest peak RSS of any
    process in its tree (each process's own high-water mark, ``VmHWM``) and the largest
    total RSS of the tree (sampled every 0.1 s)."""
    with tempfile.TemporaryFile("w+") as err:
        load = os.getloadavg()[0]
        cpu0 = _children_cpu()
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            [sys.executable, "-m", "clothcap", *args], stdout=subprocess.DEVNULL, stderr=err
        )
        # ru_maxrss of a child would start at this process's size (fork, then exec): read
        # each process's own high-water mark instead.
        peak_one, peak_total = 0, 0
        while proc.poll() is None:
            try:
                tree = [psutil.Process(proc.pid)]
                tree += tree[0].children(recursive=True)
            except psutil.NoSuchProcess:
                continue
            peak_total = max(peak_total, sum(_rss(p) for p in tree))
            peak_one = max([peak_one, *(_high_water(p.pid) for p in tree)])
            time.sleep(0.1)
        seconds = time.perf_counter() - t0
        cpu = _children_cpu() - cpu0
        if proc.returncode != 0:
            err.seek(0)
            raise RuntimeError(f"clothcap {' '.join(args)} failed: {err.read()[-2000:]}")
    return {
        "seconds": seconds,
        "cpu_seconds": cpu,
        "load_average": load,
        "peak_process_rss_mb": peak_one / 2**20,
        "peak_total_rss_mb": peak_total / 2**20,
    }


def _between_results(capture: Capture, frames: range) -> float | None:
    """Frames per second from the first frame's start to the last frame's result written
    (each result's modification time, less its recorded ``run.seconds`` for its start): the
    throughput without the process's start and end."""
    starts, ends = [], []
    for f in frames:
        path = frame_result_path(capture.root, f)
        end = path.stat().st_mtime
        ends.append(end)
        starts.append(end - float(load_frame_meta(path)["run"]["seconds"]))
    span = max(ends) - min(starts)
    return len(ends) / span if span > 0 else None


def _children_cpu() -> float:
    """User and system CPU seconds of the child processes waited for so far (and theirs)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _high_water(pid: int) -> int:
    """A process's peak resident memory so far (bytes), from /proc; 0 if it is gone."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _rss(process) -> int:
    try:
        return process.memory_info().rss
    except psutil.NoSuchProcess:
        return 0


def bench_long(
    cache: Path,
    n_frames: int = LONG_FRAMES,
    *,
    rendered: int = LONG_RENDERED,
    timed_frames: int = LONG_TIMED_FRAMES,
    workers: tuple[int, ...] = LONG_WORKERS,
    window: int = MESH_WINDOW_FRAMES,
    whole_frames: int | None = None,
    scheduler: str | None = None,
) -> dict:
    """Throughput and peak memory on a long pants-scale capture.

    ``rendered`` frames of the pants-scale sheet (about 3000 markers, 8 cameras) are
    rendered once and cycled into an ``n_frames`` capture (``long_capture``). Acquisition
    is timed over ``timed_frames`` frames with each number of ``workers`` (local worker
    processes; 1 is in-process), each as its own ``clothcap acquire`` process; the other
    frames take the results of the frame with the same images. Then ``clothcap mesh``
    processes all ``n_frames`` in windows of ``window``; with ``whole_frames``, the
    whole-sequence pass is also measured on that many frames, for comparison.

    Parameters
    ----------
    cache : folder of the benchmark captures
    n_frames : frames of the long capture
    rendered : distinct frames rendered
    timed_frames : frames acquisition is timed over
    workers : worker counts to time acquisition with
    window : mesh window (frames)
    whole_frames : frames of the windowed-versus-whole-sequence comparison (None: none)
    scheduler : ``tcp://HOST:PORT`` of a running Dask scheduler: acquisition is also timed on
        its workers (``acquire.scheduler``; their CPU is not in ``cpu_seconds``)

    Returns
    -------
    dict
        Markers, cameras, frames; per worker count (and on the scheduler) the acquisition's
        seconds, frames per second (also from its first frame's start to its last result:
        without the process's start and end), CPU seconds of its process tree, the load
        average it started at and peak memory; the same for meshing; ``peak_total_rss_mb``.

    Raises
    ------
    ClothcapError
        When the frame counts are inconsistent.
    """
    if not 1 <= rendered <= timed_frames <= n_frames:
        raise ClothcapError(
            f"bench long: need 1 <= rendered ({rendered}) <= timed frames ({timed_frames}) "
            f"<= frames ({n_frames})"
        )
    source = prepare_scene("pants_scale_sheet", cache, rendered)
    capture = long_capture(source, cache / f"long-pants-{rendered}x{n_frames}", n_frames)
    root = str(capture.root)
    timed = range(0, min(timed_frames, n_frames))
    out: dict = {
        "markers": capture.pattern.n_markers,
        "cameras": len(capture.camera_names),
        "frames": n_frames,
        "distinct_frames": rendered,
        "acquire": {},
    }
    frames = ["--frames", f"{timed.start}:{timed.stop}", "--force"]
    runs = [(f"workers_{w}", ["--workers", str(w)]) for w in workers]
    if scheduler is not None:
        runs.append(("scheduler", ["--scheduler", scheduler]))
    for label, how in runs:
        run = _measured_run(["acquire", root, *frames, *how])
        run["frames"] = len(timed)
        run["frames_per_second"] = len(timed) / run["seconds"]
        run["frames_per_second_between_results"] = _between_results(capture, timed)
        out["acquire"][label] = run
    out["acquire"]["frames_reused"] = _reuse_results(capture, timed)
    run = _measured_run(["mesh", root, "--window", str(window), "--force"])
    run["frames_per_second"] = n_frames / run["seconds"]
    run["window_frames"] = window
    out["mesh"] = run
    if whole_frames:
        small = long_capture(source, cache / f"long-pants-{rendered}x{whole_frames}", whole_frames)
        _copy_results(capture, small)
        for label, win in (("windowed", window), ("whole_sequence", 0)):
            run = _measured_run(["mesh", str(small.root), "--window", str(win), "--force"])
            run["frames"] = whole_frames
            out[f"mesh_{whole_frames}_{label}"] = run
    peak = [out["mesh"]["peak_total_rss_mb"]]
    peak += [v["peak_total_rss_mb"] for v in out["acquire"].values() if isinstance(v, dict)]
    out["peak_total_rss_mb"] = max(peak)
    return out


def _copy_results(capture: Capture, other: Capture) -> None:
    """Copy ``capture``'s frame results of ``other``'s frames into ``other`` (same footage)."""
    (other.root / "correspond").mkdir(exist_ok=True)
    for f in other.info.frames:
        shutil.copy2(frame_result_path(capture.root, f), frame_result_path(other.root, f))


__all__ = ["bench_long", "long_capture"]
