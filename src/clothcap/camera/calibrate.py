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

Observations are flat arrays, one row per corner seen, so every stage is vectorised.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import breadth_first_order, connected_components, minimum_spanning_tree
from scipy.spatial.transform import Rotation
from threadpoolctl import threadpool_limits

from clothcap.camera.board import (
    Board,
    BoardDetection,
    BoardPoses,
    detect_board,
    rotation_matrices,
)
from clothcap.camera.model import Camera, CameraGroup, distortion_count_problem
from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path, write_text_atomic

# Board frame of a board lying face up on the floor, in the world (z up): x along x, z down.
FLOOR_ROTATION = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class BoardObservations:
    """Board corners seen by the cameras of a rig over a sequence of synchronized views.

    cameras : tuple of str, camera names
    sizes : tuple of (width, height) int, pixels, one per camera
    views : tuple of str, a label per view (frame number or image name)
    camera, view, corner : (n,) int, which camera saw which corner id in which view
    pixels : (n, 2) float, where, pixels
    skipped : tuple of str, images (``CAM/VIEW``) in which no board was found
    """

    cameras: tuple[str, ...]
    sizes: tuple[tuple[int, int], ...]
    views: tuple[str, ...]
    camera: np.ndarray
    view: np.ndarray
    corner: np.ndarray
    pixels: np.ndarray
    skipped: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        n = len(self.camera)
        if not (len(self.view) == len(self.corner) == len(self.pixels) == n):
            raise ValueError("camera, view, corner and pixels must have one row per corner")
        if len(self.sizes) != len(self.cameras):
            raise ValueError("need one image size per camera")

    def seen(self) -> np.ndarray:
        """(n_cameras, n_views) bool: the camera found the board in the view."""
        out = np.zeros((len(self.cameras), len(self.views)), bool)
        out[self.camera, self.view] = True
        return out

    def subset(self, keep: np.ndarray) -> BoardObservations:
        """The observations (rows) where ``keep`` (n,) bool is true."""
        return BoardObservations(
            self.cameras,
            self.sizes,
            self.views,
            self.camera[keep],
            self.view[keep],
            self.corner[keep],
            self.pixels[keep],
            self.skipped,
        )


@dataclass(frozen=True)
class Intrinsics:
    """One camera calibrated on its own (``cv2.calibrateCamera``).

    matrix : (3, 3) float, K, pixels
    distortions : (5,) float, [k1, k2, p1, p2, k3] (OpenCV's default model, which this fits)
    rms : float, reprojection RMS, pixels
    views : (k,) int, the views used
    view_rms : (k,) float, pixels
    rotations, translations : (k, 3) float, board to camera (Rodrigues; metres)
    """

    matrix: np.ndarray
    distortions: np.ndarray
    rms: float
    views: np.ndarray
    view_rms: np.ndarray
    rotations: np.ndarray
    translations: np.ndarray


@dataclass(frozen=True)
class CalibrationReport:
    """How well the rig fits its observations.

    cameras : tuple of str
    intrinsic_rms : (C,) float, each camera calibrated alone, pixels
    camera_rms : (C,) float, after the bundle adjustment, pixels
    rms : float, all observations after the bundle adjustment, pixels
    view_rms : (C, V) float, per camera and view, pixels (NaN: board not seen)
    flagged : tuple of (camera, view label, rms px): views that fit far worse than the rest
    skipped : tuple of str, images in which no board was found
    n_views : (C,) int, views in which each camera found the board
    spacing_m : (mean, std) metres, of neighbouring corners triangulated from the cameras
    world : str, how the world frame was chosen
    """

    cameras: tuple[str, ...]
    views: tuple[str, ...]
    intrinsic_rms: np.ndarray
    camera_rms: np.ndarray
    rms: float
    view_rms: np.ndarray
    flagged: tuple[tuple[str, str, float], ...]
    skipped: tuple[str, ...]
    n_views: np.ndarray
    spacing_m: tuple[float, float]
    world: str
    square_m: float = 0.0
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        cams = []
        for i, name in enumerate(self.cameras):
            cams.append(
                {
                    "name": name,
                    "n_views": int(self.n_views[i]),
                    "intrinsic_rms_px": float(self.intrinsic_rms[i]),
                    "bundle_rms_px": float(self.camera_rms[i]),
                }
            )
        views = {
            cam: {
                self.views[v]: round(float(self.view_rms[c, v]), 4)
                for v in range(len(self.views))
                if np.isfinite(self.view_rms[c, v])
            }
            for c, cam in enumerate(self.cameras)
        }
        return {
            "world": self.world,
            "rms_px": self.rms,
            "cameras": cams,
            "spacing_m": {"mean": self.spacing_m[0], "std": self.spacing_m[1]},
            "square_m": self.square_m,
            "flagged_views": [
                {"camera": c, "view": v, "rms_px": float(r)} for c, v, r in self.flagged
            ],
            "skipped_images": list(self.skipped),
            "view_rms_px": views,
        }

    def summary(self) -> str:
        """A few lines of text for people."""
        lines = [
            f"world frame: {self.world}",
            f"bundle RMS {self.rms:.3f} px over {len(self.cameras)} cameras",
        ]
        for i, name in enumerate(self.cameras):
            lines.append(
                f"  {name}: {int(self.n_views[i])} views, alone {self.intrinsic_rms[i]:.3f} px, "
                f"in the rig {self.camera_rms[i]:.3f} px"
            )
        if np.isfinite(self.spacing_m[0]) and self.square_m > 0:
            lines.append(
                f"triangulated corner spacing {self.spacing_m[0] / self.square_m:.4f} "
                f"+- {self.spacing_m[1] / self.square_m:.4f} squares"
            )
        if self.flagged:
            lines.append(
                f"{len(self.flagged)} bad view(s), RMS far above the rest, left out of the fit:"
            )
            lines += [f"  {c} {v}: {r:.2f} px" for c, v, r in self.flagged]
        if self.skipped:
            lines.append(f"{len(self.skipped)} image(s) without a board were skipped")
        return "\n".join(lines)


@dataclass(frozen=True)
class RigCalibration:
    """The result: the rig, the board poses it was fitted to, and how well it fits.

    group : CameraGroup, in the world frame, metres
    board_poses : BoardPoses, board to world, one per view (NaN where no camera saw it)
    report : CalibrationReport
    """

    group: CameraGroup
    board_poses: BoardPoses
    report: CalibrationReport


# --------------------------------------------------------------------------- observing


def observe_board(
    board: Board,
    cameras: Sequence[str],
    views: Sequence[str],
    images: Iterable[tuple[int, int, np.ndarray]],
    progress: Callable[[int], object] | None = None,
) -> BoardObservations:
    """Find the board in every image of a synchronized sequence.

    images : (camera index, view index, (h, w[, 3]) uint8 image) triples, any order
    progress : optional callable told after each image (e.g. a tqdm ``update``)
    returns : the corners found; images without a board are listed in ``skipped``
    """
    cameras, views = tuple(cameras), tuple(str(v) for v in views)
    sizes: list[tuple[int, int] | None] = [None] * len(cameras)
    dets: list[tuple[int, int, BoardDetection]] = []
    skipped = []
    for ci, vi, image in images:
        size = (int(image.shape[1]), int(image.shape[0]))
        if sizes[ci] is None:
            sizes[ci] = size
        elif sizes[ci] != size:
            raise ClothcapError(
                f"camera {cameras[ci]!r}: image {views[vi]} is {size[0]}x{size[1]}, "
                f"earlier ones are {sizes[ci][0]}x{sizes[ci][1]}"
            )
        det = detect_board(board, image)
        if det is None:
            skipped.append(f"{cameras[ci]}/{views[vi]}")
        else:
            dets.append((ci, vi, det))
        if progress is not None:
            progress(1)
    missing = [c for c, s in zip(cameras, sizes, strict=True) if s is None]
    if missing:
        raise ClothcapError(f"camera(s) {', '.join(missing)} have no images")
    return observations_from_detections(board, cameras, sizes, views, dets, skipped)


def observations_from_detections(
    board: Board,
    cameras: Sequence[str],
    sizes: Sequence[tuple[int, int]],
    views: Sequence[str],
    detections: Iterable[tuple[int, int, BoardDetection]],
    skipped: Sequence[str] = (),
) -> BoardObservations:
    """Flatten per-image detections (camera index, view index, detection) into observations."""
    cam, view, corner, pixels = [], [], [], []
    for ci, vi, det in detections:
        k = len(det.ids)
        cam.append(np.full(k, ci))
        view.append(np.full(k, vi))
        corner.append(np.asarray(det.ids, np.int64))
        pixels.append(np.asarray(det.pixels, np.float64).reshape(k, 2))
    if not cam:
        raise ClothcapError(f"the board {board.describe()} was found in none of the images")
    return BoardObservations(
        tuple(cameras),
        tuple((int(w), int(h)) for w, h in sizes),
        tuple(str(v) for v in views),
        np.concatenate(cam),
        np.concatenate(view),
        np.concatenate(corner),
        np.concatenate(pixels),
        tuple(skipped),
    )


@dataclass(frozen=True)
class BoardFootage:
    """Synchronized board images or videos, one source per camera.

    cameras : tuple of str
    views : tuple of str, view labels (image file stems, or video frame numbers)
    sources : tuple, per camera a dict view label -> image path, or a video path
    step : int, every step-th video frame is a view
    """

    cameras: tuple[str, ...]
    views: tuple[str, ...]
    sources: tuple
    step: int = 1

    @property
    def n_images(self) -> int:
        return sum(len(s) if isinstance(s, dict) else len(self.views) for s in self.sources)

    def images(self):
        """Yield (camera index, view index, RGB uint8 image), camera by camera."""
        from clothcap.io.capture import read_image

        index = {v: i for i, v in enumerate(self.views)}
        for ci, src in enumerate(self.sources):
            if isinstance(src, dict):
                for view, path in src.items():
                    yield ci, index[view], read_image(path, require_colour=False)
                continue
            cap = cv2.VideoCapture(str(src))
            try:
                frame = 0
                while frame // self.step < len(self.views):
                    ok, img = cap.read()
                    if not ok:
                        break
                    if frame % self.step == 0:
                        yield ci, frame // self.step, cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
                    frame += 1
            finally:
                cap.release()


def read_board_footage(root: str | os.PathLike, step: int = 1) -> BoardFootage:
    """Find the board footage of a capture folder or of a plain folder.

    A capture (``capture.toml``) uses ``footage/`` and its cameras; otherwise ``root/footage``
    or ``root`` itself holds one sub-folder of images per camera (synchronized by file name)
    or one video per camera (``CAM.mp4``, synchronized by frame number).
    """
    from clothcap.io.capture import IMAGE_EXTS, VIDEO_EXTS, load_capture_info

    root = Path(root)
    if not root.is_dir():
        raise ClothcapError(f"{root}: no such folder")
    if step < 1:
        raise ValueError("step must be >= 1")
    wanted = None
    if (root / "capture.toml").exists():
        wanted = load_capture_info(root).cameras
        folder = root / "footage"
    else:
        folder = root / "footage" if (root / "footage").is_dir() else root
    found: dict[str, object] = {}
    for entry in sorted(folder.iterdir()) if folder.is_dir() else []:
        if entry.is_dir():
            imgs = {p.stem: p for p in sorted(entry.iterdir()) if p.suffix.lower() in IMAGE_EXTS}
            if imgs:
                found[entry.name] = imgs
        elif entry.suffix.lower() in VIDEO_EXTS:
            found[entry.stem] = entry
    if wanted is not None:
        missing = [c for c in wanted if c not in found]
        if missing:
            raise ClothcapError(f"{folder}: no images or video for camera(s) {', '.join(missing)}")
        found = {c: found[c] for c in wanted}
    if not found:
        raise ClothcapError(
            f"{folder}: no footage: expected one folder of images or one video per camera"
        )
    videos = {c: s for c, s in found.items() if not isinstance(s, dict)}
    if videos and len(videos) != len(found):
        raise ClothcapError(f"{folder}: mixes image folders and videos; use one kind")
    if videos:
        counts = {}
        for cam, path in videos.items():
            cap = cv2.VideoCapture(str(path))
            counts[cam] = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
            cap.release()
            if counts[cam] <= 0:
                raise ClothcapError(f"{path}: unreadable video")
        n = (max(counts.values()) + step - 1) // step
        views = tuple(f"{i * step:06d}" for i in range(n))
    else:
        stems = set().union(*(s.keys() for s in found.values()))
        views = tuple(sorted(stems, key=lambda v: (len(v), v)))
    return BoardFootage(tuple(found), views, tuple(found.values()), step)


# --------------------------------------------------------------------------- intrinsics


def calibrate_intrinsics(
    board: Board, observations: BoardObservations, camera: int, min_views: int = 4
) -> Intrinsics:
    """Calibrate one camera alone from the views in which it saw the board.

    camera : index into ``observations.cameras``
    min_views : fewer usable views is an error naming the camera
    """
    obs = observations
    name = obs.cameras[camera]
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
    intrinsics: Sequence[Intrinsics], cameras: Sequence[str], root: int
) -> tuple[np.ndarray, np.ndarray]:
    """Camera poses relative to camera ``root`` from the board poses each camera saw.

    Pairwise relative poses (averaged over shared views) are chained along the spanning tree of
    cameras that maximises the number of shared views.
    returns : rotations (C, 3) Rodrigues, translations (C, 3), root frame to each camera
    raises : ClothcapError naming the cameras not linked to the others by shared views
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
        lonely = [cameras[c] for c in range(C) if labels[c] != labels[root]]
        raise ClothcapError(
            f"camera(s) {', '.join(lonely)} share no board view with camera "
            f"{cameras[root]!r} or any camera linked to it; film the board so that every "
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


# --------------------------------------------------------------------------- bundle adjustment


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

    intr : (C, 9) fx, fy, cx, cy, k1, k2, p1, p2, k3; cam_r, cam_t : (C, 3) root to camera
    brd_r, brd_t : (V, 3) board to root (NaN rows: views nobody saw)
    fixed : the camera whose pose stays put (the gauge)
    f_scale_px : residual size, pixels, beyond which the soft-L1 loss stops trusting a corner
    returns : the refined (intr, cam_r, cam_t, brd_r, brd_t)
    """
    obs = observations
    views = np.flatnonzero(np.all(np.isfinite(brd_r), axis=1))
    layout = _Layout(len(obs.cameras), fixed, views)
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


# --------------------------------------------------------------------------- the whole


def calibrate_rig(
    board: Board,
    observations: BoardObservations,
    world: str = "floor",
    min_views: int = 4,
    drop_bad_views: bool = True,
) -> RigCalibration:
    """Calibrate every camera and the rig from board observations.

    world : ``floor`` (the board in the first view lies on the floor),
        ``floor:VIEW`` (the view with that label), or ``camera:NAME``
    min_views : the least number of views a camera must see the board in
    drop_bad_views : refit without the views flagged as bad (they stay in the report)
    returns : RigCalibration (cameras in the order of ``observations.cameras``)
    """
    obs = observations
    C = len(obs.cameras)
    kind, _, arg = world.partition(":")
    seen = obs.seen()
    if kind == "camera":
        if arg not in obs.cameras:
            raise ClothcapError(
                f"--world camera:{arg}: no camera {arg!r}; the cameras are {', '.join(obs.cameras)}"
            )
        root = obs.cameras.index(arg)
    elif kind == "floor":
        root = int(np.argmax(np.bincount(obs.camera, minlength=C)))
        floor_view = _floor_view(obs, arg, seen)
    else:
        raise ClothcapError(f"--world {world!r}: expected floor, floor:VIEW or camera:NAME")
    short = [n for n, k in zip(obs.cameras, seen.sum(1), strict=True) if k < min_views]
    if short:
        counts = ", ".join(
            f"{n} ({int(k)})" for n, k in zip(obs.cameras, seen.sum(1), strict=True) if n in short
        )
        raise ClothcapError(
            f"camera(s) {counts} found the board in fewer than {min_views} views; "
            "film the board longer in front of them"
        )
    intrinsics = [calibrate_intrinsics(board, obs, c, min_views) for c in range(C)]
    cam_r, cam_t = chain_extrinsics(intrinsics, obs.cameras, root)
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
    view_rms = _view_rms(board, obs, intr, cam_r, cam_t, brd_r, brd_t)
    flagged = _flag(view_rms)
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
    cameras = tuple(
        Camera(
            name=obs.cameras[c],
            size=obs.sizes[c],
            matrix=np.array([[intr[c, 0], 0, intr[c, 2]], [0, intr[c, 1], intr[c, 3]], [0, 0, 1]]),
            distortions=intr[c, 4:9],
            rotation=cam_r[c],
            translation=cam_t[c],
        )
        for c in range(C)
    )
    group = CameraGroup(cameras, {"board": board.describe(), "world": world_text})
    poses = BoardPoses(brd_r, brd_t)
    report = _report(board, obs, fit, group, poses, intrinsics, flagged, view_rms, world_text)
    return RigCalibration(group, poses, report)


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


# --------------------------------------------------------------------------- report


def triangulate(
    group: CameraGroup, camera: np.ndarray, point: np.ndarray, pixels: np.ndarray, n_points: int
) -> np.ndarray:
    """Linear least-squares triangulation of points seen by several cameras.

    camera : (n,) int, camera index of each sighting; point : (n,) int, point id in [0, n_points)
    pixels : (n, 2) float, distorted pixels
    returns : (n_points, 3) float, metres (NaN for points seen by fewer than two cameras)
    """
    camera, point = np.asarray(camera), np.asarray(point)
    pixels = np.asarray(pixels, float).reshape(-1, 2)
    xy = np.zeros_like(pixels)
    for c, cam in enumerate(group):  # one undistortion call per camera, vectorised inside
        rows = camera == c
        if rows.any():
            xy[rows] = cam.undistort(pixels[rows])
    P = np.stack([np.hstack([cam.R, cam.translation[:, None]]) for cam in group])[camera]
    # Each sighting gives two linear equations x P3 - P1 = 0, y P3 - P2 = 0 in homogeneous X;
    # summing A^T A per point and taking its smallest eigenvector solves all points at once.
    A = np.stack([xy[:, :1] * P[:, 2] - P[:, 0], xy[:, 1:] * P[:, 2] - P[:, 1]], axis=1)
    AtA = np.zeros((n_points, 4, 4))
    np.add.at(AtA, point, np.einsum("nki,nkj->nij", A, A))
    count = np.bincount(point, minlength=n_points)
    _, vecs = np.linalg.eigh(AtA + np.eye(4) * (count < 2)[:, None, None])
    X = vecs[:, :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        out = X[:, :3] / X[:, 3:]
    out[count < 2] = np.nan
    return out


def corner_spacing(board: Board, observations: BoardObservations, group: CameraGroup):
    """Distances between neighbouring corners triangulated from all cameras.

    returns : (k,) float, metres (each pair of row or column neighbours seen by two cameras)
    """
    obs = observations
    n = board.n_corners
    X = triangulate(group, obs.camera, obs.view * n + obs.corner, obs.pixels, len(obs.views) * n)
    X = X.reshape(len(obs.views), *board.corner_grid[::-1], 3)
    d = np.concatenate(
        [
            np.linalg.norm(np.diff(X, axis=1), axis=-1).ravel(),
            np.linalg.norm(np.diff(X, axis=2), axis=-1).ravel(),
        ]
    )
    return d[np.isfinite(d)]


def _view_rms(board, obs, intr, cam_r, cam_t, brd_r, brd_t) -> np.ndarray:
    """(C, V) reprojection RMS per camera and view, pixels (NaN: not seen)."""
    px = project_board(
        intr, cam_r, cam_t, brd_r, brd_t, board.object_points[obs.corner], obs.camera, obs.view
    )
    err2 = np.sum((px - obs.pixels) ** 2, axis=1)
    shape = (len(obs.cameras), len(obs.views))
    sums, counts = np.zeros(shape), np.zeros(shape)
    np.add.at(sums, (obs.camera, obs.view), err2)
    np.add.at(counts, (obs.camera, obs.view), 1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(sums / counts)


def _flag(view_rms: np.ndarray) -> np.ndarray:
    """(C, V) bool: views whose RMS exceeds three times the median and half a pixel."""
    finite = view_rms[np.isfinite(view_rms)]
    limit = max(3.0 * float(np.median(finite)), 0.5)
    return np.nan_to_num(view_rms, nan=0.0) > limit


def _report(
    board, obs, fit, group, poses, intrinsics, flagged, first_rms, world_text
) -> CalibrationReport:
    intr = np.array(
        [
            [c.matrix[0, 0], c.matrix[1, 1], c.matrix[0, 2], c.matrix[1, 2], *c.full_distortions]
            for c in group
        ]
    )
    cam_r = np.stack([c.rotation for c in group])
    cam_t = np.stack([c.translation for c in group])
    # A view left out of the fit by every camera has no fitted board pose: its errors are those
    # of the first adjustment, which flagged it; the rest are the final fit's.
    ok = np.all(np.isfinite(poses.rotations), axis=1)
    sub = obs.subset(ok[obs.view])
    view_rms = _view_rms(board, sub, intr, cam_r, cam_t, poses.rotations, poses.translations)
    view_rms = np.where(np.isnan(view_rms) & flagged, first_rms, view_rms)
    px = project_board(
        intr,
        cam_r,
        cam_t,
        poses.rotations,
        poses.translations,
        board.object_points[fit.corner],
        fit.camera,
        fit.view,
    )
    err2 = np.sum((px - fit.pixels) ** 2, axis=1)
    C = len(obs.cameras)
    per_cam = np.bincount(fit.camera, weights=err2, minlength=C)
    n_cam = np.bincount(fit.camera, minlength=C)
    bad = np.argwhere(flagged)
    flagged_list = tuple((obs.cameras[c], obs.views[v], float(view_rms[c, v])) for c, v in bad)
    d = corner_spacing(board, fit, group)
    spacing = (float(d.mean()), float(d.std())) if len(d) else (float("nan"), float("nan"))
    return CalibrationReport(
        cameras=obs.cameras,
        views=obs.views,
        intrinsic_rms=np.array([i.rms for i in intrinsics]),
        camera_rms=np.sqrt(per_cam / np.maximum(n_cam, 1)),
        rms=float(np.sqrt(err2.mean())),
        view_rms=view_rms,
        flagged=flagged_list,
        skipped=obs.skipped,
        n_views=fit.seen().sum(1),
        spacing_m=spacing,
        world=world_text,
        square_m=board.square_m,
    )


def plot_rig(calibration: RigCalibration, board: Board, path: str | os.PathLike) -> Path:
    """Draw the rig (camera frusta) and the board poses in 3D, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    group, poses = calibration.group, calibration.board_poses
    centres = np.stack([c.centre for c in group])
    ok = np.all(np.isfinite(poses.rotations), axis=1)
    corners = BoardPoses(poses.rotations[ok], poses.translations[ok]).corners(board)
    nx, ny = board.corner_grid
    outline = corners[:, [0, nx - 1, nx * ny - 1, nx * (ny - 1), 0]]
    extent = np.ptp(np.vstack([centres, corners.reshape(-1, 3)]), axis=0).max()
    depth = 0.12 * extent
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    for o in outline:
        ax.plot(*o.T, color="tab:orange", lw=0.8, alpha=0.7)
    for cam in group:
        w, h = cam.size
        px = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
        origin, dirs = cam.rays(px)
        z = dirs @ cam.R[2]  # depth along the optical axis
        far = origin + dirs * (depth / z)[:, None]
        for p in far:
            ax.plot(*np.stack([cam.centre, p]).T, color="tab:blue", lw=0.8)
        ax.plot(*np.vstack([far, far[:1]]).T, color="tab:blue", lw=1.2)
        ax.text(*cam.centre, f" {cam.name}", fontsize=8)
    pts = np.vstack([centres, corners.reshape(-1, 3)])
    mid, half = 0.5 * (pts.max(0) + pts.min(0)), 0.5 * np.ptp(pts, axis=0).max()
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    r = calibration.report
    ax.set_title(f"{len(group)} cameras, {int(ok.sum())} board poses, RMS {r.rms:.3f} px")
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)
    return path


def write_report(calibration: RigCalibration, board: Board, folder: str | os.PathLike) -> Path:
    """Write ``report.json``, ``report.txt`` and ``rig.png`` into ``folder``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    r = calibration.report
    write_text_atomic(folder / "report.json", json.dumps(r.to_dict(), indent=1) + "\n")
    write_text_atomic(folder / "report.txt", r.summary() + "\n")
    plot_rig(calibration, board, folder / "rig.png")
    return folder
