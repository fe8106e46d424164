"""An inter-process lock around building a cached test fixture, so that two pytest workers
(``make test`` runs two, ``pytest -n 2``) never build or delete the same cache entry at once."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path

from filelock import FileLock


@contextmanager
def building(root: Path):
    """Hold ``ROOT.lock`` beside the cache entry ``root`` while it is checked and built."""
    root.parent.mkdir(parents=True, exist_ok=True)
    with FileLock(str(root) + ".lock"):
        yield
