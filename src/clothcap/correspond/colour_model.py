"""The colour model (paper sections 3.2 and 4): Gaussian noise on colour-plane distance.

An observed marker colour is its reference colour plus isotropic Gaussian noise in the
luminance-free colour plane; the one free parameter is the noise sigma (colour-plane units),
estimated for each recording set-up. The colour affinity of image marker i and pattern
marker j is ``c_ij = exp(-d(C_i, C_j)^2 / (2 sigma^2))``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

#: Colour affinities below this are "large colour differences" that the colour-processing step
#: eliminates from further consideration (paper section 4). It equals the final (N = 0)
#: threshold, so no hypothesis is lost that could ever match on colour alone, and a true
#: match falls below it with probability 1e-5.
DEFAULT_GATE = 1e-5


@dataclass(frozen=True)
class ColourCandidates:
    """Sparse colour affinities of n image markers against M pattern markers.

    Pairs are sorted by image marker, then pattern marker.

    Attributes
    ----------
    rows : (p,) int
        Image marker i.
    cols : (p,) int
        Pattern marker j.
    affinity : (p,) float
        c_ij in (gate, 1].
    n_image, n_markers : int
        n and M.
    """

    rows: np.ndarray
    cols: np.ndarray
    affinity: np.ndarray
    n_image: int
    n_markers: int

    @property
    def indptr(self) -> np.ndarray:
        """(n_image + 1,) int, CSR row pointers of the pairs."""
        return np.concatenate([[0], np.cumsum(np.bincount(self.rows, minlength=self.n_image))])


def _check_sigma(sigma: float) -> float:
    sigma = float(sigma)
    if not np.isfinite(sigma) or sigma <= 0:
        raise ValueError(f"colour sigma must be positive and finite, got {sigma}")
    return sigma


def _check_plane(name: str, x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 2 or not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be a finite (n, 2) array of colour-plane points")
    return x


def colour_affinity(observed: np.ndarray, reference: np.ndarray, sigma: float) -> np.ndarray:
    """Dense colour affinities c_ij.

    Parameters
    ----------
    observed : (n, 2) float
        Colour-plane points of image markers.
    reference : (M, 2) float
        Reference colour-plane points of pattern markers.
    sigma : float, colour-plane units
        Noise sigma of the colour model.

    Returns
    -------
    (n, M) float in (0, 1]
        ``exp(-d^2 / (2 sigma^2))`` of the colour-plane distances d.
    """
    sigma = _check_sigma(sigma)
    observed, reference = _check_plane("observed", observed), _check_plane("reference", reference)
    d2 = ((observed[:, None, :] - reference[None, :, :]) ** 2).sum(axis=-1)
    return np.exp(-d2 / (2.0 * sigma**2))


def gate_radius(sigma: float, gate: float = DEFAULT_GATE) -> float:
    """Colour-plane distance at which c_ij falls to ``gate``.

    Parameters
    ----------
    sigma : float, colour-plane units
        Noise sigma of the colour model.
    gate : float
        The affinity, in (0, 1).

    Returns
    -------
    float, colour-plane units
        ``sigma * sqrt(2 ln(1 / gate))``.
    """
    if not 0 < gate < 1:
        raise ValueError(f"gate must be in (0, 1), got {gate}")
    return _check_sigma(sigma) * float(np.sqrt(2.0 * np.log(1.0 / gate)))


def colour_candidates(
    observed: np.ndarray,
    reference: np.ndarray | cKDTree,
    sigma: float,
    gate: float = DEFAULT_GATE,
) -> ColourCandidates:
    """All pairs with colour affinity above ``gate`` (a KD-tree range search).

    Parameters
    ----------
    observed : (n, 2) float
        Colour-plane points of image markers.
    reference : (M, 2) float or cKDTree
        Reference colour-plane points, or a cKDTree built on them.
    sigma : float, colour-plane units
        Noise sigma of the colour model.
    gate : float
        The smallest affinity kept, in (0, 1).

    Returns
    -------
    ColourCandidates
        The pairs (i, j) sorted by i then j, with their affinities c_ij.
    """
    observed = _check_plane("observed", observed)
    tree = (
        reference
        if isinstance(reference, cKDTree)
        else cKDTree(_check_plane("reference", reference))
    )
    radius = gate_radius(sigma, gate)
    pairs = cKDTree(observed).sparse_distance_matrix(tree, radius, output_type="ndarray")
    pairs = pairs[np.argsort(pairs["i"].astype(np.int64) * tree.n + pairs["j"])]
    c = np.exp(-(pairs["v"] ** 2) / (2.0 * sigma**2))
    keep = c > gate
    return ColourCandidates(
        pairs["i"][keep].astype(np.int64),
        pairs["j"][keep].astype(np.int64),
        c[keep],
        len(observed),
        tree.n,
    )


def estimate_sigma(
    observed: np.ndarray, reference: np.ndarray, inlier_sigmas: float = 3.5
) -> float:
    """Noise sigma of the colour model from matched (observed, reference) colour pairs.

    Under the model the distance d is Rayleigh distributed with scale sigma. A median
    estimate (robust to mislabelled pairs) starts a truncated maximum-likelihood estimate over
    the pairs with ``d < inlier_sigmas * sigma``.

    Parameters
    ----------
    observed, reference : (n, 2) float
        Colour-plane points of matched pairs, n >= 2.
    inlier_sigmas : float
        The truncation, in sigmas.

    Returns
    -------
    float, colour-plane units
        sigma.
    """
    observed, reference = _check_plane("observed", observed), _check_plane("reference", reference)
    if observed.shape != reference.shape or len(observed) < 2:
        raise ValueError("observed and reference must be matching (n, 2) arrays with n >= 2")
    d = np.hypot(*(observed - reference).T)
    sigma = float(np.median(d)) / np.sqrt(2.0 * np.log(2.0))
    if sigma == 0:
        return float(np.sqrt(np.mean(d**2) / 2.0))
    k = float(inlier_sigmas)
    # E[d^2 | d < k sigma] = 2 sigma^2 (1 - (k^2 / 2) e^(-k^2/2) / (1 - e^(-k^2/2))).
    q = np.exp(-(k**2) / 2.0)
    shrink = 1.0 - (k**2 / 2.0) * q / (1.0 - q)
    for _ in range(20):
        inl = d < k * sigma
        new = float(np.sqrt(np.mean(d[inl] ** 2) / (2.0 * shrink)))
        if abs(new - sigma) <= 1e-9 * sigma:
            break
        sigma = new
    return sigma


def colour_bits(reference: np.ndarray, sigma: float, n_samples: int = 2048, seed: int = 0) -> float:
    """Colour information C: bits one colour observation gives about a marker's identity.

    We use the mutual information ``I(identity; colour) = log2 M - E[H(identity | colour)]``
    under the Gaussian model with a uniform prior over the M pattern markers; it is what the
    information budget's bits mean (how far one observation narrows the identity), it counts
    the crowding of this pattern's actual reference colours, and it is at most log2 M. The
    expectation is a Monte Carlo average over ``n_samples`` simulated observations.

    Parameters
    ----------
    reference : (M, 2) float
        Reference colour-plane points.
    sigma : float, colour-plane units
        Noise sigma of the colour model.
    n_samples : int
        Number of simulated observations, >= 1.
    seed : int
        Seed of the simulated observations.

    Returns
    -------
    float, bits
        C, in [0, log2 M].
    """
    reference = _check_plane("reference", reference)
    sigma = _check_sigma(sigma)
    if n_samples < 1:
        raise ValueError("n_samples must be positive")
    m = len(reference)
    rng = np.random.default_rng(seed)
    truth = rng.integers(0, m, n_samples)
    x = reference[truth] + rng.normal(0.0, sigma, (n_samples, 2))
    # Posterior weights below e^-20 of the best add under 1e-4 bits: search within 6.6 sigma
    # (the best candidate is within 1.5 sigma in all but ~1% of samples).
    radius = sigma * np.sqrt(2.0 * 21.5)
    pairs = cKDTree(x).sparse_distance_matrix(cKDTree(reference), radius, output_type="ndarray")
    i, d = pairs["i"], pairs["v"]
    e = d**2 / (2.0 * sigma**2)
    e_min = np.full(n_samples, np.inf)
    np.minimum.at(e_min, i, e)
    w = np.exp(-(e - e_min[i]))
    z = np.bincount(i, weights=w, minlength=n_samples)
    p = w / z[i]
    entropy = -np.bincount(i, weights=p * np.log2(np.maximum(p, 1e-300)), minlength=n_samples)
    return float(np.log2(m) - entropy.mean())
