"""Retargeting captured cloth to skeletal motion capture with MeshIK (paper section 6.2).

The basis poses (``clothcap.retarget.basis``) are extended with proxy vertices at the
skeleton's joints (``clothcap.retarget.proxies``). For each frame of a clip:

1. the root transform (the pelvis's position and orientation) is taken from the skeleton;
2. the joints are expressed in the root frame and, by default, conformed to the basis
   skeleton's bone lengths (the clip's joint angles, the captured subject's proportions);
3. MeshIK places the whole mesh with the proxies as its only constraints, its Gauss-Newton
   started from the pose prior's weights (below), or without the prior, as the paper's
   MeshIK, warm-started from the previous frame's;
4. the root transform takes the mesh back to the world, so the garment's global position
   and orientation follow the skeleton's root.

MeshIK's energy alone hardly tells cloth states apart that fit the same joints: a swinging leg
tube fits them in many states. By default (``Retargeter(pose_prior=)``, 0 for the paper's
MeshIK) a pose-space prior adds ``pose_prior * A * sum_i (w_i - t_i)^2`` to the energy, A the
mesh's area and t a Gaussian kernel blend of the basis poses by their distance from the frame
in skeleton features: the proxies' root-frame positions and their velocities over the last
third of a second (``motion_features``), as the cloth's state depends on the recent motion.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.mesh.meshik import MeshIK
from clothcap.progress import Progress, advance, start_phase
from clothcap.retarget.basis import (
    Basis,
    from_root_frame,
    motion_features,
    to_root_frame,
)
from clothcap.retarget.bvh import Motion, conform_bones
from clothcap.retarget.defaults import POSE_PRIOR
from clothcap.retarget.proxies import Proxies, attach_proxies, with_proxies

__all__ = [
    "POSE_PRIOR",
    "PRIOR_WIDTH",
    "RetargetResult",
    "Retargeter",
    "retarget",
    "retarget_motion",
]


#: Default kernel width of the prior, in median nearest-neighbour distances of the basis poses.
#: Studio pants, "cover" basis, mean held-out RMSE over five simulations: 0.35 and 0.5 gave
#: 15.6 mm, 0.25 16.1 mm, 0.7 18.0 mm, 1.0 20.5 mm (issue 5's notes).
PRIOR_WIDTH = 0.5


@dataclass(frozen=True)
class RetargetResult:
    """An animated garment driven by a skeleton.

    Attributes
    ----------
    vertices : (T, V, 3) float, metres
        World positions of the garment's vertices.
    faces : (M, 3) int
        The garment's triangles.
    weights : (T, k) float
        MeshIK's example weights per frame.
    seconds : (T,) float, seconds
        Wall time of each frame's solve.
    fps : float, frames per second
        The motion's frame rate.
    """

    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    seconds: np.ndarray
    fps: float


class Retargeter:
    """MeshIK over a basis extended with joint proxies, constrained at the proxies.

    ``solve_local`` is ``MeshIKSystem.solve`` (Gauss-Newton on the weights from the given
    start: ``retarget`` gives the prior's weights, or the previous frame's without it),
    stopping when an iteration lowers the energy by less than ``tolerance`` (relative):
    tighter convergence does not bring the garment closer to the truth (the energy, not the
    iteration, limits it). Studio pants with the prior, eight draws: tolerance 1e-3 (at most
    20 iterations), 1e-2 (10) or the default 2e-2 (5) gave the same RMSE to 0.1 mm, with
    4.3-5.2, 3.5-4.2 and 3.1-3.7 iterations per frame.

    Parameters
    ----------
    basis : Basis
        The example poses and their skeletons.
    proxy_joints : sequence of str, optional
        Names of the joints to proxy (default: every joint but the root; for the leg
        skeleton the hips, knees and ankles, the paper's six joints of figure 11).
    n_attached : int
        Cloth vertices joined to each proxy (about two rings of the pants).
    locality : float >= 0
        Optional prior on MeshIK's weights (``weight_penalty``): the energy gains
        locality * A * sum_i w_i^2 (d_i^2 - min d^2) / L^2, A the mesh's area, d_i the RMS
        distance of basis pose i's proxies from the frame's, L the skeleton's RMS proxy
        distance from the root. MeshIK's energy alone cannot tell cloth states with similar
        joints apart; the prior favours basis poses whose skeleton is near. Default 0, the
        paper's MeshIK: on the studio pants it gave no consistent gain (walk 24.6 -> 23.6 /
        22.2 mm at 0.5 / 2, hop 23.1 -> 23.3 / 26.1 mm).
    pose_prior : float >= 0
        Weight of the pose-space prior (module docstring) relative to the mesh's area; 0 is
        the paper's MeshIK. A basis without ``joint_history`` needs 0.
    prior_width : float > 0
        The prior's kernel width in median nearest-neighbour feature distances of the basis
        poses.

    Attributes
    ----------
    proxies : Proxies
        The joint proxies.
    ik : MeshIK
        MeshIK over the extended meshes, rest mesh the basis's first pose.
    system : MeshIKSystem
        Its factored system constrained at the proxies.
    bone_lengths : (J,) float, metres
        The basis skeleton's mean bone lengths.
    area : float, m^2
        The extended rest mesh's area.
    history_s : (L,) float, seconds, or None
        Lags of the basis's joint history (None without one).
    prior_sigma : float, metres
        The prior's kernel width.
    """

    def __init__(
        self,
        basis: Basis,
        *,
        proxy_joints: tuple[str, ...] | list[str] | None = None,
        n_attached: int = 48,
        locality: float = 0.0,
        pose_prior: float = POSE_PRIOR,
        prior_width: float = PRIOR_WIDTH,
    ):
        if not (np.isfinite(locality) and locality >= 0):
            raise ValueError(f"locality must be >= 0, got {locality}")
        if not (np.isfinite(pose_prior) and pose_prior >= 0):
            raise ValueError(f"pose_prior must be >= 0, got {pose_prior}")
        if not (np.isfinite(prior_width) and prior_width > 0):
            raise ValueError(f"prior_width must be > 0, got {prior_width}")
        if pose_prior > 0 and basis.joint_history is None:
            raise ValueError("the basis has no joint_history for the pose prior: pick it again")
        self.basis = basis
        names = basis.joint_names
        if proxy_joints is None:
            proxy_joints = [n for n, p in zip(names, basis.joint_parents, strict=True) if p >= 0]
        unknown = [n for n in proxy_joints if n not in names]
        if unknown or not proxy_joints:
            raise ValueError(f"proxy joints {unknown or '(none)'} are not joints of the basis")
        self.proxy_index = np.array([names.index(n) for n in proxy_joints], dtype=np.int64)
        joints = basis.joints[:, self.proxy_index]
        self.proxies: Proxies = attach_proxies(
            basis.faces,
            basis.meshes,
            joints,
            tuple(proxy_joints),
            n_attached=min(n_attached, basis.meshes.shape[1]),
        )
        faces = np.concatenate([basis.faces, self.proxies.faces])
        examples = with_proxies(basis.meshes, joints)
        self.ik = MeshIK(examples[0], faces, examples)
        self.system = self.ik.constrain(self.proxies.vertex_ids)
        parents = basis.joint_parents
        bones = basis.joints - basis.joints[:, np.maximum(parents, 0)]
        self.bone_lengths = np.where(parents >= 0, np.linalg.norm(bones, axis=2).mean(axis=0), 0)
        self.locality = float(locality)
        self._basis_proxies = joints  # (k, P, 3), root frame
        # The energy is an area integral (m^2), the distances relative to the skeleton's size.
        area = (
            0.5
            * np.linalg.norm(
                np.cross(
                    examples[0][faces[:, 1]] - examples[0][faces[:, 0]],
                    examples[0][faces[:, 2]] - examples[0][faces[:, 0]],
                ),
                axis=1,
            ).sum()
        )
        self._penalty_scale = area / max(float(np.mean(np.sum(joints**2, axis=2))), 1e-300)
        self.area = float(area)
        self.pose_prior = float(pose_prior)
        self.history_s = None
        if basis.joint_history is not None:
            k, n_lags = basis.joint_history.shape[:2]
            self.history_s = np.asarray(basis.history_lags, dtype=np.float64) / basis.fps
            now = conform_bones(basis.joints, parents, self.bone_lengths)[:, self.proxy_index]
            before = conform_bones(
                basis.joint_history.reshape(k * n_lags, *basis.joints.shape[1:]),
                parents,
                self.bone_lengths,
            )[:, self.proxy_index].reshape(k, n_lags, len(self.proxy_index), 3)
            self._basis_features = motion_features(now, before, self.history_s)
            gaps = np.linalg.norm(
                self._basis_features[:, None] - self._basis_features[None], axis=2
            )
            np.fill_diagonal(gaps, np.inf)
            nearest = np.median(gaps.min(axis=1)) if k > 1 else 1.0
            self.prior_sigma = float(prior_width * max(nearest, 1e-12))

    def motion_features(self, proxy_positions: np.ndarray, fps: float) -> np.ndarray:
        """Skeleton features of a clip's frames, as the basis poses' (module docstring).

        proxy_positions : (T, P, 3) float, metres, root frame (each frame its own), consecutive
            frames at ``fps``; before the first frame the clip holds its first pose
        returns : (T, F) float, metres
        """
        if self.history_s is None:
            raise ValueError("the basis has no joint_history: no motion features")
        pos = np.asarray(proxy_positions, dtype=np.float64)
        lags = np.maximum(1, np.round(self.history_s * float(fps)).astype(np.int64))
        rows = np.maximum(np.arange(len(pos))[:, None] - lags[None], 0)  # (T, L)
        return motion_features(pos, pos[rows], lags / float(fps))

    def prior_weights(self, features: np.ndarray) -> np.ndarray:
        """The pose prior's weights t (k,) for a frame's features (F,): a Gaussian kernel over
        the basis poses' features, normalised to sum 1."""
        if self.history_s is None:
            raise ValueError("the basis has no joint_history: no pose prior")
        d2 = np.sum((self._basis_features - np.asarray(features, float)[None]) ** 2, axis=1)
        w = np.exp(-(d2 - d2.min()) / (2 * self.prior_sigma**2))
        return w / w.sum()

    def weight_penalty(self, proxy_positions: np.ndarray) -> np.ndarray:
        """MeshIK's weight penalty for a skeleton pose (``MeshIKSystem.solve``), (k,) m^2:
        ``locality`` times the mesh's area times how much farther, relative to the skeleton's
        size, each basis pose's proxies are than the nearest basis pose's (mean squares)."""
        d2 = np.sum((self._basis_proxies - proxy_positions[None]) ** 2, axis=2).mean(axis=1)
        return self.locality * self._penalty_scale * (d2 - d2.min())

    def solve_local(
        self,
        proxy_positions: np.ndarray,
        weights0: np.ndarray | None = None,
        *,
        prior: np.ndarray | None = None,
        max_iterations: int | None = None,
        tolerance: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The garment for one skeleton pose, in the root frame.

        proxy_positions : (P, 3) float, metres, root frame, in ``proxies.joint_names`` order
        weights0 : (k,) float, starting weights (None: the best single basis pose)
        prior : (k,) float, the pose prior's weights (``prior_weights``); None or
            ``pose_prior`` 0: none
        max_iterations : int, Gauss-Newton iterations at most (None: 5 with the prior, 10
            without)
        tolerance : float, stop when an iteration lowers the energy by less than this fraction
            (None: 2e-2 with the prior, 1e-2 without)
        returns : vertices (V, 3) float, metres, root frame; weights (k,) float
        """
        pos = np.asarray(proxy_positions, dtype=np.float64)
        n_proxies = len(self.system.constraint_ids)
        if pos.shape != (n_proxies, 3) or not np.isfinite(pos).all():
            raise ValueError(f"proxy_positions must be finite ({n_proxies}, 3)")
        penalty, target = self.weight_penalty(pos), None
        with_prior = prior is not None and self.pose_prior > 0
        # The paper's MeshIK, warm-started, keeps the tighter stop: at 2e-2 it lost 0.4 mm.
        max_iterations = (5 if with_prior else 10) if max_iterations is None else max_iterations
        tolerance = (2e-2 if with_prior else 1e-2) if tolerance is None else tolerance
        if with_prior:
            # Two quadratics in w: p (w - 0)^2 + q (w - t)^2 = (p + q) (w - q t / (p + q))^2 + c.
            q = self.pose_prior * self.area
            target = q * np.asarray(prior, dtype=np.float64) / (penalty + q)
            penalty = penalty + q
        vertices, weights = self.system.solve(
            pos,
            weights0=weights0,
            max_iterations=int(max_iterations),
            tolerance=tolerance,
            weight_penalty=penalty,
            weight_target=target,
        )
        return vertices[: self.proxies.n_cloth_vertices], weights


def retarget(
    basis: Basis,
    joints: np.ndarray,
    root_rotation: np.ndarray,
    *,
    fps: float,
    conform: bool = True,
    retargeter: Retargeter | None = None,
    max_iterations: int | None = None,
    progress: Progress | None = None,
    solve_frames: np.ndarray | None = None,
) -> RetargetResult:
    """Animate the basis's garment with a skeleton's motion.

    Parameters
    ----------
    basis : Basis
    joints : (T, J, 3) float
        Metres, world positions of ``basis.joint_names``.
    root_rotation : (T, 3, 3) float
        The root's world orientation (root frame -> world).
    fps : float
        Frames per second.
    conform : bool
        Give the skeleton the basis skeleton's bone lengths first.
    retargeter : Retargeter, optional
        A Retargeter of ``basis`` to reuse (built if None).
    max_iterations : int, optional
        MeshIK Gauss-Newton iterations per frame at most (None: as
        ``Retargeter.solve_local``).
    progress : Progress, optional
        Told of each frame solved (``clothcap.progress``).
    solve_frames : (T,) bool, optional
        The frames to solve (default all); the others only give the motion before the
        solved ones (the pose prior's features).

    Returns
    -------
    RetargetResult
        Of the solved frames.
    """
    joints = np.asarray(joints, dtype=np.float64)
    root_rotation = np.asarray(root_rotation, dtype=np.float64)
    n_joints = len(basis.joint_names)
    if joints.ndim != 3 or joints.shape[1:] != (n_joints, 3) or len(joints) == 0:
        raise ValueError(f"joints must be (T, {n_joints}, 3) with T > 0, got {joints.shape}")
    if root_rotation.shape != (len(joints), 3, 3):
        raise ValueError(f"root_rotation must be ({len(joints)}, 3, 3)")
    if not (np.isfinite(joints).all() and np.isfinite(root_rotation).all()):
        raise ValueError("joints and root_rotation must be finite")
    rt = Retargeter(basis) if retargeter is None else retargeter
    origin = joints[:, basis.root]
    local = to_root_frame(joints, origin, root_rotation)
    if conform:
        local = conform_bones(local, basis.joint_parents, rt.bone_lengths)
    targets = local[:, rt.proxy_index]
    solve = np.ones(len(joints), bool) if solve_frames is None else np.asarray(solve_frames)
    if solve.shape != (len(joints),) or solve.dtype != bool or not solve.any():
        raise ValueError(f"solve_frames must be ({len(joints)},) bool with a frame to solve")
    features = rt.motion_features(targets, fps) if rt.pose_prior > 0 else None
    rows = np.flatnonzero(solve)
    t_count = len(rows)
    out = np.empty((t_count, basis.meshes.shape[1], 3))
    weights = np.empty((t_count, basis.n_poses))
    seconds = np.empty(t_count)
    w = None
    start_phase(progress, t_count)
    for t, row in enumerate(rows):
        start = time.perf_counter()
        prior = None if features is None else rt.prior_weights(features[row])
        # A warm start from the frame before can stay in its local minimum after the prior has
        # moved on (studio pants, "cover" basis, mean of seven draws: 17.6 mm from warm starts,
        # 16.7 mm from the prior's weights); without the prior, the paper's warm start.
        out[t], w = rt.solve_local(
            targets[row], w if prior is None else prior, prior=prior, max_iterations=max_iterations
        )
        seconds[t] = time.perf_counter() - start
        weights[t] = w
        advance(progress)
    world = from_root_frame(out, origin[rows], root_rotation[rows])
    return RetargetResult(world, basis.faces.copy(), weights, seconds, float(fps))


def retarget_motion(
    basis: Basis,
    motion: Motion,
    **options,
) -> RetargetResult:
    """``retarget`` driven by a Motion (a BVH clip).

    Parameters
    ----------
    basis : Basis
    motion : Motion
        With every joint of ``basis.joint_names`` (``read_bvh``, ``resample``).
    **options
        As ``retarget``'s.

    Returns
    -------
    RetargetResult

    Raises
    ------
    ClothcapError
        When the motion lacks joints the basis needs.
    """
    missing = [n for n in basis.joint_names if n not in motion.joint_names]
    if missing:
        raise ClothcapError(f"{motion.source}: no joints {missing} that the basis needs")
    idx = [motion.joint_names.index(n) for n in basis.joint_names]
    return retarget(
        basis, motion.positions[:, idx], motion.root_rotation, fps=motion.fps, **options
    )
