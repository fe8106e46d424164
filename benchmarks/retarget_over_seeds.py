"""The studio retargeting test's figures over simulation seeds: the spread its bounds must
hold on (tests/test_retarget.py::test_pose_prior_and_cover_basis_retarget_the_studio_motion_
closer_than_the_paper, issue 14).

    python benchmarks/retarget_over_seeds.py [SEED ...] [--cache DIR] [--trajectory NPZ ...]

For each seed: the studio's 120-frame pants walk (``simulated_pants``), a 27-pose basis of
it (``cover`` and the paper's ``extreme``), and the held-out RMSE in mm of the paper's method
(extreme poses, MeshIK alone), the extreme poses with the pose prior, the cover basis with
the prior (the default), and each frame's nearest basis pose placed by the root. One JSON
line per seed. ``--trajectory`` takes instead the seed-0 walk simulated with another
perturbation (``vertices`` (T, V, 3) of ``benchmarks/penetration.py --out``: a jitter, a step).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from clothcap.pattern.design import new_pattern
from clothcap.retarget.basis import LEG_PARENTS, from_root_frame, select_basis, to_root_frame
from clothcap.retarget.bvh import REQUIRED_JOINTS, read_bvh
from clothcap.retarget.retarget import POSE_PRIOR, Retargeter, retarget
from clothcap.synth.pants import (
    PANTS_MARKER_EDGE_M,
    PANTS_SIZE_M,
    default_clip,
    simulated_pants,
    studio_motion,
)


def _rmse_mm(a: np.ndarray, b: np.ndarray) -> float:
    return 1000 * float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def figures(pattern, truth: np.ndarray, skeleton) -> dict:
    """The four held-out RMSEs (mm) and their ratios on one simulated walk ``truth``
    (T, V, 3) metres of ``pattern``'s pants on ``skeleton``."""
    joints = skeleton.positions[:, :7]

    def basis(selection: str):
        return select_basis(
            truth, pattern.garment.faces, joints, REQUIRED_JOINTS, LEG_PARENTS,
            skeleton.root_rotation, 27, selection=selection,
        )  # fmt: skip

    def held_out(b, prior: float) -> float:
        solve = ~np.isin(np.arange(len(truth)), b.frames)
        result = retarget(
            b, joints, skeleton.root_rotation, fps=24, solve_frames=solve,
            retargeter=Retargeter(b, pose_prior=prior),
        )  # fmt: skip
        return _rmse_mm(result.vertices, truth[solve])

    cover, extreme = basis("cover"), basis("extreme")
    rows = np.flatnonzero(~np.isin(np.arange(len(truth)), extreme.frames))
    local = to_root_frame(joints[rows], skeleton.positions[rows, 0], skeleton.root_rotation[rows])
    near = np.argmin(np.linalg.norm(local[:, None] - extreme.joints[None], axis=3).sum(axis=2), 1)
    placed = from_root_frame(
        extreme.meshes[near], skeleton.positions[rows, 0], skeleton.root_rotation[rows]
    )
    out = {
        "paper_mm": held_out(extreme, 0.0),
        "extreme_prior_mm": held_out(extreme, POSE_PRIOR),
        "cover_prior_mm": held_out(cover, POSE_PRIOR),
        "placed_mm": _rmse_mm(placed, truth[rows]),
    }
    out["paper_over_placed"] = out["paper_mm"] / out["placed_mm"]
    out["cover_over_paper"] = out["cover_prior_mm"] / out["paper_mm"]
    out["cover_over_extreme_prior"] = out["cover_prior_mm"] / out["extreme_prior_mm"]
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("seeds", nargs="*", type=int, default=[0, 1, 2, 3, 4])
    parser.add_argument("--cache", type=Path, default=None, help="simulation cache folder")
    parser.add_argument("--trajectory", type=Path, action="append", default=[])
    args = parser.parse_args(argv)
    with threadpool_limits(1):  # MeshIK's small solves: BLAS threads only cost here
        if args.trajectory:
            pattern = new_pattern(
                "pants", seed=0, marker_edge_m=PANTS_MARKER_EDGE_M, **PANTS_SIZE_M
            )
            skeleton = studio_motion(read_bvh(default_clip()), 120, 24.0)
            for path in args.trajectory:
                with np.load(path) as z:
                    row = {"run": path.stem, **figures(pattern, z["vertices"], skeleton)}
                print(json.dumps(row), flush=True)
            return
        for seed in args.seeds:
            start = time.perf_counter()
            pattern, cloth, skeleton = simulated_pants(args.cache, seed=seed)
            row = {"seed": seed, **figures(pattern, cloth.vertices, skeleton)}
            print(json.dumps(row | {"seconds": time.perf_counter() - start}), flush=True)


if __name__ == "__main__":
    main()
