"""Mesh processing (paper section 5): meshing, hole filling with MeshIK, smoothing."""

from clothcap.mesh.holes import FILL_LINEAR, FILL_MESHIK, FILL_NONE, fill_sequence, find_holes
from clothcap.mesh.meshfile import load_mesh_sequence, save_mesh_sequence
from clothcap.mesh.meshik import MeshIK, MeshIKSystem
from clothcap.mesh.meshing import vertices_from_centres
from clothcap.mesh.sequence import MeshParams, MeshSequence, process_sequence
from clothcap.mesh.smooth import flexibility_preserving_smooth, neighbourhoods

__all__ = [
    "FILL_LINEAR",
    "FILL_MESHIK",
    "FILL_NONE",
    "MeshIK",
    "MeshIKSystem",
    "MeshParams",
    "MeshSequence",
    "fill_sequence",
    "find_holes",
    "flexibility_preserving_smooth",
    "load_mesh_sequence",
    "neighbourhoods",
    "process_sequence",
    "save_mesh_sequence",
    "vertices_from_centres",
]
