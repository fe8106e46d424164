"""Parallelism that pays (issue 17): the local worker processes are set up once each (one
OpenCV and one BLAS thread, malloc thresholds that suit image-sized arrays), not per task;
a task's error reaches the caller; the workers die with a killed run, which resumes to the
single-process result."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
from threadpoolctl import threadpool_info

from clothcap.correspond.framefile import load_frame_result
from clothcap.errors import ClothcapError
from clothcap.stages import scaleout
from clothcap.stages.acquire import acquire_capture
from clothcap.stages.scaleout import pool_map, run_frames
from clothcap.store.capture import open_capture
from clothcap.store.layout import frame_result_path
from tests._tiny_capture import copy_capture, tiny_capture

ROOT = Path(__file__).resolve().parent.parent


def _task_state(i: int) -> tuple:
    """What a worker process looks like to a task: its pid, how often its set-up ran, its
    OpenCV and BLAS threads."""
    time.sleep(0.05)  # long enough for both workers to take tasks
    blas = [p["num_threads"] for p in threadpool_info()]
    return os.getpid(), scaleout.SETUP_RUNS, cv2.getNumThreads(), max(blas, default=1), i


def _fail(i: int) -> int:
    if i == 2:
        raise ClothcapError(f"frame {i}: bad")
    return i


def test_worker_setup_runs_once_per_worker_not_per_task():
    out = []
    pool_map(_task_state, [(i,) for i in range(12)], out.append, 2)
    assert sorted(r[-1] for r in out) == list(range(12))
    pids = {r[0] for r in out}
    assert len(pids) == 2 and os.getpid() not in pids  # two workers, not this process
    assert {r[1] for r in out} == {1}  # the set-up ran once in each, before 6 tasks each
    assert {r[2] for r in out} == {1}  # OpenCV on one thread
    assert {r[3] for r in out} == {1}  # BLAS on one thread


def test_run_frames_chooses_this_process_or_the_pool():
    one, two = [], []
    run_frames(_task_state, [(i,) for i in range(3)], one.append, workers=1)
    assert {r[0] for r in one} == {os.getpid()}
    run_frames(_task_state, [(i,) for i in range(4)], two.append, workers=2)
    assert os.getpid() not in {r[0] for r in two}
    with pytest.raises(ClothcapError, match="at least 1"):
        run_frames(_task_state, [(0,)], one.append, workers=0)


def test_a_failing_task_raises_its_error_here():
    done = []
    with pytest.raises(ClothcapError, match="frame 2: bad"):
        pool_map(_fail, [(i,) for i in range(6)], done.append, 2)
    assert 2 not in done


def _child(code: str, **env) -> subprocess.CompletedProcess:
    environ = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), str(ROOT)])}
    environ.update(env)
    return subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=120,
        env=environ,
    )


_FAULTS = """
    import resource
    import numpy as np
    from clothcap.stages.scaleout import worker_setup

    def faults():
        # image-sized arrays, allocated and freed as a frame's steps do
        before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
        for _ in range(50):
            a = np.ones((480, 640, 3))
            del a
        return resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before

    faults()
    fixed = faults()
    tuned = worker_setup()["malloc_tuned"]
    faults()
    print(fixed, tuned, faults())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc malloc")
def test_worker_setup_undoes_the_malloc_trim_threshold_dask_workers_get():
    # Dask's nanny starts workers with MALLOC_TRIM_THRESHOLD_=65536: glibc then maps, zeroes
    # and unmaps every image-sized array (a page fault per 4 KiB page each time).
    out = _child(_FAULTS, MALLOC_TRIM_THRESHOLD_="65536")
    assert out.returncode == 0, out.stderr
    fixed, tuned, after = (int(x) if x.isdigit() else x for x in out.stdout.split())
    assert fixed >= 50 * 10 and tuned == "True"  # faults on every one of the 50 arrays
    assert after <= fixed // 100  # after worker_setup the heap's blocks are reused
    plain = _child(_FAULTS)  # no such variable: malloc is left alone
    assert plain.returncode == 0, plain.stderr
    assert plain.stdout.split()[1] == "False"


_KILLED = """
    import os, sys, time
    from clothcap.stages.scaleout import pool_map

    def task(folder):
        open(os.path.join(folder, str(os.getpid())), "w").close()
        time.sleep(600)

    if __name__ == "__main__":
        pool_map(task, [(sys.argv[1],)] * 4, print, 2)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl")
def test_the_workers_die_with_a_killed_run(tmp_path):
    script = tmp_path / "killed.py"
    script.write_text(textwrap.dedent(_KILLED))
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path)], env=env)
    t_end = time.monotonic() + 60
    while len(list(tmp_path.glob("[0-9]*"))) < 2:
        assert proc.poll() is None and time.monotonic() < t_end, "the workers never started"
        time.sleep(0.05)
    workers = [int(p.name) for p in tmp_path.glob("[0-9]*")]
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    t_end = time.monotonic() + 30
    while any(Path(f"/proc/{pid}").exists() and _alive(pid) for pid in workers):
        assert time.monotonic() < t_end, "a worker outlived the killed run"
        time.sleep(0.05)


def _alive(pid: int) -> bool:
    """Running (not a zombie waiting for its reaper)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="prctl")
def test_a_killed_two_worker_run_resumes_to_the_single_process_result(tmp_path):
    single = copy_capture(tiny_capture(12), tmp_path / "single")
    acquire_capture(open_capture(single), progress=False)
    root = copy_capture(tiny_capture(12), tmp_path / "cap")
    cmd = [sys.executable, "-m", "clothcap", "acquire", str(root), "--workers", "2"]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    t_end = time.monotonic() + 120
    while not any((root / "correspond").glob("[0-9]*.npz")):
        assert proc.poll() is None, f"acquire ended before the kill: {proc.communicate()}"
        assert time.monotonic() < t_end, "no frame was ever written"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    done = len(list((root / "correspond").glob("[0-9]*.npz")))
    assert 1 <= done < 12
    # the rerun gets the capture lock (no worker of the killed run holds it) and resumes
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    for f in range(12):
        a = load_frame_result(frame_result_path(root, f))
        b = load_frame_result(frame_result_path(single, f))
        for name in ("marker_ids", "points", "reprojection_px", "observations"):
            assert np.array_equal(getattr(a, name), getattr(b, name)), (f, name)
