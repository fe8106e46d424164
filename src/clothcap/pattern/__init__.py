"""Garment patterns: triangle-marker panels, seams, random colours, the pattern file, print."""

from clothcap.pattern.colour import plane_distance, plane_to_rgb, rgb_to_plane
from clothcap.pattern.design import Pattern, new_pattern, random_marker_colours
from clothcap.pattern.garment import TEMPLATES, Garment, face_neighbours
from clothcap.pattern.patternfile import load_pattern, save_pattern

__all__ = [
    "TEMPLATES",
    "Garment",
    "Pattern",
    "face_neighbours",
    "load_pattern",
    "new_pattern",
    "plane_distance",
    "plane_to_rgb",
    "random_marker_colours",
    "rgb_to_plane",
    "save_pattern",
]
