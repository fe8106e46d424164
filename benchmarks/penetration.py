"""Benchmark: worst cloth penetration and stretch of the studio scenes over perturbed runs.

    PYTHONPATH=src .venv/bin/python benchmarks/penetration.py [--scene pants] [--frames 120]
        [--runs base jitter threads2 seed1 seed3 step35] [--out DIR]

Cloth simulation is chaotic: floating-point differences between machines change the
trajectory. Each run perturbs the simulation a little:

- ``base``: the studio's simulation (seed 0)
- ``jitter``: the initial cloth moved by a further 1e-9 m (normal, per coordinate)
- ``threads2``: MuJoCo with a 2-thread pool (``mju_threadpool``; on MuJoCo 4.0.1 it gives the
  single thread's trajectory bit for bit)
- ``seedN``: another seed (a 0.05 mm jitter of the initial cloth for the pants)
- ``stepNN``: the requested step NN/10000 s (e.g. ``step35``: 3.5 ms asked, 1/(24*12) s used)
- ``a+b``: both (``seed3+jitter``)

Prints, per run, the worst depth of a cloth vertex (the flex sphere's centre) inside the
body's capsules (exact capsules, and the test's convex meshes) and below the floor, the
largest edge stretch, the frames and vertices where they occur, what is nearest to the worst
vertices, and the simulation's wall and CPU time (MuJoCo runs on one thread: on a loaded
machine the CPU time is the idle machine's wall time). ``--out`` keeps each run's
vertices (npz).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import mujoco
import numpy as np

import clothcap.synth.cloth as cloth_module
import clothcap.synth.pants as pants_module
from clothcap.pattern.design import new_pattern
from clothcap.retarget.bvh import read_bvh
from clothcap.synth.cloth import ClothMotion, edge_strain, penetration_depth


def _segment_depth(points: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Depth (m, > 0 inside) of points (T, V, 3) in capsules a-b (T, 3) of radius r."""
    d = b - a
    t = np.einsum("tvk,tk->tv", points - a[:, None], d) / np.einsum("tk,tk->t", d, d)[:, None]
    near = a[:, None] + np.clip(t, 0, 1)[..., None] * d[:, None]
    return r - np.linalg.norm(points - near, axis=2)


def _perturb(run: str, scene: str = "pants"):
    """Monkeypatches for one run (``a+b``: both), the benchmark's only way in."""
    build, dressed = cloth_module._build, pants_module._dressed_rest
    seed, kwargs = 0, {}
    for part in run.split("+"):
        seed, kwargs = _perturb_one(part, scene, seed, kwargs)

    def undo():
        cloth_module._build, pants_module._dressed_rest = build, dressed

    return seed, kwargs, undo


def _perturb_one(run: str, scene: str, seed: int, kwargs: dict):
    build, dressed = cloth_module._build, pants_module._dressed_rest
    if run == "jitter" and scene != "pants":

        def build_jitter(garment, start, *args, **kw):
            start = start + np.random.default_rng(99).normal(0.0, 1e-9, start.shape)
            return build(garment, start, *args, **kw)

        cloth_module._build = build_jitter
    elif run == "jitter":

        def dressed_jitter(garment, track, legs, seed):
            rest, ring = dressed(garment, track, legs, seed)
            return rest + np.random.default_rng(99).normal(0.0, 1e-9, rest.shape), ring

        pants_module._dressed_rest = dressed_jitter
    elif run.startswith("threads"):
        n = int(run[len("threads") :])

        def build_threads(*args, **kw):
            model, data, used = build(*args, **kw)
            mujoco.mju_threadpool(data, n)
            return model, data, used

        cloth_module._build = build_threads
    elif run.startswith("seed"):
        seed = int(run[len("seed") :])
    elif run.startswith("step"):
        kwargs["timestep"] = int(run[len("step") :]) / 10000
    elif run != "base":
        raise SystemExit(f"unknown run {run!r}")
    return seed, kwargs


def _pants(run: str, n_frames: int):
    seed, kwargs, undo = _perturb(run)
    try:
        pattern = new_pattern(
            "pants",
            seed=0,
            marker_edge_m=pants_module.PANTS_MARKER_EDGE_M,
            **pants_module.PANTS_SIZE_M,
        )
        motion = pants_module.studio_motion(read_bvh(pants_module.default_clip()), n_frames, 24.0)
        t0, c0 = time.perf_counter(), time.process_time()
        cloth = pants_module.simulate_pants(pattern, motion, n_frames, 24.0, seed, **kwargs)
        seconds = (time.perf_counter() - t0, time.process_time() - c0)
    finally:
        undo()
    return pattern, cloth, motion, seconds


def _report_pants(run: str, pattern, cloth: ClothMotion, motion, seconds: tuple) -> dict:
    v = cloth.vertices
    g = pattern.garment
    caps = pants_module.leg_capsules(motion)
    depth = np.stack([_segment_depth(v, a, b, r) for a, b, r in caps.values()])  # (C, T, V)
    names = list(caps)
    leg = depth.max(axis=0)  # (T, V)
    t_leg, v_leg = np.unravel_index(leg.argmax(), leg.shape)
    c_leg = names[int(depth[:, t_leg, v_leg].argmax())]
    floor = (cloth.floor_z or 0.0) - v[:, :, 2]
    t_fl, v_fl = np.unravel_index(floor.argmax(), floor.shape)
    # What else is at the deepest floor vertex: its depth in (or distance off) each capsule.
    near_floor = {n: round(float(depth[i, t_fl, v_fl]) * 1000, 2) for i, n in enumerate(names)}
    mesh_depth = penetration_depth(ClothMotion(v, cloth.obstacles, cloth.fps, None))
    e = cloth_module._edges(g.faces)
    length = np.linalg.norm(v[:, e[:, 0]] - v[:, e[:, 1]], axis=2) / g.marker_edge_m - 1
    stretch = length.max(axis=1)
    per_frame_leg = leg.max(axis=1)
    per_frame_floor = floor.max(axis=1)
    out = {
        "run": run,
        "seconds": round(seconds[0], 1),
        "cpu_seconds": round(seconds[1], 1),
        "leg_mm": round(float(leg.max()) * 1000, 2),
        "leg_mesh_mm": round(float(mesh_depth.max()) * 1000, 2),
        "leg_at": [int(t_leg), int(v_leg), c_leg, round(float(v[t_leg, v_leg, 2]) * 1000, 1)],
        "floor_z_mm": round(float(cloth.floor_z or 0.0) * 1000, 2),
        "floor_mm": round(float(floor.max()) * 1000, 2),
        "floor_at": [int(t_fl), int(v_fl)],
        "floor_vertex_in_capsules_mm": near_floor,
        "stretch": round(float(stretch.max()), 4),
        "stretch_p99": round(float(np.percentile(length, 99)), 4),
        "frames_leg_over_3mm": np.flatnonzero(per_frame_leg > 0.003).tolist(),
        "frames_floor_over_3mm": np.flatnonzero(per_frame_floor > 0.003).tolist(),
        "n_vertex_frames_leg_over_2mm": int((leg > 0.002).sum()),
        "n_vertex_frames_floor_over_2mm": int((floor > 0.002).sum()),
    }
    return out


def _cloth(scene: str, run: str) -> tuple[dict, ClothMotion]:
    params = {"drop": ("sheet", 0.03, 24, cloth_module.simulate_drop)}
    params["sleeve"] = ("tube", 0.02, 48, cloth_module.simulate_sleeve)
    template, edge, n_frames, simulate = params[scene]
    seed, kwargs, undo = _perturb(run, scene)
    try:
        pattern = new_pattern(template, seed=0, marker_edge_m=edge)
        t0 = time.perf_counter()
        motion = simulate(pattern, n_frames=n_frames, seed=seed, **kwargs)
        seconds = time.perf_counter() - t0
    finally:
        undo()
    g = pattern.garment
    depth = penetration_depth(motion)
    stretch = edge_strain(g.rest_vertices, g.faces, motion.vertices, stretch_only=True)
    return {
        "run": run,
        "seconds": round(seconds, 1),
        "depth_mm": round(float(depth.max()) * 1000, 2),
        "depth_frame": int(depth.argmax()),
        "end_depth_mm": round(float(depth[-1]) * 1000, 2),
        "stretch": round(float(stretch.max()), 4),
    }, motion


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", choices=("pants", "drop", "sleeve"), default="pants")
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--runs", nargs="+", default=["base", "jitter", "threads2", "seed1"])
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    for run in args.runs:
        if args.scene == "pants":
            pattern, cloth, motion, seconds = _pants(run, args.frames)
            row = _report_pants(run, pattern, cloth, motion, seconds)
        else:
            row, cloth = _cloth(args.scene, run)
        print(json.dumps(row), flush=True)
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(args.out / f"{args.scene}-{run}.npz", vertices=cloth.vertices)


if __name__ == "__main__":
    main()
