"""Retargeting captured cloth to skeletal motion capture with MeshIK (paper section 6.2).

The basis poses (``clothcap.retarget.basis``) are extended with proxy vertices at the
skeleton's joints (``clothcap.retarget.proxies``). For each frame of a clip:

1. the root transform (the pelvis's position and orientation) is taken from the skeleton;
2. the joints are expressed in the root frame and, by default, conformed to the basis
   skeleton's bone lengths (the clip's joint angles, the captured subject's proportions);
3. MeshIK places the whole mesh with the proxies as its only constraints, warm-started from
   the previous frame's example weights;
4. the root transform takes the mesh back to the world, so the garment's global position
   and orientation follow the skeleton's root.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.retarget.basis import Basis, from_root_frame, to_root_frame
from clothcap.retarget.bvh import Motion
from clothcap.retarget.proxies import Proxies, attach_proxies, with_proxies

__all__ = [
    "RetargetResult",
    "Retargeter",
    "bench_retarget",
    "conform_bones",
    "evaluate_retarget",
    "retarget",
    "retarget_capture",
    "retarget_motion",
]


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

    Attributes: ``proxies`` (Proxies), ``ik`` (MeshIK over the extended meshes, rest mesh the
    basis's first pose), ``system`` (its factored system constrained at the proxies),
    ``bone_lengths`` (J,) metres, the basis skeleton's mean bone lengths.

    ``solve_local`` is ``MeshIKSystem.solve`` (Gauss-Newton on the weights, warm-started from
    the previous frame) stopping when an iteration lowers the energy by less than
    ``tolerance`` (relative): tighter convergence does not bring the garment closer to the
    truth (the energy, not the iteration, limits it).
    """

    def __init__(
        self,
        basis: Basis,
        *,
        proxy_joints: tuple[str, ...] | list[str] | None = None,
        n_attached: int = 48,
        locality: float = 0.0,
    ):
        from clothcap.mesh.meshik import MeshIK

        if not (np.isfinite(locality) and locality >= 0):
            raise ValueError(f"locality must be >= 0, got {locality}")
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
        max_iterations: int = 10,
        tolerance: float = 1e-2,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The garment for one skeleton pose, in the root frame.

        proxy_positions : (P, 3) float, metres, root frame, in ``proxies.joint_names`` order
        weights0 : (k,) float, starting weights (None: the best single basis pose)
        max_iterations : int, Gauss-Newton iterations at most
        tolerance : float, stop when an iteration lowers the energy by less than this fraction
        returns : vertices (V, 3) float, metres, root frame; weights (k,) float
        """
        pos = np.asarray(proxy_positions, dtype=np.float64)
        n_proxies = len(self.system.constraint_ids)
        if pos.shape != (n_proxies, 3) or not np.isfinite(pos).all():
            raise ValueError(f"proxy_positions must be finite ({n_proxies}, 3)")
        vertices, weights = self.system.solve(
            pos,
            weights0=weights0,
            max_iterations=int(max_iterations),
            tolerance=tolerance,
            weight_penalty=self.weight_penalty(pos),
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
    max_iterations: int = 10,
    progress: Callable[[int, int], None] | None = None,
) -> RetargetResult:
    """Animate the basis's garment with a skeleton's motion.

    basis : Basis
    joints : (T, J, 3) float, metres, world positions of ``basis.joint_names``
    root_rotation : (T, 3, 3) float, the root's world orientation (root frame -> world)
    fps : float, frames per second
    conform : bool, give the skeleton the basis skeleton's bone lengths first
    retargeter : a Retargeter of ``basis`` to reuse (built if None)
    max_iterations : int, MeshIK Gauss-Newton iterations per frame at most
    progress : called as ``progress(done, total)`` after each frame
    returns : RetargetResult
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
    t_count = len(joints)
    out = np.empty((t_count, basis.meshes.shape[1], 3))
    weights = np.empty((t_count, basis.n_poses))
    seconds = np.empty(t_count)
    w = None
    for t in range(t_count):  # each frame warm-starts from the one before
        start = time.perf_counter()
        out[t], w = rt.solve_local(targets[t], w, max_iterations=max_iterations)
        seconds[t] = time.perf_counter() - start
        weights[t] = w
        if progress:
            progress(t + 1, t_count)
    world = from_root_frame(out, origin, root_rotation)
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
) -> tuple[Path, RetargetResult]:
    """Animate a capture's basis with a BVH clip and export the mesh sequence.

    capture : Capture with ``retarget/basis.npz`` (``clothcap retarget basis``)
    bvh : the clip (``read_bvh``), resampled to ``fps`` (default: the capture's)
    out_dir : folder for ``CLIP.EXT`` (for obj/ply a folder ``CLIP/``)
    fmt : export format (``clothcap.io.export.FORMATS``)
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
    motion = resample(read_bvh(bvh, unit=unit), basis.fps if fps is None else fps)
    result = retarget_motion(basis, motion, progress=progress)
    stem = Path(bvh).stem
    out = Path(out_dir) / (stem if key in ("obj", "ply") else f"{stem}.{key}")
    name = "cloth_" + "".join(c if c.isalnum() or c == "_" else "_" for c in stem)
    written = export_mesh_sequence(
        out, key, result.vertices, result.faces, result.fps, None, name=name
    )
    return written, result


def evaluate_retarget(
    capture, *, basis_file: str | os.PathLike | None = None, max_frames: int | None = None
) -> dict:
    """Retarget a synthetic capture's own skeleton motion and score it against the truth.

    The frames not in the basis are driven by the capture's skeleton (``truth/skeleton.npz``)
    and compared with the simulated cloth (``truth/markers.npz`` vertices).
    capture : Capture with ``retarget/basis.npz`` and ground truth
    max_frames : int, score at most this many of those frames (evenly spread)
    returns : dict of ``retarget_rmse_mm`` (over all scored vertices and frames),
        ``retarget_frame_rmse_mm_median`` and ``_max``, ``basis_rmse_mm`` (the basis meshes
        against the truth at their own frames: the capture's error), ``frames_scored``,
        ``basis_poses``, ``ms_per_frame_median``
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
    result = retarget(
        basis,
        skeleton.positions[rows, :j],
        skeleton.root_rotation[rows],
        fps=capture.info.fps,
    )
    err = np.sum((result.vertices - truth[rows]) ** 2, axis=2)  # (T, V) m^2
    basis_rows = np.searchsorted(frames, basis.frames)
    basis_err = np.sum((basis.world_meshes() - truth[basis_rows]) ** 2, axis=2)
    return {
        "retarget_rmse_mm": 1000 * float(np.sqrt(err.mean())),
        "retarget_frame_rmse_mm_median": 1000 * float(np.median(np.sqrt(err.mean(axis=1)))),
        "retarget_frame_rmse_mm_max": 1000 * float(np.sqrt(err.mean(axis=1)).max()),
        "basis_rmse_mm": 1000 * float(np.sqrt(basis_err.mean())),
        "frames_scored": int(len(rows)),
        "basis_poses": basis.n_poses,
        "ms_per_frame_median": 1000 * float(np.median(result.seconds)),
    }


# --------------------------------------------------------------------------- benchmark
def bench_retarget(
    cache: str | os.PathLike,
    *,
    capture: str | os.PathLike | None = None,
    n_frames: int = 48,
    n_poses: int = 27,
) -> dict:
    """Milliseconds per retargeted frame (median) for the pants, on one core.

    capture : a capture with ``retarget/basis.npz`` and a skeleton; by default the studio's
        pants simulation (made once under ``cache``) with ``n_poses`` basis poses picked from
        the simulated cloth (the timing does not depend on where the poses came from)
    n_frames : frames to retarget (those not in the basis, in order)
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
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):  # one core, as the acquisition benchmark
        start = time.perf_counter()
        rt = Retargeter(basis)
        setup_s = time.perf_counter() - start
        result = retarget(
            basis,
            skeleton.positions[rows, :j],
            skeleton.root_rotation[rows],
            fps=basis.fps,
            retargeter=rt,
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
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
    }
    if truth is not None:
        err = np.sum((result.vertices - truth) ** 2, axis=2)
        out["rmse_mm"] = 1000 * float(np.sqrt(err.mean()))
    return out
