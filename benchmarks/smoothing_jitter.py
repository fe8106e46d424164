"""Where a synthetic capture's rigid-region jitter stays after flexibility-preserving smoothing
(``evaluate_mesh``'s jitter_rigid, issue 14).

    python benchmarks/smoothing_jitter.py CAPTURE [CAPTURE ...]

For each acquired capture with ground truth: the rigid-region jitter (RMS acceleration error,
mm per frame^2, of the truth's most rigid half of the vertex-frames) before and after
smoothing, its split between measured vertices (all their markers recovered) and the others
(fills, vertices missing markers), the share of its square in the worst 5% of vertex-frames,
the smoothing width those rigid vertex-frames get, the measured vertices' frame-to-frame
error by hops to the nearest unmeasured vertex, and the jitter after smoothing with other
``min_measured`` values, with each frame's own width (the rule before the narrowest width on
the way), and with the full width everywhere (the best any choice of width could do). One
JSON line per capture.
"""

from __future__ import annotations

import argparse
import dataclasses
import json

import numpy as np

from clothcap.analysis.evaluate import load_truth
from clothcap.mesh import smooth
from clothcap.mesh.meshing import fully_recovered_vertices, vertex_adjacency
from clothcap.mesh.sequence import MeshParams, process_sequence
from clothcap.store.capture import open_capture
from clothcap.store.results import load_results


def _accel(v: np.ndarray) -> np.ndarray:
    return v[2:] - 2 * v[1:-1] + v[:-2]


def _own_width_run(x, rot, trans, motion, sigma_frames, scale, floor):
    """``smooth._smooth_run`` with each frame gathering its neighbours at its own width."""
    excess_sq = np.maximum(np.nan_to_num(motion) ** 2 - floor**2, 0.0)
    sigma = sigma_frames / (1.0 + excess_sq / scale**2)
    t_count, n = x.shape[:2]
    acc_r = np.empty((t_count, n, 3, 3))
    acc_t = np.empty((t_count, n, 3))
    acc_r[0], acc_t[0] = np.eye(3), 0.0
    for t in range(1, t_count):
        acc_r[t] = acc_r[t - 1] @ rot[t - 1]
        acc_t[t] = np.einsum("nij,nj->ni", acc_r[t - 1], trans[t - 1]) + acc_t[t - 1]
    z = np.einsum("tnij,tnj->tni", acc_r, x) + acc_t
    total, weight = z.copy(), np.ones((t_count, n))
    for off in range(1, min(int(np.ceil(3 * sigma_frames)), t_count - 1) + 1):
        g = np.exp(-0.5 * off**2 / sigma[:-off] ** 2)
        total[:-off] += g[..., None] * z[off:]
        weight[:-off] += g
        g = np.exp(-0.5 * off**2 / sigma[off:] ** 2)
        total[off:] += g[..., None] * z[:-off]
        weight[off:] += g
    return np.einsum("tnji,tnj->tni", acc_r, total / weight[..., None] - acc_t)


def _full_width_run(x, rot, trans, motion, sigma_frames, scale, floor):
    """``smooth._smooth_run`` with every vertex-frame at the full width."""
    return _SMOOTH_RUN(x, rot, trans, np.zeros_like(motion), sigma_frames, scale, floor)


_SMOOTH_RUN = smooth._smooth_run


def capture_figures(root: str) -> dict:
    """The figures above for one acquired capture.

    Parameters
    ----------
    root : str
        The capture's directory (with ``correspond`` results and ``truth``).

    Returns
    -------
    dict
        Named figures, mm and mm per frame^2.
    """
    capture = open_capture(root)
    results = load_results(capture)
    params = MeshParams()
    truth = load_truth(capture)
    index = {int(f): i for i, f in enumerate(truth["frames"])}
    frames = sorted(results)
    true_v = truth["vertices"][[index[f] for f in frames]]
    ids = [results[f].marker_ids for f in frames]
    pts = [results[f].points for f in frames]
    g = capture.pattern.garment
    unsmoothed = dataclasses.replace(params, smooth=False)
    x = process_sequence(capture.pattern, ids, pts, params=unsmoothed).vertices
    measured = fully_recovered_vertices(g.faces, g.n_vertices, ids, pts)
    nbr = smooth.neighbourhoods(g.faces, g.rest_vertices, params.neighbourhood_size)
    valid = np.isfinite(x).all(axis=(1, 2))
    rigidity = smooth.non_rigidity(true_v, smooth.neighbourhoods(g.faces, g.rest_vertices))
    rigid = rigidity[1:-1] <= np.quantile(rigidity[1:-1], 0.5)
    ok = np.isfinite(x).all(axis=2)
    rigid &= ok[1:-1] & ok[:-2] & ok[2:]

    def err(v):
        return np.linalg.norm(_accel(v) - _accel(true_v), axis=2)

    def rms(e, mask=rigid):
        return round(1000 * float(np.sqrt(np.mean(e[mask] ** 2))), 3)

    def smoothed(min_measured=params.min_measured, run=None):
        smooth._smooth_run = run or _SMOOTH_RUN
        try:
            return smooth.flexibility_preserving_smooth(
                x,
                nbr,
                sigma_frames=params.sigma_frames,
                rigidity_scale_m=params.rigidity_scale_m,
                valid=valid,
                measured=measured,
                min_measured=min_measured,
                min_run_frames=params.smooth_min_run,
            )
        finally:
            smooth._smooth_run = _SMOOTH_RUN

    before, after = err(x), err(smoothed())
    worst = np.sort(after[rigid] ** 2)[::-1]
    inner = measured[1:-1]
    # The width each rigid vertex-frame gets from its own motion (before the narrowest rule).
    motion = smooth.non_rigidity(x, nbr, measured, params.min_measured)
    floor = np.percentile(motion[np.isfinite(motion)], 10)
    excess_sq = np.maximum(np.nan_to_num(motion) ** 2 - floor**2, 0.0)
    width = (params.sigma_frames / (1.0 + excess_sq / params.rigidity_scale_m**2))[1:-1][rigid]
    # Hops from each measured vertex-frame to the nearest unmeasured vertex of its frame.
    step = (vertex_adjacency(g.faces, g.n_vertices) > 0).astype(np.int8)
    hops = np.where(measured, 99, 0)
    reach = ~measured
    for h in range(1, 5):
        reach = reach | ((step @ reach.T.astype(np.int8)).T > 0)
        hops[reach & (hops == 99)] = h
    step_err = 1000 * np.linalg.norm(np.diff(x, axis=0) - np.diff(true_v, axis=0), axis=2)
    return {
        "capture": root,
        "jitter_rigid_before": rms(before),
        "jitter_rigid_after": rms(after),
        "measured_share_of_rigid": round(float(inner[rigid].mean()), 3),
        "after_measured": rms(after, rigid & inner),
        "after_not_measured": rms(after, rigid & ~inner),
        "after_share_in_worst_5pc": round(float(worst[: len(worst) // 20].sum() / worst.sum()), 3),
        "rigid_width_median": round(float(np.median(width)), 3),
        "rigid_width_below_half_share": round(float(np.mean(width < 0.5 * params.sigma_frames)), 3),
        "measured_step_error_by_hops_mm": {
            str(h): round(float(np.sqrt(np.mean(step_err[(hops == h)[1:]] ** 2))), 2)
            for h in (1, 2, 3, 4, 99)
        },
        "after_min_measured": {str(m): rms(err(smoothed(m))) for m in (0.5, 0.75, 0.9, 1.0)},
        "after_own_width": rms(err(smoothed(run=_own_width_run))),
        "after_full_width": rms(err(smoothed(run=_full_width_run))),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("captures", nargs="+", help="acquired synthetic captures")
    for root in parser.parse_args().captures:
        print(json.dumps(capture_figures(root)), flush=True)


if __name__ == "__main__":
    main()
