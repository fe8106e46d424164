"""The export stage: ``mesh/meshes.npz`` -> ``export/NAME.EXT`` (``export/NAME_obj/``, ...)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.export import (
    FLAG_FILLED_LINEAR,
    FLAG_FILLED_MESHIK,
    FLAG_OBSERVED,
    FLAG_UNKNOWN,
    TEXTURE_FORMATS,
    UV_FORMATS,
    check_export_options,
    default_export_path,
    export_mesh_sequence,
)
from clothcap.mesh import MeshSequence, load_mesh_sequence
from clothcap.mesh.holes import FILL_LINEAR, FILL_MESHIK
from clothcap.pattern.printing import layout_pattern
from clothcap.pattern.texture import DEFAULT_TEXTURE_DPI, pattern_texture, texture_uvs
from clothcap.store.capture import Capture
from clothcap.store.layout import export_folder
from clothcap.store.results import check_mesh_current


def export_flags(seq: MeshSequence) -> np.ndarray:
    """Per-vertex export flags: 1 observed, 2 linear fill, 3 MeshIK fill, 0 none.

    Parameters
    ----------
    seq : MeshSequence

    Returns
    -------
    (T, V) uint8 array
    """
    flags = np.full(seq.observed.shape, FLAG_UNKNOWN, dtype=np.uint8)
    flags[seq.observed] = FLAG_OBSERVED
    flags[seq.filled_by == FILL_LINEAR] = FLAG_FILLED_LINEAR
    flags[seq.filled_by == FILL_MESHIK] = FLAG_FILLED_MESHIK
    return flags


def export_capture(
    capture: Capture,
    fmt: str = "usd",
    out: str | os.PathLike | None = None,
    *,
    name: str | None = None,
) -> Path:
    """Write the capture's mesh sequence for other tools; returns the path written.

    Parameters
    ----------
    capture : Capture with ``mesh/meshes.npz``
    fmt : a key of ``clothcap.export.FORMATS`` (usd, abc, pc2, mdd, obj, ply, glb)
    out : file (or folder, for obj/ply) to write; by default
        ``clothcap.export.default_export_path(export/, fmt, name)``: ``export/STEM.EXT``,
        and ``export/STEM_obj/``, ``export/STEM_ply/`` for the sequences
    name : the export's name (any text); the capture's name by default

    Returns
    -------
    Path written. The formats that carry UVs get the pattern's flat layout as the UV map, and
    those that carry a texture get the printed pattern (``clothcap.pattern.texture``).

    Raises
    ------
    ClothcapError
        When the mesh's faces are not the pattern's garment faces (remesh with ``--force``).
    """
    name = capture.info.name if name is None else name
    key, name = check_export_options(fmt, name, out)
    path = check_mesh_current(capture)
    seq = load_mesh_sequence(path)
    if out is None:
        out = default_export_path(export_folder(capture.root), key, name)
    vertices = seq.vertices
    if np.isnan(vertices).any():
        # Skipped frames have no shape: hold the previous complete frame (documented).
        vertices = hold_previous(vertices)
    uvs = texture = None
    if key in UV_FORMATS:
        if not np.array_equal(seq.faces, capture.pattern.garment.faces):
            raise ClothcapError(
                f"{path}: the mesh's faces are not the pattern's garment faces; "
                f"run 'clothcap mesh {capture.root} --force'"
            )
        if key in TEXTURE_FORMATS:
            tex = pattern_texture(capture.pattern)
            uvs, texture = tex.face_uvs, tex.image
        else:  # the UVs alone: no need to render the print
            uvs = texture_uvs(layout_pattern(capture.pattern), DEFAULT_TEXTURE_DPI)
    return export_mesh_sequence(
        out,
        key,
        vertices,
        seq.faces,
        capture.info.fps,
        export_flags(seq),
        name=name,
        start_frame=capture.info.first_frame,
        uvs=uvs,
        texture=texture,
    )


def hold_previous(vertices: np.ndarray) -> np.ndarray:
    """Skipped frames (NaN vertices) take the shape of the previous complete frame (the
    first complete one, before it).

    Parameters
    ----------
    vertices : (T, V, 3) float array

    Returns
    -------
    (T, V, 3) float array
        A copy without NaN frames.

    Raises
    ------
    ClothcapError
        When every frame was skipped.
    """
    v = vertices.copy()
    bad = np.isnan(v).any(axis=(1, 2))
    if bad.all():
        raise ClothcapError("every frame of the mesh sequence was skipped: nothing to export")
    good = np.flatnonzero(~bad)
    src = good[np.clip(np.searchsorted(good, np.arange(len(v)), side="right") - 1, 0, None)]
    return v[src]


__all__ = ["export_capture", "export_flags", "hold_previous"]
