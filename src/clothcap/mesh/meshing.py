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
    "fully_recovered_vertices",
    "meshing_regulariser",
    "vertex_adjacency",
    "vertices_from_centres",
    "vertices_from_centres_sequence",
]


def centroid_operator(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Sparse (m, n) matrix taking vertex positions to triangle centroids.

    Parameters
    ----------
    faces : (m, 3) int
        The triangles.
    n_vertices : int
        n.

    Returns
    -------
    (m, n) scipy.sparse.csr_matrix
        1/3 at each triangle's three corners.
    """
    faces = np.asarray(faces)
    rows = np.repeat(np.arange(len(faces)), 3)
    return sp.csr_matrix(
        (np.full(faces.size, 1.0 / 3.0), (rows, faces.ravel())), shape=(len(faces), n_vertices)
    )


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """Sparse symmetric (n, n) 0/1 matrix of mesh edges.

    Parameters
    ----------
    faces : (m, 3) int
        The triangles.
    n_vertices : int
        n.

    Returns
    -------
    (n, n) scipy.sparse.csr_matrix
        1 where two vertices share an edge.
    """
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

    Parameters
    ----------
    faces : (m, 3) int
        The triangles.
    rest_vertices : (n, 3) float, metres
        The rest layout, to find sharp boundary corners.
    high_pass : bool
        Penalise the change of the second differences from vertex to vertex rather than the
        second differences themselves, so smooth curvature is not flattened.

    Returns
    -------
    (r, n) scipy.sparse.csr_matrix
        Without ``high_pass`` one second-difference row per vertex that is not a sharp
        boundary corner; with it r = n, each vertex's row minus the mean of its neighbours'.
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

    Parameters
    ----------
    faces : (m, 3) int
        The garment's triangles (one per marker).
    rest_vertices : (n, 3) float, metres
        The garment's rest layout.
    marker_ids : (r,) int
        Distinct recovered marker ids (face indices).
    centres : (r, 3) float, metres
        Their recovered 3D centres (rows with NaN are ignored).
    smoothness : float
        Weight of the regulariser relative to the centroid term, > 0.
    min_markers : int
        A vertex with fewer recovered adjacent markers (or fewer than all its markers, where it
        has fewer) is a hole vertex.
    regulariser : scipy.sparse.csr_matrix, optional
        ``meshing_regulariser(faces, rest_vertices)``, to reuse over frames.

    Returns
    -------
    vertices : (n, 3) float, metres
        NaN at hole vertices.
    observed : (n,) bool
        False at hole vertices.
    """
    if smoothness <= 0 or min_markers < 1:
        raise ValueError("smoothness must be > 0 and min_markers >= 1")
    system = _CentroidSystem(faces, rest_vertices, smoothness, regulariser)
    return system.vertices(marker_ids, centres, min_markers)


def vertices_from_centres_sequence(
    faces: np.ndarray,
    rest_vertices: np.ndarray,
    marker_ids_per_frame: list[np.ndarray],
    centres_per_frame: list[np.ndarray],
    *,
    smoothness: float = 0.3,
    min_markers: int = 3,
) -> tuple[np.ndarray, np.ndarray]:
    """``vertices_from_centres`` of every frame, sharing one factored system.

    A frame missing few markers is solved from the all-recovered system's factor by a
    low-rank (Woodbury) correction instead of a factorisation of its own.

    Parameters
    ----------
    faces : (m, 3) int
        The garment's triangles (one per marker).
    rest_vertices : (n, 3) float, metres
        The garment's rest layout.
    marker_ids_per_frame : list of (r_t,) int
        T frames of recovered marker ids.
    centres_per_frame : list of (r_t, 3) float, metres
        T frames of their centres.
    smoothness : float
        As in ``vertices_from_centres``.
    min_markers : int
        As in ``vertices_from_centres``.

    Returns
    -------
    vertices : (T, n, 3) float, metres
        NaN at hole vertices.
    observed : (T, n) bool
        False at hole vertices.

    Raises
    ------
    ValueError
        Naming the frame whose input is malformed.
    """
    if smoothness <= 0 or min_markers < 1:
        raise ValueError("smoothness must be > 0 and min_markers >= 1")
    if len(marker_ids_per_frame) != len(centres_per_frame):
        raise ValueError("as many frames of marker ids as of centres needed")
    system = _CentroidSystem(faces, rest_vertices, smoothness)
    n = len(rest_vertices)
    vertices = np.full((len(centres_per_frame), n, 3), np.nan)
    observed = np.zeros((len(centres_per_frame), n), dtype=bool)
    for t, (ids, pts) in enumerate(zip(marker_ids_per_frame, centres_per_frame, strict=True)):
        try:
            vertices[t], observed[t] = system.vertices(ids, pts, min_markers)
        except ValueError as exc:
            raise ValueError(f"frame {t}: {exc}") from None
    return vertices, observed


def fully_recovered_vertices(
    faces: np.ndarray, n_vertices: int, marker_ids_per_frame: list, centres_per_frame: list
) -> np.ndarray:
    """Vertices all of whose adjacent markers were recovered (with finite centres), per frame.

    A vertex placed from only some of its markers leans on the regulariser and is the
    noisier for it (studio sleeve: 2.2 mm RMS against 0.7 mm for fully recovered vertices).

    Parameters
    ----------
    faces : (m, 3) int
        The garment's triangles (one per marker).
    n_vertices : int
        n.
    marker_ids_per_frame : list of (r_t,) int
        T frames of recovered marker ids.
    centres_per_frame : list of (r_t, 3) float, metres
        T frames of their centres.

    Returns
    -------
    (T, n) bool
        True for fully recovered vertices.
    """
    faces = np.asarray(faces)
    n_adjacent = np.bincount(faces.ravel(), minlength=n_vertices)
    out = np.zeros((len(marker_ids_per_frame), n_vertices), dtype=bool)
    for t, (ids, pts) in enumerate(zip(marker_ids_per_frame, centres_per_frame, strict=True)):
        ids = np.asarray(ids, dtype=np.int64)[np.isfinite(np.asarray(pts)).all(axis=1)]
        out[t] = np.bincount(faces[ids].ravel(), minlength=n_vertices) == n_adjacent
    return out


#: Missing markers up to which a frame is solved by a Woodbury correction of the
#: all-recovered factor: r solves against it cost about what one factorisation does at 64 on
#: a pants-scale garment (3075 markers).
_WOODBURY_MAX_MISSING = 64


class _CentroidSystem:
    """The meshing normal equations of one garment (module docstring), per frame's markers.

    The fixed part (regulariser and ridge) is formed once; the all-recovered system is
    factored at most once and reused for frames missing few markers.
    """

    def __init__(self, faces, rest_vertices, smoothness, regulariser=None):
        self.faces = np.asarray(faces)
        self.n = len(rest_vertices)
        if regulariser is None:
            regulariser = meshing_regulariser(self.faces, rest_vertices)
        self.centroids = centroid_operator(self.faces, self.n)
        # The regulariser vanishes on affine fields, so a tiny ridge keeps the system definite
        # when few markers are recovered; it moves nothing measurably (1e-10 vs O(1) terms).
        self.fixed = (
            smoothness**2 * (regulariser.T @ regulariser) + 1e-10 * sp.eye(self.n)
        ).tocsr()
        self.full = None

    def _factor(self, normal: sp.spmatrix) -> CholeskySolverD:
        normal = normal.tocoo()
        # cholespy: CHOLMOD from a pip wheel (SciPy has no sparse Cholesky).
        return CholeskySolverD(
            self.n,
            normal.row.astype(np.int32),
            normal.col.astype(np.int32),
            normal.data,
            MatrixType.COO,
        )

    @staticmethod
    def _solve(factor: CholeskySolverD, rhs: np.ndarray) -> np.ndarray:
        rhs = np.ascontiguousarray(rhs, dtype=np.float64)
        out = np.zeros_like(rhs)
        factor.solve(rhs, out)
        return out

    def vertices(self, marker_ids, centres, min_markers):
        faces, n, m = self.faces, self.n, len(self.faces)
        ids = np.asarray(marker_ids)
        centres = np.asarray(centres, dtype=np.float64)
        if ids.ndim != 1 or (len(ids) and not np.issubdtype(ids.dtype, np.integer)):
            raise ValueError(f"marker_ids must be a (r,) integer array, got shape {ids.shape}")
        if centres.shape != (len(ids), 3):
            raise ValueError(f"centres must be ({len(ids)}, 3), got {centres.shape}")
        if len(ids) and (ids.min() < 0 or ids.max() >= m or len(np.unique(ids)) != len(ids)):
            raise ValueError(f"marker_ids must be distinct marker ids in [0, {m})")
        good = np.isfinite(centres).all(axis=1)
        ids, centres = ids[good], centres[good]
        vertices = np.full((n, 3), np.nan)
        n_adjacent = np.bincount(faces.ravel(), minlength=n)
        n_recovered = np.bincount(faces[ids].ravel(), minlength=n)
        observed = (n_recovered >= np.minimum(min_markers, n_adjacent)) & (n_recovered > 0)
        if len(ids) == 0:
            return vertices, observed
        rhs = self.centroids[ids].T @ centres
        missing = np.ones(m, dtype=bool)
        missing[ids] = False
        if missing.sum() <= _WOODBURY_MAX_MISSING:
            if self.full is None:
                self.full = self._factor(self.centroids.T @ self.centroids + self.fixed)
            # (K - U U^T)^-1 b with U = C_missing^T: z + Y (I - U^T Y)^-1 U^T z, Y = K^-1 U.
            u = self.centroids[missing].T.toarray()  # (n, r)
            z = self._solve(self.full, rhs)
            if u.shape[1]:
                y = self._solve(self.full, u)
                capacitance = np.eye(u.shape[1]) - u.T @ y
                z = z + y @ np.linalg.solve(capacitance, u.T @ z)
            solution = z
        else:
            data = self.centroids[ids]
            solution = self._solve(self._factor(data.T @ data + self.fixed), rhs)
        vertices[observed] = solution[observed]
        return vertices, observed
