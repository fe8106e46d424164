"""The mesh stage's file, ``mesh/meshes.npz`` (documented in docs/formats.md)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.io.npzfile import read_npz
from clothcap.mesh.holes import FILL_MESHIK
from clothcap.mesh.sequence import MeshSequence

FORMAT = "clothcap.meshes"
VERSION = 1

__all__ = ["load_mesh_sequence", "save_mesh_sequence"]


def save_mesh_sequence(
    sequence: MeshSequence, path: str | os.PathLike, *, inputs: str | None = None
) -> Path:
    """Write ``sequence`` to ``path`` (compressed .npz) atomically.

    Parameters
    ----------
    sequence : MeshSequence
        The mesh sequence.
    path : str or os.PathLike
        The ``.npz`` file to write.
    inputs : str, optional
        Fingerprint of what the sequence was made from (the ``inputs`` entry; the stage runner
        remeshes when it changes).

    Returns
    -------
    Path
        The path written.
    """
    path = Path(path)
    extra = {} if inputs is None else {"inputs": np.array(str(inputs))}
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(
            tmp,
            **extra,
            format=np.array(FORMAT),
            version=np.array(VERSION),
            faces=sequence.faces.astype(np.int32),
            vertices_m=sequence.vertices.astype(np.float64),
            observed=sequence.observed.astype(bool),
            filled_by=sequence.filled_by.astype(np.uint8),
            skipped_frames=sequence.skipped_frames.astype(np.int64),
            unsmoothed_frames=np.asarray(sequence.unsmoothed_frames, np.int64),
        )
    return path


def load_mesh_sequence(path: str | os.PathLike) -> MeshSequence:
    """Read and validate a mesh file.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.npz`` mesh file written by ``save_mesh_sequence``.

    Returns
    -------
    MeshSequence
        The sequence (files from before ``unsmoothed_frames`` was recorded read with none).

    Raises
    ------
    ClothcapError
        Naming the file and problem when it is unreadable, of another format or version, or
        holds arrays of the wrong shape or out-of-range ids.
    """
    path = Path(path)
    arrays = read_npz(path, "mesh file")
    try:
        if str(arrays["format"]) != FORMAT:
            raise ValueError(f"format is {str(arrays['format'])!r}, expected {FORMAT!r}")
        if int(arrays["version"]) != VERSION:
            raise ValueError(f"version {int(arrays['version'])} is not supported")
        faces = arrays["faces"].astype(np.int64)
        vertices = arrays["vertices_m"].astype(np.float64)
        observed = arrays["observed"].astype(bool)
        filled_by = arrays["filled_by"].astype(np.uint8)
        skipped = arrays["skipped_frames"].astype(np.int64)
        # (files from before it was recorded have no unsmoothed_frames: none known)
        unsmoothed = arrays.get("unsmoothed_frames", np.zeros(0, np.int64)).astype(np.int64)
    except KeyError as exc:
        raise ClothcapError(f"{path}: malformed mesh file (missing {exc})") from None
    except (TypeError, ValueError) as exc:
        raise ClothcapError(f"{path}: malformed mesh file ({exc})") from None
    t_count = vertices.shape[0] if vertices.ndim == 3 else -1
    n = vertices.shape[1] if vertices.ndim == 3 else -1
    problems = []
    if vertices.ndim != 3 or vertices.shape[2] != 3:
        problems.append(f"vertices_m has shape {vertices.shape}, expected (T, V, 3)")
    if (
        faces.ndim != 2
        or faces.shape[1] != 3
        or (faces.size and (faces.min() < 0 or faces.max() >= n))
    ):
        problems.append(f"faces must be (M, 3) vertex ids in [0, {n})")
    if observed.shape != (t_count, n) or filled_by.shape != (t_count, n):
        problems.append(f"observed and filled_by must be ({t_count}, {n})")
    elif filled_by.max(initial=0) > FILL_MESHIK:
        problems.append(f"filled_by codes must be 0..{FILL_MESHIK}")
    if skipped.ndim != 1 or (skipped.size and (skipped.min() < 0 or skipped.max() >= t_count)):
        problems.append(f"skipped_frames must be frame indices in [0, {t_count})")
    if unsmoothed.ndim != 1 or (
        unsmoothed.size and (unsmoothed.min() < 0 or unsmoothed.max() >= t_count)
    ):
        problems.append(f"unsmoothed_frames must be frame indices in [0, {t_count})")
    if problems:
        raise ClothcapError(f"{path}: malformed mesh file ({'; '.join(problems)})")
    return MeshSequence(faces, vertices, observed, filled_by, skipped, unsmoothed)
