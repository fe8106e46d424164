"""The mesh windows' parts in the capture folder: ``mesh/parts/KIND-AAAAAA-BBBBBB.npz``.

A ``clothcap.mesh.windows.PartStore`` on files: each part is stored with the fingerprint
of its inputs, and one stored with other inputs counts as missing.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

from clothcap.io.atomic import atomic_path


class PartFolder:
    """Window parts as ``FOLDER/NAME.npz``, each with its ``inputs``.

    Parameters
    ----------
    folder : Path
        The parts folder (``clothcap.store.layout.mesh_parts_folder``).
    force : bool
        Treat every part as missing until this run has written it.
    """

    def __init__(self, folder: Path, force: bool = False) -> None:
        self.folder, self.force = folder, force
        self.names: set[str] = set()  # parts of this layout
        self.written: set[str] = set()  # parts written by this run

    def get(self, name: str, inputs: str) -> dict | None:
        """The arrays of part ``name`` if stored with ``inputs``, else None."""
        self.names.add(name)
        path = self.folder / f"{name}.npz"
        if (self.force and name not in self.written) or not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                if "inputs" not in z.files or str(z["inputs"]) != inputs:
                    return None
                return {k: z[k] for k in z.files if k != "inputs"}
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error):
            return None

    def put(self, name: str, inputs: str, arrays: dict) -> None:
        """Store part ``name`` (atomically) with its ``inputs``."""
        self.names.add(name)
        with atomic_path(self.folder / f"{name}.npz") as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, inputs=np.array(inputs), **arrays)
        self.written.add(name)

    def prune(self) -> None:
        """Remove parts of other window layouts (left by runs with other settings)."""
        for path in self.folder.glob("*.npz"):
            if path.stem not in self.names:
                path.unlink(missing_ok=True)


__all__ = ["PartFolder"]
