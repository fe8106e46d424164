"""Per-frame work on Dask: a local cluster of single-threaded worker processes, or an
existing cluster given by its scheduler address.

Tasks are plain functions of picklable arguments that write their own results into the
capture folder (the workers share its file system); the client only collects small
summaries, in the order frames finish.
"""

from __future__ import annotations

import contextlib
import logging
import os
import uuid
from collections.abc import Callable, Iterable, Iterator, Sequence

import cv2
from threadpoolctl import threadpool_limits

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


def _single_threaded() -> None:
    """Runs once in every worker: OpenCV and BLAS on one thread (one task per core)."""
    cv2.setNumThreads(1)
    threadpool_limits(1)


def _plugin():
    from distributed.diagnostics.plugin import WorkerPlugin  # heavy: only with a cluster

    class SingleThreaded(WorkerPlugin):
        """Sets one OpenCV and one BLAS thread in each worker as it joins the cluster."""

        name = "clothcap-single-threaded"

        def setup(self, worker) -> None:
            _single_threaded()

    return SingleThreaded()


@contextlib.contextmanager
def dask_client(workers: int, scheduler: str | None = None) -> Iterator[object]:
    """A ``distributed.Client``: on ``scheduler`` if given, else on a new LocalCluster.

    Parameters
    ----------
    workers : int
        Worker processes of the local cluster (one thread each); ignored with a scheduler
        (the cluster has its own workers).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running scheduler.

    Returns
    -------
    context manager yielding the ``distributed.Client``

    Raises
    ------
    ClothcapError
        When ``workers`` is under 1, or the scheduler cannot be reached.
    """
    from distributed import Client, LocalCluster  # heavy: only with a cluster

    if workers < 1:
        raise ClothcapError(f"--workers must be at least 1, got {workers}")
    cluster = None
    try:
        if scheduler is not None:
            client = Client(scheduler)
        else:
            # Workers inherit OMP/MKL/OPENBLAS_NUM_THREADS=1 from Dask's nanny defaults.
            cluster = LocalCluster(
                n_workers=workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # any free port: never clash with a running one
                silence_logs=logging.ERROR,
            )
            client = Client(cluster)
    except (OSError, TimeoutError) as exc:
        if cluster is not None:
            cluster.close()
        where = scheduler or "a local cluster"
        raise ClothcapError(f"--scheduler {where}: cannot connect ({exc})") from None
    try:
        client.register_plugin(_plugin())
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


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
    """Run ``fn(*args)`` over ``calls``: in this process when ``workers == 1`` and no
    scheduler is given, on Dask otherwise; ``on_done(result)`` as each finishes.

    Parameters
    ----------
    fn, calls, on_done, label : as ``map_as_completed``'s
    workers : worker processes of a local cluster (1 and no scheduler: in this process)
    scheduler : ``tcp://HOST:PORT`` of a running scheduler, optional

    Returns
    -------
    None
    """
    calls = list(calls)
    if not calls:
        return
    if scheduler is None and workers == 1:
        for args in calls:
            on_done(fn(*args))
        return
    with dask_client(workers, scheduler) as client:
        map_as_completed(client, fn, calls, on_done, label=label)


__all__ = ["SCHEDULER_ENV", "dask_client", "map_as_completed", "run_frames", "scheduler_address"]
