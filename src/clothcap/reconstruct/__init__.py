"""3D reconstruction of identified markers: multi-view triangulation with reprojection pruning."""

from clothcap.camera.triangulate import triangulate_linear
from clothcap.reconstruct.triangulate import (
    Reconstruction,
    project,
    reconstruct,
    refine,
    reprojection_errors,
    triangulate,
)

__all__ = [
    "Reconstruction",
    "project",
    "reconstruct",
    "refine",
    "reprojection_errors",
    "triangulate",
    "triangulate_linear",
]
