"""The print on fabric of the studio's real camera: what a textile printer does to a pattern.

- ``printer_profile`` / ``printed_colours``: the printer's colour profile, seeded per
  garment: a 3x3 mix near the identity and a per-channel tone curve, so the ink is not
  exactly the sRGB colour sent to the printer (the flat reference shots see the same ink,
  so ``clothcap pattern measure`` absorbs it);
- ``Fabric.bleed``: ink that wicks into the white gap between printed triangles, fading
  with the distance from the printed edge;
- ``Fabric.weave_amplitude``: the weave's threads modulating the luma of ink and fabric.

The renderer (``clothcap.synth.render._shade``) applies ``bleed`` and ``weave`` to a
``PrintedCloth`` carrying a ``Fabric``; see docs/studio.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Fabric:
    """How the print sits on the fabric.

    Attributes
    ----------
    bleed : float
        Width of the ink's bleed into the gap, as a share of the gap width (0 = sharp).
    bleed_strength : float
        Ink coverage at the printed edge's side of the bleed (falls linearly to 0).
    weave_amplitude : float
        Relative luma modulation of the weave (0 = smooth fabric).
    weave_period_m : float
        Thread spacing, metres.
    """

    bleed: float = 0.35
    bleed_strength: float = 0.6
    weave_amplitude: float = 0.06
    weave_period_m: float = 0.0015


def printer_profile(seed: int, mix: float = 0.04, tone: float = 0.08) -> tuple:
    """A garment's printer profile, seeded.

    Parameters
    ----------
    seed : int
        The garment's seed.
    mix : float
        Off-diagonal spread of the 3x3 colour mix (rows sum to 1).
    tone : float
        Spread of each channel's tone-curve exponent around 1.

    Returns
    -------
    ((3, 3) float, (3,) float)
        The mix (sRGB in, sRGB out) and the per-channel exponents.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9817]))
    m = np.eye(3) + rng.uniform(-mix, mix, (3, 3)) * (1 - np.eye(3))
    m /= m.sum(axis=1, keepdims=True)
    gamma = 1.0 + rng.uniform(-tone, tone, 3)
    return m, gamma


def printed_colours(srgb: np.ndarray, seed: int) -> np.ndarray:
    """The sRGB colours the printer puts on the fabric for requested colours ``srgb``.

    Parameters
    ----------
    srgb : (M, 3) float in [0, 1]
        Colours sent to the printer (``Pattern.printed_rgb``).
    seed : int
        The garment's seed (``printer_profile``).

    Returns
    -------
    (M, 3) float in [0, 1]
    """
    m, gamma = printer_profile(seed)
    mixed = np.clip(np.asarray(srgb, dtype=np.float64) @ m.T, 0.0, 1.0)
    return mixed**gamma


def weave(u_m: np.ndarray, v_m: np.ndarray, fabric: Fabric) -> np.ndarray:
    """Luma factor of the weave at fabric coordinates ``(u_m, v_m)`` (metres).

    A plain weave: warp and weft threads, each a raised cosine across its width, meeting
    in a checker of over/under crossings.

    Parameters
    ----------
    u_m, v_m : (n,) float
        Coordinates along the warp and the weft, metres.
    fabric : Fabric

    Returns
    -------
    (n,) float, around 1
    """
    p = fabric.weave_period_m
    a = 2 * np.pi * np.asarray(u_m) / p
    b = 2 * np.pi * np.asarray(v_m) / p
    return 1.0 + fabric.weave_amplitude * np.cos(a) * np.cos(b) * np.sign(np.sin(0.5 * (a + b)))
