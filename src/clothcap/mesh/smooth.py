"""Flexibility-preserving smoothing (paper section 5.3).

Around each vertex a local region (typically 25 points) is rigidly aligned (Kabsch) to the
previous and next frames; what motion remains after the alignment measures how non-rigidly
the region moves. A Gaussian temporal filter whose width shrinks as that non-rigid motion
grows is then applied to the vertex's aligned positions, so near-rigid cloth is smoothed
heavily and fast folding barely at all (akin to anisotropic diffusion).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from clothcap.mesh.meshing import vertex_adjacency

__all__ = [
    "flexibility_preserving_smooth",
    "neighbourhoods",
    "non_rigidity",
    "smoothing_window",
    "unsmoothed_frames",
]


def smoothing_window(sigma_frames: float) -> int:
    """Frames of the temporal Gaussian's whole window, ``2 ceil(3 sigma) + 1``.

    Parameters
    ----------
    sigma_frames : float
        The Gaussian's width on rigid regions, frames.

    Returns
    -------
    int
        The least length of a run of frames that ``flexibility_preserving_smooth`` smooths
        by default (11 at the default 1.5 frames).
    """
    return 2 * int(np.ceil(3 * sigma_frames)) + 1


def unsmoothed_frames(valid: np.ndarray, min_run_frames: int) -> np.ndarray:
    """The valid frames that smoothing leaves as they are: those in runs of valid frames
    shorter than ``min_run_frames``.

    Parameters
    ----------
    valid : (T,) bool
        Frames that can be smoothed (not skipped).
    min_run_frames : int
        Least run length that is smoothed.

    Returns
    -------
    (k,) int
        Frame indices, increasing.
    """
    valid = np.asarray(valid, dtype=bool)
    edges = np.flatnonzero(np.diff(np.r_[0, valid.astype(np.int8), 0]))
    short = [np.arange(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True)]
    short = [r for r in short if len(r) < min_run_frames]
    return np.concatenate(short).astype(np.int64) if short else np.zeros(0, np.int64)


def neighbourhoods(faces: np.ndarray, rest_vertices: np.ndarray, size: int = 25) -> np.ndarray:
    """The ``size`` vertices nearest each vertex over the mesh, itself first.

    Nearest by edge hops, ties broken by rest-layout distance.

    Parameters
    ----------
    faces : (m, 3) int
        The triangles.
    rest_vertices : (n, 3) float, metres
        The rest layout.
    size : int
        Vertices per neighbourhood, >= 1 (capped at n).

    Returns
    -------
    (n, size) int
        Vertex ids.
    """
    rest = np.asarray(rest_vertices, dtype=np.float64)
    n = len(rest)
    size = min(int(size), n)
    if size < 1:
        raise ValueError("size must be >= 1")
    step = (vertex_adjacency(faces, n) + sp.eye(n)).tocsr()
    reach = sp.eye(n, format="csr")
    hops = sp.csr_matrix((n, n))
    h = 0
    while True:
        grown = (reach @ step).tocsr()
        grown.data[:] = 1.0
        # Newly reached entries get hop count h + 1 (stored +1 so that hop 0 is kept).
        hops = hops + (grown - reach) * (h + 2)
        reach, h = grown, h + 1
        if np.diff(reach.indptr).min() >= size or h > n:
            break
    hops = (hops + sp.eye(n)).tocsr()  # the vertex itself: stored hop 1
    hops.sort_indices()
    row = np.repeat(np.arange(n), np.diff(hops.indptr))
    col = hops.indices
    dist = np.linalg.norm(rest[row] - rest[col], axis=1)
    order = np.lexsort((dist, hops.data, row))
    rank = np.arange(len(order)) - hops.indptr[row[order]]
    pick = order[rank < size]
    return col[pick].reshape(n, size)


def _consecutive(x: np.ndarray, nbr: np.ndarray, measured: np.ndarray, min_measured: float):
    """Align each vertex's neighbourhood in frame t + 1 onto frame t (batched Kabsch) on the
    region's points measured in both frames.

    x : (T, n, 3); nbr : (n, k); measured : (T, n) bool
    returns : rotations (T-1, n, 3, 3) and translations (T-1, n, 3) mapping frame t + 1 to
        frame t (p -> R p + b), and the mean squared residual (T-1, n) of the measured points;
        a region with fewer than ``min_measured`` (fraction) of them takes the nearest
        region's that has enough (the identity and a NaN residual when none has)
    """
    pts = x[:, nbr]  # (T, n, k, 3)
    m = measured[:, nbr]
    both = (m[1:] & m[:-1]).astype(np.float64)  # (T-1, n, k)
    count = both.sum(axis=2)
    known = count >= min_measured * nbr.shape[1]
    w = both / np.maximum(count, 1.0)[..., None]
    src, dst = pts[1:], pts[:-1]
    mean_src = np.einsum("tnk,tnkj->tnj", w, src)
    mean_dst = np.einsum("tnk,tnkj->tnj", w, dst)
    src = src - mean_src[:, :, None]
    dst = dst - mean_dst[:, :, None]
    wsrc = w[..., None] * src
    u, sv, vt = np.linalg.svd(np.swapaxes(wsrc, -1, -2) @ dst)
    d = np.sign(np.linalg.det(u @ vt))
    vt[..., 2, :] *= d[..., None]
    rot = np.swapaxes(u @ vt, -1, -2)  # dst ~ rot @ src
    trans = mean_dst - np.einsum("tnij,tnj->tni", rot, mean_src)
    # Kabsch's residual from its singular values, without moving the k points.
    traced = sv[..., 0] + sv[..., 1] + d * sv[..., 2]
    ss = np.einsum("tnkj,tnkj->tn", wsrc, src) + np.einsum("tnk,tnkj,tnkj->tn", w, dst, dst)
    residual = np.maximum(ss - 2 * traced, 0.0)
    # Too few measured points to tell the region's motion (a fill's own motion is its
    # frame-to-frame error): it moves as the nearest region that has enough.
    _from_nearest_known(known, nbr, rot, trans, residual)
    rot[~known] = np.eye(3)  # nothing measured anywhere near: taken as not moving
    trans[~known] = 0.0
    residual[~known] = np.nan
    return rot, trans, residual


def _from_nearest_known(known, nbr, *arrays) -> None:
    """In place, give each unknown (t, vertex) of ``arrays`` (T-1, n, ...) the values of the
    first known vertex of its region (nearest first), sweep after sweep so that values spread
    into large unknown areas; ``known`` (T-1, n) is updated."""
    while True:
        near = known[:, nbr]  # (T-1, n, k)
        take = ~known & near.any(axis=2)
        if not take.any():
            return
        t, v = np.nonzero(take)
        src = nbr[v, np.argmax(near[t, v], axis=1)]
        for arr in arrays:
            arr[t, v] = arr[t, src]
        known[t, v] = True


def non_rigidity(
    vertices: np.ndarray,
    nbr: np.ndarray,
    measured: np.ndarray | None = None,
    min_measured: float = 1.0,
) -> np.ndarray:
    """RMS motion of each vertex's region left after rigid alignment to the previous and next
    frames, over the region's measured points.

    Parameters
    ----------
    vertices : (T, n, 3) float, metres
        The sequence.
    nbr : (n, k) int
        Each vertex's region, from ``neighbourhoods``.
    measured : (T, n) bool, optional
        Vertex-frames placed from measurements (default all).
    min_measured : float
        Fraction of a region measured in both frames that an alignment needs (default 1:
        wholly measured regions; see ``flexibility_preserving_smooth``).

    Returns
    -------
    (T, n) float, metres per frame
        NaN where neither neighbouring frame has enough measured points; 0 for a single frame.
    """
    x = np.asarray(vertices, dtype=np.float64)
    measured = np.ones(x.shape[:2], bool) if measured is None else np.asarray(measured, bool)
    if measured.shape != x.shape[:2]:
        raise ValueError(f"measured must be {x.shape[:2]}")
    if len(x) < 2:
        return np.zeros(x.shape[:2])
    return _per_frame(_consecutive(x, nbr, measured, min_measured)[2])


def _per_frame(residual: np.ndarray) -> np.ndarray:
    """(T, n) RMS of the known (finite) mean squared residuals (T-1, n) of each frame's pairs
    with its previous and next frames; NaN where neither is known."""
    pad = np.full((1,) + residual.shape[1:], np.nan)
    pairs = np.stack([np.concatenate([residual, pad]), np.concatenate([pad, residual])])
    known = np.isfinite(pairs)
    total = np.where(known, pairs, 0.0).sum(axis=0)
    count = known.sum(axis=0)
    return np.where(count > 0, np.sqrt(total / np.maximum(count, 1)), np.nan)


def flexibility_preserving_smooth(
    vertices: np.ndarray,
    nbr: np.ndarray,
    *,
    sigma_frames: float = 3.0,
    rigidity_scale_m: float = 0.002,
    noise_floor_m: float | None = None,
    valid: np.ndarray | None = None,
    measured: np.ndarray | None = None,
    min_measured: float = 1.0,
    min_run_frames: int | None = None,
) -> np.ndarray:
    """Temporally smooth a mesh sequence, rigid motion heavily and non-rigid motion little.

    Each vertex's region is aligned to the previous and next frames; the aligned frames of a
    window are reached by chaining these transforms, so each vertex's positions are carried
    into one moving reference frame, filtered there with its own width per frame, and carried
    back; near a run's ends the window is cut to the frames the run has.

    Parameters
    ----------
    vertices : (T, n, 3) float, metres
        The sequence.
    nbr : (n, k) int
        Each vertex's region (``neighbourhoods``; the paper uses 25 points).
    sigma_frames : float, frames
        Width of the Gaussian on perfectly rigid regions.
    rigidity_scale_m : float, metres per frame
        A region whose non-rigid motion (above the noise floor) is this large gets half the
        width: sigma / (1 + excess^2 / scale^2) with excess^2 = motion^2 - floor^2.
    noise_floor_m : float, metres per frame, optional
        The non-rigid motion that measurement noise alone causes; by default the 10th
        percentile of the sequence's motion (most cloth moves near-rigidly from one frame to
        the next).
    valid : (T,) bool, optional
        Frames to smooth and to use; runs of valid frames are smoothed apart and invalid
        (skipped) frames are left as they are.
    measured : (T, n) bool, optional
        Vertex-frames placed from measurements (default all; ``process_sequence`` passes the
        vertices with all their markers recovered). Regions are aligned, and their non-rigid
        motion measured, on these points only: a fill's own motion is its frame-to-frame
        error, not the cloth's motion.
    min_measured : float
        Fraction of a region measured in both frames that its alignment needs; a region with
        fewer (mostly fills) moves, and flexes, as the nearest region that has enough: aligned
        on a few points or on fills, the alignment's own jitter would be carried back into the
        result (on the studio sleeve, whose underside is never seen, that left rigid-region
        jitter at 2.3 of 2.4 mm per frame^2). Default 1, wholly measured regions only: the
        measured vertices beside a hole are placed worse (studio sleeve: frame-to-frame error
        1.2-1.4 mm next to it, 0.4 mm four hops away), and a region aligned on them takes
        their error as non-rigid motion (a narrower width) and as its alignment's jitter. At
        0.5 the sleeve's rigid-region jitter fell 2.36 -> 0.95 (seed 1) and 2.01 -> 1.17
        (seed 2) mm per frame^2; at 1, to 0.54 and 0.77 (issue 14).
    min_run_frames : int, optional
        Runs of valid frames shorter than this are left as they are (``unsmoothed_frames``
        lists them); default ``smoothing_window(sigma_frames)``, the Gaussian's whole window
        (11 frames at 1.5). On a clip that short no frame has its whole window and little of
        the cloth moves rigidly for long: whether smoothing helps cannot be told from the data.
        Measured (rigid-region jitter, mm per frame^2, at the stage's settings): the seed-0
        studio drop's first 6 frames (2 falling, 4 folding) 0.33 -> 0.37 and frames 1..5
        0.38 -> 0.58, but 6 frames of the seed-1 drop 0.56 -> 0.16; 11 and 12 frames of the
        seed-1 drop 0.52 -> 0.10.

    Returns
    -------
    (T, n, 3) float, metres
        The smoothed sequence.
    """
    x = np.asarray(vertices, dtype=np.float64)
    nbr = np.asarray(nbr)
    if x.ndim != 3 or x.shape[2] != 3:
        raise ValueError(f"vertices must be (T, n, 3), got {x.shape}")
    t_count, n = x.shape[:2]
    if nbr.ndim != 2 or len(nbr) != n or nbr.min() < 0 or nbr.max() >= n:
        raise ValueError(f"nbr must be ({n}, k) vertex indices")
    if sigma_frames <= 0 or rigidity_scale_m <= 0:
        raise ValueError("sigma_frames and rigidity_scale_m must be > 0")
    if not 0.0 < min_measured <= 1.0:
        raise ValueError("min_measured must be in (0, 1]")
    if min_run_frames is None:
        min_run_frames = smoothing_window(sigma_frames)
    valid = np.ones(t_count, dtype=bool) if valid is None else np.asarray(valid, dtype=bool)
    if valid.shape != (t_count,):
        raise ValueError(f"valid must be ({t_count},)")
    measured = np.ones((t_count, n), bool) if measured is None else np.asarray(measured, bool)
    if measured.shape != (t_count, n):
        raise ValueError(f"measured must be ({t_count}, {n})")
    edges = np.flatnonzero(np.diff(np.r_[0, valid.astype(np.int8), 0]))
    runs = [(a, b) for a, b in zip(edges[::2], edges[1::2], strict=True) if b - a > 1]
    aligned = {a: _consecutive(x[a:b], nbr, measured[a:b], min_measured) for a, b in runs}
    motion = {a: _per_frame(r[2]) for a, r in aligned.items()}
    if noise_floor_m is None:  # from every run, smoothed or not (as mesh.windows pools it)
        pooled = np.concatenate([m.ravel() for m in motion.values()] or [np.zeros(1)])
        pooled = pooled[np.isfinite(pooled)]
        noise_floor_m = float(np.percentile(pooled, 10)) if pooled.size else 0.0
    out = x.copy()
    for a, b in runs:
        if b - a < min_run_frames:
            continue  # too short to smooth (see min_run_frames)
        rot, trans, _ = aligned[a]
        out[a:b] = _smooth_run(
            x[a:b], rot, trans, motion[a], sigma_frames, rigidity_scale_m, noise_floor_m
        )
    return out


def _smooth_run(x, rot, trans, motion, sigma_frames, scale, floor):
    """Smooth one run of valid frames (T >= 2) in each vertex's chained reference frame."""
    t_count, n = x.shape[:2]
    # Nothing measured near enough to show non-rigid motion: the full width.
    excess_sq = np.maximum(np.nan_to_num(motion) ** 2 - floor**2, 0.0)
    sigma = sigma_frames / (1.0 + excess_sq / scale**2)  # (T, n)
    # Per vertex, frame t's coordinates carried into frame 0's: p -> A_t p + c_t.
    acc_r = np.empty((t_count, n, 3, 3))
    acc_t = np.empty((t_count, n, 3))
    acc_r[0] = np.eye(3)
    acc_t[0] = 0.0
    for t in range(1, t_count):
        acc_r[t] = acc_r[t - 1] @ rot[t - 1]
        acc_t[t] = np.einsum("nij,nj->ni", acc_r[t - 1], trans[t - 1]) + acc_t[t - 1]
    z = np.einsum("tnij,tnj->tni", acc_r, x) + acc_t
    half = min(int(np.ceil(3 * sigma_frames)), t_count - 1)
    total = z.copy()
    weight = np.ones((t_count, n))
    # Frame t gathers t + off (and t - off) with the narrowest width of the frames from t to
    # there: a rigid frame next to a fold must not pull the fold's shape in (the chained
    # alignment removes rigid motion only). With frame t's own width alone, the first two
    # (rigid, falling) frames of the studio drop gathered the next frames' folding: their
    # position error grew from 0.15 to 0.43 mm and rigid-region jitter over the 6-frame clip
    # from 0.33 to 0.61 mm per frame^2 (0.37 with this).
    ahead = sigma.copy()  # ahead[t] = min(sigma[t .. t + off])
    behind = sigma.copy()  # behind[t] = min(sigma[t - off .. t])
    for off in range(1, half + 1):
        ahead = np.minimum(ahead[:-1], sigma[off:])
        behind = np.minimum(behind[1:], sigma[:-off])
        g = np.exp(-0.5 * off**2 / ahead**2)  # (T - off, n)
        total[:-off] += g[..., None] * z[off:]
        weight[:-off] += g
        g = np.exp(-0.5 * off**2 / behind**2)
        total[off:] += g[..., None] * z[:-off]
        weight[off:] += g
    smoothed = total / weight[..., None]
    return np.einsum("tnji,tnj->tni", acc_r, smoothed - acc_t)
