"""The information budget and markers per megapixel (paper sections 2, 3.1, 6.1, appendix B).

It takes log2 M bits to identify one of M markers. The cues of a correspondence method add
up to the budget ``I = (N + 1) C + S - A``: N observed neighbours, C bits of colour per
marker, S bits from strain, minus A bits of structural ambiguity (which neighbour is which).
A method identifies markers when I exceeds log2 M.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def bits_needed(n_markers: int) -> float:
    """log2 M: the bits that identify one of ``n_markers`` markers.

    Parameters
    ----------
    n_markers : int
        M, at least 1.

    Returns
    -------
    float
        Bits.

    Examples
    --------
    >>> bits_needed(1024)
    10.0
    """
    if n_markers < 1:
        raise ValueError(f"n_markers must be positive, got {n_markers}")
    return float(np.log2(n_markers))


def information_budget(
    n_neighbours: int, colour_bits: float, strain_bits: float = 0.0, ambiguity_bits: float = 0.0
) -> float:
    """I = (N + 1) C + S - A, bits (paper section 3.1).

    Parameters
    ----------
    n_neighbours : int
        N, observed neighbours used per match.
    colour_bits : float
        C, bits per marker observation.
    strain_bits : float
        S, bits from strain constraints.
    ambiguity_bits : float
        A, bits lost to structural ambiguity.

    Returns
    -------
    float
        I, bits.

    Examples
    --------
    >>> information_budget(3, 2.5, 1.0, 1.5)
    9.5
    """
    if n_neighbours < 0:
        raise ValueError(f"n_neighbours must be >= 0, got {n_neighbours}")
    return float((n_neighbours + 1) * colour_bits + strain_bits - ambiguity_bits)


def structural_ambiguity_bits(n_orientations: int, extra_bits: float = 0.0) -> float:
    """A = log2 (possible neighbourhood orientations) + extra bits.

    A triangle mesh has 3 rotations (A = 1.59 bits); Scholz et al.'s grid has 4 directions and
    one more bit for oblique views (A = 3 bits, appendix B).

    Parameters
    ----------
    n_orientations : int
        Orientations a neighbourhood can be seen in, at least 1.
    extra_bits : float
        Further bits lost.

    Returns
    -------
    float
        A, bits.
    """
    if n_orientations < 1:
        raise ValueError(f"n_orientations must be positive, got {n_orientations}")
    return float(np.log2(n_orientations) + extra_bits)


def discrete_colour_bits(n_colours: int, error_rate: float) -> float:
    """C of a pattern with ``n_colours`` printed colours recognised with ``error_rate``.

    C = log2 k - H, H the entropy of the observed colour given the printed one when the error
    spreads equally over the other k - 1 colours (appendix B, for Scholz et al. 2005).

    Parameters
    ----------
    n_colours : int
        k, at least 2.
    error_rate : float
        e, in [0, (k - 1) / k].

    Returns
    -------
    float
        C, bits per marker.

    Examples
    --------
    >>> round(discrete_colour_bits(5, 0.05), 4)  # the paper quotes 1.93, truncated
    1.9355
    """
    k = int(n_colours)
    e = float(error_rate)
    if k < 2 or not 0 <= e <= (k - 1) / k:
        raise ValueError("need n_colours >= 2 and 0 <= error_rate <= (k - 1) / k")
    p = np.array([1.0 - e] + [e / (k - 1)] * (k - 1))
    p = p[p > 0]
    return float(np.log2(k) + (p * np.log2(p)).sum())


def strain_bits(fraction_excluded: float) -> float:
    """S = -log2 (1 - fraction of candidates strain excludes).

    Parameters
    ----------
    fraction_excluded : float
        In [0, 1).

    Returns
    -------
    float
        S, bits.

    Examples
    --------
    >>> strain_bits(0.875)
    3.0
    """
    f = float(fraction_excluded)
    if not 0 <= f < 1:
        raise ValueError(f"fraction_excluded must be in [0, 1), got {f}")
    return float(-np.log2(1.0 - f))


def megapixels(image_sizes: Sequence[tuple[int, int]]) -> float:
    """Total megapixels of a rig: sum of width x height over its cameras / 1e6.

    Parameters
    ----------
    image_sizes : sequence of (int, int)
        (width, height) of every camera, pixels, all positive.

    Returns
    -------
    float
        Megapixels.
    """
    sizes = np.asarray(image_sizes, dtype=np.float64).reshape(-1, 2)
    if len(sizes) == 0 or np.any(sizes <= 0):
        raise ValueError("image_sizes must be positive (width, height) pairs")
    return float((sizes[:, 0] * sizes[:, 1]).sum() / 1e6)


def markers_per_megapixel(
    recovered_markers: float, image_sizes: Sequence[tuple[int, int]]
) -> float:
    """Recovered 3D markers per megapixel of the whole rig (paper figure 3).

    Parameters
    ----------
    recovered_markers : float
        Markers recovered per frame (an average may be fractional).
    image_sizes : sequence of (int, int)
        (width, height) of every camera, pixels.

    Returns
    -------
    float
        Markers per megapixel.
    """
    if recovered_markers < 0:
        raise ValueError("recovered_markers must be >= 0")
    return float(recovered_markers) / megapixels(image_sizes)


def recovered_percentage(recovered_markers: float, total_markers: int) -> float:
    """Recovered markers as a percentage of all markers on the garment (section 6.1 table).

    Parameters
    ----------
    recovered_markers : float
        Markers recovered (per frame, or an average).
    total_markers : int
        M, at least 1.

    Returns
    -------
    float
        Percent.
    """
    if total_markers < 1 or recovered_markers < 0:
        raise ValueError("need total_markers >= 1 and recovered_markers >= 0")
    return 100.0 * float(recovered_markers) / total_markers
