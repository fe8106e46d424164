"""Benchmark: per-frame mesh-processing time (meshing, hole filling, smoothing).

    .venv/bin/python benchmarks/bench_mesh.py [--frames 24] [--markers 858 3000] [--accuracy]

A sheet draping over a cylinder (analytic ground truth) with about 22% of the markers hidden
per frame (the paper's average) by moving discs and 1 mm marker noise. Prints the median
per-frame time of each stage (wall clock and process CPU) and the fill error. ``--accuracy``
also prints the issue's target figures on the scenes of tests/test_mesh.py.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from clothcap.bench.shapes import (
    bend_tube,
    drape_sheet,
    occlude,
    rigid_and_waving_sheet,
    rmse_mm,
)
from clothcap.mesh import (
    MeshParams,
    fill_sequence,
    flexibility_preserving_smooth,
    neighbourhoods,
    process_sequence,
)
from clothcap.pattern import new_pattern
from clothcap.progress import RecordedProgress


def run(markers: int, frames: int, seed: int = 0) -> None:
    edge = 0.03 * np.sqrt(858 / markers)
    pattern = new_pattern("sheet", width_m=0.6, height_m=0.57, marker_edge_m=edge)
    g = pattern.garment
    rest = g.rest_vertices
    truth = np.stack([drape_sheet(rest, a) for a in np.radians(np.linspace(20, 140, frames))])
    centres = truth[:, g.faces].mean(axis=2)
    rest_c = rest[g.faces].mean(axis=1)
    rng = np.random.default_rng(seed)
    ids, pts = [], []
    for t in range(frames):
        hidden = np.zeros(len(rest_c), dtype=bool)
        while hidden.mean() < 0.22:
            centre = rest_c[rng.integers(len(rest_c))]
            hidden |= np.linalg.norm(rest_c - centre, axis=1) < rng.uniform(0.04, 0.1)
        i = np.flatnonzero(~hidden)
        ids.append(i)
        pts.append(centres[t, i] + rng.normal(0, 0.001, (len(i), 3)))
    phases = RecordedProgress()
    t0 = (time.perf_counter(), time.process_time())
    seq = process_sequence(pattern, ids, pts, params=MeshParams(), progress=phases)
    prev = t0
    per_stage: dict[str, list[tuple[float, float]]] = {}
    for phase, _, wall, cpu in phases.records:
        stage = phase.removeprefix("mesh: ")
        per_stage.setdefault(stage, []).append((wall - prev[0], cpu - prev[1]))
        prev = (wall, cpu)
    print(f"sheet, {g.n_markers} markers, {g.n_vertices} vertices, {frames} frames")
    total_wall = np.zeros(frames)
    total_cpu = np.zeros(frames)
    for stage, times in per_stage.items():
        arr = np.array(times)
        if len(arr) == 1:  # smoothing reports once for the whole sequence
            arr = np.repeat(arr / frames, frames, axis=0)
        total_wall += arr[:, 0]
        total_cpu += arr[:, 1]
        wall, cpu = 1000 * np.median(arr, axis=0)
        print(f"  {stage:14s} median {wall:7.1f} ms wall  {cpu:7.1f} ms cpu")
    wall, cpu = 1000 * np.median(total_wall), 1000 * np.median(total_cpu)
    print(f"  {'per frame':14s} median {wall:7.1f} ms wall  {cpu:7.1f} ms cpu")
    holes = ~seq.observed
    err = np.linalg.norm(seq.vertices - truth, axis=2)
    seen_mm = 1000 * np.sqrt(np.mean(err[~holes] ** 2))
    filled_mm = 1000 * np.sqrt(np.mean(err[holes] ** 2))
    print(
        f"  unobserved {holes.mean():.1%}; RMSE observed {seen_mm:.2f} mm,"
        f" filled {filled_mm:.2f} mm"
    )


def accuracy() -> None:
    """The target figures, on the same scenes (and seeds) as tests/test_mesh.py."""
    tube = new_pattern("tube", circumference_m=0.3, length_m=0.5, marker_edge_m=0.02)
    g = tube.garment
    truth = np.stack([bend_tube(g.rest_vertices, a) for a in np.radians(np.linspace(0, 100, 16))])
    observed = occlude(g.rest_vertices, 1, 16, 0.07, z_band=(0.18, 0.32))
    x = np.where(observed[..., None], truth, np.nan)
    holes = ~observed
    lin, _, _ = fill_sequence(g, x, observed, meshik_passes=0, n_examples=6)
    filled, _, _ = fill_sequence(g, x, observed, n_examples=6)
    linear, meshik = rmse_mm(lin[holes], truth[holes]), rmse_mm(filled[holes], truth[holes])
    print(f"bending sleeve, holes on the elbow, {1 - observed.mean():.1%} unobserved:")
    print(f"  fill_rmse_mm_linear {linear:.3f}  fill_rmse_mm_meshik {meshik:.3f}")

    sheet = new_pattern("sheet", width_m=0.6, height_m=0.57, marker_edge_m=0.03)
    g = sheet.garment
    rest = g.rest_vertices
    truth = np.stack([drape_sheet(rest, a) for a in np.radians(np.linspace(20, 140, 12))])
    observed = occlude(rest, seed=3, count=12, radius_m=0.1)
    d = np.linalg.norm(rest[:, :2] - [0.05, 0.0], axis=1)
    observed[6] = d > np.quantile(d, 0.70)
    x = np.where(observed[..., None], truth, np.nan)
    hidden = ~observed[6]
    lin, _, _ = fill_sequence(g, x, observed, meshik_passes=0)
    filled, _, _ = fill_sequence(g, x, observed, n_examples=6)
    print(f"draped sheet, frame with {hidden.mean():.1%} unobserved:")
    print(
        f"  fill_rmse_mm_linear {rmse_mm(lin[6, hidden], truth[6, hidden]):.3f}"
        f"  fill_rmse_mm_meshik {rmse_mm(filled[6, hidden], truth[6, hidden]):.3f}"
    )

    truth, rigid, flexible = rigid_and_waving_sheet(sheet, 30)
    noisy = truth + np.random.default_rng(0).normal(0.0, 0.001, truth.shape)
    smoothed = flexibility_preserving_smooth(noisy, neighbourhoods(g.faces, rest))
    print("smoothing, 1 mm noise:")
    for name, sel in (("rigid", rigid), ("flexible", flexible)):
        print(
            f"  {name:8s} RMSE noisy {rmse_mm(noisy[:, sel], truth[:, sel]):.3f} mm"
            f"  smoothed {rmse_mm(smoothed[:, sel], truth[:, sel]):.3f} mm"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=24)
    parser.add_argument("--markers", type=int, nargs="+", default=[858, 3000])
    parser.add_argument("--accuracy", action="store_true")
    args = parser.parse_args()
    if args.accuracy:
        accuracy()
    for m in args.markers:
        run(m, args.frames)


if __name__ == "__main__":
    main()
