"""Benchmark: the studio retargeting test's figures on perturbed pants simulations.

    .venv/bin/python benchmarks/retarget_perturbed.py RUN.npz [...]

Each file holds ``vertices`` (T, V, 3) of the studio clip simulated with a perturbation
(``benchmarks/penetration.py --out``). For each it prints the held-out RMSE (mm) of
tests/test_retarget.py's studio test: the cover basis with the pose prior, the extreme poses
with the prior, the paper's (extreme poses, MeshIK alone), and the nearest-pose placement,
so that the test's thresholds can be checked on trajectories other than the cached one.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from clothcap.pattern.design import new_pattern
from clothcap.retarget.basis import LEG_PARENTS, from_root_frame, select_basis, to_root_frame
from clothcap.retarget.bvh import REQUIRED_JOINTS, read_bvh
from clothcap.retarget.retarget import POSE_PRIOR, Retargeter, retarget
from clothcap.synth.pants import PANTS_MARKER_EDGE_M, PANTS_SIZE_M, default_clip, studio_motion


def _rmse_mm(a, b) -> float:
    return 1000 * float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def _studio_basis(pattern, vertices, skeleton, selection="cover"):
    """27 basis poses of the simulated pants, as the studio retarget test picks them."""
    return select_basis(
        vertices, pattern.garment.faces, skeleton.positions[:, :7], REQUIRED_JOINTS,
        LEG_PARENTS, skeleton.root_rotation, 27, selection=selection,
    )  # fmt: skip


def _figures(pattern, truth, skeleton) -> dict:
    basis = _studio_basis(pattern, truth, skeleton)
    extreme = _studio_basis(pattern, truth, skeleton, "extreme")

    def held_out(b, prior):
        solve = ~np.isin(np.arange(len(truth)), b.frames)
        result = retarget(
            b,
            skeleton.positions[:, :7],
            skeleton.root_rotation,
            fps=24,
            solve_frames=solve,
            retargeter=Retargeter(b, pose_prior=prior),
        )
        return _rmse_mm(result.vertices, truth[solve])

    rows = np.flatnonzero(~np.isin(np.arange(len(truth)), extreme.frames))
    local = to_root_frame(
        skeleton.positions[rows, :7], skeleton.positions[rows, 0], skeleton.root_rotation[rows]
    )
    near = np.argmin(np.linalg.norm(local[:, None] - extreme.joints[None], axis=3).sum(axis=2), 1)
    placed = from_root_frame(
        extreme.meshes[near], skeleton.positions[rows, 0], skeleton.root_rotation[rows]
    )
    out = {
        "cover_prior": held_out(basis, POSE_PRIOR),
        "extreme_prior": held_out(extreme, POSE_PRIOR),
        "paper": held_out(extreme, 0.0),
        "placed": _rmse_mm(placed, truth[rows]),
    }
    return {k: round(float(v), 2) for k, v in out.items()}


def main() -> None:
    pattern = new_pattern("pants", seed=0, marker_edge_m=PANTS_MARKER_EDGE_M, **PANTS_SIZE_M)
    skeleton = studio_motion(read_bvh(default_clip()), 120, 24.0)
    for name in sys.argv[1:]:
        with np.load(name) as z:
            truth = z["vertices"]
        row = {"run": Path(name).stem, **_figures(pattern, truth, skeleton)}
        c, e, p = row["cover_prior"], row["extreme_prior"], row["paper"]
        row["test_holds"] = bool(
            p < 0.5 * row["placed"] and c < 0.8 * p and c < 0.9 * e and c < 18.0
        )
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
