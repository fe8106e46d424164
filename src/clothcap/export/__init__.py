"""Mesh sequence exports for other tools: USD, Alembic, PC2, MDD, OBJ/PLY sequences, glTF.

One module per family of formats (``usd``, ``alembic``, ``pointcache`` for PC2 and MDD,
``meshfiles`` for the OBJ and PLY sequences, ``gltf``); ``options`` holds the format table and
the checks on an export's format, name and path; ``clip`` the checks of the arrays every
exporter takes and ``ExportedSequence``, what every reader gives back. This package sits over
``mesh``, ``pattern`` and ``io``; the export stage (the capture store's side) calls it.

Every exporter takes plain arrays: ``vertices`` (T, V, 3) float, metres, in the clothcap world
(z up); ``faces`` (F, 3) int, counter-clockwise seen from the front; ``fps`` frames per second.
Frame ``i`` of a clip is frame number ``start_frame + i``, at ``(start_frame + i) / fps``
seconds. Positions are stored as float32 in every format.

Per-vertex ``flags`` (T, V) uint8 say where each vertex came from (``FLAG_OBSERVED``,
``FLAG_FILLED_LINEAR``, ``FLAG_FILLED_MESHIK``; 0 = unknown). USD, Alembic, PLY and glTF
carry them; PC2, MDD and OBJ cannot (``FLAG_FORMATS`` lists the ones that can).

``uvs`` (F, 3, 2) are per face corner, OpenGL convention (v up), as
``clothcap.pattern.texture.pattern_texture`` gives them; USD, Alembic, OBJ and glTF carry
them (``UV_FORMATS``), and USD, OBJ and glTF also write the ``texture`` image and a material
using it (``TEXTURE_FORMATS``).

An export's ``name`` is any text (``check_export_name``): formats that need an identifier get
``export_identifier(name)``, file names get ``export_file_stem(name)`` (never a path outside
the folder), and formats with free-text names keep it unchanged.

Each ``read_*`` function reads a file written here back into an ``ExportedSequence`` in
clothcap conventions (z up, counter-clockwise faces); the tests use them with the formats' own
libraries (pxr, alembic3d, pygltflib).

Examples
--------
>>> import numpy as np
>>> from clothcap.export import export_mesh_sequence, read_mesh_sequence
>>> v = np.zeros((2, 3, 3)); v[:, 1, 0] = v[:, 2, 1] = 1.0
>>> path = export_mesh_sequence(tmp / "c.pc2", "pc2", v, [[0, 1, 2]], 25.0)  # doctest: +SKIP
>>> read_mesh_sequence(path, "pc2").frames  # doctest: +SKIP
array([0., 1.])
"""

from __future__ import annotations

import os
from pathlib import Path

from numpy.typing import ArrayLike

from clothcap.export.alembic import export_alembic, read_alembic
from clothcap.export.clip import (
    FLAG_FILLED_LINEAR,
    FLAG_FILLED_MESHIK,
    FLAG_OBSERVED,
    FLAG_UNKNOWN,
    ExportedSequence,
)
from clothcap.export.gltf import GLTF_MAX_FRAMES, export_gltf, read_gltf
from clothcap.export.meshfiles import (
    export_obj_sequence,
    export_ply_sequence,
    read_obj_sequence,
    read_ply_sequence,
)
from clothcap.export.options import (
    FLAG_FORMATS,
    FORMAT_ALIASES,
    FORMATS,
    SEQUENCE_FORMATS,
    TEXTURE_FORMATS,
    UV_FORMATS,
    check_export_name,
    check_export_options,
    default_export_path,
    export_file_stem,
    export_identifier,
    format_key,
)
from clothcap.export.pointcache import export_mdd, export_pc2, read_mdd, read_pc2
from clothcap.export.usd import export_usd, read_usd, texture_file

__all__ = [
    "FLAG_FILLED_LINEAR",
    "FLAG_FILLED_MESHIK",
    "FLAG_FORMATS",
    "FLAG_OBSERVED",
    "FLAG_UNKNOWN",
    "FORMATS",
    "FORMAT_ALIASES",
    "GLTF_MAX_FRAMES",
    "SEQUENCE_FORMATS",
    "TEXTURE_FORMATS",
    "UV_FORMATS",
    "ExportedSequence",
    "check_export_name",
    "check_export_options",
    "default_export_path",
    "export_alembic",
    "export_file_stem",
    "export_gltf",
    "export_identifier",
    "export_mdd",
    "export_mesh_sequence",
    "export_obj_sequence",
    "export_pc2",
    "export_ply_sequence",
    "export_usd",
    "format_key",
    "read_alembic",
    "read_gltf",
    "read_mdd",
    "read_mesh_sequence",
    "read_obj_sequence",
    "read_pc2",
    "read_ply_sequence",
    "read_usd",
    "texture_file",
]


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
