"""Calibrating a rig from synchronized images of a board (Zhang 2000; Bouguet's toolbox).

1. Every camera's intrinsics on its own (``cv2.calibrateCamera``), with the board's pose in
   each view it saw.
2. The cameras' poses in one frame: a relative pose for every pair of cameras from the views
   they share, chained over the spanning tree of cameras that maximises the shared views.
3. A bundle adjustment of all intrinsics, camera poses and board poses together
   (``scipy.optimize.least_squares``, sparse Jacobian pattern, robust loss), one camera held
   fixed to fix the gauge.
4. The world frame: a board lying on the floor (origin at its corner 0, z up) or a chosen
   camera. Scale is the board's square size.

Observations are flat arrays, one row per corner seen, so every stage is vectorised. This
module composes the steps: the observations come from ``clothcap.camera.observe``, the
adjustment from ``clothcap.camera.bundle``, the report and its plot from
``clothcap.camera.calibreport``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial.transform import Rotation

from clothcap.camera.board import Board, BoardPoses, rotation_matrices
from clothcap.camera.bundle import bundle_adjust, view_rms
from clothcap.camera.calibreport import (
    RigCalibration,
    calibration_report,
)
from clothcap.camera.defaults import CALIBRATION_MIN_VIEWS, CALIBRATION_WORLD
from clothcap.camera.model import Camera, CameraGroup
from clothcap.camera.observe import (
    BoardObservations,
)
from clothcap.errors import ClothcapError

__all__ = [
    "FLOOR_ROTATION",
    "Intrinsics",
    "calibrate_intrinsics",
    "calibrate_rig",
    "chain_extrinsics",
]

# Board frame of a board lying face up on the floor, in the world (z up): x along x, z down.
FLOOR_ROTATION = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Intrinsics:
    """One camera calibrated on its own (``cv2.calibrateCamera``).

    Attributes
    ----------
    matrix : (3, 3) float, pixels
        Intrinsics K.
    distortions : (5,) float
        [k1, k2, p1, p2, k3] (OpenCV's default model, which this fits).
    rms : float, pixels
        Reprojection RMS.
    views : (k,) int
        The views used.
    view_rms : (k,) float, pixels
        Reprojection RMS of each view used.
    rotations, translations : (k, 3) float
        Board to camera per view used: Rodrigues vectors, and metres.
    """

    matrix: np.ndarray
    distortions: np.ndarray
    rms: float
    views: np.ndarray
    view_rms: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray


# --------------------------------------------------------------------------- intrinsics


def calibrate_intrinsics(
    board: Board, observations: BoardObservations, camera: int, min_views: int = 4
) -> Intrinsics:
    """Calibrate one camera alone from the views in which it saw the board.

    Parameters
    ----------
    board : Board
    observations : BoardObservations
    camera : int
        Index into ``observations.camera_names``.
    min_views : int
        Fewer usable views is an error naming the camera.

    Returns
    -------
    Intrinsics
        OpenCV's 5-coefficient model, with the board's pose in each view used.

    Raises
    ------
    ClothcapError
        When the board was found in fewer than ``min_views`` views.
    """
    obs = observations
    name = obs.camera_names[camera]
    mine = obs.camera == camera
    views = np.unique(obs.view[mine])
    if len(views) < min_views:
        raise ClothcapError(
            f"camera {name!r}: the board was found in {len(views)} view(s); "
            f"calibrating it needs at least {min_views}"
        )
    objpts, imgpts = [], []
    for v in views:  # one list entry per view is what calibrateCamera takes
        rows = mine & (obs.view == v)
        objpts.append(board.object_points[obs.corner[rows]].astype(np.float32))
        imgpts.append(obs.pixels[rows].astype(np.float32).reshape(-1, 1, 2))
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    rms, K, dist, rvecs, tvecs, _, _, per_view = cv2.calibrateCameraExtended(
        objpts, imgpts, obs.sizes[camera], None, None, criteria=crit
    )
    return Intrinsics(
        matrix=np.asarray(K, float),
        distortions=np.asarray(dist, float).ravel(),  # no flags: OpenCV's 5 coefficients
        rms=float(rms),
        views=views,
        view_rms=np.asarray(per_view, float).ravel(),
        rotations=np.asarray(rvecs, float).reshape(-1, 3),
        translations=np.asarray(tvecs, float).reshape(-1, 3),
    )


# --------------------------------------------------------------------------- extrinsics


def chain_extrinsics(
    intrinsics: Sequence[Intrinsics], camera_names: Sequence[str], root: int
) -> tuple[np.ndarray, np.ndarray]:
    """Camera poses relative to camera ``root`` from the board poses each camera saw.

    Pairwise relative poses (averaged over shared views) are chained along the spanning tree of
    cameras that maximises the number of shared views.

    Parameters
    ----------
    intrinsics : sequence of Intrinsics
        One per camera, with the board poses it saw.
    camera_names : sequence of str
        Camera names (for the error).
    root : int
        The camera whose frame the poses are in.

    Returns
    -------
    (C, 3) float ndarray, (C, 3) float ndarray
        Rotations (Rodrigues) and translations, root frame to each camera. ClothcapError
        naming the cameras not linked to the others by shared views.

    Raises
    ------
    ClothcapError
        When some cameras share no board view with the root camera or any camera linked to it.
    """
    C = len(intrinsics)
    poses = [
        {
            int(v): (cv2.Rodrigues(r)[0], t)
            for v, r, t in zip(i.views, i.rotations, i.translations, strict=True)
        }
        for i in intrinsics
    ]
    shared = np.zeros((C, C), int)
    for a in range(C):
        for b in range(a + 1, C):
            shared[a, b] = shared[b, a] = len(poses[a].keys() & poses[b].keys())
    n_parts, labels = connected_components(shared > 0, directed=False)
    if n_parts > 1:
        lonely = [camera_names[c] for c in range(C) if labels[c] != labels[root]]
        raise ClothcapError(
            f"camera(s) {', '.join(lonely)} share no board view with camera "
            f"{camera_names[root]!r} or any camera linked to it; film the board so that every "
            "camera sees it together with another"
        )
    weights = np.where(shared > 0, 1.0 / np.maximum(shared, 1), 0.0)
    tree = minimum_spanning_tree(weights)
    order, parent = breadth_first_order(tree, root, directed=False)
    R = np.zeros((C, 3, 3))
    t = np.zeros((C, 3))
    R[root] = np.eye(3)
    for c in order[1:]:
        p = parent[c]
        rel_R, rel_t = [], []
        for v in poses[p].keys() & poses[c].keys():
            Rp, tp = poses[p][v]
            Rc, tc = poses[c][v]
            Rpc = Rc @ Rp.T  # camera p to camera c
            rel_R.append(Rpc)
            rel_t.append(tc - Rpc @ tp)
        Rpc = Rotation.from_matrix(np.array(rel_R)).mean().as_matrix()
        tpc = np.median(np.array(rel_t), axis=0)
        R[c] = Rpc @ R[p]
        t[c] = Rpc @ t[p] + tpc
    return Rotation.from_matrix(R).as_rotvec(), t


def _initial_board_poses(
    intrinsics: Sequence[Intrinsics], cam_R: np.ndarray, cam_t: np.ndarray, n_views: int
) -> tuple[np.ndarray, np.ndarray]:
    """Board to root-frame poses per view, averaged over the cameras that saw the board."""
    rots: list[list[np.ndarray]] = [[] for _ in range(n_views)]
    trans: list[list[np.ndarray]] = [[] for _ in range(n_views)]
    Rc_all = rotation_matrices(cam_R)
    for c, intr in enumerate(intrinsics):
        Rcv = rotation_matrices(intr.rotations)
        Rc = Rc_all[c]
        for k, v in enumerate(intr.views):
            rots[v].append(Rc.T @ Rcv[k])
            trans[v].append(Rc.T @ (intr.translations[k] - cam_t[c]))
    R = np.full((n_views, 3), np.nan)
    t = np.full((n_views, 3), np.nan)
    for v in range(n_views):
        if rots[v]:
            R[v] = Rotation.from_matrix(np.array(rots[v])).mean().as_rotvec()
            t[v] = np.mean(trans[v], axis=0)
    return R, t


# --------------------------------------------------------------------------- the whole


def calibrate_rig(
    board: Board,
    observations: BoardObservations,
    world: str = CALIBRATION_WORLD,
    min_views: int = CALIBRATION_MIN_VIEWS,
    drop_bad_views: bool = True,
) -> RigCalibration:
    """Calibrate every camera and the rig from board observations.

    Parameters
    ----------
    board : Board
    observations : BoardObservations
    world : str
        ``floor`` (the board in the first view lies on the floor), ``floor:VIEW`` (the view
        with that label), or ``camera:NAME``.
    min_views : int
        The least number of views a camera must see the board in.
    drop_bad_views : bool
        Refit without the views flagged as bad (they stay in the report).

    Returns
    -------
    RigCalibration
        Cameras in the order of ``observations.camera_names``.

    Raises
    ------
    ClothcapError
        When the floor board's view fits badly in every camera (choose another with
        ``--world floor:VIEW``), or a camera cannot be calibrated or linked to the rig.
    """
    obs = observations
    C = len(obs.camera_names)
    kind, _, arg = world.partition(":")
    root, floor_view = _world_choice(obs, world)
    _check_view_counts(obs, min_views)
    intrinsics = [calibrate_intrinsics(board, obs, c, min_views) for c in range(C)]
    cam_r, cam_t = chain_extrinsics(intrinsics, obs.camera_names, root)
    brd_r, brd_t = _initial_board_poses(intrinsics, cam_r, cam_t, len(obs.views))
    intr0 = np.array(
        [
            [i.matrix[0, 0], i.matrix[1, 1], i.matrix[0, 2], i.matrix[1, 2], *i.distortions]
            for i in intrinsics
        ]
    )
    intr, cam_r, cam_t, brd_r, brd_t = bundle_adjust(
        board, obs, intr0, cam_r, cam_t, brd_r, brd_t, fixed=root
    )
    # Views that fit far worse than the rest (a misdetected board, motion blur) are flagged
    # and left out of a second adjustment.
    first_rms = view_rms(board, obs, intr, cam_r, cam_t, brd_r, brd_t)
    flagged = _flag_views(first_rms)
    fit = obs
    if drop_bad_views and flagged.any():
        fit = obs.subset(~flagged[obs.camera, obs.view])
        unseen = ~fit.seen().any(axis=0)
        brd_r[unseen] = np.nan
        brd_t[unseen] = np.nan
        intr, cam_r, cam_t, brd_r, brd_t = bundle_adjust(
            board, fit, intr, cam_r, cam_t, brd_r, brd_t, fixed=root
        )
    if kind == "floor" and not np.all(np.isfinite(brd_r[floor_view])):
        raise ClothcapError(
            f"the floor board (view {obs.views[floor_view]}) fits badly in every camera; "
            "choose another view with --world floor:VIEW"
        )
    if kind == "floor":
        cam_r, cam_t, brd_r, brd_t = _to_floor_frame(cam_r, cam_t, brd_r, brd_t, floor_view)
        world_text = f"floor (the board in view {obs.views[floor_view]})"
    else:
        world_text = f"camera {arg}"
    cams = tuple(
        Camera(
            name=obs.camera_names[c],
            size=obs.sizes[c],
            matrix=np.array([[intr[c, 0], 0, intr[c, 2]], [0, intr[c, 1], intr[c, 3]], [0, 0, 1]]),
            distortions=intr[c, 4:9],
            rotation=cam_r[c],
            translation=cam_t[c],
        )
        for c in range(C)
    )
    cameras = CameraGroup(cams, {"board": board.describe(), "world": world_text})
    poses = BoardPoses(brd_r, brd_t)
    report = calibration_report(
        board,
        obs,
        fit,
        cameras,
        poses,
        np.array([i.rms for i in intrinsics]),
        flagged,
        first_rms,
        world_text,
    )
    return RigCalibration(cameras, poses, report)


def _world_choice(obs: BoardObservations, world: str) -> tuple[int, int | None]:
    """The camera that fixes the gauge and, for a floor world, the floor board's view."""
    kind, _, arg = world.partition(":")
    if kind == "camera":
        if arg not in obs.camera_names:
            raise ClothcapError(
                f"--world camera:{arg}: no camera {arg!r}; "
                f"the cameras are {', '.join(obs.camera_names)}"
            )
        return obs.camera_names.index(arg), None
    if kind == "floor":
        root = int(np.argmax(np.bincount(obs.camera, minlength=len(obs.camera_names))))
        return root, _floor_view(obs, arg, obs.seen())
    raise ClothcapError(f"--world {world!r}: expected floor, floor:VIEW or camera:NAME")


def _check_view_counts(obs: BoardObservations, min_views: int) -> None:
    """ClothcapError naming the cameras that found the board in fewer than ``min_views``."""
    seen = obs.seen()
    short = [n for n, k in zip(obs.camera_names, seen.sum(1), strict=True) if k < min_views]
    if short:
        counts = ", ".join(
            f"{n} ({int(k)})"
            for n, k in zip(obs.camera_names, seen.sum(1), strict=True)
            if n in short
        )
        raise ClothcapError(
            f"camera(s) {counts} found the board in fewer than {min_views} views; "
            "film the board longer in front of them"
        )


def _floor_view(obs: BoardObservations, arg: str, seen: np.ndarray) -> int:
    labels = list(obs.views)
    if not arg:
        if not seen[:, 0].any():
            raise ClothcapError(
                f"--world floor: no camera found the board in the first view ({labels[0]}), "
                "where it should lie on the floor; name the floor view with floor:VIEW or use "
                "camera:NAME"
            )
        return 0
    if arg in labels:
        v = labels.index(arg)
    else:
        matches = [i for i, lab in enumerate(labels) if lab.lstrip("0") == arg.lstrip("0")]
        if not matches:
            raise ClothcapError(f"--world floor:{arg}: there is no view {arg!r}")
        v = matches[0]
    if not seen[:, v].any():
        raise ClothcapError(f"--world floor:{arg}: no camera found the board in that view")
    return v


def _to_floor_frame(cam_r, cam_t, brd_r, brd_t, floor_view: int):
    """Re-express everything in the frame of the floor board (z up, origin at its corner 0)."""
    Rf = cv2.Rodrigues(brd_r[floor_view])[0]
    tf = brd_t[floor_view].copy()
    M = Rf @ FLOOR_ROTATION  # world to root: X_root = M X_world + tf
    Rc = rotation_matrices(cam_r)
    new_cam_R = Rc @ M
    new_cam_t = np.einsum("cij,j->ci", Rc, tf) + cam_t
    ok = np.all(np.isfinite(brd_r), axis=1)
    new_brd_r = np.full_like(brd_r, np.nan)
    new_brd_t = np.full_like(brd_t, np.nan)
    Rb = rotation_matrices(brd_r[ok])
    new_brd_r[ok] = Rotation.from_matrix(M.T @ Rb).as_rotvec()
    new_brd_t[ok] = (brd_t[ok] - tf) @ M  # M^T (t - tf), row-wise
    return Rotation.from_matrix(new_cam_R).as_rotvec(), new_cam_t, new_brd_r, new_brd_t


def _flag_views(rms: np.ndarray) -> np.ndarray:
    """(C, V) bool: views whose RMS exceeds three times the median and half a pixel."""
    finite = rms[np.isfinite(rms)]
    limit = max(3.0 * float(np.median(finite)), 0.5)
    return np.nan_to_num(rms, nan=0.0) > limit
