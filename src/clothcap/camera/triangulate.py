"""Linear (DLT) triangulation of points seen by several cameras of a rig.

The one triangulation routine of clothcap [Hartley and Zisserman 2000, section 12.2]: each
view of a point gives two linear equations ``x P3 - P1 = 0``, ``y P3 - P2 = 0`` in its
homogeneous coordinates, with ``(x, y)`` the undistorted normalised image coordinates and
``P = [R | t]``; the normal equations ``A^T A`` are summed over the views and the smallest
eigenvector solves every point at once. ``clothcap.reconstruct`` refines these estimates by
reprojection error; calibration measures its board with them.
"""

from __future__ import annotations

import numpy as np

from clothcap.camera.model import CameraGroup


def check_pixels(cameras: CameraGroup, pixels: np.ndarray) -> np.ndarray:
    """The observations as a float array, after checking their shape.

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    pixels : (r, C, 2) array_like
        Distorted pixels of r points in each camera, NaN where a camera does not see one.

    Returns
    -------
    (r, C, 2) float64 ndarray
        ``pixels``; ValueError if the shape is not (r, C, 2).
    """
    pixels = np.asarray(pixels, dtype=np.float64)
    if pixels.ndim != 3 or pixels.shape[1:] != (len(cameras), 2):
        raise ValueError(f"pixels must be (r, {len(cameras)}, 2), got {pixels.shape}")
    return pixels


def normalised_coordinates(cameras: CameraGroup, pixels: np.ndarray) -> np.ndarray:
    """Undistorted normalised image coordinates (x/z, y/z) of distorted pixels.

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    pixels : (r, C, 2) float ndarray
        Distorted pixels, NaN where not observed.

    Returns
    -------
    (r, C, 2) float ndarray
        Normalised coordinates, NaN where not observed.
    """
    out = np.full(pixels.shape, np.nan)
    seen = np.all(np.isfinite(pixels), axis=2)
    for c, cam in enumerate(cameras):  # one undistortion call per camera, vectorised inside
        rows = np.flatnonzero(seen[:, c])
        if len(rows):
            out[rows, c] = cam.undistort(pixels[rows, c])
    return out


def triangulate_normalised(cameras: CameraGroup, normalised: np.ndarray) -> np.ndarray:
    """DLT triangulation of points from their normalised image coordinates.

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    normalised : (r, C, 2) float ndarray
        Undistorted normalised coordinates (``normalised_coordinates``), NaN where not
        observed.

    Returns
    -------
    (r, 3) float ndarray
        Points, metres; NaN for rows seen in fewer than two views.
    """
    r = len(normalised)
    seen = np.all(np.isfinite(normalised), axis=2)
    ata = np.zeros((r, 4, 4))
    for c, cam in enumerate(cameras):
        rows = np.flatnonzero(seen[:, c])
        if len(rows) == 0:
            continue
        xy = normalised[rows, c]
        p = np.hstack([cam.R, cam.translation[:, None]])
        # Rows of the DLT system: x P3 - P1 and y P3 - P2; normal equations accumulate A^T A.
        a1 = xy[:, 0:1] * p[2] - p[0]
        a2 = xy[:, 1:2] * p[2] - p[1]
        ata[rows] += a1[:, :, None] * a1[:, None, :] + a2[:, :, None] * a2[:, None, :]
    out = np.full((r, 3), np.nan)
    ok = seen.sum(axis=1) >= 2
    if ok.any():
        _, vec = np.linalg.eigh(ata[ok])
        h = vec[:, :, 0]
        with np.errstate(divide="ignore", invalid="ignore"):
            out[ok] = h[:, :3] / h[:, 3:4]
    return out


def triangulate_linear(cameras: CameraGroup, pixels: np.ndarray) -> np.ndarray:
    """DLT triangulation of points from their distorted pixels (undistorted first).

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    pixels : (r, C, 2) array_like
        Distorted pixels, NaN where a camera does not see the point.

    Returns
    -------
    (r, 3) float ndarray
        Points, metres; NaN for rows seen in fewer than two views.

    Examples
    --------
    >>> from clothcap.camera.model import CameraGroup, look_at
    >>> a = look_at("a", [2, 0, 1], [0, 0, 1])
    >>> cams = CameraGroup((a, look_at("b", [0, 2, 1], [0, 0, 1])))
    >>> px = np.stack([c.project([[0.1, 0.2, 1.0]]) for c in cams], axis=1)
    >>> np.round(triangulate_linear(cams, px), 6)
    array([[0.1, 0.2, 1. ]])
    """
    pixels = check_pixels(cameras, pixels)
    return triangulate_normalised(cameras, normalised_coordinates(cameras, pixels))
