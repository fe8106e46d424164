"""Per-frame work in parallel: on local single-threaded worker processes forked from this
one (``pool_map``), or on an existing Dask cluster given by its scheduler address.

Tasks are plain functions of picklable arguments that write their own results into the
capture folder (the workers share its file system); the client only collects small
summaries, in the order frames finish.
"""

from __future__ import annotations

import contextlib
import ctypes
import multiprocessing
import os
import signal
import sys
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed

import cv2
from threadpoolctl import threadpool_info, threadpool_limits

from clothcap.errors import ClothcapError

#: Environment variable naming the scheduler, as Dask itself reads it.
SCHEDULER_ENV = "DASK_SCHEDULER_ADDRESS"


def scheduler_address(scheduler: str | None) -> str | None:
    """The scheduler to use: ``scheduler``, else ``$DASK_SCHEDULER_ADDRESS``, else None.

    Parameters
    ----------
    scheduler : str or None
        The ``--scheduler`` option.

    Returns
    -------
    str or None
        ``tcp://HOST:PORT``, or None for a local run.

    Raises
    ------
    ClothcapError
        When the address has no scheme.
    """
    address = scheduler or os.environ.get(SCHEDULER_ENV) or None
    if address is not None and "://" not in address:
        raise ClothcapError(f"--scheduler {address!r}: expected an address like tcp://HOST:PORT")
    return address


#: glibc ``mallopt`` parameters and what ``_worker_malloc`` sets them to: blocks up to 32 MiB
#: come from the heap and up to 64 MiB of free heap is kept (glibc's own dynamic thresholds
#: grow to these; the frames' image-sized arrays are then reused instead of mapped, zeroed
#: and unmapped at every allocation).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3
_MMAP_THRESHOLD_BYTES = 32 * 2**20
_TRIM_THRESHOLD_BYTES = 64 * 2**20
#: The environment variable Dask's nanny sets in its workers (64 KiB); glibc then stops
#: adapting its thresholds and a frame costs about twice the CPU (docs/reliability.md).
_MALLOC_TRIM_ENV = "MALLOC_TRIM_THRESHOLD_"


def _start_method() -> str:
    """``fork`` on Linux (a fresh worker then costs no imports), else ``spawn``."""
    return "fork" if sys.platform.startswith("linux") else "spawn"


def _worker_malloc() -> bool:
    """Give glibc's malloc back thresholds that suit image-sized arrays when the worker's
    environment fixed them (``MALLOC_TRIM_THRESHOLD_``, as Dask's nanny sets it); returns
    whether it did. Elsewhere (no glibc, no such variable) malloc is left alone."""
    if _MALLOC_TRIM_ENV not in os.environ or not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(
        mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)
        and mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES)
    )


def worker_setup() -> dict:
    """What every worker runs once as it joins: one OpenCV and one BLAS/OpenMP thread (one
    task per core; BLAS through ``threadpoolctl`` since a forked or already started worker
    has loaded it), and malloc thresholds that suit image-sized arrays (``_worker_malloc``).

    Returns
    -------
    dict
        ``opencv_threads`` and ``blas_threads`` (the limits now in force, ``None`` where no
        BLAS is loaded), ``malloc_tuned`` (bool) and ``pid``; ``SETUP_RUNS`` counts the
        calls in this process.
    """
    global SETUP_RUNS
    cv2.setNumThreads(1)
    threadpool_limits(1)
    SETUP_RUNS += 1
    blas = [p["num_threads"] for p in threadpool_info()]
    return {
        "opencv_threads": cv2.getNumThreads(),
        "blas_threads": max(blas) if blas else None,
        "malloc_tuned": _worker_malloc(),
        "pid": os.getpid(),
    }


#: How many times ``worker_setup`` ran in this process (once per worker, not per task).
SETUP_RUNS = 0


def _plugin():
    from distributed.diagnostics.plugin import WorkerPlugin  # heavy: only with a cluster

    class WorkerSetup(WorkerPlugin):
        """Runs ``worker_setup`` in each worker as it joins the cluster (once per worker)."""

        name = "clothcap-worker-setup"
        idempotent = True  # a later client's registration does not run it again

        def setup(self, worker) -> None:
            worker_setup()

    return WorkerSetup()


@contextlib.contextmanager
def dask_client(scheduler: str) -> Iterator[object]:
    """A ``distributed.Client`` on a running scheduler, its workers set up
    (``worker_setup``, once per worker).

    Parameters
    ----------
    scheduler : str
        ``tcp://HOST:PORT`` of a running scheduler.

    Returns
    -------
    context manager yielding the ``distributed.Client``

    Raises
    ------
    ClothcapError
        When the scheduler cannot be reached.
    """
    from distributed import Client  # heavy: only with a cluster

    try:
        client = Client(scheduler)
    except (OSError, TimeoutError) as exc:
        raise ClothcapError(f"--scheduler {scheduler}: cannot connect ({exc})") from None
    try:
        client.register_plugin(_plugin())
        yield client
    finally:
        client.close()


def _pool_worker(parent: int) -> None:
    """The set-up of a local pool's worker process: ``worker_setup``, and on Linux the
    worker dies with ``parent``, the process that started it (a killed run leaves no worker
    behind)."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
        if os.getppid() != parent:  # the parent died before the line above
            os._exit(1)
    worker_setup()


#: prctl(2): ask for a signal when the thread that started this process ends.
_PR_SET_PDEATHSIG = 1


def pool_map(fn: Callable, calls: Sequence[tuple], on_done: Callable, workers: int) -> None:
    """Run ``fn(*args)`` for every ``args`` in ``calls`` on ``workers`` local processes;
    ``on_done(result)`` in this process as each ends.

    The workers are forked from this process where the platform allows it
    (``_start_method``): they start in milliseconds with clothcap, NumPy and OpenCV already
    imported, and run ``worker_setup`` once each. A task that raises re-raises here
    (ClothcapError stays a ClothcapError); the tasks not started are cancelled.

    Parameters
    ----------
    fn : a picklable function (it writes its own results)
    calls : the argument tuples
    on_done : called with each result, in the order tasks finish
    workers : worker processes

    Returns
    -------
    None
    """
    context = multiprocessing.get_context(_start_method())
    with ProcessPoolExecutor(
        workers, mp_context=context, initializer=_pool_worker, initargs=(os.getpid(),)
    ) as pool:
        futures = [pool.submit(fn, *args) for args in calls]
        try:
            for fut in as_completed(futures):
                on_done(fut.result())
        finally:
            for fut in futures:
                fut.cancel()


def map_as_completed(
    client,
    fn: Callable,
    calls: Sequence[tuple],
    on_done: Callable,
    *,
    label: str = "task",
) -> None:
    """Submit ``fn(*args)`` for every ``args`` in ``calls``; ``on_done(result)`` as each ends.

    A task that raises re-raises here (ClothcapError stays a ClothcapError); the tasks still
    pending are cancelled.

    Parameters
    ----------
    client : distributed.Client
    fn : a picklable function (it writes its own results)
    calls : the argument tuples
    on_done : called with each result, in the order tasks finish
    label : names the tasks (``clothcap-LABEL-I-TOKEN``)

    Returns
    -------
    None
    """
    from distributed import as_completed  # heavy: only with a cluster

    token = uuid.uuid4().hex[:8]
    futures = [
        client.submit(fn, *args, key=f"clothcap-{label}-{i}-{token}", pure=False)
        for i, args in enumerate(calls)
    ]
    try:
        for fut in as_completed(futures):
            on_done(fut.result())
    finally:
        client.cancel([f for f in futures if not f.done()])


def run_frames(
    fn: Callable,
    calls: Iterable[tuple],
    on_done: Callable,
    *,
    workers: int = 1,
    scheduler: str | None = None,
    label: str = "task",
) -> None:
    """Run ``fn(*args)`` over ``calls``: on the Dask cluster of ``scheduler`` if given, else
    in this process when ``workers == 1``, else on ``workers`` local processes
    (``pool_map``); ``on_done(result)`` in this process as each finishes.

    Parameters
    ----------
    fn, calls, on_done, label : as ``map_as_completed``'s
    workers : local worker processes (1: in this process); ignored with a scheduler (the
        cluster has its own workers)
    scheduler : ``tcp://HOST:PORT`` of a running scheduler, optional

    Returns
    -------
    None

    Raises
    ------
    ClothcapError
        When ``workers`` is under 1, or the scheduler cannot be reached.
    """
    if workers < 1:
        raise ClothcapError(f"--workers must be at least 1, got {workers}")
    calls = list(calls)
    if not calls:
        return
    if scheduler is not None:
        with dask_client(scheduler) as client:
            map_as_completed(client, fn, calls, on_done, label=label)
    elif workers == 1 or len(calls) == 1:
        for args in calls:
            on_done(fn(*args))
    else:
        pool_map(fn, calls, on_done, min(workers, len(calls)))


__all__ = [
    "SCHEDULER_ENV",
    "SETUP_RUNS",
    "dask_client",
    "map_as_completed",
    "pool_map",
    "run_frames",
    "scheduler_address",
    "worker_setup",
]
