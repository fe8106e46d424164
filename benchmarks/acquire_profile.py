"""Where acquisition's time goes (issue 17): per frame, the CPU seconds of each phase in the
workers, of the workers' other threads, of their start-up and of the parent, and how long each
worker waited.

    python benchmarks/acquire_profile.py CAPTURE [--frames 0:16] [--workers 2]
        [--scheduler tcp://HOST:PORT] [--tracking on|off] [--json OUT]

Runs ``acquire_capture(..., force=True)`` in this process with the stage's tasks wrapped:
every task times its phases (image reading, detection, writing the detections,
correspondence, writing the result, opening the capture) with ``time.thread_time`` and
records its process's CPU time and its threads' CPU (``/proc/self/task``) when it ends.
With ``--scheduler`` the workers must see this script's output folder (the same machine or a
shared file system). CPU seconds, not wall time, are what to compare on a loaded machine.
"""

from __future__ import annotations

import argparse
import collections
import functools
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import clothcap.stages.acquire as acquire
import clothcap.store.capture as store
from clothcap.store.capture import open_capture

#: The phases timed, by the name ``clothcap.stages.acquire`` calls them by.
PHASES = (
    "open_capture",
    "rest_distances",
    "matching_detections",
    "detect_frame",
    "save_detections",
    "track_labels",
    "correspond_frame",
    "save_frame_result",
    "load_frame_result",
)

#: The phase timings of the running task, kept on the stage module: with a scheduler, Dask
#: ships this script's functions by value, and every task would get its own copy.
_STATE = "_acquire_profile_times"


def _timed(name, fn):
    @functools.wraps(fn)
    def timed(*args, **kwargs):
        t, w = time.thread_time(), time.perf_counter()
        try:
            return fn(*args, **kwargs)
        finally:
            entry = getattr(acquire, _STATE).setdefault(name, [0.0, 0.0, 0])
            entry[0] += time.thread_time() - t
            entry[1] += time.perf_counter() - w
            entry[2] += 1

    return timed


def _patch() -> None:
    """Wrap the phases in the process running the task (once)."""
    if hasattr(acquire, _STATE):
        return
    setattr(acquire, _STATE, {})
    for name in PHASES:
        setattr(acquire, name, _timed(name, getattr(acquire, name)))
    store.Capture.read_frame = _timed("read_frame", store.Capture.read_frame)


def _threads() -> dict:
    """CPU seconds of each thread of this process."""
    out, hz = {}, os.sysconf("SC_CLK_TCK")
    for tid in os.listdir("/proc/self/task"):
        try:
            stat = Path(f"/proc/self/task/{tid}/stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2 :].split()
        out[tid] = (int(fields[11]) + int(fields[12])) / hz
    return out


def _profiled(task, folder, *args):
    """Run ``task(*args)`` with its phases timed; append the record to FOLDER/PID.jsonl."""
    _patch()
    t0w, t0c, t0t = time.time(), time.process_time(), time.thread_time()
    out = task(*args)
    rec = {
        "pid": os.getpid(),
        "start": t0w,
        "end": time.time(),
        "thread_cpu": time.thread_time() - t0t,
        "cpu_start": t0c,
        "cpu_end": time.process_time(),
        "frames": len(out),
        "phases": {k: list(v) for k, v in getattr(acquire, _STATE).items()},
        "threads": _threads(),
        "task_thread": str(threading.get_native_id()),
    }
    getattr(acquire, _STATE).clear()
    with open(Path(folder) / f"{os.getpid()}.jsonl", "a") as fh:
        fh.write(json.dumps(rec) + "\n")
    return out


def profile(capture: Path, frames: str, workers: int, scheduler: str | None, tracking: str):
    """Acquire ``frames`` of ``capture`` (forced) and return the records and timings."""
    folder = Path(tempfile.mkdtemp(prefix="acquire-profile-"))
    cap = open_capture(capture)
    chosen = acquire.parse_frames(frames, cap)
    run_frames = acquire.run_frames

    def profiled_run_frames(task, *args, **kwargs):
        return run_frames(functools.partial(_profiled, task, str(folder)), *args, **kwargs)

    acquire.run_frames = profiled_run_frames
    c0, t0 = time.process_time(), time.time()
    acquire.acquire_capture(
        cap,
        chosen,
        workers=workers,
        scheduler=scheduler,
        force=True,
        progress=False,
        tracking=acquire.tracking_params(tracking),
    )
    c1, t1 = time.process_time(), time.time()
    records = [json.loads(line) for p in folder.glob("*.jsonl") for line in p.open()]
    return {
        "frames": len(chosen),
        "workers": workers,
        "scheduler": scheduler,
        "load_average": os.getloadavg()[0],
        "parent_cpu_before": c0,
        "parent_cpu_run": c1 - c0,
        "run_start": t0,
        "run_seconds": t1 - t0,
        "records": records,
    }


def summary(run: dict) -> dict:
    """Per-frame CPU of the phases, the workers' other threads and start-up, per worker."""
    n = run["frames"]
    phases = collections.defaultdict(float)
    workers = {}
    by_pid = collections.defaultdict(list)
    for r in run["records"]:
        by_pid[r["pid"]].append(r)
    for pid, recs in by_pid.items():
        recs.sort(key=lambda r: r["start"])
        busy = sum(r["end"] - r["start"] for r in recs)
        last = recs[-1]
        task_threads = {r["task_thread"] for r in recs}
        workers[pid] = {
            "frames": sum(r["frames"] for r in recs),
            "task_cpu": sum(r["thread_cpu"] for r in recs),
            "other_threads_cpu_in_tasks": sum(r["cpu_end"] - r["cpu_start"] for r in recs)
            - sum(r["thread_cpu"] for r in recs),
            "other_threads_cpu": sum(
                v for k, v in last["threads"].items() if k not in task_threads
            ),
            "cpu_before_first_task": recs[0]["cpu_start"],
            "first_task_after_s": recs[0]["start"] - run["run_start"],
            "busy_fraction_of_run": busy / run["run_seconds"],
        }
        for r in recs:
            for k, v in r["phases"].items():
                phases[k] += v[0]
    in_parent = os.getpid() in workers
    return {
        "frames": n,
        "workers_asked": run["workers"],
        "scheduler": run["scheduler"],
        "load_average_at_end": round(run["load_average"], 2),
        "run_seconds": round(run["run_seconds"], 2),
        "task_cpu_per_frame": round(sum(w["task_cpu"] for w in workers.values()) / n, 3),
        "phase_cpu_per_frame": {k: round(v / n, 4) for k, v in sorted(phases.items())},
        "parent_cpu_before_run": round(run["parent_cpu_before"], 2),
        "parent_cpu_during_run": None if in_parent else round(run["parent_cpu_run"], 2),
        "workers": {
            str(pid): {k: round(v, 3) if isinstance(v, float) else v for k, v in w.items()}
            for pid, w in workers.items()
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture", type=Path)
    ap.add_argument("--frames", default="0:16")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scheduler", default=None)
    ap.add_argument("--tracking", default="off", choices=("on", "off"))
    ap.add_argument("--json", type=Path, default=None, help="also write the raw records here")
    args = ap.parse_args(argv)
    run = profile(args.capture, args.frames, args.workers, args.scheduler, args.tracking)
    out = summary(run)
    print(json.dumps(out, indent=1))
    if args.json is not None:
        args.json.write_text(json.dumps({"summary": out, **run}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
