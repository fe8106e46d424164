"""The retarget stage: a capture's basis and skeleton read from its folder, a BVH clip
retargeted onto the basis and exported (paper section 6.2).

The algorithm is ``clothcap.retarget`` (``select_basis``, ``Retargeter``, ``retarget``); this
module reads and writes the capture folder around it: ``mesh/meshes.npz`` and the skeleton
(``truth/skeleton.npz`` of a synthetic capture, or a BVH clip recorded with the footage) in,
``retarget/basis.npz`` and the exported clip out (docs/formats.md).
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.export import export_mesh_sequence, format_key
from clothcap.mesh import load_mesh_sequence
from clothcap.progress import Progress
from clothcap.retarget.basis import LEG_PARENTS, Basis, load_basis, load_skeleton, select_basis
from clothcap.retarget.bvh import REQUIRED_JOINTS, Motion, read_bvh, resample
from clothcap.retarget.retarget import POSE_PRIOR, Retargeter, RetargetResult, retarget_motion
from clothcap.stages.defaults import (
    BASIS_MIN_OBSERVED,
    BASIS_POSES,
    BASIS_SEED,
    BASIS_SELECTION,
    SKELETON_OFFSET,
)
from clothcap.store.capture import Capture

__all__ = [
    "basis_path",
    "basis_retargeter",
    "capture_basis",
    "capture_skeleton",
    "retarget_capture",
]


def basis_path(root: str | os.PathLike) -> Path:
    """Where a capture's basis is kept.

    Parameters
    ----------
    root : str or path
        The capture folder.

    Returns
    -------
    Path
        ``CAPTURE/retarget/basis.npz``.
    """
    return Path(root) / "retarget" / "basis.npz"


def capture_skeleton(
    capture: Capture,
    bvh: str | os.PathLike | None = None,
    *,
    unit: float | str = "auto",
    offset: int = SKELETON_OFFSET,
) -> Motion:
    """The skeleton pose at every frame of a capture, resampled to its frame rate.

    Parameters
    ----------
    capture : Capture
    bvh : str or path, optional
        A BVH clip recorded with the capture, its first frame at the capture's first frame
        plus ``offset`` frames; None reads ``truth/skeleton.npz`` (synthetic captures).
    unit : float or str
        The BVH's unit (``read_bvh``).
    offset : int
        Frames of the clip before the capture's first frame.

    Returns
    -------
    Motion
        One pose per capture frame (``capture.info.frames``).

    Raises
    ------
    ClothcapError
        When the capture has no skeleton and none is given, the skeleton file lacks poses of some
        frames, or the motion clip does not cover the capture's frames from the offset.
    """
    info = capture.info
    if bvh is None:
        path = Path(capture.root) / "truth" / "skeleton.npz"
        if not path.exists():
            raise ClothcapError(
                f"{path}: no skeleton; give the motion capture recorded with the footage "
                "(--skeleton FILE.bvh)"
            )
        motion, frames = load_skeleton(path)
        where = {int(f): i for i, f in enumerate(frames)}
        missing = [f for f in info.frames if f not in where]
        if missing:
            raise ClothcapError(f"{path}: no skeleton pose for frames {missing[:5]}...")
        rows = [where[f] for f in info.frames]
    else:
        motion = resample(read_bvh(bvh, unit=unit), info.fps)
        rows = list(range(int(offset), int(offset) + info.n_frames))
        if rows[0] < 0 or rows[-1] >= motion.n_frames:
            raise ClothcapError(
                f"{bvh}: {motion.n_frames} frames at {info.fps:g} fps do not cover the "
                f"capture's {info.n_frames} frames from offset {offset}"
            )
    return dataclasses.replace(
        motion, positions=motion.positions[rows], root_rotation=motion.root_rotation[rows]
    )


def capture_basis(
    capture: Capture,
    k: int = BASIS_POSES,
    *,
    skeleton: Motion | None = None,
    min_observed: float = BASIS_MIN_OBSERVED,
    mesh_file: str | os.PathLike | None = None,
    selection: str = BASIS_SELECTION,
    seed: int = BASIS_SEED,
) -> Basis:
    """Pick ``k`` example poses of a capture's mesh sequence (``mesh/meshes.npz``).

    Parameters
    ----------
    capture : Capture
    k : int
        Basis poses to pick.
    skeleton : Motion, optional
        One pose per capture frame (default ``capture_skeleton(capture)``).
    min_observed : float in [0, 1]
        The least fraction of observed vertices a frame needs.
    mesh_file : str or path, optional
        The mesh sequence (default ``CAPTURE/mesh/meshes.npz``).
    selection, seed
        As ``select_basis``'s (``"extreme"``: the paper's).

    Returns
    -------
    Basis
        Of the ``REQUIRED_JOINTS`` skeleton.

    Raises
    ------
    ClothcapError
        When the capture has no mesh sequence (or one of another length), ``min_observed`` is
        outside [0, 1], or the skeleton's poses do not match the capture's frames.
    """
    path = Path(mesh_file) if mesh_file is not None else Path(capture.root) / "mesh/meshes.npz"
    if not path.exists():
        raise ClothcapError(f"{path}: no mesh sequence; run 'clothcap mesh {capture.root}' first")
    seq = load_mesh_sequence(path)
    info = capture.info
    if seq.n_frames != info.n_frames:
        raise ClothcapError(f"{path}: {seq.n_frames} frames, the capture has {info.n_frames}")
    if not 0.0 <= float(min_observed) <= 1.0:
        raise ClothcapError(f"min_observed must be in [0, 1], got {min_observed}")
    skeleton = capture_skeleton(capture) if skeleton is None else skeleton
    if skeleton.n_frames != info.n_frames:
        raise ClothcapError(
            f"{skeleton.source}: {skeleton.n_frames} poses, the capture has {info.n_frames} frames"
        )
    j = len(REQUIRED_JOINTS)
    return select_basis(
        seq.vertices,
        seq.faces,
        skeleton.positions[:, :j],
        REQUIRED_JOINTS,
        LEG_PARENTS,
        skeleton.root_rotation,
        k,
        frames=np.asarray(list(info.frames)),
        fps=info.fps,
        candidates=seq.observed.mean(axis=1) >= float(min_observed),
        selection=selection,
        seed=seed,
    )


def retarget_capture(
    capture: Capture,
    bvh: str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    fmt: str = "usd",
    unit: float | str = "auto",
    fps: float | None = None,
    basis_file: str | os.PathLike | None = None,
    progress: Progress | None = None,
    pose_prior: float = POSE_PRIOR,
) -> tuple[Path, RetargetResult]:
    """Animate a capture's basis with a BVH clip and export the mesh sequence.

    Parameters
    ----------
    capture : Capture
        With ``retarget/basis.npz`` (``clothcap retarget basis``).
    bvh : str or path
        The clip (``read_bvh``), resampled to ``fps``.
    out_dir : str or path
        Folder for ``CLIP.EXT`` (for obj/ply a folder ``CLIP/``).
    fmt : str
        Export format (``clothcap.export.FORMATS``).
    unit : float or str
        The clip's length unit (``read_bvh``).
    fps : float, optional
        Frames per second of the result (default: the capture's).
    basis_file : str or path, optional
        The basis (default ``basis_path(capture.root)``).
    progress : Progress, optional
        Told of each frame retargeted (``clothcap.progress``).
    pose_prior : float
        The pose-space prior's weight (``Retargeter``; 0: the paper's MeshIK).

    Returns
    -------
    (Path, RetargetResult)
        The path written and the retargeted garment.

    Raises
    ------
    ClothcapError
        When the capture has no basis (``clothcap retarget basis`` makes it).
    """
    key = format_key(fmt)
    path = Path(basis_file) if basis_file is not None else basis_path(capture.root)
    if not path.exists():
        raise ClothcapError(f"{path}: no basis; run 'clothcap retarget basis {capture.root}' first")
    basis = load_basis(path)
    rt = basis_retargeter(basis, path, pose_prior)
    motion = resample(read_bvh(bvh, unit=unit), basis.fps if fps is None else fps)
    result = retarget_motion(basis, motion, progress=progress, retargeter=rt)
    stem = Path(bvh).stem
    out = Path(out_dir) / (stem if key in ("obj", "ply") else f"{stem}.{key}")
    name = "cloth_" + "".join(c if c.isalnum() or c == "_" else "_" for c in stem)
    written = export_mesh_sequence(
        out, key, result.vertices, result.faces, result.fps, None, name=name
    )
    return written, result


def basis_retargeter(basis: Basis, path: str | os.PathLike, pose_prior: float) -> Retargeter:
    """The Retargeter of a basis read from a file, refused with a one-line error naming the
    file when the pose prior needs a skeleton history the basis lacks.

    Parameters
    ----------
    basis : Basis
    path : str or path
        The file ``basis`` was read from (for the message).
    pose_prior : float
        The pose-space prior's weight (0: the paper's MeshIK).

    Returns
    -------
    Retargeter

    Raises
    ------
    ClothcapError
        When the pose prior is asked for but the basis has no skeleton history.
    """
    if pose_prior > 0 and basis.joint_history is None:
        raise ClothcapError(
            f"{path}: the basis has no skeleton history for the pose prior; pick it again "
            "('clothcap retarget basis') or use --pose-prior 0 (the paper's MeshIK)"
        )
    return Retargeter(basis, pose_prior=pose_prior)
