"""Multi-view triangulation of identified markers (paper section 4, "3D Reconstruction").

Markers with the same identity in two or more views are triangulated with the textbook
methods [Hartley and Zisserman 2000]: a linear (DLT) estimate on undistorted normalised image
coordinates (``clothcap.camera.triangulate``, the one linear triangulation), refined by
minimising the reprojection error in the distorted images (Levenberg-Marquardt, batched over
markers). Points whose reprojection error exceeds 2 pixels in a view lose that view; points
left with fewer than two views are discarded.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from clothcap.camera.model import CameraGroup
from clothcap.camera.triangulate import (
    check_pixels,
    normalised_coordinates,
    triangulate_linear,
    triangulate_normalised,
)

__all__ = [
    "Reconstruction",
    "project",
    "reconstruct",
    "refine",
    "reprojection_errors",
    "triangulate",
]


@dataclass(frozen=True)
class Reconstruction:
    """Triangulated markers.

    Attributes
    ----------
    points : (r, 3) float, metres
        NaN for discarded rows.
    reprojection_px : (r, C) float, pixels
        Per view; NaN where the view is not used.
    used : (r, C) bool
        The views each point was triangulated from.
    """

    points: np.ndarray
    reprojection_px: np.ndarray
    used: np.ndarray

    @property
    def valid(self) -> np.ndarray:
        """(r,) bool, rows with a 3D point."""
        return np.all(np.isfinite(self.points), axis=1)

    @property
    def mean_reprojection_px(self) -> np.ndarray:
        """(r,) float, pixels: mean reprojection error over each point's views (NaN if none)."""
        n = self.used.sum(axis=1)
        total = np.where(self.used, self.reprojection_px, 0.0).sum(axis=1)
        return np.where(n > 0, total / np.maximum(n, 1), np.nan)


def project(cameras: CameraGroup, points: np.ndarray) -> np.ndarray:
    """Distorted pixel positions of points in every camera.

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    points : (r, 3) float, metres
        The points.

    Returns
    -------
    (r, C, 2) float, pixels
        NaN for NaN points or points behind a camera.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    out = np.full((len(points), len(cameras), 2), np.nan)
    ok = np.all(np.isfinite(points), axis=1)
    for c, cam in enumerate(cameras):
        front = ok.copy()
        front[ok] = cam.depth(points[ok]) > 0
        out[front, c] = cam.project(points[front])
    return out


def reprojection_errors(cameras: CameraGroup, points: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Pixel distance between observed and reprojected markers, per view.

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    points : (r, 3) float, metres
        The points.
    pixels : (r, C, 2) float, pixels
        Observed distorted pixels, NaN where not observed.

    Returns
    -------
    (r, C) float, pixels
        NaN where not observed, inf where behind the camera.
    """
    pixels = check_pixels(cameras, pixels)
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return _view_errors(cameras, points, pixels, np.all(np.isfinite(pixels), axis=2))


def _view_errors(cameras, points, pixels, views) -> np.ndarray:
    """(r, C) reprojection errors, pixels, of the views marked in ``views`` (r, C) bool only
    (the others are not projected): NaN elsewhere, inf where the point is NaN or behind the
    camera."""
    out = np.full(views.shape, np.nan)
    for c, cam in enumerate(cameras):
        sel = np.flatnonzero(views[:, c])
        if len(sel) == 0:
            continue
        pts = points[sel]
        ok = np.all(np.isfinite(pts), axis=1)
        ok[ok] = cam.depth(pts[ok]) > 0
        e = np.full(len(sel), np.inf)
        e[ok] = np.linalg.norm(cam.project(pts[ok]) - pixels[sel[ok], c], axis=1)
        out[sel, c] = np.where(np.isfinite(e), e, np.inf)
    return out


def _residuals_and_jacobian(cameras, points, pixels, seen):
    """Stacked residuals (r, C, 2) and Jacobians (r, C, 2, 3) of the distorted projections."""
    r = len(points)
    res = np.zeros((r, len(cameras), 2))
    jac = np.zeros((r, len(cameras), 2, 3))
    for c, cam in enumerate(cameras):
        rows = np.flatnonzero(seen[:, c])
        if len(rows) == 0:
            continue
        px, j = cv2.projectPoints(
            points[rows], cam.rotation, cam.translation, cam.matrix, cam.distortions
        )
        res[rows, c] = px.reshape(-1, 2) - pixels[rows, c]
        # d(pixel)/d(point) = d(pixel)/d(translation) @ R, since camera coords are R X + t.
        jac[rows, c] = j[:, 3:6].reshape(-1, 2, 3) @ cam.R
    return res, jac


def refine(
    cameras: CameraGroup, points: np.ndarray, pixels: np.ndarray, iterations: int = 10
) -> np.ndarray:
    """Minimise each point's reprojection error (distortion included), Levenberg-Marquardt.

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    points : (r, 3) float, metres
        Initial estimates (NaN rows, and rows seen in fewer than two views, are left alone).
    pixels : (r, C, 2) float, pixels
        Distorted pixels, NaN where not observed.
    iterations : int
        Largest number of Levenberg-Marquardt steps.

    Returns
    -------
    (r, 3) float, metres
        The refined points.
    """
    pixels = check_pixels(cameras, pixels)
    points = np.array(points, dtype=np.float64)
    seen = np.all(np.isfinite(pixels), axis=2) & np.all(np.isfinite(points), axis=1)[:, None]
    live = np.flatnonzero(seen.sum(axis=1) >= 2)
    if len(live) == 0:
        return points
    x, pix, sn = points[live], pixels[live], seen[live]
    res, jac = _residuals_and_jacobian(cameras, x, pix, sn)
    cost = (res**2).sum(axis=(1, 2))
    lam = np.full(len(x), 1e-3)
    active = np.arange(len(x))  # the points still moving
    for _ in range(iterations):
        j, r = jac[active], res[active]
        h = np.einsum("rcki,rckj->rij", j, j)
        g = np.einsum("rcki,rck->ri", j, r)
        damp = lam[active, None, None] * (np.trace(h, axis1=1, axis2=2)[:, None, None] / 3 + 1e-12)
        step = np.linalg.solve(h + damp * np.eye(3), -g[:, :, None])[:, :, 0]
        # A point whose step is under 1e-10 m has converged: it is not evaluated again.
        moving = ~np.all(np.abs(step) < 1e-10, axis=1)
        active, step = active[moving], step[moving]
        if len(active) == 0:
            break
        trial = x[active] + step
        res_t, jac_t = _residuals_and_jacobian(cameras, trial, pix[active], sn[active])
        cost_t = (res_t**2).sum(axis=(1, 2))
        better = np.isfinite(cost_t) & (cost_t < cost[active])
        moved = active[better]
        x[moved], res[moved], jac[moved], cost[moved] = (
            trial[better],
            res_t[better],
            jac_t[better],
            cost_t[better],
        )
        lam[active] = np.where(better, lam[active] * 0.1, lam[active] * 10.0)
    points[live] = x
    return points


def triangulate(cameras: CameraGroup, pixels: np.ndarray, refine_points: bool = True) -> np.ndarray:
    """Triangulate markers seen in two or more views: DLT, then nonlinear refinement.

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    pixels : (r, C, 2) float, pixels
        Distorted pixel positions; NaN where a view does not see it.
    refine_points : bool
        Refine the DLT points (``refine``); False returns the linear triangulation.

    Returns
    -------
    (r, 3) float, metres
        NaN for rows with fewer than two views.
    """
    points = triangulate_linear(cameras, pixels)
    return refine(cameras, points, pixels) if refine_points else points


def reconstruct(
    cameras: CameraGroup,
    pixels: np.ndarray,
    max_reprojection_px: float = 2.0,
    min_views: int = 2,
    leave_one_out: bool = True,
) -> Reconstruction:
    """Triangulate and prune by reprojection error.

    While a point's worst view reprojects further than ``max_reprojection_px``, that view is
    dropped (a point with only ``min_views`` views is discarded instead) and the point is
    triangulated again. With ``leave_one_out``, a point seen in more views than
    ``min_views`` is also judged by its worst view's error against the point triangulated
    from its other views (linear triangulation), so one wrong view cannot hide by pulling
    the point towards itself.

    Parameters
    ----------
    cameras : CameraGroup
        C cameras.
    pixels : (r, C, 2) float, pixels
        Distorted pixels, NaN where not observed.
    max_reprojection_px : float, pixels
        Largest reprojection error a view may keep.
    min_views : int
        Fewest views a point is kept with, >= 2.
    leave_one_out : bool
        Also judge the worst view against the point of the other views.

    Returns
    -------
    Reconstruction
        Points (NaN for discarded rows), per-view errors and the views used.
    """
    pixels = check_pixels(cameras, pixels)
    if min_views < 2:
        raise ValueError("min_views must be at least 2")
    used = np.all(np.isfinite(pixels), axis=2)
    used[used.sum(axis=1) < min_views] = False
    points = np.full((len(pixels), 3), np.nan)
    err = np.full(used.shape, np.nan)
    todo = np.flatnonzero(used.any(axis=1))
    normalised = normalised_coordinates(cameras, np.where(used[:, :, None], pixels, np.nan))
    for _ in range(len(cameras)):
        if len(todo) == 0:
            break
        pix = np.where(used[todo, :, None], pixels[todo], np.nan)
        xy = np.where(used[todo, :, None], normalised[todo], np.nan)
        points[todo] = refine(cameras, triangulate_normalised(cameras, xy), pix)
        err[todo] = _view_errors(cameras, points[todo], pix, used[todo])
        e = np.where(used[todo], err[todo], -1.0)
        worst = np.argmax(e, axis=1)
        crit = e[np.arange(len(todo)), worst]
        many = np.flatnonzero(used[todo].sum(axis=1) > min_views)
        if leave_one_out and len(many):
            rest = xy[many].copy()
            rest[np.arange(len(many)), worst[many]] = np.nan
            one = np.zeros((len(many), len(cameras)), dtype=bool)
            one[np.arange(len(many)), worst[many]] = True
            d = _view_errors(cameras, triangulate_normalised(cameras, rest), pix[many], one)
            d = d[np.arange(len(many)), worst[many]]
            crit[many] = np.maximum(crit[many], np.where(np.isfinite(d), d, np.inf))
        bad = crit > max_reprojection_px
        rows = todo[bad]
        few = used[rows].sum(axis=1) <= min_views
        used[rows[few]] = False
        used[rows[~few], worst[bad][~few]] = False
        todo = rows[~few]
    gone = ~used.any(axis=1)
    points[gone] = np.nan
    err[~used] = np.nan
    return Reconstruction(points, err, used)
