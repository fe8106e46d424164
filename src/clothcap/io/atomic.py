"""Atomic file writes: write to a temporary name beside the target, then rename.

An interrupted run therefore never leaves a file that looks complete: either the old file
(or nothing) is there, or the whole new one.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def atomic_path(target: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success rename it onto ``target``.

    The temporary name keeps the target's suffix (so writers that pick a format from the
    extension, like OpenCV or Pillow, still work) and ends in ``.tmp`` before it, e.g.
    ``.frame.png.tmp-abc.png``. On an exception the temporary file is removed. The target's
    folder is created if missing.

    Parameters
    ----------
    target : str or os.PathLike
        The file to write.
    suffix : str, optional
        Suffix of the temporary file (default the target's).

    Yields
    ------
    Path
        The temporary file to write to (created empty, with a plain ``open()``'s mode).

    Raises
    ------
    OSError
        When the folder or temporary file cannot be made, or the write or rename fails; the
        error names ``target``, not the temporary file.

    Examples
    --------
    >>> with atomic_path("out/frame.png") as tmp:  # doctest: +SKIP
    ...     cv2.imwrite(str(tmp), image)
    """
    target = Path(target)
    suffix = target.suffix if suffix is None else suffix
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.tmp-", suffix=suffix, dir=target.parent)
    except OSError as exc:
        _name_target(exc, target)
        raise
    os.close(fd)
    tmp_path = Path(tmp)
    # mkstemp creates 0600; give the file the mode a plain open() would (0666 less umask).
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp_path, 0o666 & ~umask)
    try:
        yield tmp_path
        os.replace(tmp_path, target)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        if isinstance(exc, OSError) and exc.filename in (None, str(tmp_path), tmp):
            # A full disk or a failed rename: name the file being written, not its temporary.
            _name_target(exc, target)
        raise


def _name_target(exc: OSError, target: Path) -> None:
    """Make ``exc`` name ``target`` (what the user asked to write) as its file.

    Only an error with an errno: for one without, a file name would replace its message.
    """
    if exc.errno is not None:
        exc.filename, exc.filename2 = str(target), None


def write_bytes_atomic(target: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``target`` atomically.

    Parameters
    ----------
    target : str or os.PathLike
        The file to write.
    data : bytes
        Its content.

    Returns
    -------
    Path
        The target path.
    """
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)
    return Path(target)


def write_text_atomic(target: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``target`` atomically.

    Parameters
    ----------
    target : str or os.PathLike
        The file to write.
    text : str
        Its content.

    Returns
    -------
    Path
        The target path.
    """
    return write_bytes_atomic(target, text.encode("utf-8"))
