"""Scale-out on Dask (issue 8, part 1): acquisition on an existing cluster, a real scheduler
and two single-threaded workers started as separate processes on loopback, gives exactly
the single-process result; so do two local worker processes (``--workers 2``)."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from clothcap.cli import main
from clothcap.correspond.framefile import load_frame_result
from clothcap.detect import detections_path, load_detections
from clothcap.stages.acquire import acquire_capture
from clothcap.store.capture import open_capture
from clothcap.store.layout import frame_result_path
from tests._tiny_capture import copy_capture, tiny_capture

pytestmark = pytest.mark.slow

FRAMES = 8


@pytest.fixture(scope="module")
def tiny():
    return tiny_capture(12)


@pytest.fixture(scope="module")
def single(tiny, tmp_path_factory):
    """Acquisition in this process, without Dask."""
    root = copy_capture(tiny, tmp_path_factory.mktemp("single") / "cap")
    acquire_capture(open_capture(root), range(FRAMES), progress=False)
    return root


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two workers (one thread each), separate processes on 127.0.0.1."""
    folder = tmp_path_factory.mktemp("dask")
    sched_file = folder / "scheduler.json"
    env = dict(os.environ)
    procs = []
    try:
        procs.append(
            subprocess.Popen(
                [sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                 "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)],
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
            )
        )  # fmt: skip
        t_end = time.monotonic() + 60
        while not sched_file.exists():
            assert time.monotonic() < t_end and procs[0].poll() is None, "no scheduler"
            time.sleep(0.1)
        for i in range(2):
            procs.append(
                subprocess.Popen(
                    [sys.executable, "-m", "distributed.cli.dask_worker", "--scheduler-file",
                     str(sched_file), "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                     "--name", f"w{i}", "--local-directory", str(folder / f"w{i}")],
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env,
                )
            )  # fmt: skip
        from distributed import Client

        address = json.loads(sched_file.read_text())["address"]
        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=90)
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()


def _assert_same_acquisition(a: Path, b: Path, frames) -> None:
    cameras = open_capture(a).camera_names
    for f in frames:
        ra, rb = (
            load_frame_result(frame_result_path(a, f)),
            load_frame_result(frame_result_path(b, f)),
        )
        for name in ("marker_ids", "points", "reprojection_px", "observations"):
            assert np.array_equal(getattr(ra, name), getattr(rb, name)), (f, name)
        assert all(np.array_equal(x, y) for x, y in zip(ra.labels, rb.labels, strict=True))
        assert ra.budget == rb.budget
        for c in cameras:
            da = load_detections(detections_path(a, c, f))
            db = load_detections(detections_path(b, c, f))
            assert np.array_equal(da.centres, db.centres)
            assert np.array_equal(da.colours, db.colours)
            assert np.array_equal(da.links, db.links)


def _frames_run_on_workers(address: str) -> int:
    """Acquisition tasks the cluster's workers have run (their worker caches' lookups)."""
    from distributed import Client

    def lookups() -> int:
        from clothcap.stages.acquire import _job_context

        info = _job_context.cache_info()
        return info.hits + info.misses

    with Client(address, timeout="30s") as client:
        return sum(client.run(lookups).values())


def test_acquisition_on_an_existing_cluster_equals_the_single_process_run(
    tiny, single, cluster, tmp_path
):
    root = copy_capture(tiny, tmp_path / "cap")
    ran = _frames_run_on_workers(cluster)
    result = CliRunner().invoke(
        main, ["acquire", str(root), "--frames", f"0:{FRAMES}", "--scheduler", cluster]
    )
    assert result.exit_code == 0, (result.output, result.stderr, result.exception)
    assert f"{FRAMES} frame(s) acquired" in result.output
    _assert_same_acquisition(root, single, range(FRAMES))
    assert _frames_run_on_workers(cluster) - ran == FRAMES  # every frame ran on the workers
    summary = json.loads((root / "correspond" / "summary.json").read_text())
    assert sorted(map(int, summary["seconds_per_frame"])) == list(range(FRAMES))


def test_scheduler_from_the_environment_is_used(tiny, single, cluster, tmp_path, monkeypatch):
    root = copy_capture(tiny, tmp_path / "cap")
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", cluster)
    summary = acquire_capture(open_capture(root), range(2), progress=False)
    assert summary.computed == [0, 1]
    _assert_same_acquisition(root, single, range(2))


def _worker_state() -> tuple:
    import cv2
    from threadpoolctl import threadpool_info

    from clothcap.stages import scaleout

    blas = [p["num_threads"] for p in threadpool_info()]
    return scaleout.SETUP_RUNS, cv2.getNumThreads(), max(blas, default=1)


def test_cluster_workers_were_set_up_once_each(cluster):
    # after two acquisitions (two clients) on the cluster: one set-up per worker, in force
    from distributed import Client

    with Client(cluster, timeout="30s") as client:
        states = client.run(_worker_state)
    assert len(states) == 2
    assert set(states.values()) == {(1, 1, 1)}  # set up once; one OpenCV and one BLAS thread


def test_two_local_workers_equal_the_single_process_run(tiny, single, tmp_path):
    root = copy_capture(tiny, tmp_path / "cap")
    summary = acquire_capture(open_capture(root), range(FRAMES), workers=2, progress=False)
    assert sorted(summary.computed) == list(range(FRAMES))
    _assert_same_acquisition(root, single, range(FRAMES))
