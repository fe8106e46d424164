"""Mesh sequence exports for other tools: USD, Alembic, PC2, MDD, OBJ/PLY sequences, glTF.

One module per family of formats (``usd``, ``alembic``, ``pointcache`` for PC2 and MDD,
``meshfiles`` for the OBJ and PLY sequences, ``gltf``); ``options`` holds the format table and
the checks on an export's format, name and path; ``clip`` the checks of the arrays every
exporter takes and ``ExportedSequence``, what every reader gives back; ``dispatch``
``export_mesh_sequence`` and ``read_mesh_sequence``, one call for every format. This package
sits over ``mesh``, ``pattern`` and ``io``; the export stage (the capture store's side) calls
it.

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

The names of ``__all__`` are imported on first use (PEP 562): the command line's ``--help``
reads ``options.FORMATS`` without loading NumPy or the format libraries.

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

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from clothcap.export.alembic import export_alembic, read_alembic
    from clothcap.export.clip import (
        FLAG_FILLED_LINEAR,
        FLAG_FILLED_MESHIK,
        FLAG_OBSERVED,
        FLAG_UNKNOWN,
        ExportedSequence,
    )
    from clothcap.export.dispatch import export_mesh_sequence, read_mesh_sequence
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

#: The module of each name of ``__all__``.
_HOME = {
    "export_alembic": "alembic",
    "read_alembic": "alembic",
    "ExportedSequence": "clip",
    "FLAG_FILLED_LINEAR": "clip",
    "FLAG_FILLED_MESHIK": "clip",
    "FLAG_OBSERVED": "clip",
    "FLAG_UNKNOWN": "clip",
    "export_mesh_sequence": "dispatch",
    "read_mesh_sequence": "dispatch",
    "GLTF_MAX_FRAMES": "gltf",
    "export_gltf": "gltf",
    "read_gltf": "gltf",
    "export_obj_sequence": "meshfiles",
    "export_ply_sequence": "meshfiles",
    "read_obj_sequence": "meshfiles",
    "read_ply_sequence": "meshfiles",
    "FLAG_FORMATS": "options",
    "FORMATS": "options",
    "FORMAT_ALIASES": "options",
    "SEQUENCE_FORMATS": "options",
    "TEXTURE_FORMATS": "options",
    "UV_FORMATS": "options",
    "check_export_name": "options",
    "check_export_options": "options",
    "default_export_path": "options",
    "export_file_stem": "options",
    "export_identifier": "options",
    "format_key": "options",
    "export_mdd": "pointcache",
    "export_pc2": "pointcache",
    "read_mdd": "pointcache",
    "read_pc2": "pointcache",
    "export_usd": "usd",
    "read_usd": "usd",
    "texture_file": "usd",
}


def __getattr__(name: str) -> object:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
    globals()[name] = value
    return value
