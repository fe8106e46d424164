"""Camera rigs of the synthetic studio: cameras on rings around the subject, looking at it.

Each camera gets a small seeded lens distortion (k1, k2) and principal-point offset, so that
a pipeline which ignores the calibration's distortion visibly loses accuracy.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import numpy as np

from clothcap.camera.model import CameraGroup, look_at
from clothcap.errors import ClothcapError


def ring_rig(
    n_cameras: int,
    target: Sequence[float],
    *,
    radius_m: float | Sequence[float],
    heights_m: float | Sequence[float],
    size: tuple[int, int] = (640, 480),
    fov_x_deg: float = 50.0,
    azimuth0_deg: float = 0.0,
    jitter_deg: float = 4.0,
    k1_range: tuple[float, float] = (-0.12, -0.03),
    k2_range: tuple[float, float] = (0.0, 0.06),
    principal_jitter_px: float = 3.0,
    seed: int = 0,
    prefix: str = "cam",
) -> CameraGroup:
    """Cameras evenly around a vertical axis through ``target``, each looking at it.

    Parameters
    ----------
    n_cameras : int
        Number of cameras, named ``{prefix}0``, ``{prefix}1``, ...
    target : (3,) float, metres
        The point every camera looks at (world z up).
    radius_m : float or sequence of float, metres
        Horizontal distance of the cameras from the axis, cycled over the cameras.
    heights_m : float or sequence of float, metres
        Camera heights (world z), cycled over the cameras, so two values make two interleaved
        rings.
    size : (width, height) int, pixels
        Image size.
    fov_x_deg : float, degrees
        Horizontal field of view of the undistorted camera.
    azimuth0_deg : float, degrees
        Azimuth of camera 0.
    jitter_deg : float, degrees
        Seeded uniform jitter of each azimuth.
    k1_range, k2_range : (low, high) float
        Seeded uniform radial distortion coefficients.
    principal_jitter_px : float, pixels
        Seeded uniform offset of the principal point.
    seed : int
        Seed of every random choice.
    prefix : str
        Camera name prefix.

    Returns
    -------
    CameraGroup
        The cameras.

    Raises
    ------
    ClothcapError
        For no cameras, a target that is not a finite 3D point, a radius that is not
        positive or a height that is not finite, a field of view outside [1, 170) degrees or
        an image side under 8 pixels.

    Examples
    --------
    >>> rig = ring_rig(4, (0.0, 0.0, 1.0), radius_m=2.5, heights_m=(1.0, 2.0))
    >>> rig.names
    ['cam0', 'cam1', 'cam2', 'cam3']
    """
    target = np.asarray(target, dtype=np.float64)
    heights = np.atleast_1d(np.asarray(heights_m, dtype=np.float64))
    radii = np.atleast_1d(np.asarray(radius_m, dtype=np.float64))
    if int(n_cameras) != n_cameras or n_cameras < 1:
        raise ClothcapError(f"a rig needs a positive number of cameras, got {n_cameras}")
    if target.shape != (3,) or not np.isfinite(target).all():
        raise ClothcapError(f"rig target must be a finite 3D point, got {target}")
    if not (len(radii) and np.all(radii > 0) and len(heights) and np.isfinite(heights).all()):
        raise ClothcapError("rig radius must be positive and heights finite")
    if not 1 <= fov_x_deg < 170 or min(size) < 8:
        raise ClothcapError(f"bad rig field of view {fov_x_deg} or image size {size}")
    n = int(n_cameras)
    rng = np.random.default_rng(seed)
    azimuth = np.deg2rad(azimuth0_deg + 360.0 * np.arange(n) / n)
    azimuth += np.deg2rad(rng.uniform(-jitter_deg, jitter_deg, n))
    k1 = rng.uniform(*k1_range, n)
    k2 = rng.uniform(*k2_range, n)
    principal = rng.uniform(-principal_jitter_px, principal_jitter_px, (n, 2))
    cameras = []
    for i in range(n):
        eye = np.array(
            [
                target[0] + radii[i % len(radii)] * np.cos(azimuth[i]),
                target[1] + radii[i % len(radii)] * np.sin(azimuth[i]),
                heights[i % len(heights)],
            ]
        )
        cam = look_at(
            f"{prefix}{i}",
            eye,
            target,
            size=size,
            fov_x_deg=fov_x_deg,
            distortions=(k1[i], k2[i], 0.0, 0.0, 0.0),
        )
        matrix = cam.matrix.copy()
        matrix[:2, 2] += principal[i]
        cameras.append(dataclasses.replace(cam, matrix=matrix))
    return CameraGroup(tuple(cameras), {"rig": "ring", "seed": int(seed)})
