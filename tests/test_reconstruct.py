"""3D reconstruction (paper section 4): triangulation with lens distortion, reprojection pruning."""

import dataclasses

import numpy as np
import pytest

from clothcap.camera import CameraGroup, look_at
from clothcap.reconstruct import (
    reconstruct,
    reprojection_errors,
    triangulate,
    triangulate_linear,
)

DISTORTED = (-0.25, 0.12, 0.002, -0.001, -0.02)


def _rig(n=4, distortions=DISTORTED):
    cams = []
    for k in range(n):
        a = 2 * np.pi * k / n
        eye = [2.0 * np.cos(a), 2.0 * np.sin(a), 0.5 + 0.3 * (k % 2)]
        cams.append(look_at(f"c{k}", eye, [0, 0, 0], (640, 480), 60.0, distortions=distortions))
    return CameraGroup(tuple(cams))


def _points(n=500, seed=0, spread=0.4):
    return np.random.default_rng(seed).uniform(-spread, spread, (n, 3))


def _observe(cams, points, noise=0.0, seed=1):
    rng = np.random.default_rng(seed)
    px = np.stack([c.project(points) for c in cams], axis=1)
    return px + rng.normal(0, noise, px.shape) if noise else px


def test_triangulation_is_exact_without_noise_and_includes_distortion():
    cams = _rig()
    pts = _points(500, spread=0.8)
    px = _observe(cams, pts)
    assert np.abs(triangulate_linear(cams, px) - pts).max() < 1e-9
    assert np.abs(triangulate(cams, px) - pts).max() < 1e-9
    # The same pixels through the same cameras without their distortion miss by millimetres.
    pinhole = CameraGroup(tuple(dataclasses.replace(c, distortions=np.zeros(5)) for c in cams))
    assert np.median(np.linalg.norm(triangulate(pinhole, px) - pts, axis=1)) > 0.002
    # Two views suffice; missing views are NaN.
    two = px.copy()
    two[:, 2:] = np.nan
    assert np.abs(triangulate(cams, two) - pts).max() < 1e-9
    one = px.copy()
    one[:, 1:] = np.nan
    assert np.isnan(triangulate(cams, one)).all()


def test_nonlinear_refinement_lowers_the_reprojection_error():
    cams = _rig()
    pts = _points()
    px = _observe(cams, pts, noise=0.5)
    lin = triangulate_linear(cams, px)
    ref = triangulate(cams, px)
    e_lin = (reprojection_errors(cams, lin, px) ** 2).sum(axis=1)
    e_ref = (reprojection_errors(cams, ref, px) ** 2).sum(axis=1)
    assert np.all(e_ref <= e_lin + 1e-9)
    assert e_ref.mean() < 0.99 * e_lin.mean()
    # Error about the noise level: 4 views, 3 dof -> rms residual 0.5 * sqrt(5/8) px.
    rms = np.sqrt(e_ref.sum() / (len(pts) * 8))
    assert rms == pytest.approx(0.5 * np.sqrt(5 / 8), rel=0.1)


def test_points_with_reprojection_over_2px_are_discarded():
    cams = _rig()
    pts = _points(300)
    px = _observe(cams, pts, noise=0.2)
    # Rows 0..99: a wrong observation in view 3 (12 px off); rows 100..149: only two views,
    # one of them wrong.
    px[:100, 3] += [12.0, -9.0]
    px[100:150, 2:] = np.nan
    px[100:150, 1] += [0.0, 15.0]
    rec = reconstruct(cams, px, max_reprojection_px=2.0)
    assert not rec.used[:100, 3].any()  # the wrong view is dropped ...
    assert rec.used[:100, :3].all()  # ... the others kept
    assert np.abs(rec.points[:100] - pts[:100]).max() < 0.005
    assert not rec.valid[100:150].any()  # two views that disagree: no point
    assert rec.valid[150:].all() and rec.used[150:].all()
    assert np.nanmax(rec.reprojection_px) <= 2.0
    assert rec.mean_reprojection_px[150:].mean() < 0.3


def test_one_wrong_view_cannot_hide_by_pulling_the_point():
    cams = _rig(6)
    pts = _points(200)
    px = _observe(cams, pts, noise=0.1)
    # 2.6 px off in one of six views: plain residuals stay under 2 px (the point moves
    # towards the wrong view), the residual against the other five views does not.
    px[:, 0] += [2.6 / np.sqrt(2), 2.6 / np.sqrt(2)]
    plain = reconstruct(cams, px, leave_one_out=False)
    assert plain.used[:, 0].mean() > 0.5
    rec = reconstruct(cams, px)
    assert not rec.used[:, 0].any()
    assert rec.used[:, 1:].all()


def test_reconstruct_rejects_bad_shapes():
    cams = _rig()
    with pytest.raises(ValueError):
        triangulate(cams, np.zeros((5, 3, 2)))
    with pytest.raises(ValueError):
        reconstruct(cams, np.zeros((5, 4, 2)), min_views=1)
