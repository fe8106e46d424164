"""Garment patterns: triangle-marker panels, seams, random colours, the pattern file, print.

The names below are imported on first use (PEP 562), so that importing one light module
of the package (``clothcap.pattern.defaults``, for ``--help``) does not load OpenCV.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from clothcap.pattern.colour import plane_distance, plane_to_rgb, rgb_to_plane
    from clothcap.pattern.design import (
        Pattern,
        camera_marker_colours,
        new_pattern,
        random_marker_colours,
    )
    from clothcap.pattern.garment import TEMPLATES, Garment, face_neighbours
    from clothcap.pattern.patternfile import load_pattern, save_pattern

__all__ = [
    "TEMPLATES",
    "Garment",
    "Pattern",
    "camera_marker_colours",
    "face_neighbours",
    "load_pattern",
    "new_pattern",
    "plane_distance",
    "plane_to_rgb",
    "random_marker_colours",
    "rgb_to_plane",
    "save_pattern",
]

#: The module of each name of ``__all__``.
_HOME = {
    "plane_distance": "colour",
    "plane_to_rgb": "colour",
    "rgb_to_plane": "colour",
    "Pattern": "design",
    "camera_marker_colours": "design",
    "new_pattern": "design",
    "random_marker_colours": "design",
    "TEMPLATES": "garment",
    "Garment": "garment",
    "face_neighbours": "garment",
    "load_pattern": "patternfile",
    "save_pattern": "patternfile",
}


def __getattr__(name: str) -> object:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
    globals()[name] = value
    return value
