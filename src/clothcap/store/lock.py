"""The capture lock (one writer at a time) and the temporaries an interrupted writer left."""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

from clothcap.errors import ClothcapError
from clothcap.store.layout import lock_path


@contextlib.contextmanager
def capture_lock(root: str | os.PathLike):
    """Hold ``CAPTURE/.clothcap.lock`` (an advisory ``flock``) while a stage writes.

    A second run on the same capture fails at once with a one-line error instead of
    racing the first; the lock goes with its process, even on SIGKILL.

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    context manager yielding the lock file's Path

    Raises
    ------
    ClothcapError
        When the capture cannot be written into, or another run holds the lock.
    """
    path = lock_path(root)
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
    and their sub-folders. Call it holding ``capture_lock``.

    Parameters
    ----------
    *folders : folders to clean (missing ones are skipped)

    Returns
    -------
    int
        How many files were deleted.
    """
    n = 0
    for folder in folders:
        if folder.is_dir():
            for tmp in folder.rglob(".*.tmp-*"):
                with contextlib.suppress(FileNotFoundError):
                    tmp.unlink()
                    n += 1
    return n


__all__ = ["capture_lock", "remove_stale_temporaries"]
