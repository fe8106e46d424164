"""Analytic cloth deformations with known ground truth, for the mesh-processing tests.

A tube bent at a smooth elbow (a sleeve at the elbow) and a sheet draped over a cylinder.
Both map the garment's rest layout (metres) to a deformed pose (metres).
"""

from __future__ import annotations

import numpy as np


def bend_tube(
    rest: np.ndarray,
    angle_rad: float,
    *,
    direction_rad: float = 0.0,
    elbow_centre_m: float | None = None,
    elbow_length_m: float = 0.15,
) -> np.ndarray:
    """Bend a tube along +z (rest (n, 3), axis through the origin) by ``angle_rad``.

    The centreline turns smoothly (smoothstep of the angle) over ``elbow_length_m`` around
    ``elbow_centre_m`` (default mid-length), in the plane at ``direction_rad`` about z.
    Cross-sections stay planar and normal to the centreline, so the inner side compresses.
    """
    z = rest[:, 2]
    z_max = float(z.max())
    centre = 0.5 * z_max if elbow_centre_m is None else elbow_centre_m
    s = np.linspace(0.0, z_max, 4001)
    u = np.clip((s - centre + 0.5 * elbow_length_m) / elbow_length_m, 0.0, 1.0)
    psi = angle_rad * (3 * u**2 - 2 * u**3)
    cb, sb = np.cos(direction_rad), np.sin(direction_rad)
    tangent = np.stack([np.sin(psi) * cb, np.sin(psi) * sb, np.cos(psi)], axis=1)
    steps = 0.5 * (tangent[1:] + tangent[:-1]) * np.diff(s)[:, None]
    line = np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])
    c = np.stack([np.interp(z, s, line[:, i]) for i in range(3)], axis=1)
    p = np.interp(z, s, psi)
    normal = np.stack([np.cos(p) * cb, np.cos(p) * sb, -np.sin(p)], axis=1)
    binormal = np.array([-sb, cb, 0.0])
    a = rest[:, 0] * cb + rest[:, 1] * sb
    b = -rest[:, 0] * sb + rest[:, 1] * cb
    return c + a[:, None] * normal + b[:, None] * binormal


def drape_sheet(rest: np.ndarray, wrap_rad: float, radius_m: float = 0.08) -> np.ndarray:
    """Drape a flat sheet (rest (n, 3), z = 0) over a cylinder along y, isometrically.

    The strip |x| <= radius * wrap_rad lies on the cylinder (top at z = 0), the rest hangs
    straight along the tangent where it leaves the cylinder.
    """
    x, y = rest[:, 0], rest[:, 1]
    a = radius_m * wrap_rad
    ax = np.abs(x)
    on = np.minimum(ax, a) / radius_m
    px = radius_m * np.sin(on)
    pz = radius_m * np.cos(on) - radius_m
    off = np.maximum(ax - a, 0.0)
    px = px + off * np.cos(wrap_rad)
    pz = pz - off * np.sin(wrap_rad)
    return np.stack([np.sign(x) * px, y, pz], axis=1)
