"""MeshIK (Sumner, Zwicker, Gotsman, Popovic 2005): posing a mesh from example poses.

Each example is described by one deformation gradient per triangle relative to the rest mesh
(the fourth vertex of each triangle placed along its normal, as in Sumner and Popovic 2004),
split by polar decomposition into a rotation and a symmetric stretch. A pose is a non-linear
blend with one weight per example: rotations are blended in log space, stretches linearly,

    T_j(w) = exp(sum_i w_i log R_ij) (sum_i w_i S_ij).

Given some vertices' positions (the constraints), MeshIK finds the vertex positions x and
weights w minimising sum_j area_j |T_j(x) - T_j(w)|^2 by Gauss-Newton. The fixed part of
the linearised system (the gradient operator's normal matrix over the free vertices) is
factored once by sparse Cholesky and reused every iteration (paper section 5.2). The
Jacobian of all k examples' feature rows is one batched product with operands fixed per mesh
(``MeshIK._blend_rows``). ``MeshIKSystem.solve`` takes a warm start (``weights0``) and an
optional quadratic prior on the weights (``weight_penalty`` towards ``weight_target``), as
retargeting uses them.

The fourth vertex of each solved triangle enters only its own triangle's term, so it is
eliminated analytically: the energy reduces to the in-plane columns of T_j (``_gradient_operator``).
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.sparse as sp
from cholespy import CholeskySolverD, MatrixType
from scipy.spatial.transform import Rotation

from clothcap.mesh.facegraph import face_tree

__all__ = ["MeshIK", "MeshIKSystem", "polar_decomposition", "rotation_logs"]


def polar_decomposition(matrices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split matrices into a rotation and a symmetric stretch, M = R S.

    Parameters
    ----------
    matrices : (..., 3, 3) float
        The matrices.

    Returns
    -------
    R : (..., 3, 3) float
        Proper rotations (a reflection is moved into the stretch).
    S : (..., 3, 3) float
        Symmetric stretches.
    """
    matrices = np.asarray(matrices, dtype=np.float64)
    if matrices.shape[-2:] != (3, 3):
        raise ValueError(f"matrices must be (..., 3, 3), got {matrices.shape}")
    u, s, vt = np.linalg.svd(matrices)
    # A reflection (det < 0) is moved into the stretch, so R stays a proper rotation.
    flip = np.linalg.det(u @ vt) < 0
    u[flip, :, 2] *= -1
    s[flip, 2] *= -1
    rotation = u @ vt
    stretch = np.swapaxes(vt, -1, -2) @ (s[..., :, None] * vt)
    return rotation, stretch


def _nearest_branch(logs: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """The log of each rotation (principal ``logs``, (N, 3)) nearest its ``reference`` (N, 3).

    A rotation by angle t about axis a has logs a (t + 2 pi n); near 180 degrees the principal
    one jumps to the opposite axis, so blends would cancel instead of average.
    """
    angle = np.sqrt(np.sum(logs * logs, axis=-1, keepdims=True))
    ref_norm = np.sqrt(np.sum(reference * reference, axis=-1, keepdims=True))
    fallback = np.where(ref_norm > 1e-12, reference / np.maximum(ref_norm, 1e-300), 0.0)
    axis = np.where(angle > 1e-12, logs / np.maximum(angle, 1e-300), fallback)
    # |a (t + 2 pi n) - ref| is least for t + 2 pi n nearest a . ref.
    along = np.sum(axis * reference, axis=-1, keepdims=True)
    turns = np.round((along - angle) / (2 * np.pi))
    return axis * (angle + 2 * np.pi * turns)


def rotation_logs(rotations: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Rotation logarithms (axis times angle) that vary continuously over the mesh.

    Per connected component, the root (the triangle least rotated over all examples) takes in
    every example the branch nearest its principal log in the example where it turns least;
    every other triangle takes the branch nearest its parent's in a breadth-first tree over
    edge neighbours (vectorised per tree level).

    Parameters
    ----------
    rotations : (k, m, 3, 3) float
        Rotations per example and triangle.
    faces : (m, 3) int
        The triangles (their edge adjacency orders the unwrapping).

    Returns
    -------
    (k, m, 3) float, radians
        Angles may exceed pi where the surface turns past 180 degrees, so that blending
        examples in log space stays consistent.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    k, m = rotations.shape[:2]
    logs = Rotation.from_matrix(rotations.reshape(-1, 3, 3)).as_rotvec().reshape(k, m, 3)
    worst = np.linalg.norm(logs, axis=-1).max(axis=0)
    roots, depth, parent = face_tree(faces, root_cost=worst)
    # Roots agree across examples: each takes the branch nearest the least-rotated example's.
    angle = np.linalg.norm(logs[:, roots], axis=-1)  # (k, roots)
    ref = logs[np.argmin(angle, axis=0), roots]  # (roots, 3)
    logs[:, roots] = _nearest_branch(
        logs[:, roots].reshape(-1, 3), np.broadcast_to(ref, (k,) + ref.shape).reshape(-1, 3)
    ).reshape(k, len(roots), 3)
    for level in range(1, int(depth.max()) + 1):
        at = np.flatnonzero(depth == level)
        ref = logs[:, parent[at]].reshape(-1, 3)
        logs[:, at] = _nearest_branch(logs[:, at].reshape(-1, 3), ref).reshape(k, len(at), 3)
    return logs


def _skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices [v]_x of vectors v (..., 3)."""
    z = np.zeros(v.shape[:-1])
    x, y, w = v[..., 0], v[..., 1], v[..., 2]
    return np.stack(
        [np.stack([z, -w, y], -1), np.stack([w, z, -x], -1), np.stack([-y, x, z], -1)], -2
    )


class MeshIK:
    """A triangle mesh with k example poses, ready to be posed by point constraints.

    Parameters
    ----------
    rest_vertices : (n, 3) float, metres
        The rest mesh the deformation gradients refer to.
    faces : (m, 3) int
        The triangles.
    examples : (k, n, 3) float, metres
        Example poses with the rest mesh's connectivity.
    example_polar : (rotations, stretches), each (k, m, 3, 3) float, optional
        The examples' deformation gradients already split
        (``polar_decomposition(deformation_gradients(...))``), to skip recomputing them.

    Attributes
    ----------
    rotation_logs : (k, m, 3) float, radians
        The examples' rotations (``rotation_logs``, continuous over the mesh).
    stretches : (k, m, 3, 3) float
        The examples' symmetric stretches.
    """

    def __init__(
        self,
        rest_vertices: np.ndarray,
        faces: np.ndarray,
        examples: np.ndarray,
        *,
        example_polar: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        rest = np.asarray(rest_vertices, dtype=np.float64)
        faces = np.asarray(faces)
        examples = np.asarray(examples, dtype=np.float64)
        if rest.ndim != 2 or rest.shape[1] != 3 or not np.isfinite(rest).all():
            raise ValueError(f"rest_vertices must be finite (n, 3), got {rest.shape}")
        n = len(rest)
        if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
            raise ValueError(f"faces must be (m, 3) with m > 0, got {faces.shape}")
        if not np.issubdtype(faces.dtype, np.integer) or faces.min() < 0 or faces.max() >= n:
            raise ValueError(f"faces must be integer vertex indices in [0, {n})")
        if examples.ndim != 3 or examples.shape[1:] != (n, 3) or len(examples) == 0:
            raise ValueError(f"examples must be (k, {n}, 3) with k > 0, got {examples.shape}")
        if not np.isfinite(examples).all():
            raise ValueError("examples must be finite (fill their holes first)")
        self.rest_vertices = rest
        self.faces = faces.astype(np.int64)
        self.examples = examples
        e1 = rest[faces[:, 1]] - rest[faces[:, 0]]
        e2 = rest[faces[:, 2]] - rest[faces[:, 0]]
        normal = np.cross(e1, e2)
        double_area = np.linalg.norm(normal, axis=1)
        if np.any(double_area <= 1e-12 * np.maximum(np.sum(e1**2, axis=1), 1e-300)):
            raise ValueError("rest mesh has degenerate (zero-area) triangles")
        # Per triangle an orthonormal rest frame (q1 along e1, q3 the normal) and the rest
        # edges' 2D coordinates in it.
        q1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
        q3 = normal / double_area[:, None]
        q2 = np.cross(q3, q1)
        self._frame = np.stack([q1, q2, q3], axis=2)  # (m, 3, 3), columns q1 q2 q3
        rest2 = np.stack(
            [
                np.stack([np.sum(e1 * q1, 1), np.zeros(len(e1))], 1),
                np.stack([np.sum(e2 * q1, 1), np.sum(e2 * q2, 1)], 1),
            ],
            axis=2,
        )  # (m, 2, 2), columns: rest edges in the frame
        self._rest2_inv = np.linalg.inv(rest2)
        self._rest_normal_scale = np.sqrt(double_area)
        self._sqrt_area = np.sqrt(0.5 * double_area)
        self._operator = self._gradient_operator()
        k, m = len(examples), len(faces)
        if example_polar is None:
            self._example_gradients = self.deformation_gradients(examples)  # (k, m, 3, 3)
            rotations, self.stretches = polar_decomposition(self._example_gradients)
        else:
            rotations, self.stretches = (np.asarray(a, dtype=np.float64) for a in example_polar)
            if rotations.shape != (k, m, 3, 3) or self.stretches.shape != (k, m, 3, 3):
                raise ValueError(f"example_polar must be two ({k}, {m}, 3, 3) arrays")
            self._example_gradients = rotations @ self.stretches
        self.rotation_logs = rotation_logs(rotations, self.faces)

    @property
    def n_examples(self) -> int:
        return int(self.examples.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.rest_vertices.shape[0])

    def deformation_gradients(self, vertices: np.ndarray) -> np.ndarray:
        """Per-triangle deformation gradients of poses relative to the rest mesh.

        vertices : (..., n, 3) float, metres
        returns : (..., m, 3, 3) float; maps rest-space vectors to pose-space vectors
        """
        x = np.asarray(vertices, dtype=np.float64)
        f = self.faces
        e1 = x[..., f[:, 1], :] - x[..., f[:, 0], :]
        e2 = x[..., f[:, 2], :] - x[..., f[:, 0], :]
        normal = np.cross(e1, e2)
        scale = np.sqrt(np.maximum(np.linalg.norm(normal, axis=-1), 1e-300))
        # Fourth vertex along the normal, scaled as Sumner and Popovic 2004 do.
        e3 = normal / (scale * self._rest_normal_scale)[..., None]
        in_plane = np.stack([e1, e2], axis=-1) @ self._rest2_inv  # (..., m, 3, 2)
        local = np.concatenate([in_plane, e3[..., None]], axis=-1)
        return local @ np.swapaxes(self._frame, -1, -2)

    def _gradient_operator(self) -> sp.csr_matrix:
        """Sparse G (2m, n): row (j, c) of G x_d is column c of triangle j's in-plane gradient,
        coordinate d, weighted by sqrt(area_j)."""
        m = len(self.faces)
        inv = self._rest2_inv * self._sqrt_area[:, None, None]  # (m, 2, 2)
        coeff_b, coeff_c = inv[:, 0, :], inv[:, 1, :]  # (m, 2) per column c
        coeff_a = -(coeff_b + coeff_c)
        rows = np.repeat(np.arange(2 * m), 3)
        cols = np.repeat(self.faces, 2, axis=0)  # (2m, 3): a, b, c of the row's triangle
        vals = np.stack([coeff_a, coeff_b, coeff_c], axis=2).reshape(2 * m, 3)
        return sp.csr_matrix((vals.ravel(), (rows, cols.ravel())), shape=(2 * m, self.n_vertices))

    def _targets(self, gradients: np.ndarray) -> np.ndarray:
        """Feature rows (2m, 3) (columns: coordinates) of gradients (m, 3, 3): their in-plane
        columns T q1, T q2 weighted by sqrt(area), the right-hand side G x should match."""
        in_plane = gradients @ self._frame[:, :, :2]  # (m, 3, 2)
        return (in_plane * self._sqrt_area[:, None, None]).transpose(0, 2, 1).reshape(-1, 3)

    def blend(
        self, weights: np.ndarray, jacobian: bool = True
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Blended deformation gradients and their derivative by the weights.

        weights : (k,) float, one per example
        jacobian : bool, also return the derivative
        returns : T (m, 3, 3) and dT/dw (m, 3, 3, k) (None without ``jacobian``)
        """
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (self.n_examples,):
            raise ValueError(f"weights must be ({self.n_examples},), got {w.shape}")
        phi = np.tensordot(w, self.rotation_logs, axes=1)  # (m, 3)
        stretch = np.tensordot(w, self.stretches, axes=1)  # (m, 3, 3)
        rot = Rotation.from_rotvec(phi).as_matrix()
        if not jacobian:
            return rot @ stretch, None
        # d exp(phi)/d w_i = exp(phi) [J_r(phi) log R_i]_x, J_r the right Jacobian of SO(3).
        theta = np.linalg.norm(phi, axis=1)
        small = theta < 1e-4
        t = np.where(small, 1.0, theta)
        a = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(t)) / t**2)
        b = np.where(small, 1 / 6 - theta**2 / 120, (t - np.sin(t)) / t**3)
        li = self.rotation_logs  # (k, m, 3)
        cross1 = np.cross(phi[None], li)
        v = li - a[None, :, None] * cross1 + b[None, :, None] * np.cross(phi[None], cross1)
        d_rot = rot[None] @ _skew(v)  # (k, m, 3, 3)
        d_t = d_rot @ stretch[None] + rot[None] @ self.stretches
        return rot @ stretch, np.moveaxis(d_t, 0, -1)

    @functools.cached_property
    def _blend_operands(self) -> tuple[np.ndarray, np.ndarray]:
        """Constants of ``_blend_rows``: the examples' stretch feature columns S_ij q_c sqrt(a_j)
        (k, m, 3, 2) and, per feature row (j, c), the stacked [log R_ij; S_ij q_c sqrt(a_j)]
        of every example i (2m, 6, k)."""
        k, m = self.n_examples, len(self.faces)
        columns = self._frame[:, :, :2] * self._sqrt_area[:, None, None]  # (m, 3, 2)
        stretch_cols = self.stretches @ columns
        logs = np.broadcast_to(self.rotation_logs[:, :, None, :], (k, m, 2, 3))
        stacked = np.concatenate([logs, stretch_cols.transpose(0, 1, 3, 2)], axis=3)
        return stretch_cols, np.ascontiguousarray(stacked.transpose(1, 2, 3, 0).reshape(-1, 6, k))

    def _blend_state(self, weights: np.ndarray) -> tuple[np.ndarray, ...]:
        """What ``_blend_rows`` needs of the weights: phi (m, 3), R (m, 3, 3), the blended
        stretch columns (m, 3, 2) and the feature rows (2m, 3)."""
        stretch_cols, _ = self._blend_operands
        phi = np.tensordot(weights, self.rotation_logs, axes=1)  # (m, 3)
        rot = Rotation.from_rotvec(phi).as_matrix()
        cols = np.tensordot(weights, stretch_cols, axes=1)  # (m, 3, 2)
        rows = np.matmul(rot, cols).transpose(0, 2, 1).reshape(-1, 3)
        return phi, rot, cols, rows

    def _blend_rows(
        self, weights: np.ndarray, jacobian: bool, state: tuple | None = None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Feature rows of the blend (``_targets(blend(weights)[0])``, (2m, 3)) and their
        derivative by the weights (2m, 3k), columns (coordinate d, example i) at d k + i.

        With T_j = R_j S_j and v_ij = J_r(phi_j) log R_ij = M_j log R_ij, row (j, c) moves by
        R_j (v_ij x c_jc + S_ij q_c sqrt(a_j)); v x c = -[c]x v, so one (3, 6) matrix per row,
        [-R_j [c_jc]x M_j | R_j], maps every example's stacked operand at once.
        ``state``: ``_blend_state(weights)`` when the caller has it already.
        """
        phi, rot, cols, rows = self._blend_state(weights) if state is None else state
        if not jacobian:
            return rows, None
        operand = self._blend_operands[1]
        theta = np.linalg.norm(phi, axis=1)
        small = theta < 1e-4
        t = np.where(small, 1.0, theta)
        a = np.where(small, 0.5 - theta**2 / 24, (1 - np.cos(t)) / t**2)
        b = np.where(small, 1 / 6 - theta**2 / 120, (t - np.sin(t)) / t**3)
        px = _skew(phi)
        right_jac = np.eye(3) - a[:, None, None] * px + b[:, None, None] * (px @ px)  # M_j
        # R [c]x = [R c]x R, and R c is the row itself: -R [c]x M = -[row]x (R M).
        turn = -_skew(rows.reshape(-1, 2, 3)) @ (rot @ right_jac)[:, None]
        m = len(self.faces)
        lhs = np.concatenate([turn, np.broadcast_to(rot[:, None], (m, 2, 3, 3))], axis=3)
        jac = np.matmul(lhs.reshape(-1, 3, 6), operand)  # (2m, 3, k)
        return rows, jac.reshape(2 * m, -1)

    def constrain(self, constraint_ids: np.ndarray) -> MeshIKSystem:
        """Prefactor the system for a fixed set of constrained vertices.

        constraint_ids : (c,) int, distinct vertex indices, c >= 1 (each connected component of
            the mesh needs one, or its position is undetermined)
        """
        return MeshIKSystem(self, constraint_ids)

    def solve(
        self, constraint_ids: np.ndarray, constraint_positions: np.ndarray, **options
    ) -> tuple[np.ndarray, np.ndarray]:
        """Pose the mesh: ``constrain(constraint_ids).solve(constraint_positions, **options)``."""
        return self.constrain(constraint_ids).solve(constraint_positions, **options)


class MeshIKSystem:
    """MeshIK with a fixed constraint set: G_free^T G_free factored once (sparse Cholesky).

    Built by ``MeshIK.constrain``; ``solve`` may be called for many constraint positions.

    Parameters
    ----------
    ik : MeshIK
        The mesh and its examples.
    constraint_ids : (c,) int
        Distinct constrained vertex indices, c >= 1 (one per connected component at least).
    """

    def __init__(self, ik: MeshIK, constraint_ids: np.ndarray):
        ids = np.asarray(constraint_ids)
        n = ik.n_vertices
        if ids.ndim != 1 or len(ids) == 0 or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError("constraint_ids must be a non-empty (c,) integer array")
        if ids.min() < 0 or ids.max() >= n or len(np.unique(ids)) != len(ids):
            raise ValueError(f"constraint_ids must be distinct vertex indices in [0, {n})")
        self.ik = ik
        self.constraint_ids = ids.astype(np.int64)
        free = np.ones(n, dtype=bool)
        free[ids] = False
        self.free_ids = np.flatnonzero(free)
        g = ik._operator.tocsc()
        self._g_free = g[:, self.free_ids].tocsr()
        self._g_fixed = g[:, self.constraint_ids].tocsr()
        self._factor = None
        if len(self.free_ids):
            normal = (self._g_free.T @ self._g_free).tocoo()
            # cholespy ships CHOLMOD in its wheel (pip only); SciPy has no sparse Cholesky.
            self._factor = CholeskySolverD(
                len(self.free_ids),
                normal.row.astype(np.int32),
                normal.col.astype(np.int32),
                normal.data,
                MatrixType.COO,
            )

    def _project_out(self, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For columns h of rhs (2m, r): free positions y = A^-1 G_f^T h and residual h - G_f y."""
        _, y = self._normal_products(rhs)
        return y, rhs - self._g_free @ y

    def _normal_products(self, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For columns h of rhs (2m, r): G_f^T h and A^-1 G_f^T h, each (free vertices, r)."""
        b = np.ascontiguousarray(self._g_free.T @ rhs)
        y = np.zeros_like(b)
        if self._factor is not None:
            self._factor.solve(b, y)
        return b, y

    def solve(
        self,
        constraint_positions: np.ndarray,
        *,
        weights0: np.ndarray | None = None,
        optimise_weights: bool = True,
        max_iterations: int = 30,
        tolerance: float = 1e-9,
        weight_penalty: np.ndarray | None = None,
        weight_target: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Vertex positions and example weights meeting the constraints.

        constraint_positions : (c, 3) float, metres, one per constraint id
        weights0 : (k,) float, starting weights (a warm start, e.g. the previous frame's); by
            default the single example that fits best
        optimise_weights : bool, False keeps ``weights0`` and only solves for the vertices
        max_iterations : int, Gauss-Newton iterations at most
        tolerance : float, stop when the relative decrease of the energy is below this
        weight_penalty : (k,) float >= 0, optional; adds sum_i p_i (w_i - t_i)^2 (units of the
            energy, m^2) to the energy, to keep the weights near a prior
        weight_target : (k,) float, the prior's weights t (default 0: a penalty on examples the
            caller deems far)
        returns : vertices (n, 3) float, metres (constraints met exactly); weights (k,) float
        """
        pos = np.asarray(constraint_positions, dtype=np.float64)
        c, k = len(self.constraint_ids), self.ik.n_examples
        if pos.shape != (c, 3) or not np.isfinite(pos).all():
            raise ValueError(f"constraint_positions must be finite ({c}, 3), got {pos.shape}")
        penalty = np.zeros(k)
        if weight_penalty is not None:
            penalty = np.asarray(weight_penalty, dtype=np.float64)
            if penalty.shape != (k,) or not np.isfinite(penalty).all() or penalty.min() < 0:
                raise ValueError(f"weight_penalty must be finite and >= 0, ({k},)")
        target = np.zeros(k)
        if weight_target is not None:
            target = np.asarray(weight_target, dtype=np.float64)
            if target.shape != (k,) or not np.isfinite(target).all():
                raise ValueError(f"weight_target must be finite ({k},), got {target.shape}")
        fixed_part = self._g_fixed @ pos  # (2m, 3)
        ik = self.ik

        def energy_of(rhs_cols: np.ndarray) -> np.ndarray:
            _, resid = self._project_out(rhs_cols)
            return np.sum(resid.reshape(resid.shape[0], -1, 3) ** 2, axis=(0, 2))

        if weights0 is None:
            # Every single example as a start, all k in one batched solve.
            one_hot = np.concatenate(
                [ik._targets(ik._example_gradients[i]) - fixed_part for i in range(k)], axis=1
            )
            # The prior of one-hot e_j: sum_i p_i t_i^2 + p_j (1 - 2 t_j).
            prior = penalty @ target**2 + penalty * (1 - 2 * target)
            weights = np.eye(k)[int(np.argmin(energy_of(one_hot) + prior))]
        else:
            weights = np.asarray(weights0, dtype=np.float64)
            if weights.shape != (k,) or not np.isfinite(weights).all():
                raise ValueError(f"weights0 must be finite ({k},), got {weights.shape}")
        state, free_pos = ik._blend_state(weights), None  # free_pos: of the accepted weights
        for _ in range(max_iterations if optimise_weights else 0):
            rows, jac = ik._blend_rows(weights, True, state)
            offset = rows - fixed_part  # (2m, 3)
            # Gauss-Newton on the weights with the vertices eliminated (Schur complement of
            # the joint linearised system [G_f, -J] over vertices and weights): with
            # P = I - G_f A^-1 G_f^T, the energy is h'Ph and the normal equations need J'PJ
            # and J'Ph, each x'Py = x'y - (G_f'x)' A^-1 (G_f'y): one solve of the n-row
            # products, never P applied to the 2m-row columns.
            g_x, a_inv_g_x = self._normal_products(np.concatenate([offset, jac], axis=1))
            g_h, g_j = g_x[:, :3].ravel(), g_x[:, 3:].reshape(-1, k)
            y_h, y_j = a_inv_g_x[:, :3].ravel(), a_inv_g_x[:, 3:].reshape(-1, k)
            h, jac = offset.ravel(), jac.reshape(-1, k)  # rows (j, c, coordinate)
            energy = float(h @ h - g_h @ y_h + penalty @ (weights - target) ** 2)
            jtj = jac.T @ jac - g_j.T @ y_j
            jtj = 0.5 * (jtj + jtj.T) + np.diag(penalty)
            jtr = jac.T @ h - g_j.T @ y_h + penalty * (weights - target)
            damping = 1e-10 * max(float(np.trace(jtj)), 1e-300)
            step = -np.linalg.solve(jtj + damping * np.eye(k), jtr)
            # Backtracking keeps every accepted step an energy decrease.
            accepted = False
            for _ in range(8):
                trial_w = weights + step
                trial_state = ik._blend_state(trial_w)
                trial_pos, resid = self._project_out(trial_state[3] - fixed_part)
                trial = float(np.sum(resid**2) + penalty @ (trial_w - target) ** 2)
                if trial < energy:
                    accepted = True
                    break
                step = 0.5 * step
            if not accepted:
                break
            weights, state, free_pos = trial_w, trial_state, trial_pos
            if energy - trial <= tolerance * max(energy, 1e-300):
                break
        if free_pos is None:
            free_pos, _ = self._project_out(state[3] - fixed_part)
        vertices = np.empty((ik.n_vertices, 3))
        vertices[self.constraint_ids] = pos
        vertices[self.free_ids] = free_pos
        return vertices, weights
