"""``export_mesh_sequence`` and ``read_mesh_sequence``: one call for every format of
``FORMATS`` (the conventions are in the package docstring, ``clothcap.export``)."""

from __future__ import annotations

import os
from pathlib import Path

from numpy.typing import ArrayLike

from clothcap.export.alembic import export_alembic, read_alembic
from clothcap.export.clip import ExportedSequence
from clothcap.export.gltf import export_gltf, read_gltf
from clothcap.export.meshfiles import (
    export_obj_sequence,
    export_ply_sequence,
    read_obj_sequence,
    read_ply_sequence,
)
from clothcap.export.options import format_key
from clothcap.export.pointcache import export_mdd, export_pc2, read_mdd, read_pc2
from clothcap.export.usd import export_usd, read_usd

__all__ = ["export_mesh_sequence", "read_mesh_sequence"]


def export_mesh_sequence(
    path: str | os.PathLike,
    fmt: str,
    vertices: ArrayLike,
    faces: ArrayLike,
    fps: float,
    flags: ArrayLike | None = None,
    *,
    name: str = "cloth",
    start_frame: int = 0,
    uvs: ArrayLike | None = None,
    texture: ArrayLike | None = None,
) -> Path:
    """Export a mesh sequence in format ``fmt`` (a key of ``FORMATS``, or alembic/gltf/usda/usdc).

    Parameters
    ----------
    path : the file, or for ``obj`` and ``ply`` the folder, to write
    fmt : the format
    vertices, faces, fps : the clip (see the module docstring)
    flags : (T, V) uint8 or None; dropped by formats not in ``FLAG_FORMATS``
    name : str, the export's name (any text; ``check_export_name``)
    start_frame : int, the first frame's number
    uvs : (F, 3, 2) or None, per face corner, v up; written by the ``UV_FORMATS``
    texture : (h, w, 3) uint8 or None; written by the ``TEXTURE_FORMATS`` (needs ``uvs``)

    Returns
    -------
    Path, the path written
    """
    key = format_key(fmt)
    if key == "pc2":
        return export_pc2(path, vertices, fps, start_frame=start_frame)
    if key == "mdd":
        return export_mdd(path, vertices, fps, start_frame=start_frame)
    common = {"name": name, "start_frame": start_frame, "uvs": uvs}
    if key == "obj":
        return export_obj_sequence(path, vertices, faces, fps, texture=texture, **common)
    if key == "ply":
        return export_ply_sequence(
            path, vertices, faces, fps, flags=flags, name=name, start_frame=start_frame
        )
    if key == "abc":
        return export_alembic(path, vertices, faces, fps, flags=flags, **common)
    writer = {"usd": export_usd, "glb": export_gltf}[key]
    return writer(path, vertices, faces, fps, flags=flags, texture=texture, **common)


def read_mesh_sequence(path: str | os.PathLike, fmt: str) -> ExportedSequence:
    """Read back an export of format ``fmt`` (as ``export_mesh_sequence`` names them).

    Parameters
    ----------
    path : the file, or folder for obj/ply
    fmt : the format

    Returns
    -------
    ExportedSequence
    """
    return _READERS[format_key(fmt)](path)


_READERS = {
    "usd": read_usd,
    "abc": read_alembic,
    "pc2": read_pc2,
    "mdd": read_mdd,
    "obj": read_obj_sequence,
    "ply": read_ply_sequence,
    "glb": read_gltf,
}
