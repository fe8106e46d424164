"""Analytic cloth deformations with known ground truth, for the mesh benchmark and tests.

A tube bent at a smooth elbow (a sleeve at the elbow) and a sheet draped over a cylinder
(``bend_tube``, ``drape_sheet``: the garment's rest layout (metres) to a deformed pose
(metres)), a sheet turning rigidly with a waving part (``rigid_and_waving_sheet``), discs
of markers hidden per frame (``occlude``) and the error measure (``rmse_mm``): the scenes of
tests/test_mesh.py, which benchmarks/bench_mesh.py reports figures on.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from clothcap.pattern.design import Pattern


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

    Parameters
    ----------
    rest : (n, 3) rest positions (metres), the tube along +z
    angle_rad : bend angle
    direction_rad : direction of the bend about z
    elbow_centre_m, elbow_length_m : where along z and over what length it bends

    Returns
    -------
    (n, 3) float array
        The bent positions.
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

    Parameters
    ----------
    rest : (n, 3) rest positions (metres), z = 0
    wrap_rad : angle of the cylinder the sheet wraps either side of its top
    radius_m : the cylinder's radius

    Returns
    -------
    (n, 3) float array
        The draped positions.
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


def rmse_mm(a: np.ndarray, b: np.ndarray) -> float:
    """Root-mean-square distance of two point sets, in millimetres.

    Parameters
    ----------
    a, b : (..., 3) arrays (metres)

    Returns
    -------
    float
    """
    return 1000 * float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def occlude(
    rest: np.ndarray, seed: int, count: int, radius_m: float, z_band: tuple | None = None
) -> np.ndarray:
    """Observed masks with a disc of the rest layout hidden per frame.

    Parameters
    ----------
    rest : (n, 3) rest positions (metres)
    seed : random seed of the discs' centres
    count : frames
    radius_m : the discs' radius
    z_band : (lo, hi) metres the centres' z is drawn from, if given

    Returns
    -------
    (count, n) bool array
        True where observed.
    """
    rng = np.random.default_rng(seed)
    centres = rest[rng.integers(len(rest), size=count)].copy()
    if z_band is not None:
        centres[:, 2] = rng.uniform(*z_band, size=count)
    return np.linalg.norm(rest[None] - centres[:, None], axis=2) > radius_m


def rigid_and_waving_sheet(
    sheet: Pattern, frames: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sheet turning and drifting rigidly, its right part waving fast (period 6 frames).

    Parameters
    ----------
    sheet : Pattern of a sheet
    frames : frames of the motion

    Returns
    -------
    truth : (frames, n, 3) float array
    rigid, flexible : (n,) bool arrays, the vertices that only move rigidly and that wave
    """
    rest = sheet.garment.rest_vertices
    truth = []
    for k in range(frames):
        rot = Rotation.from_rotvec([0.0, 0.01 * k, 0.02 * k]).as_matrix()
        reach = np.maximum(rest[:, 0] - 0.05, 0.0)
        wave = 0.03 * np.sin(2 * np.pi * (k / 6.0 - reach / 0.2)) * np.clip(reach / 0.25, 0, 1)
        truth.append(rest @ rot.T + [0.005 * k, 0.0, 0.002 * k] + wave[:, None] * rot[:, 2])
    return np.stack(truth), rest[:, 0] < -0.05, rest[:, 0] > 0.12


__all__ = ["bend_tube", "drape_sheet", "occlude", "rigid_and_waving_sheet", "rmse_mm"]
