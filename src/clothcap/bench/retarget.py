"""The retargeting benchmark (``clothcap bench retarget``): milliseconds per retargeted frame
of the studio's pants on one core, against the paper's 5-10 s (section 6.2)."""

from __future__ import annotations

import os
import resource
import time

import numpy as np
from threadpoolctl import threadpool_limits

from clothcap.bench.defaults import RETARGET_FRAMES, RETARGET_POSES
from clothcap.retarget.basis import LEG_PARENTS, load_basis, select_basis
from clothcap.retarget.bvh import REQUIRED_JOINTS
from clothcap.retarget.retarget import POSE_PRIOR, Retargeter, retarget
from clothcap.stages.retarget import basis_path, capture_skeleton
from clothcap.store.capture import open_capture
from clothcap.synth.pants import simulated_pants

__all__ = ["bench_retarget"]


def bench_retarget(
    cache: str | os.PathLike,
    *,
    capture: str | os.PathLike | None = None,
    n_frames: int = RETARGET_FRAMES,
    n_poses: int = RETARGET_POSES,
    pose_prior: float = POSE_PRIOR,
) -> dict:
    """Milliseconds per retargeted frame (median) for the pants, on one core.

    Parameters
    ----------
    cache : str or path
        Folder for the studio's pants simulation (made once).
    capture : str or path, optional
        A capture with ``retarget/basis.npz`` and a skeleton; by default the studio's pants
        simulation (made once under ``cache``) with ``n_poses`` basis poses picked from the
        simulated cloth (the timing does not depend on where the poses came from).
    n_frames : int
        Frames to retarget (those not in the basis, in order).
    n_poses : int
        Basis poses picked from the simulation (without ``capture``).
    pose_prior : float
        The pose-space prior's weight (``Retargeter``; 0: the paper's MeshIK).

    Returns
    -------
    dict
        ``ms_per_frame_median``, ``ms_per_frame_p90``, ``setup_s`` (proxies, MeshIK and its
        factorisation), ``n_vertices``, ``n_markers``, ``n_poses``, ``frames``, ``rmse_mm``
        (against the simulated cloth, when known), ``paper_s_per_frame``, ``pose_prior`` and
        ``peak_rss_mb``.
    """
    j = len(REQUIRED_JOINTS)
    truth = None
    if capture is not None:
        cap = open_capture(capture, check_footage=False)
        basis = load_basis(basis_path(cap.root))
        skeleton = capture_skeleton(cap)
        frames = np.asarray(list(cap.info.frames))
        rows = np.flatnonzero(~np.isin(frames, basis.frames))[: int(n_frames)]
    else:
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
