"""The basis of example poses (paper sections 5.2 and 6.2, figure 12), and skeleton files.

The paper captures 27 extreme poses of the pants "covering the major modes of deformation"
and uses them both to fill holes and to retarget motion capture. Here they are picked from a
captured, hole-filled mesh sequence: each frame is taken into its skeleton's root frame
(pelvis at the origin, pelvis rotation removed) and described by its triangles' rotation
logarithms relative to the most typical frame (weighted by sqrt(area), so the feature distance
is an area integral). Two selections (``select_basis(selection=)``):

- ``"extreme"``, the paper's: farthest-point sampling in that space, poses as far from each
  other as possible, starting from the typical one;
- ``"cover"`` (default): k-medoids (FasterPAM, ``kmedoids``) over the cloth's deformation and
  the skeleton's motion features (``motion_features``: the joints and their recent
  velocities), each scaled to unit total variance. Every frame then has a basis pose near it
  in the cloth's shape and in the motion the retargeter's pose prior compares, instead of
  the basis spending poses on a few outlying frames.
  Studio pants, held-out retarget RMSE with the pose prior, mean of five simulations:
  15.5 mm against 21.3 mm for the extreme poses (issue 5's notes).

Either way the first pose is the typical one of those picked (MeshIK's rest mesh) and the rest
follow in farthest-point order.

Files: ``CAPTURE/retarget/basis.npz`` (``save_basis``) and the skeleton of a synthetic
capture, ``CAPTURE/truth/skeleton.npz`` (``save_skeleton``); both in docs/formats.md. Picking
a capture's basis from its folder is a stage (``clothcap.stages.retarget.capture_basis``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import kmedoids
import numpy as np
from scipy.spatial.distance import cdist

from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.io.npzfile import read_npz
from clothcap.mesh.meshik import MeshIK
from clothcap.retarget.bvh import REQUIRED_JOINTS, Motion

__all__ = [
    "HISTORY_S",
    "LEG_PARENTS",
    "MOTION_TIME_S",
    "SELECTIONS",
    "Basis",
    "cover_poses",
    "deformation_features",
    "farthest_poses",
    "from_root_frame",
    "load_basis",
    "load_skeleton",
    "motion_features",
    "save_basis",
    "save_skeleton",
    "select_basis",
    "to_root_frame",
]

BASIS_FORMAT = "clothcap.retarget-basis"
SKELETON_FORMAT = "clothcap.skeleton"
VERSION = 1

#: Parent of each of ``REQUIRED_JOINTS`` (-1: the root, the pelvis).
LEG_PARENTS = (-1, 0, 1, 2, 0, 4, 5)

#: Seconds before each basis pose at which the skeleton is kept too (``Basis.joint_history``):
#: the cloth's state depends on the recent motion, not only the pose.
HISTORY_S = (1 / 12, 1 / 6, 1 / 3)
#: Seconds that scale the joints' velocities in the motion features (metres per second times
#: this are metres, comparable with the positions).
MOTION_TIME_S = 1 / 12
#: ``select_basis`` selections: the paper's extreme poses, or poses that cover the sequence.
SELECTIONS = ("cover", "extreme")
#: The most frames the ``"cover"`` selection clusters (its distance matrix: 128 MB of float64).
COVER_FRAMES = 4000


@dataclass(frozen=True)
class Basis:
    """Extreme poses of a garment with the skeleton poses they were captured in.

    Attributes
    ----------
    faces : (M, 3) int
        The garment's triangles.
    meshes : (k, V, 3) float, metres
        Each pose in its skeleton's root frame.
    joint_names : (J,) str
        The skeleton's joints.
    joint_parents : (J,) int
        Each joint's parent (an earlier index), -1 for the one root.
    joints : (k, J, 3) float, metres
        Root frame (the root at the origin).
    frames : (k,) int
        The capture frame numbers the poses come from.
    root_position : (k, 3) float, metres
        World position of the root.
    root_rotation : (k, 3, 3) float
        World orientation of the root (root frame -> world).
    fps : float, frames per second
        The capture's frame rate.
    history_lags : (L,) int or None
        Frames before each pose at which ``joint_history`` holds the skeleton (None: a basis
        without history, as files from before it had).
    joint_history : (k, L, J, 3) float or None, metres
        The joints ``history_lags`` frames before each pose (clamped at the capture's
        first frame), each in its own root frame.
    """

    faces: np.ndarray
    meshes: np.ndarray
    joint_names: tuple[str, ...]
    joint_parents: np.ndarray
    joints: np.ndarray
    frames: np.ndarray
    root_position: np.ndarray
    root_rotation: np.ndarray
    fps: float
    history_lags: np.ndarray | None = None
    joint_history: np.ndarray | None = None

    def __post_init__(self) -> None:
        problems = _basis_problems(self)
        if problems:
            raise ValueError("; ".join(problems))

    @property
    def n_poses(self) -> int:
        return int(self.meshes.shape[0])

    @property
    def root(self) -> int:
        """Index of the root joint."""
        return int(np.flatnonzero(self.joint_parents == -1)[0])

    def world_meshes(self) -> np.ndarray:
        """(k, V, 3) float, metres: the poses where they were captured."""
        return from_root_frame(self.meshes, self.root_position, self.root_rotation)


def to_root_frame(
    points: np.ndarray, root_position: np.ndarray, root_rotation: np.ndarray
) -> np.ndarray:
    """World points in the root frame, ``R^T (p - o)``.

    Parameters
    ----------
    points : (T, N, 3) float, metres
        World points per frame.
    root_position : (T, 3) float, metres
        The root's world position o per frame.
    root_rotation : (T, 3, 3) float
        The root's world orientation R per frame.

    Returns
    -------
    (T, N, 3) float, metres
        The points in the root frame.
    """
    p = np.asarray(points, dtype=np.float64) - np.asarray(root_position, float)[:, None]
    return p @ np.asarray(root_rotation, float)


def from_root_frame(
    points: np.ndarray, root_position: np.ndarray, root_rotation: np.ndarray
) -> np.ndarray:
    """Root-frame points in the world, ``R p + o`` (the inverse of ``to_root_frame``).

    Parameters
    ----------
    points : (T, N, 3) float, metres
        Root-frame points per frame.
    root_position : (T, 3) float, metres
        The root's world position o per frame.
    root_rotation : (T, 3, 3) float
        The root's world orientation R per frame.

    Returns
    -------
    (T, N, 3) float, metres
        The points in the world.
    """
    p = np.asarray(points, dtype=np.float64) @ np.swapaxes(np.asarray(root_rotation, float), 1, 2)
    return p + np.asarray(root_position, float)[:, None]


def deformation_features(meshes: np.ndarray, faces: np.ndarray, reference: int) -> np.ndarray:
    """Per-frame deformation features: the triangles' rotation logs relative to a frame.

    Parameters
    ----------
    meshes : (T, V, 3) float, metres
        Finite meshes (rigid motion already removed).
    faces : (M, 3) int
        The triangles.
    reference : int
        The frame the rotations are measured from.

    Returns
    -------
    (T, 3 M) float, radians times metres
        ``log R_j sqrt(area_j)`` of every triangle j.
    """
    meshes = np.asarray(meshes, dtype=np.float64)
    ik = MeshIK(meshes[reference], faces, meshes)
    e1 = meshes[reference][faces[:, 1]] - meshes[reference][faces[:, 0]]
    e2 = meshes[reference][faces[:, 2]] - meshes[reference][faces[:, 0]]
    sqrt_area = np.sqrt(0.5 * np.linalg.norm(np.cross(e1, e2), axis=1))
    return (ik.rotation_logs * sqrt_area[:, None]).reshape(len(meshes), -1)


def farthest_poses(features: np.ndarray, k: int, first: int) -> np.ndarray:
    """Farthest-point sampling: k rows, each the farthest from those picked before it.

    Parameters
    ----------
    features : (T, D) float
        One row per frame.
    k : int
        Rows to pick, 1 <= k <= T.
    first : int
        The row picked first.

    Returns
    -------
    (k,) int
        Row indices in the order picked.
    """
    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2 or not 1 <= int(k) <= len(x):
        raise ValueError(f"need 1 <= k <= {len(x)} rows of (T, D) features, got k = {k}")
    picked = [int(first)]
    nearest = np.linalg.norm(x - x[first], axis=1)
    for _ in range(int(k) - 1):
        nxt = int(np.argmax(nearest))
        picked.append(nxt)
        nearest = np.minimum(nearest, np.linalg.norm(x - x[nxt], axis=1))
    return np.array(picked, dtype=np.int64)


def cover_poses(features: list[np.ndarray], k: int, seed: int = 0) -> np.ndarray:
    """k rows that cover the others: the medoids of a k-medoids clustering.

    FasterPAM from a BUILD start (Schubert and Rousseeuw 2021, via ``kmedoids``) under
    Euclidean distance.

    Parameters
    ----------
    features : list of (T, D_b) float
        Blocks, each scaled to unit total variance first so that every block counts alike.
    k : int
        Rows to pick, 1 <= k <= T.
    seed : int
        FasterPAM's seed (its processing order).

    Returns
    -------
    (k,) int
        Row indices, ascending.

    See Also
    --------
    farthest_poses : the paper's extreme poses.
    """
    blocks = [np.asarray(f, dtype=np.float64) for f in features]
    t_count = len(blocks[0]) if blocks else 0
    if not blocks or any(b.ndim != 2 or len(b) != t_count for b in blocks):
        raise ValueError("features must be (T, D) blocks with the same T")
    if not 1 <= int(k) <= t_count:
        raise ValueError(f"need 1 <= k <= {t_count}, got k = {k}")
    scaled = np.hstack([b / max(float(np.sqrt(b.var(axis=0).sum())), 1e-300) for b in blocks])
    if int(k) == t_count:
        return np.arange(t_count)
    distances = cdist(scaled, scaled)
    result = kmedoids.fasterpam(
        distances, int(k), max_iter=100, init="build", random_state=int(seed), n_cpu=1
    )
    return np.sort(np.asarray(result.medoids, dtype=np.int64))


def motion_features(now: np.ndarray, before: np.ndarray, lags_s: np.ndarray) -> np.ndarray:
    """Skeleton motion features: joint positions and their mean velocities over each lag.

    Parameters
    ----------
    now : (N, P, 3) float, metres
        Joints in the root frame.
    before : (N, L, P, 3) float, metres
        The same joints ``lags_s`` before, each in its own root frame.
    lags_s : (L,) float, seconds
        The lags.

    Returns
    -------
    (N, P 3 (L + 1)) float, metres
        Positions, then per lag the velocity times ``MOTION_TIME_S``.
    """
    velocity = (now[:, None] - before) / np.asarray(lags_s, float)[None, :, None, None]
    return np.concatenate(
        [now.reshape(len(now), -1), MOTION_TIME_S * velocity.reshape(len(now), -1)], axis=1
    )


def select_basis(
    vertices: np.ndarray,
    faces: np.ndarray,
    joints: np.ndarray,
    joint_names: tuple[str, ...] | list[str],
    joint_parents: tuple[int, ...] | np.ndarray,
    root_rotation: np.ndarray,
    k: int,
    *,
    frames: np.ndarray | None = None,
    fps: float = 24.0,
    candidates: np.ndarray | None = None,
    history_s: tuple[float, ...] = HISTORY_S,
    selection: str = "cover",
    seed: int = 0,
) -> Basis:
    """Pick k example poses of a mesh sequence (module docstring).

    Parameters
    ----------
    vertices : (T, V, 3) float, metres
        World meshes; frames with NaN are never picked.
    faces : (M, 3) int
        The triangles.
    joints : (T, J, 3) float, metres
        World joint positions.
    joint_names : sequence of str
        J names.
    joint_parents : (J,) int
        Parent of each joint, -1 for the root (exactly one).
    root_rotation : (T, 3, 3) float
        The root's world orientation.
    k : int
        Poses to pick (the paper: 27).
    frames : (T,) int, optional
        Frame numbers (default 0..T-1).
    fps : float, frames per second
        The sequence's frame rate.
    candidates : (T,) bool, optional
        Frames allowed (default: every complete frame).
    history_s : tuple of float, seconds
        Lags before each pose at which to keep the skeleton (``Basis.joint_history``; the rows
        of the sequence are taken as consecutive frames at ``fps``); the ``"cover"`` selection's
        motion features use the same lags.
    selection : str
        ``"cover"`` (k-medoids over deformation and motion; of more than ``COVER_FRAMES``
        usable frames, an even subsample) or ``"extreme"`` (the paper's farthest-point
        sampling).
    seed : int
        The k-medoids seed (``cover_poses``).

    Returns
    -------
    Basis
        The typical pose of those picked first, the others in farthest-point order.

    Raises
    ------
    ClothcapError
        When fewer than k usable frames are left to pick from.

    See Also
    --------
    clothcap.stages.retarget.capture_basis, cover_poses, farthest_poses
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    joints = np.asarray(joints, dtype=np.float64)
    root_rotation = np.asarray(root_rotation, dtype=np.float64)
    parents = np.asarray(joint_parents, dtype=np.int64)
    if vertices.ndim != 3 or vertices.shape[2] != 3:
        raise ValueError(f"vertices must be (T, V, 3), got {vertices.shape}")
    t_count = len(vertices)
    if joints.shape != (t_count, len(joint_names), 3) or parents.shape != (len(joint_names),):
        raise ValueError(
            f"joints must be ({t_count}, {len(joint_names)}, 3) with one parent per joint"
        )
    if root_rotation.shape != (t_count, 3, 3):
        raise ValueError(f"root_rotation must be ({t_count}, 3, 3), got {root_rotation.shape}")
    if not all(np.isfinite(h) and h > 0 for h in history_s):
        raise ValueError(f"history_s must be positive seconds, got {history_s}")
    if selection not in SELECTIONS:
        raise ValueError(f"selection must be one of {SELECTIONS}, got {selection!r}")
    frames = np.arange(t_count) if frames is None else np.asarray(frames, dtype=np.int64)
    ok = np.isfinite(vertices).all(axis=(1, 2)) & np.isfinite(joints).all(axis=(1, 2))
    if candidates is not None:
        ok &= np.asarray(candidates, dtype=bool)
    pool = np.flatnonzero(ok)
    if not 1 <= int(k) <= len(pool):
        raise ClothcapError(
            f"cannot pick {k} basis poses from {len(pool)} usable frames (complete meshes"
            + (" with enough observed vertices)" if candidates is not None else ")")
        )
    root = int(np.flatnonzero(parents == -1)[0]) if (parents == -1).sum() == 1 else -1
    if root < 0:
        raise ValueError("joint_parents must name exactly one root (-1)")
    lags = np.unique([max(1, int(round(s * fps))) for s in history_s]).astype(np.int64)
    if selection == "cover":
        # k-medoids needs all pairwise distances: beyond COVER_FRAMES frames, every s-th one
        # (neighbouring frames of a take are near-duplicates).
        pool = pool[:: -(-len(pool) // COVER_FRAMES)] if len(pool) > COVER_FRAMES else pool
        if len(pool) < int(k):
            raise ClothcapError(f"cannot pick {k} basis poses from {len(pool)} frames")
    local = to_root_frame(vertices[pool], joints[pool, root], root_rotation[pool])
    if selection == "cover":
        # Each frame's joints in its own root frame (the root itself stays at the origin).
        skeleton = to_root_frame(joints, joints[:, root], root_rotation)
        before = skeleton[np.maximum(pool[:, None] - lags[None], 0)]  # (T, L, J, 3)
        motion = motion_features(skeleton[pool], before, lags / float(fps))
        deformation = deformation_features(local, np.asarray(faces), _typical(local))
        keep = cover_poses([deformation, motion], int(k), seed=seed)
        pool, local = pool[keep], local[keep]
    origin = joints[pool, root]
    typical = _typical(local)
    features = deformation_features(local, np.asarray(faces), typical)
    order = farthest_poses(features, int(k), typical)
    chosen = pool[order]
    before = np.maximum(chosen[:, None] - lags[None], 0)  # (k, L) rows
    history = to_root_frame(
        joints[before.ravel()], joints[before.ravel(), root], root_rotation[before.ravel()]
    ).reshape(len(chosen), len(lags), *joints.shape[1:])
    return Basis(
        faces=np.asarray(faces, dtype=np.int64),
        meshes=local[order],
        joint_names=tuple(str(n) for n in joint_names),
        joint_parents=parents,
        joints=to_root_frame(joints[chosen], origin[order], root_rotation[chosen]),
        frames=frames[chosen],
        root_position=origin[order],
        root_rotation=root_rotation[chosen],
        fps=float(fps),
        history_lags=lags,
        joint_history=history,
    )


def _typical(local: np.ndarray) -> int:
    """The most typical of (T, V, 3) root-frame meshes: nearest their mean shape."""
    return int(np.argmin(np.sum((local - local.mean(axis=0)) ** 2, axis=(1, 2))))


# --------------------------------------------------------------------------- files
def save_basis(basis: Basis, path: str | os.PathLike) -> Path:
    """Write ``basis`` to ``path`` (compressed .npz) atomically.

    Parameters
    ----------
    basis : Basis
        The example poses and their skeletons.
    path : str or os.PathLike
        The ``.npz`` file to write.

    Returns
    -------
    Path
        The path written.
    """
    path = Path(path)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(
            tmp,
            format=np.array(BASIS_FORMAT),
            version=np.array(VERSION),
            faces=basis.faces.astype(np.int32),
            meshes_m=basis.meshes,
            joint_names=np.array(basis.joint_names),
            joint_parents=basis.joint_parents.astype(np.int32),
            joints_m=basis.joints,
            frames=basis.frames.astype(np.int64),
            root_position_m=basis.root_position,
            root_rotation=basis.root_rotation,
            fps=np.array(basis.fps),
            **(
                {}
                if basis.joint_history is None
                else dict(history_lags=basis.history_lags, joint_history_m=basis.joint_history)
            ),
        )
    return path


def load_basis(path: str | os.PathLike) -> Basis:
    """Read and validate a basis file.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.npz`` basis file written by ``save_basis``.

    Returns
    -------
    Basis
        The basis (without joint history for files picked before it was kept).

    Raises
    ------
    ClothcapError
        Naming the file and problem when it is unreadable, of another format or version, or
        malformed.
    """
    path = Path(path)
    arrays = _read_npz(path, "basis", BASIS_FORMAT)
    try:
        fields = dict(
            faces=arrays["faces"].astype(np.int64),
            meshes=arrays["meshes_m"].astype(np.float64),
            joint_names=tuple(str(n) for n in arrays["joint_names"]),
            joint_parents=arrays["joint_parents"].astype(np.int64),
            joints=arrays["joints_m"].astype(np.float64),
            frames=arrays["frames"].astype(np.int64),
            root_position=arrays["root_position_m"].astype(np.float64),
            root_rotation=arrays["root_rotation"].astype(np.float64),
            fps=float(arrays["fps"]),
            history_lags=None,
            joint_history=None,
        )
        if "joint_history_m" in arrays:  # optional: bases picked before it was kept lack it
            fields["history_lags"] = arrays["history_lags"].astype(np.int64)
            fields["joint_history"] = arrays["joint_history_m"].astype(np.float64)
    except KeyError as exc:
        raise ClothcapError(f"{path}: malformed basis file (missing {exc})") from None
    except (TypeError, ValueError) as exc:
        raise ClothcapError(f"{path}: malformed basis file ({exc})") from None
    basis = object.__new__(Basis)
    for name, value in fields.items():
        object.__setattr__(basis, name, value)
    problems = _basis_problems(basis)
    if problems:
        raise ClothcapError(f"{path}: malformed basis file ({'; '.join(problems)})")
    return basis


def save_skeleton(motion: Motion, path: str | os.PathLike, frames: np.ndarray) -> Path:
    """Write a skeleton's joint positions per frame (compressed .npz) atomically.

    Parameters
    ----------
    motion : Motion
        One pose per frame of ``frames``.
    path : str or os.PathLike
        The ``.npz`` file to write.
    frames : (T,) int
        The capture frame numbers of the poses.

    Returns
    -------
    Path
        The path written.
    """
    path = Path(path)
    frames = np.asarray(frames, dtype=np.int64)
    if frames.shape != (motion.n_frames,):
        raise ValueError(f"frames must be ({motion.n_frames},), got {frames.shape}")
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez_compressed(
            tmp,
            format=np.array(SKELETON_FORMAT),
            version=np.array(VERSION),
            joint_names=np.array(motion.joint_names),
            positions_m=motion.positions,
            root_rotation=motion.root_rotation,
            frames=frames,
            fps=np.array(motion.fps),
            source=np.array(motion.source),
        )
    return path


def load_skeleton(path: str | os.PathLike) -> tuple[Motion, np.ndarray]:
    """Read a skeleton file written by ``save_skeleton``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` skeleton file.

    Returns
    -------
    motion : Motion
        The poses.
    frames : (T,) int
        Their capture frame numbers.

    Raises
    ------
    ClothcapError
        Naming the file and problem when it is unreadable, of another format or version, its
        joints do not start with ``REQUIRED_JOINTS``, or the frames do not match the poses.
    """
    path = Path(path)
    arrays = _read_npz(path, "skeleton", SKELETON_FORMAT)
    try:
        names = tuple(str(n) for n in arrays["joint_names"])
        frames = arrays["frames"].astype(np.int64)
        motion = Motion(
            joint_names=names,
            positions=arrays["positions_m"].astype(np.float64),
            root_rotation=arrays["root_rotation"].astype(np.float64),
            fps=float(arrays["fps"]),
            source=str(arrays["source"]),
        )
    except KeyError as exc:
        raise ClothcapError(f"{path}: malformed skeleton file (missing {exc})") from None
    except (TypeError, ValueError) as exc:
        raise ClothcapError(f"{path}: malformed skeleton file ({exc})") from None
    if names[: len(REQUIRED_JOINTS)] != REQUIRED_JOINTS or frames.shape != (motion.n_frames,):
        raise ClothcapError(
            f"{path}: malformed skeleton file (joints must start {', '.join(REQUIRED_JOINTS)} "
            "and frames must give one frame number per pose)"
        )
    return motion, frames


# --------------------------------------------------------------------------- helpers
def _read_npz(path: Path, what: str, fmt: str) -> dict:
    arrays = read_npz(path, f"{what} file")
    try:
        if str(arrays["format"]) != fmt:
            raise ClothcapError(f"{path}: format is {str(arrays['format'])!r}, expected {fmt!r}")
        if int(arrays["version"]) != VERSION:
            raise ClothcapError(f"{path}: {what} file version {int(arrays['version'])} unknown")
    except KeyError as exc:
        raise ClothcapError(f"{path}: malformed {what} file (missing {exc})") from None
    return arrays


def _basis_problems(b: Basis) -> list[str]:
    problems = []
    m = b.meshes
    if m.ndim != 3 or m.shape[2] != 3 or len(m) == 0 or not np.isfinite(m).all():
        return [f"meshes must be finite (k, V, 3) with k > 0, got {m.shape}"]
    k, v = m.shape[:2]
    j = len(b.joint_names)
    f = b.faces
    if f.ndim != 2 or f.shape[1] != 3 or len(f) == 0 or f.min() < 0 or f.max() >= v:
        problems.append(f"faces must be (M, 3) vertex ids in [0, {v})")
    if b.joints.shape != (k, j, 3) or not np.isfinite(b.joints).all():
        problems.append(f"joints must be finite ({k}, {j}, 3)")
    p = b.joint_parents
    if p.shape != (j,) or (p == -1).sum() != 1 or np.any((p >= np.arange(j)) | (p < -1)):
        problems.append("joint_parents must give one root (-1) and each joint an earlier parent")
    if b.frames.shape != (k,):
        problems.append(f"frames must be ({k},)")
    if b.root_position.shape != (k, 3) or b.root_rotation.shape != (k, 3, 3):
        problems.append(f"root_position and root_rotation must be ({k}, 3) and ({k}, 3, 3)")
    if not (np.isfinite(b.fps) and b.fps > 0):
        problems.append(f"fps must be positive, got {b.fps}")
    if (b.history_lags is None) != (b.joint_history is None):
        problems.append("history_lags and joint_history must be given together")
    elif b.joint_history is not None:
        lags, h = np.asarray(b.history_lags), np.asarray(b.joint_history)
        if lags.ndim != 1 or len(lags) == 0 or np.any(lags < 1):
            problems.append("history_lags must be (L,) positive frame counts")
        elif h.shape != (k, len(lags), j, 3) or not np.isfinite(h).all():
            problems.append(f"joint_history must be finite ({k}, {len(lags)}, {j}, 3)")
    return problems
