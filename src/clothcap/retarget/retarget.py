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

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.retarget.basis import (
    MOTION_TIME_S,
    Basis,
    from_root_frame,
    motion_features,
    to_root_frame,
)
from clothcap.retarget.bvh import Motion
from clothcap.retarget.proxies import Proxies, attach_proxies, with_proxies

__all__ = [
    "MOTION_TIME_S",
    "POSE_PRIOR",
    "PRIOR_WIDTH",
    "RetargetResult",
    "Retargeter",
    "bench_retarget",
    "conform_bones",
    "evaluate_retarget",
    "retarget",
    "retarget_capture",
    "retarget_motion",
]


#: Default weight of the pose-space prior (``Retargeter``), relative to the mesh's area.
POSE_PRIOR = 0.03
#: Default kernel width of the prior, in median nearest-neighbour distances of the basis poses.
#: Studio pants, "cover" basis, mean held-out RMSE over five simulations: 0.35 and 0.5 gave
#: 15.6 mm, 0.25 16.1 mm, 0.7 18.0 mm, 1.0 20.5 mm (issue 5's notes).
PRIOR_WIDTH = 0.5


@dataclass(frozen=True)
class RetargetResult:
    """An animated garment driven by a skeleton.

    vertices : (T, V, 3) float, metres, world
    faces : (M, 3) int
    weights : (T, k) float, MeshIK's example weights per frame
    seconds : (T,) float, wall time of each frame's solve
    fps : float, frames per second
    """

    vertices: np.ndarray
    faces: np.ndarray
    weights: np.ndarray
    seconds: np.ndarray
    fps: float


def conform_bones(joints: np.ndarray, parents: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Joint positions with the same bone directions and the given bone lengths.

    joints : (T, J, 3) float, metres; parents : (J,) int, -1 for the root (earlier indices)
    lengths : (J,) float, metres, each joint's distance from its parent (the root's ignored)
    returns : (T, J, 3) float, metres; the root stays where it is. A bone of zero length
        keeps the clip's offset.
    """
    joints = np.asarray(joints, dtype=np.float64)
    parents = np.asarray(parents)
    lengths = np.asarray(lengths, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[2] != 3 or parents.shape != (joints.shape[1],):
        raise ValueError(f"joints must be (T, J, 3) with one parent per joint, got {joints.shape}")
    if lengths.shape != parents.shape or np.any(parents >= np.arange(len(parents))):
        raise ValueError("lengths must be (J,) and every parent an earlier joint (or -1)")
    out = joints.copy()
    for j, p in enumerate(parents):
        if p < 0:
            continue
        bone = joints[:, j] - joints[:, p]
        norm = np.linalg.norm(bone, axis=1, keepdims=True)
        scale = np.where(norm > 1e-9, lengths[j] / np.maximum(norm, 1e-300), 1.0)
        out[:, j] = out[:, p] + bone * scale
    return out


class Retargeter:
    """MeshIK over a basis extended with joint proxies, constrained at the proxies.

    basis : Basis
    proxy_joints : names of the joints to proxy (default: every joint but the root; for the
        leg skeleton the hips, knees and ankles, the paper's six joints of figure 11)
    n_attached : int, cloth vertices joined to each proxy (about two rings of the pants)
    locality : float >= 0, optional prior on MeshIK's weights (``weight_penalty``): the energy
        gains locality * A * sum_i w_i^2 (d_i^2 - min d^2) / L^2, A the mesh's area, d_i the
        RMS distance of basis pose i's proxies from the frame's, L the skeleton's RMS proxy
        distance from the root. MeshIK's energy alone cannot tell cloth states with similar
        joints apart; the prior favours basis poses whose skeleton is near. Default 0, the
        paper's MeshIK: on the studio pants it gave no consistent gain (walk 24.6 -> 23.6 /
        22.2 mm at 0.5 / 2, hop 23.1 -> 23.3 / 26.1 mm).
    pose_prior : float >= 0, weight of the pose-space prior (module docstring) relative to the
        mesh's area; 0 is the paper's MeshIK. A basis without ``joint_history`` needs 0.
    prior_width : float > 0, the prior's kernel width in median nearest-neighbour feature
        distances of the basis poses

    Attributes: ``proxies`` (Proxies), ``ik`` (MeshIK over the extended meshes, rest mesh the
    basis's first pose), ``system`` (its factored system constrained at the proxies),
    ``bone_lengths`` (J,) metres, the basis skeleton's mean bone lengths, ``area`` m^2, the
    extended rest mesh's, ``history_s`` (L,) seconds of the basis's joint history (None
    without one) and ``prior_sigma`` metres, the prior's kernel width.

    ``solve_local`` is ``MeshIKSystem.solve`` (Gauss-Newton on the weights from the given
    start: ``retarget`` gives the prior's weights, or the previous frame's without it),
    stopping when an iteration lowers the energy by less than ``tolerance`` (relative):
    tighter convergence does not bring the garment closer to the truth (the energy, not the
    iteration, limits it). Studio pants with the prior, eight draws: tolerance 1e-3 (at most
    20 iterations), 1e-2 (10) or the default 2e-2 (5) gave the same RMSE to 0.1 mm, with
    4.3-5.2, 3.5-4.2 and 3.1-3.7 iterations per frame.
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
        from clothcap.mesh.meshik import MeshIK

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
    progress: Callable[[int, int], None] | None = None,
    solve_frames: np.ndarray | None = None,
) -> RetargetResult:
    """Animate the basis's garment with a skeleton's motion.

    basis : Basis
    joints : (T, J, 3) float, metres, world positions of ``basis.joint_names``
    root_rotation : (T, 3, 3) float, the root's world orientation (root frame -> world)
    fps : float, frames per second
    conform : bool, give the skeleton the basis skeleton's bone lengths first
    retargeter : a Retargeter of ``basis`` to reuse (built if None)
    max_iterations : int, MeshIK Gauss-Newton iterations per frame at most (None: as
        ``Retargeter.solve_local``)
    progress : called as ``progress(done, total)`` after each frame
    solve_frames : (T,) bool, the frames to solve (default all); the others only give the
        motion before the solved ones (the pose prior's features)
    returns : RetargetResult of the solved frames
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
        if progress:
            progress(t + 1, t_count)
    world = from_root_frame(out, origin[rows], root_rotation[rows])
    return RetargetResult(world, basis.faces.copy(), weights, seconds, float(fps))


def retarget_motion(
    basis: Basis,
    motion: Motion,
    **options,
) -> RetargetResult:
    """``retarget`` driven by a Motion (a BVH clip); options as ``retarget``'s."""
    missing = [n for n in basis.joint_names if n not in motion.joint_names]
    if missing:
        raise ClothcapError(f"{motion.source}: no joints {missing} that the basis needs")
    idx = [motion.joint_names.index(n) for n in basis.joint_names]
    return retarget(
        basis, motion.positions[:, idx], motion.root_rotation, fps=motion.fps, **options
    )


# --------------------------------------------------------------------------- captures
def retarget_capture(
    capture,
    bvh: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    fmt: str = "usd",
    unit: float | str = "auto",
    fps: float | None = None,
    basis_file: str | os.PathLike | None = None,
    progress: Callable[[int, int], None] | None = None,
    pose_prior: float = POSE_PRIOR,
) -> tuple[Path, RetargetResult]:
    """Animate a capture's basis with a BVH clip and export the mesh sequence.

    capture : Capture with ``retarget/basis.npz`` (``clothcap retarget basis``)
    bvh : the clip (``read_bvh``), resampled to ``fps`` (default: the capture's)
    out_dir : folder for ``CLIP.EXT`` (for obj/ply a folder ``CLIP/``)
    fmt : export format (``clothcap.io.export.FORMATS``)
    pose_prior : the pose-space prior's weight (``Retargeter``; 0: the paper's MeshIK)
    returns : the path written and the RetargetResult
    """
    from clothcap.io.export import _ALIASES, FORMATS, export_mesh_sequence
    from clothcap.retarget.basis import basis_path, load_basis
    from clothcap.retarget.bvh import read_bvh, resample

    key = _ALIASES.get(str(fmt).lower(), str(fmt).lower())
    if key not in FORMATS:
        raise ClothcapError(f"unknown export format {fmt!r}; choose from {sorted(FORMATS)}")
    path = Path(basis_file) if basis_file is not None else basis_path(capture.root)
    if not path.exists():
        raise ClothcapError(f"{path}: no basis; run 'clothcap retarget basis {capture.root}' first")
    basis = load_basis(path)
    rt = _retargeter(basis, path, pose_prior)
    motion = resample(read_bvh(bvh, unit=unit), basis.fps if fps is None else fps)
    result = retarget_motion(basis, motion, progress=progress, retargeter=rt)
    stem = Path(bvh).stem
    out = Path(out_dir) / (stem if key in ("obj", "ply") else f"{stem}.{key}")
    name = "cloth_" + "".join(c if c.isalnum() or c == "_" else "_" for c in stem)
    written = export_mesh_sequence(
        out, key, result.vertices, result.faces, result.fps, None, name=name
    )
    return written, result


def _retargeter(basis: Basis, path: Path, pose_prior: float) -> Retargeter:
    if pose_prior > 0 and basis.joint_history is None:
        raise ClothcapError(
            f"{path}: the basis has no skeleton history for the pose prior; pick it again "
            "('clothcap retarget basis') or use --pose-prior 0 (the paper's MeshIK)"
        )
    return Retargeter(basis, pose_prior=pose_prior)


def evaluate_retarget(
    capture,
    *,
    basis_file: str | os.PathLike | None = None,
    max_frames: int | None = None,
    pose_prior: float = POSE_PRIOR,
) -> dict:
    """Retarget a synthetic capture's own skeleton motion and score it against the truth.

    The frames not in the basis are driven by the capture's skeleton (``truth/skeleton.npz``;
    the basis frames' poses only give the motion before them) and compared with the
    simulated cloth (``truth/markers.npz`` vertices).
    capture : Capture with ``retarget/basis.npz`` and ground truth
    max_frames : int, score at most this many of those frames (evenly spread)
    pose_prior : the pose-space prior's weight (``Retargeter``; 0: the paper's MeshIK)
    returns : dict of ``retarget_rmse_mm`` (over all scored vertices and frames),
        ``retarget_frame_rmse_mm_median`` and ``_max``, ``basis_rmse_mm`` (the basis meshes
        against the truth at their own frames: the capture's error), ``frames_scored``,
        ``basis_poses``, ``ms_per_frame_median``, ``pose_prior``;
        ``retarget_rmse_mm_with_history`` over the ``frames_with_history`` (those with the
        basis's whole motion history, 1/3 s, inside the capture); where the error lies:
        ``retarget_rmse_mm_by_height`` (the vertices in quarters by their mean height over the
        scored frames, ``top`` to ``bottom``: on pants the hems swing most) and
        ``retarget_rmse_mm_by_panel`` (the pattern's panels, when the mesh is the garment's);
        and per scored frame, ``frames`` and ``retarget_frame_rmse_mm``
    """
    from clothcap.retarget.basis import basis_path, capture_skeleton, load_basis
    from clothcap.retarget.bvh import REQUIRED_JOINTS

    path = Path(basis_file) if basis_file is not None else basis_path(capture.root)
    basis = load_basis(path)
    truth_path = Path(capture.root) / "truth" / "markers.npz"
    try:
        with np.load(truth_path) as data:
            truth = data["vertices"].astype(np.float64)
            truth_frames = data["frames"].astype(np.int64)
    except (OSError, KeyError, ValueError) as exc:
        raise ClothcapError(f"{truth_path}: no readable ground truth ({exc})") from None
    skeleton = capture_skeleton(capture)
    frames = np.asarray(list(capture.info.frames))
    if not np.array_equal(truth_frames, frames) or truth.shape[1] != basis.meshes.shape[1]:
        raise ClothcapError(f"{truth_path}: its frames or vertices do not match the capture")
    rows = np.flatnonzero(~np.isin(frames, basis.frames))
    if max_frames is not None and len(rows) > max_frames:
        rows = rows[np.unique(np.linspace(0, len(rows) - 1, int(max_frames)).round().astype(int))]
    if len(rows) == 0:
        raise ClothcapError(f"{path}: every frame of the capture is in the basis")
    j = len(REQUIRED_JOINTS)
    solve = np.zeros(len(frames), bool)
    solve[rows] = True
    result = retarget(
        basis,
        skeleton.positions[:, :j],
        skeleton.root_rotation,
        fps=capture.info.fps,
        retargeter=_retargeter(basis, path, pose_prior),
        solve_frames=solve,
    )
    err = np.sum((result.vertices - truth[rows]) ** 2, axis=2)  # (T, V) m^2
    basis_rows = np.searchsorted(frames, basis.frames)
    basis_err = np.sum((basis.world_meshes() - truth[basis_rows]) ** 2, axis=2)
    per_frame = 1000 * np.sqrt(err.mean(axis=1))
    lags = basis.history_lags
    with_history = rows >= (int(np.max(lags)) if lags is not None and len(lags) else 0)
    return {
        "retarget_rmse_mm": 1000 * float(np.sqrt(err.mean())),
        "retarget_frame_rmse_mm_median": float(np.median(per_frame)),
        "retarget_frame_rmse_mm_max": float(per_frame.max()),
        "basis_rmse_mm": 1000 * float(np.sqrt(basis_err.mean())),
        "frames_scored": int(len(rows)),
        # The first frames of a take have no motion history for the prior (clamped at the
        # first frame) and, on the studio's pants, cloth still settling from its rest shape.
        "retarget_rmse_mm_with_history": 1000 * float(np.sqrt(err[with_history].mean()))
        if with_history.any()
        else float("nan"),
        "frames_with_history": int(with_history.sum()),
        "basis_poses": basis.n_poses,
        "ms_per_frame_median": 1000 * float(np.median(result.seconds)),
        "pose_prior": float(pose_prior),
        "retarget_rmse_mm_by_height": _rmse_by_height(err, truth[rows, :, 2].mean(axis=0)),
        "retarget_rmse_mm_by_panel": _rmse_by_panel(err, capture),
        "frames": frames[rows].tolist(),
        "retarget_frame_rmse_mm": per_frame.tolist(),
    }


def _rmse_by_height(err: np.ndarray, height: np.ndarray) -> dict:
    """RMSE (mm) of the vertices in quarters by height (V,) metres: top, upper, lower, bottom.
    err : (T, V) squared errors, m^2."""
    quarter = np.digitize(height, np.quantile(height, [0.25, 0.5, 0.75]))  # 0 lowest
    names = ("bottom", "lower", "upper", "top")
    return {
        names[q]: 1000 * float(np.sqrt(err[:, quarter == q].mean()))
        for q in (3, 2, 1, 0)
        if np.any(quarter == q)
    }


def _rmse_by_panel(err: np.ndarray, capture) -> dict:
    """RMSE (mm) per pattern panel, each vertex in the panel of a triangle using it; empty
    when the mesh's vertices are not the garment's."""
    garment = capture.pattern.garment
    if garment.n_vertices != err.shape[1]:
        return {}
    panel = np.full(garment.n_vertices, -1)
    panel[garment.faces.ravel()] = np.repeat(garment.face_panel, 3)
    return {
        name: 1000 * float(np.sqrt(err[:, panel == i].mean()))
        for i, name in enumerate(garment.panel_names)
        if np.any(panel == i)
    }


# --------------------------------------------------------------------------- benchmark
def bench_retarget(
    cache: str | os.PathLike,
    *,
    capture: str | os.PathLike | None = None,
    n_frames: int = 48,
    n_poses: int = 27,
    pose_prior: float = POSE_PRIOR,
) -> dict:
    """Milliseconds per retargeted frame (median) for the pants, on one core.

    capture : a capture with ``retarget/basis.npz`` and a skeleton; by default the studio's
        pants simulation (made once under ``cache``) with ``n_poses`` basis poses picked from
        the simulated cloth (the timing does not depend on where the poses came from)
    n_frames : frames to retarget (those not in the basis, in order)
    pose_prior : the pose-space prior's weight (``Retargeter``; 0: the paper's MeshIK)
    returns : dict with ``ms_per_frame_median``, ``ms_per_frame_p90``, ``setup_s`` (proxies,
        MeshIK and its factorisation), ``n_vertices``, ``n_markers``, ``n_poses``, ``frames``,
        ``rmse_mm`` (against the simulated cloth, when known) and ``paper_s_per_frame``
    """
    import resource

    from clothcap.retarget.basis import LEG_PARENTS, select_basis
    from clothcap.retarget.bvh import REQUIRED_JOINTS

    j = len(REQUIRED_JOINTS)
    truth = None
    if capture is not None:
        from clothcap.io.capture import open_capture
        from clothcap.retarget.basis import basis_path, capture_skeleton, load_basis

        cap = open_capture(capture, check_footage=False)
        basis = load_basis(basis_path(cap.root))
        skeleton = capture_skeleton(cap)
        frames = np.asarray(list(cap.info.frames))
        rows = np.flatnonzero(~np.isin(frames, basis.frames))[: int(n_frames)]
    else:
        from clothcap.synth.pants import simulated_pants

        pattern, cloth, skeleton = simulated_pants(cache)
        vertices = cloth.vertices
        basis = select_basis(
            vertices,
            pattern.garment.faces,
            skeleton.positions[:, :j],
            REQUIRED_JOINTS,
            LEG_PARENTS,
            skeleton.root_rotation,
            int(n_poses),
            fps=skeleton.fps,
        )
        rows = np.flatnonzero(~np.isin(np.arange(len(vertices)), basis.frames))[: int(n_frames)]
        truth = vertices[rows]
    solve = np.zeros(int(rows[-1]) + 1, bool)
    solve[rows] = True
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):  # one core, as the acquisition benchmark
        start = time.perf_counter()
        rt = Retargeter(basis, pose_prior=pose_prior)
        setup_s = time.perf_counter() - start
        result = retarget(
            basis,
            skeleton.positions[: len(solve), :j],
            skeleton.root_rotation[: len(solve)],
            fps=basis.fps,
            retargeter=rt,
            solve_frames=solve,
        )
    out = {
        "ms_per_frame_median": 1000 * float(np.median(result.seconds)),
        "ms_per_frame_p90": 1000 * float(np.percentile(result.seconds, 90)),
        "setup_s": setup_s,
        "n_vertices": int(basis.meshes.shape[1]),
        "n_markers": int(len(basis.faces)),
        "n_poses": basis.n_poses,
        "frames": int(len(rows)),
        "paper_s_per_frame": "5-10 (MATLAB MeshIK)",
        "pose_prior": float(pose_prior),
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    if truth is not None:
        err = np.sum((result.vertices - truth) ** 2, axis=2)
        out["rmse_mm"] = 1000 * float(np.sqrt(err.mean()))
    return out
