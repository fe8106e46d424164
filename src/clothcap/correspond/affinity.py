"""Affinities between image markers and pattern markers, and the threshold rule (section 4.1).

    a_ij = c_ij * s_ij * prod_{l in N_j} max_{k in n_i} c_kl

with c the colour affinity, s in {0, 1} the strain constraint, n_i the image neighbours of
image marker i and N_j the parametric neighbours of pattern marker j. At iteration N the
product runs over the N best-supported parametric neighbours (the N observed neighbours of
section 3.1; N = 0 is colour and strain alone). A correspondence is declared when exactly one
affinity of image marker i is above ``10^(-5 (N + 1))``.
"""

from __future__ import annotations

import numpy as np

from clothcap.correspond.colour_model import ColourCandidates

#: The paper's threshold base: the threshold is ``THRESHOLD_BASE ** (N + 1)``.
THRESHOLD_BASE = 1e-5


def match_threshold(n_neighbours: int, base: float = THRESHOLD_BASE) -> float:
    """The affinity threshold ``base^(N + 1)`` for N neighbours (paper: 10^(-5(N+1))).

    Parameters
    ----------
    n_neighbours : int
        N, the number of neighbourhood factors in the affinity, >= 0.
    base : float
        The threshold for N = 0.

    Returns
    -------
    float
        The threshold (computed through log10, so that base 1e-5 gives exactly 1e-20,
        1e-15, ...).

    Examples
    --------
    >>> match_threshold(3)
    1e-20
    """
    if n_neighbours < 0:
        raise ValueError(f"the number of neighbours must be >= 0, got {n_neighbours}")
    # Through log10 so that base 1e-5 gives exactly 1e-20, 1e-15, ... (not 1.0000000000000004e-20).
    return float(10.0 ** (np.log10(base) * (int(n_neighbours) + 1)))


def _directed_links(links: np.ndarray, n_image: int) -> tuple[np.ndarray, np.ndarray]:
    links = np.asarray(links, dtype=np.int64).reshape(-1, 2)
    if links.size and (links.min() < 0 or links.max() >= n_image):
        raise ValueError(f"links must index image markers in [0, {n_image})")
    src = np.concatenate([links[:, 0], links[:, 1]])
    dst = np.concatenate([links[:, 1], links[:, 0]])
    keep = src != dst
    key = np.unique(src[keep] * n_image + dst[keep])
    return key // n_image, key % n_image


def _sort3_desc(f: np.ndarray) -> np.ndarray:
    """Sort the rows of an (p, 3) array in decreasing order (a min/max network)."""
    a, b, c = f[:, 0], f[:, 1], f[:, 2]
    hi = np.maximum(np.maximum(a, b), c)
    lo = np.minimum(np.minimum(a, b), c)
    return np.stack([hi, a + b + c - hi - lo, lo], axis=1)


def neighbour_factors(
    candidates: ColourCandidates, links: np.ndarray, neighbours: np.ndarray
) -> np.ndarray:
    """Neighbourhood factors ``max_{k in n_i} c_kl`` of every candidate pair (i, j).

    Parameters
    ----------
    candidates : ColourCandidates
        The gated colour affinities c (absent pairs count as 0).
    links : (k, 2) int
        Image-neighbour links between image markers (either direction).
    neighbours : (M, 3) int
        Parametric neighbours of each pattern marker, -1 for none.

    Returns
    -------
    (p, 3) float
        One factor per parametric neighbour l of j, sorted in decreasing order; 0 where j lacks
        the neighbour or no image neighbour of i has l's colour (looked up in single precision:
        the factors only meet thresholds).
    """
    neighbours = np.asarray(neighbours, dtype=np.int64)
    n, m = candidates.n_image, candidates.n_markers
    if neighbours.shape != (m, 3):
        raise ValueError(f"neighbours must be ({m}, 3), got {neighbours.shape}")
    src, dst = _directed_links(links, n)
    rows = np.asarray(candidates.rows, dtype=np.int64)
    out = np.zeros((len(rows), 3))
    if len(src) == 0 or len(rows) == 0:
        return out
    # max_{k in n_i} c_kl for every (i, l) that has one: join each link i -> k with the
    # colour candidates (k, l) of k, then keep the largest c per key i (M + 1) + l: sorted by
    # key, then value, each key's maximum is last (keys packed with the bits of c, which for
    # non-negative float32 sort like the values, sort three times faster than a lexsort).
    indptr = candidates.indptr
    count = indptr[dst + 1] - indptr[dst]
    offset = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    entry = np.repeat(indptr[dst], count) + offset
    key = np.repeat(src, count) * (m + 1) + candidates.cols[entry]
    value = candidates.affinity[entry].astype(np.float32)
    if len(key) == 0:
        return out
    if n * (m + 1) < 2**31:
        packed = np.sort((key << 32) | value.view(np.uint32).astype(np.int64))
        key, value = packed >> 32, (packed & 0xFFFFFFFF).astype(np.uint32).view(np.float32)
    else:  # keys too wide to pack
        order = np.lexsort((value, key))
        key, value = key[order], value[order]
    last = np.flatnonzero(np.append(key[1:] != key[:-1], True))
    keys, best = key[last], value[last]
    # Look up the (i, l) of every candidate pair (i, j) and parametric neighbour l of j.
    nb = np.where(neighbours >= 0, neighbours, m)[candidates.cols]  # pattern marker m: none
    q = rows[:, None] * (m + 1) + nb
    pos = np.minimum(np.searchsorted(keys, q), len(keys) - 1)
    f = np.where(keys[pos] == q, best[pos], np.float32(0.0))
    return _sort3_desc(f.astype(np.float64))


def affinities(
    colour: np.ndarray,
    factors: np.ndarray,
    n_neighbours: int,
    allowed: np.ndarray | None = None,
) -> np.ndarray:
    """Affinities a_ij of candidate pairs for N neighbours.

    Parameters
    ----------
    colour : (p,) float
        Colour affinities c_ij.
    factors : (p, 3) float
        Sorted neighbourhood factors (``neighbour_factors``).
    n_neighbours : int
        N in 0..3; the product takes the N largest factors.
    allowed : (p,) bool or None
        The strain constraint s_ij (None: all allowed).

    Returns
    -------
    (p,) float
        a_ij, 0 where not allowed.
    """
    colour, factors = _colour_and_factors(colour, factors)
    if not 0 <= n_neighbours <= 3:
        raise ValueError(f"n_neighbours must be in 0..3 for triangle markers, got {n_neighbours}")
    a = colour * np.prod(factors[:, :n_neighbours], axis=1)
    if allowed is not None:
        a = np.where(np.asarray(allowed, dtype=bool), a, 0.0)
    return a


def affinities_by_n(colour: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """Affinities a_ij of candidate pairs for N = 0, 1, 2 and 3 neighbours at once.

    Parameters
    ----------
    colour : (p,) float
        Colour affinities c_ij.
    factors : (p, 3) float
        Sorted neighbourhood factors (``neighbour_factors``).

    Returns
    -------
    (p, 4) float
        Column N is ``affinities(colour, factors, N)`` (the same products, in the same order).
    """
    colour, factors = _colour_and_factors(colour, factors)
    out = np.empty((len(colour), 4))
    out[:, 0] = 1.0
    np.cumprod(factors, axis=1, out=out[:, 1:])
    out *= colour[:, None]
    return out


def _colour_and_factors(colour, factors) -> tuple[np.ndarray, np.ndarray]:
    """``colour`` (p,) and ``factors`` (p, 3) as float64, checked to match."""
    colour = np.asarray(colour, dtype=np.float64)
    factors = np.asarray(factors, dtype=np.float64)
    if factors.shape != (len(colour), 3):
        raise ValueError("factors must be (p, 3) with one row per colour affinity")
    return colour, factors


def unique_matches(
    rows: np.ndarray, cols: np.ndarray, affinity: np.ndarray, threshold: float, n_image: int
) -> np.ndarray:
    """The threshold rule: image marker i matches j when a_ij is its only affinity above.

    Parameters
    ----------
    rows, cols : (p,) int
        Image marker i and pattern marker j of each pair.
    affinity : (p,) float
        a_ij.
    threshold : float
        The affinity threshold (``match_threshold``).
    n_image : int
        Number of image markers.

    Returns
    -------
    (n_image,) int
        The matched pattern marker, or -1.
    """
    rows = np.asarray(rows, dtype=np.int64)
    above = np.asarray(affinity) > threshold
    count = np.bincount(rows[above], minlength=n_image)
    labels = np.full(n_image, -1, dtype=np.int64)
    hit = above & (count[rows] == 1)
    labels[rows[hit]] = np.asarray(cols, dtype=np.int64)[hit]
    return labels
