"""Bundle adjustment of a rig calibration (Triggs et al. 2000; OpenCV's projection model).

All intrinsics, camera poses and board poses are refined together by minimising the corners'
reprojection error (``scipy.optimize.least_squares`` with a sparse Jacobian pattern and a
robust soft-L1 loss), one camera held fixed to fix the gauge. ``project_board`` is OpenCV's
projection written out over all observations at once.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from threadpoolctl import threadpool_limits

from clothcap.camera.board import Board, rotation_matrices
from clothcap.camera.model import distortion_count_problem
from clothcap.camera.observe import BoardObservations


@dataclass(frozen=True)
class _Layout:
    """Where each unknown lives in the parameter vector of the bundle adjustment."""

    n_cameras: int
    fixed: int  # the camera whose pose fixes the gauge
    views: np.ndarray  # (V',) view indices with a board pose to fit

    @property
    def n_params(self) -> int:
        return 9 * self.n_cameras + 6 * (self.n_cameras - 1) + 6 * len(self.views)

    def unpack(self, x: np.ndarray):
        C = self.n_cameras
        intr = x[: 9 * C].reshape(C, 9)
        free = x[9 * C : 9 * C + 6 * (C - 1)].reshape(C - 1, 6)
        cam = np.insert(free, self.fixed, 0.0, axis=0)
        brd = x[9 * C + 6 * (C - 1) :].reshape(-1, 6)
        return intr, cam[:, :3], cam[:, 3:], brd[:, :3], brd[:, 3:]

    def pack(self, intr, cam_r, cam_t, brd_r, brd_t) -> np.ndarray:
        cam = np.delete(np.hstack([cam_r, cam_t]), self.fixed, axis=0)
        return np.concatenate([intr.ravel(), cam.ravel(), np.hstack([brd_r, brd_t]).ravel()])

    def sparsity(self, camera: np.ndarray, view_slot: np.ndarray) -> coo_matrix:
        """Which parameters each residual depends on (2 residual rows per observation)."""
        C = self.n_cameras
        n = len(camera)
        cols_intr = 9 * camera[:, None] + np.arange(9)
        slot = camera - (camera > self.fixed)
        cols_cam = 9 * C + 6 * slot[:, None] + np.arange(6)
        cols_brd = 9 * C + 6 * (C - 1) + 6 * view_slot[:, None] + np.arange(6)
        has_cam = camera != self.fixed
        cols = [cols_intr, cols_brd] + [np.where(has_cam[:, None], cols_cam, -1)]
        cols = np.hstack(cols)  # (n, 21)
        rows = np.repeat(np.arange(n), cols.shape[1]).reshape(n, -1)
        keep = cols >= 0
        r, c = rows[keep], cols[keep]
        r2 = np.concatenate([2 * r, 2 * r + 1])
        c2 = np.concatenate([c, c])
        return coo_matrix((np.ones(len(r2)), (r2, c2)), shape=(2 * n, self.n_params))


def project_board(
    intr: np.ndarray,
    cam_r: np.ndarray,
    cam_t: np.ndarray,
    brd_r: np.ndarray,
    brd_t: np.ndarray,
    points: np.ndarray,
    camera: np.ndarray,
    view: np.ndarray,
) -> np.ndarray:
    """Pixels of board points, vectorised over observations (OpenCV's distortion model).

    Parameters
    ----------
    intr : (C, 4 + n) float
        fx, fy, cx, cy and each camera's n OpenCV distortion coefficients, n one of
        ``DISTORTION_COUNTS`` (k1, k2, p1, p2[, k3[, k4..k6[, s1..s4[, tau_x, tau_y]]]]);
        the bundle adjustment fits n = 5.
    cam_r, cam_t : (C, 3) float
        World to camera.
    brd_r, brd_t : (V, 3) float
        Board to world.
    points : (n, 3) float
        Board-frame points, metres.
    camera, view : (n,) int

    Returns
    -------
    (n, 2) float
        Pixels.
    """
    # Written out rather than calling cv2.projectPoints once per (camera, view) pair so that one
    # call serves all observations; it is the same model (checked against OpenCV in the tests,
    # for every coefficient count).
    intr = np.asarray(intr, dtype=np.float64)
    problem = distortion_count_problem(intr.shape[1] - 4)
    if problem:
        raise ValueError(f"project_board: {problem}")
    k = np.zeros((len(intr), 14))
    k[:, : intr.shape[1] - 4] = intr[:, 4:]
    Rb = rotation_matrices(brd_r)[view]
    Rc = rotation_matrices(cam_r)[camera]
    Xw = np.einsum("nij,nj->ni", Rb, points) + brd_t[view]
    Xc = np.einsum("nij,nj->ni", Rc, Xw) + cam_t[camera]
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    fx, fy, cx, cy = intr[camera, :4].T
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4 = k[camera, :12].T
    r2 = x * x + y * y
    r4 = r2 * r2
    radial = (1 + r2 * (k1 + r2 * (k2 + r2 * k3))) / (1 + r2 * (k4 + r2 * (k5 + r2 * k6)))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    if np.any(k[:, 12:]):  # a tilted sensor: OpenCV's computeTiltProjectionMatrix
        tilt = _tilt_matrices(k[:, 12], k[:, 13])[camera]
        v = np.einsum("nij,nj->ni", tilt, np.stack([xd, yd, np.ones_like(xd)], axis=1))
        xd, yd = v[:, 0] / v[:, 2], v[:, 1] / v[:, 2]
    return np.stack([fx * xd + cx, fy * yd + cy], axis=1)


def _tilt_matrices(tau_x: np.ndarray, tau_y: np.ndarray) -> np.ndarray:
    """(C, 3, 3) OpenCV's sensor-tilt projection ``proj_z(R_y R_x) R_y R_x`` per camera."""
    cx, sx, cy, sy = np.cos(tau_x), np.sin(tau_x), np.cos(tau_y), np.sin(tau_y)
    one, zero = np.ones_like(cx), np.zeros_like(cx)
    rot_x = np.stack([one, zero, zero, zero, cx, sx, zero, -sx, cx], -1).reshape(-1, 3, 3)
    rot_y = np.stack([cy, zero, -sy, zero, one, zero, sy, zero, cy], -1).reshape(-1, 3, 3)
    rot = rot_y @ rot_x
    r22, r02, r12 = rot[:, 2, 2], rot[:, 0, 2], rot[:, 1, 2]
    proj = np.stack([r22, zero, -r02, zero, r22, -r12, zero, zero, one], -1).reshape(-1, 3, 3)
    return proj @ rot


def bundle_adjust(
    board: Board,
    observations: BoardObservations,
    intr: np.ndarray,
    cam_r: np.ndarray,
    cam_t: np.ndarray,
    brd_r: np.ndarray,
    brd_t: np.ndarray,
    fixed: int,
    f_scale_px: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Refine all intrinsics, camera poses and board poses by minimising reprojection error.

    Parameters
    ----------
    board : Board
    observations : BoardObservations
    intr : (C, 9) float ndarray
        fx, fy, cx, cy, k1, k2, p1, p2, k3 per camera.
    cam_r, cam_t : (C, 3) float ndarray
        Root frame to camera (Rodrigues; metres).
    brd_r, brd_t : (V, 3) float ndarray
        Board to root frame (NaN rows: views nobody saw).
    fixed : int
        The camera whose pose stays put (the gauge).
    f_scale_px : float
        Residual size, pixels, beyond which the soft-L1 loss stops trusting a corner.

    Returns
    -------
    tuple of ndarray
        The refined (intr, cam_r, cam_t, brd_r, brd_t); NaN rows of ``brd_r`` stay NaN.
    """
    obs = observations
    views = np.flatnonzero(np.all(np.isfinite(brd_r), axis=1))
    layout = _Layout(len(obs.camera_names), fixed, views)
    slot_of_view = np.full(len(obs.views), -1)
    slot_of_view[views] = np.arange(len(views))
    slot = slot_of_view[obs.view]
    if np.any(slot < 0):
        raise ValueError("every observed view needs an initial board pose")
    points = board.object_points[obs.corner]
    target = obs.pixels.ravel()

    def residuals(x: np.ndarray) -> np.ndarray:
        i, cr, ct, br, bt = layout.unpack(x)
        return project_board(i, cr, ct, br, bt, points, obs.camera, slot).ravel() - target

    x0 = layout.pack(intr, cam_r, cam_t, brd_r[views], brd_t[views])
    # The sparse trust-region steps are solved by LSMR, hundreds of short vector operations per
    # step; multi-threaded BLAS only slows those down, so it runs on one thread here.
    with threadpool_limits(limits=1, user_api="blas"):
        sol = least_squares(
            residuals,
            x0,
            jac_sparsity=layout.sparsity(obs.camera, slot),
            loss="soft_l1",
            f_scale=f_scale_px,
            x_scale="jac",
            method="trf",
            ftol=1e-10,
            xtol=1e-10,
            gtol=1e-10,
            max_nfev=200,
            tr_options={"atol": 1e-10, "btol": 1e-10},
        )
    i, cr, ct, br, bt = layout.unpack(sol.x)
    out_r = np.full_like(brd_r, np.nan)
    out_t = np.full_like(brd_t, np.nan)
    out_r[views], out_t[views] = br, bt
    return i, cr, ct, out_r, out_t


def view_rms(
    board: Board,
    observations: BoardObservations,
    intr: np.ndarray,
    cam_r: np.ndarray,
    cam_t: np.ndarray,
    brd_r: np.ndarray,
    brd_t: np.ndarray,
) -> np.ndarray:
    """Reprojection RMS of the board corners per camera and view.

    Parameters
    ----------
    board : Board
    observations : BoardObservations
        C cameras, V views.
    intr, cam_r, cam_t, brd_r, brd_t : ndarray
        The rig and board poses, as in ``project_board``.

    Returns
    -------
    (C, V) float ndarray
        Pixels; NaN where the camera did not see the board in the view.
    """
    obs = observations
    px = project_board(
        intr, cam_r, cam_t, brd_r, brd_t, board.object_points[obs.corner], obs.camera, obs.view
    )
    err2 = np.sum((px - obs.pixels) ** 2, axis=1)
    shape = (len(obs.camera_names), len(obs.views))
    sums, counts = np.zeros(shape), np.zeros(shape)
    np.add.at(sums, (obs.camera, obs.view), err2)
    np.add.at(counts, (obs.camera, obs.view), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(sums / counts)
