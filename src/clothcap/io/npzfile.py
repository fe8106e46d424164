"""Reading the stages' ``.npz`` files with errors that name the file."""

from __future__ import annotations

import os
import zipfile
import zlib
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError


def read_npz(path: str | os.PathLike, what: str) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` file (no pickles), read into memory.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` file.
    what : str
        What the file is, for the messages (``"mesh file"``): ``PATH: mesh file not found``,
        ``PATH: not a readable mesh file (why)``.

    Returns
    -------
    dict of str to ndarray
        The arrays by name.

    Raises
    ------
    ClothcapError
        When the file is missing or not a readable ``.npz`` (or holds pickled objects).
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError:
        raise ClothcapError(f"{path}: {what} not found") from None
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
        raise ClothcapError(f"{path}: not a readable {what} ({exc})") from None
