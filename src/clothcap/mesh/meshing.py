"""Meshing (paper section 5.1): garment vertices from the recovered marker centres.

Each recovered marker is the centre of its triangle, so the vertex positions are those whose
triangle centroids best match the recovered centres:

    min_x  sum_{j recovered} |(x_a + x_b + x_c)/3 - c_j|^2  +  smoothness^2 |R x|^2.

The paper averages the centres around a vertex; that average is the vertex only on a flat,
fully observed interior and is pulled inwards on curved cloth and at boundaries (2.5 mm on a
bent sleeve of 2 cm markers). The centroid equations alone leave the lattice's
three-colouring mode free (vertex values a, b, c with a + b + c = 0 have zero centroids), so
the regulariser R adds one row per vertex that vanishes on flat rest cloth: the uniform
Laplacian at interior vertices and the second difference along the boundary at boundary
vertices (sharp boundary corners get none). Vertices without recovered markers are solved
too (the regulariser extends the surface over them) but reported as holes.

Seams need no special points: the garment's panels share their sewn vertices, so markers of
both panels constrain a seam vertex.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from cholespy import CholeskySolverD, MatrixType

__all__ = [
    "centroid_operator",
    "meshing_regulariser",
    "vertex_adjacency",
    "vertices_from_centres",
]


def centroid_operator(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Sparse (m, n) matrix taking vertex positions to triangle centroids.

    faces : (m, 3) int
    n_vertices : int, n
    """
    faces = np.asarray(faces)
    rows = np.repeat(np.arange(len(faces)), 3)
    return sp.csr_matrix(
        (np.full(faces.size, 1.0 / 3.0), (rows, faces.ravel())), shape=(len(faces), n_vertices)
    )


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Sparse symmetric (n, n) 0/1 matrix of mesh edges."""
    faces = np.asarray(faces)
    a = faces.ravel()
    b = np.roll(faces, -1, axis=1).ravel()
    adj = sp.csr_matrix((np.ones(2 * len(a)), (np.r_[a, b], np.r_[b, a])), shape=(n_vertices,) * 2)
    adj.data[:] = 1.0
    return adj


def meshing_regulariser(
    faces: np.ndarray, rest_vertices: np.ndarray, high_pass: bool = True
) -> sp.csr_matrix:
    """Sparse (r, n) rows that vanish on flat rest cloth (see the module docstring).

    faces : (m, 3) int
    rest_vertices : (n, 3) float, metres; the rest layout, to find sharp boundary corners
    high_pass : bool, penalise the change of the second differences from vertex to vertex
        rather than the second differences themselves, so smooth curvature is not flattened
    """
    faces = np.asarray(faces)
    rest = np.asarray(rest_vertices, dtype=np.float64)
    n = len(rest)
    edges = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2), axis=1)
    unique, count = np.unique(edges, axis=0, return_counts=True)
    rim = unique[count == 1]
    rim_adj = sp.csr_matrix(
        (np.ones(2 * len(rim)), (np.r_[rim[:, 0], rim[:, 1]], np.r_[rim[:, 1], rim[:, 0]])),
        shape=(n, n),
    )
    rim_degree = np.asarray(rim_adj.sum(axis=1)).ravel()
    on_rim = rim_degree > 0
    adj = vertex_adjacency(faces, n)
    degree = np.asarray(adj.sum(axis=1)).ravel()
    interior = (sp.eye(n) - sp.diags(1.0 / np.maximum(degree, 1)) @ adj).tocsr()[~on_rim]
    boundary = (sp.eye(n) - sp.diags(1.0 / np.maximum(rim_degree, 1)) @ rim_adj).tocsr()[on_rim]
    edge = np.mean(np.linalg.norm(rest[faces[:, 1]] - rest[faces[:, 0]], axis=1))
    straight = np.linalg.norm(boundary @ rest, axis=1) < 0.1 * edge
    # One second-difference row per vertex (zero at sharp corners), indexed by vertex.
    rows = np.r_[np.flatnonzero(~on_rim), np.flatnonzero(on_rim)[straight]]
    second = sp.vstack([interior, boundary[straight]]).tocoo()
    second = sp.csr_matrix((second.data, (rows[second.row], second.col)), shape=(n, n))
    if not high_pass:
        return second[rows]
    # High-pass: each row minus the mean of its neighbours' rows. Smoothly curved cloth has
    # smoothly varying second differences, which this cancels, while the three-colouring
    # mode alternates from vertex to vertex and is penalised more than before (2.25x).
    smooth = sp.diags(1.0 / np.maximum(degree, 1)) @ adj
    return ((sp.eye(n) - smooth) @ second).tocsr()


def vertices_from_centres(
    faces: np.ndarray,
    rest_vertices: np.ndarray,
    marker_ids: np.ndarray,
    centres: np.ndarray,
    *,
    smoothness: float = 0.3,
    min_markers: int = 3,
    regulariser: sp.csr_matrix | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares vertex positions whose triangle centroids match the recovered centres.

    faces : (m, 3) int, the garment's triangles (one per marker)
    rest_vertices : (n, 3) float, metres, the garment's rest layout
    marker_ids : (r,) int, distinct recovered marker ids (face indices)
    centres : (r, 3) float, metres, their recovered 3D centres (rows with NaN are ignored)
    smoothness : float, weight of the regulariser relative to the centroid term
    min_markers : int, a vertex with fewer recovered adjacent markers (or fewer than all its
        markers, where it has fewer) is a hole vertex
    regulariser : ``meshing_regulariser(faces, rest_vertices)``, to reuse over frames
    returns : vertices (n, 3) float, metres, NaN at hole vertices; observed (n,) bool
    """
    faces = np.asarray(faces)
    ids = np.asarray(marker_ids)
    centres = np.asarray(centres, dtype=np.float64)
    m, n = len(faces), len(rest_vertices)
    if ids.ndim != 1 or (len(ids) and not np.issubdtype(ids.dtype, np.integer)):
        raise ValueError(f"marker_ids must be a (r,) integer array, got shape {ids.shape}")
    if centres.shape != (len(ids), 3):
        raise ValueError(f"centres must be ({len(ids)}, 3), got {centres.shape}")
    if len(ids) and (ids.min() < 0 or ids.max() >= m or len(np.unique(ids)) != len(ids)):
        raise ValueError(f"marker_ids must be distinct marker ids in [0, {m})")
    if smoothness <= 0 or min_markers < 1:
        raise ValueError("smoothness must be > 0 and min_markers >= 1")
    good = np.isfinite(centres).all(axis=1)
    ids, centres = ids[good], centres[good]
    vertices = np.full((n, 3), np.nan)
    n_adjacent = np.bincount(faces.ravel(), minlength=n)
    n_recovered = np.bincount(faces[ids].ravel(), minlength=n)
    observed = (n_recovered >= np.minimum(min_markers, n_adjacent)) & (n_recovered > 0)
    if len(ids) == 0:
        return vertices, observed
    if regulariser is None:
        regulariser = meshing_regulariser(faces, rest_vertices)
    data = centroid_operator(faces, n)[ids]
    # The regulariser vanishes on affine fields, so a tiny ridge keeps the system definite
    # when few markers are recovered; it moves nothing measurably (1e-10 vs O(1) terms).
    normal = (
        data.T @ data + smoothness**2 * (regulariser.T @ regulariser) + 1e-10 * sp.eye(n)
    ).tocoo()
    rhs = np.ascontiguousarray(data.T @ centres)
    solution = np.zeros_like(rhs)
    # cholespy: CHOLMOD from a pip wheel (SciPy has no sparse Cholesky).
    CholeskySolverD(
        n, normal.row.astype(np.int32), normal.col.astype(np.int32), normal.data, MatrixType.COO
    ).solve(rhs, solution)
    vertices[observed] = solution[observed]
    return vertices, observed
