"""The pattern file, ``pattern.json`` (documented in docs/formats.md).

JSON so that any tool can read it; arrays are nested lists, one row per marker or vertex.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.io.atomic import write_text_atomic
from clothcap.io.textfile import read_json
from clothcap.pattern.design import Pattern
from clothcap.pattern.garment import Garment, face_neighbours

FORMAT = "clothcap.pattern"
VERSION = 1


def pattern_to_dict(pattern: Pattern) -> dict:
    """The JSON-ready dictionary of a pattern (see docs/formats.md).

    Parameters
    ----------
    pattern : Pattern
        The pattern.

    Returns
    -------
    dict
        Format and version, template, sizes, seed, panels, vertices and markers, as lists.
    """
    g = pattern.garment
    return {
        "format": FORMAT,
        "version": VERSION,
        "template": g.template,
        "params_m": pattern.params,
        "marker_edge_m": g.marker_edge_m,
        "seed": pattern.seed,
        "min_neighbour_distance": pattern.min_neighbour_distance,
        "colour_sigma": pattern.colour_sigma,
        "panels": [
            {"name": n, "period_m": float(p)}
            for n, p in zip(g.panel_names, g.panel_period_m, strict=True)
        ],
        "vertices": {
            "rest_m": g.rest_vertices.tolist(),
            "on_seam": g.seam_vertices.astype(int).tolist(),
        },
        "markers": {
            "id": list(range(pattern.n_markers)),
            "panel": g.face_panel.tolist(),
            "vertices": g.faces.tolist(),
            "corners_uv_m": g.face_uv.tolist(),
            "parametric_position_m": pattern.parametric_position.tolist(),
            "neighbours": pattern.neighbours.tolist(),
            "printed_srgb8": np.round(pattern.printed_rgb * 255).astype(int).tolist(),
            "reference_plane": pattern.reference_plane.tolist(),
        },
    }


def save_pattern(pattern: Pattern, path: str | os.PathLike) -> Path:
    """Write ``pattern`` to ``path`` (JSON) atomically.

    Parameters
    ----------
    pattern : Pattern
        The pattern.
    path : str or os.PathLike
        The JSON file to write.

    Returns
    -------
    Path
        The file written.
    """
    text = json.dumps(pattern_to_dict(pattern), separators=(",", ":"))
    return write_text_atomic(path, text)


def load_pattern(path: str | os.PathLike) -> Pattern:
    """Read and validate a pattern file.

    Parameters
    ----------
    path : str or os.PathLike
        A JSON pattern file (docs/formats.md).

    Returns
    -------
    Pattern
        The pattern.

    Raises
    ------
    ClothcapError
        Naming the file and problem when it is unreadable or malformed.
    """
    path = Path(path)
    data = read_json(path, "pattern file")
    try:
        return _pattern_from_dict(data)
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError) as exc:
        raise ClothcapError(
            f"{path}: malformed pattern file ({type(exc).__name__}: {exc})"
        ) from None


def _check_marker_ids(ids: np.ndarray, m: int) -> None:
    """Marker ids are the row numbers 0..m-1: refuse a duplicate, a gap or another order.

    Every other array is indexed by row, so an id that disagrees would silently mean
    another marker (and leave the stage fingerprints unchanged).
    """
    values, counts = np.unique(ids, return_counts=True)
    if np.any(counts > 1):
        dup = values[counts > 1]
        raise ValueError(
            f"marker id {int(dup[0])} appears {int(counts[counts > 1][0])} times"
            + (f" (and {len(dup) - 1} more duplicate ids)" if len(dup) > 1 else "")
        )
    if len(ids) != m or not np.array_equal(ids, np.arange(m)):
        raise ValueError(f"marker ids must be 0..{m - 1} in order, one per marker")


def _pattern_from_dict(data: dict) -> Pattern:
    if not isinstance(data, dict):
        raise TypeError("the file must hold a JSON object")
    if data.get("format") != FORMAT:
        raise ValueError(f"format is {data.get('format')!r}, expected {FORMAT!r}")
    if data.get("version") != VERSION:
        raise ValueError(f"unsupported version {data.get('version')!r}")
    mk, vx = data["markers"], data["vertices"]
    faces = np.asarray(mk["vertices"], dtype=np.int64).reshape(-1, 3)
    m = len(faces)
    if "id" in mk:
        _check_marker_ids(np.asarray(mk["id"], dtype=np.int64).reshape(-1), m)
    rest = np.asarray(vx["rest_m"], dtype=np.float64).reshape(-1, 3)
    if m == 0 or faces.min() < 0 or faces.max() >= len(rest):
        raise ValueError("marker vertex indices out of range")
    garment = Garment(
        template=str(data["template"]),
        marker_edge_m=float(data["marker_edge_m"]),
        panel_names=tuple(p["name"] for p in data["panels"]),
        panel_period_m=np.asarray([p["period_m"] for p in data["panels"]], dtype=np.float64),
        faces=faces,
        face_panel=np.asarray(mk["panel"], dtype=np.int64).reshape(m),
        face_uv=np.asarray(mk["corners_uv_m"], dtype=np.float64).reshape(m, 3, 2),
        rest_vertices=rest,
        seam_vertices=np.asarray(vx["on_seam"], dtype=bool).reshape(len(rest)),
    )
    neighbours = np.asarray(mk["neighbours"], dtype=np.int64).reshape(m, 3)
    if not np.array_equal(neighbours, face_neighbours(faces)):
        raise ValueError("marker neighbours do not match the marker triangles")
    rgb = np.asarray(mk["printed_srgb8"], dtype=np.float64).reshape(m, 3) / 255.0
    ref = np.asarray(mk["reference_plane"], dtype=np.float64).reshape(m, 2)
    uv = garment.face_uv
    for name, arr in (("rest_m", rest), ("corners_uv_m", uv), ("reference_plane", ref)):
        if not np.all(np.isfinite(arr)) or np.abs(arr).max() > 1e3:
            raise ValueError(f"{name} holds non-finite or absurd values")
    if not np.all(np.isfinite(rgb)) or rgb.min() < 0 or rgb.max() > 1:
        raise ValueError("printed_srgb8 must hold values in 0..255")
    if not garment.panel_names or garment.face_panel.min() < 0:
        raise ValueError("markers must name panels of the pattern")
    if garment.face_panel.max() >= len(garment.panel_names):
        raise ValueError("a marker names a panel the pattern does not have")
    period = garment.panel_period_m
    if period.shape != (len(garment.panel_names),) or not np.all(np.isfinite(period)):
        raise ValueError("each panel needs one finite period_m")
    if period.min() < 0:
        raise ValueError("panel period_m must not be negative")
    if not (np.isfinite(garment.marker_edge_m) and garment.marker_edge_m > 0):
        raise ValueError(f"marker_edge_m must be positive, got {garment.marker_edge_m}")
    sigma = data.get("colour_sigma")
    if sigma is not None and not (np.isfinite(float(sigma)) and float(sigma) > 0):
        raise ValueError(f"colour_sigma must be positive or null, got {sigma!r}")
    return Pattern(
        garment=garment,
        params={k: float(v) for k, v in data["params_m"].items()},
        seed=int(data["seed"]),
        min_neighbour_distance=float(data["min_neighbour_distance"]),
        neighbours=neighbours,
        printed_rgb=rgb,
        reference_plane=ref,
        colour_sigma=None if sigma is None else float(sigma),
    )
