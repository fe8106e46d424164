"""The studio's calibration-board sequences: a board waved in front of a rig, with the truth.

A planar board seen by a pinhole camera is a homography of the printed board; lens distortion
then moves every pixel. Each output pixel is therefore rendered exactly: its undistorted ray
(``Camera.undistort``) meets the board plane at a board point, which indexes a high-resolution
image of the printed board (``cv2.remap``). Pixels are supersampled, blurred (optics, before
the sensor integrates), area-averaged (the sensor integrates light over a pixel), lit unevenly,
given shot and read noise and quantised to 8 bits. Rendering a plane needs no ray tracer.

The board's first pose may lie on the floor with its frame equal to the world frame (corner 0
at the origin, board x along world x, board z down), which is what ``--world floor`` assumes.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from clothcap.camera.board import Board, BoardPoses, board_image, rotation_matrices
from clothcap.camera.model import Camera, CameraGroup
from clothcap.io.atomic import atomic_path
from clothcap.progress import Progress, advance

# The board frame of a board lying face up on the floor, in world coordinates (z up).
FLOOR_ROTATION = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class Rendering:
    """Noise and optics of a rendered view (defaults: a decent machine-vision camera).

    Attributes
    ----------
    supersample : int
        Subpixels per pixel side.
    blur_px : float, pixels
        Sigma of the optical blur.
    read_noise : float, grey levels (of 255)
        Sigma of the additive noise.
    shot_noise : float, grey levels
        Sigma of the signal-dependent noise at full white.
    light : (2,) float
        Range of the per-view illumination (1 = the white square at 255 * 0.9).
    """

    supersample: int = 3
    blur_px: float = 0.7
    read_noise: float = 1.5
    shot_noise: float = 2.0
    light: tuple[float, float] = (0.55, 1.0)


def board_poses(
    board: Board,
    cameras: CameraGroup,
    n_views: int,
    seed: int,
    *,
    centre: np.ndarray = (0.0, 0.0, 0.8),
    spread_m: float = 0.4,
    min_cameras: int = 2,
    max_tilt_deg: float = 35.0,
    approach: float = 0.0,
    floor_first: bool = True,
    max_tries: int = 20000,
) -> BoardPoses:
    """Random board poses, each seen whole by at least ``min_cameras`` cameras.

    Parameters
    ----------
    board : Board
        The calibration board.
    cameras : CameraGroup
        The rig, at least ``min_cameras`` cameras.
    n_views : int
        Poses to draw, >= 0.
    seed : int
        Seed of the draw.
    centre : (3,) float, metres
        Where the board's centre is waved around.
    spread_m : float, metres
        Half-size of the box the board's centre is drawn in.
    min_cameras : int
        Cameras that must see each pose whole (``visible_cameras``).
    max_tilt_deg : float, degrees
        How far the board's normal strays from the cameras it was turned to.
    approach : float in [0, 1)
        The board moves up to this fraction of the way towards the camera it is turned to
        (near views fill the image and pin down the principal point).
    floor_first : bool
        Pose 0 lies on the floor, its frame the world frame (not counted as drawn).
    max_tries : int
        Most candidate poses drawn.

    Returns
    -------
    BoardPoses
        ``n_views`` poses (plus the floor pose first).
    """
    if n_views < 0 or min_cameras < 1 or len(cameras) < min_cameras:
        raise ValueError("need n_views >= 0 and a rig of at least min_cameras cameras")
    rng = np.random.default_rng(seed)
    centres = np.stack([c.centre for c in cameras])
    mid = 0.5 * board.object_points.max(axis=0)
    rots, trans = [], []
    if floor_first:
        rots.append(cv2.Rodrigues(FLOOR_ROTATION)[0].ravel())
        trans.append(np.zeros(3))
    # Rejection sampling over whole poses: a short Python loop over candidate poses (n_views of
    # them, each checked against all cameras at once), not a per-pixel loop.
    tries = 0
    while len(rots) < n_views + floor_first:
        tries += 1
        if tries > max_tries:
            raise RuntimeError(f"found only {len(rots)} board poses seen by {min_cameras} cameras")
        c = np.asarray(centre, float) + rng.uniform(-spread_m, spread_m, 3)
        # Turn the board towards the cameras in turn, so that each gets its share of views.
        k = (len(rots) - floor_first) % len(cameras)
        if approach > 0:
            c = c + rng.uniform(0, approach) * (centres[k] - c)
        m = (k + rng.choice([-1, 1]) * rng.integers(1, len(cameras))) % len(cameras)
        w = rng.uniform()
        towards = w * _unit(centres[k] - c) + (1 - w) * _unit(centres[m] - c)
        normal = _tilt(_unit(towards), np.deg2rad(max_tilt_deg) * np.sqrt(rng.uniform()), rng)
        R = _frame_facing(normal, rng.uniform(0, 2 * np.pi))
        t = c - R @ mid
        pose = BoardPoses(cv2.Rodrigues(R)[0].reshape(1, 3), t.reshape(1, 3))
        if int(visible_cameras(board, cameras, pose)[0].sum()) >= min_cameras:
            rots.append(pose.rotations[0])
            trans.append(t)
    return BoardPoses(np.array(rots), np.array(trans))


def visible_cameras(
    board: Board, cameras: CameraGroup, poses: BoardPoses, margin_px: float = 12.0
) -> np.ndarray:
    """Which cameras see the board's printed face whole, per pose.

    The whole printed board, margin included, must project inside the image by ``margin_px``
    and face the camera at less than 70 degrees.

    Parameters
    ----------
    board : Board
        The calibration board.
    cameras : CameraGroup
        The rig.
    poses : BoardPoses
        The board's poses.
    margin_px : float, pixels
        Clearance from the image border.

    Returns
    -------
    (n_views, n_cameras) bool
        True where the camera sees the pose whole.
    """
    sq = board.square_m
    lo = -2 * sq
    hi = board.object_points.max(axis=0)[:2] + 2 * sq
    outline = np.array([[lo, lo, 0], [hi[0], lo, 0], [hi[0], hi[1], 0], [lo, hi[1], 0]])
    R = rotation_matrices(poses.rotations)
    world = np.einsum("vij,kj->vki", R, outline) + poses.translations[:, None]
    normals = -R[:, :, 2]  # out of the printed face
    out = np.zeros((len(poses), len(cameras)), bool)
    for ci, cam in enumerate(cameras):
        pts = world.reshape(-1, 3)
        depth = cam.depth(pts).reshape(len(poses), 4)
        px = cam.project(pts).reshape(len(poses), 4, 2)
        inside = np.all((px >= margin_px) & (px <= np.array(cam.size) - 1 - margin_px), axis=(1, 2))
        to_cam = _unit(cam.centre - poses.translations)
        facing = np.einsum("vi,vi->v", normals, to_cam) > np.cos(np.deg2rad(70))
        out[:, ci] = inside & np.all(depth > 0, axis=1) & facing
    return out


def render_board_view(
    board: Board,
    camera: Camera,
    rotation: np.ndarray,
    translation: np.ndarray,
    seed: int,
    rendering: Rendering = Rendering(),
    *,
    _rays: np.ndarray | None = None,
    _texture: np.ndarray | None = None,
) -> np.ndarray:
    """One camera's image of the board at one pose.

    Parameters
    ----------
    board : Board
        The calibration board.
    camera : Camera
        The camera.
    rotation : (3,) float
        Rodrigues vector, board to world.
    translation : (3,) float, metres
        Board to world.
    seed : int
        Seed of the sensor noise.
    rendering : Rendering
        Supersampling, optical blur, noise and illumination.

    Returns
    -------
    (h, w, 3) uint8
        RGB image (grey).
    """
    rng = np.random.default_rng(seed)
    s = int(rendering.supersample)
    w, h = camera.size
    rays = _rays if _rays is not None else _subpixel_rays(camera, s)
    pps = 64
    texture = _texture if _texture is not None else board_image(board, pps)
    # Board to camera: camera (R_c, t_c) after board to world (R_b, t_b).
    R_b = cv2.Rodrigues(np.asarray(rotation, float))[0]
    R = camera.R @ R_b
    t = camera.R @ np.asarray(translation, float) + camera.translation
    # Normalised image point (x, y) -> board point: the inverse of the board's homography;
    # then board metres -> texture pixels (board_image: pixel centres at integers, one square
    # of white margin). One homography takes every subpixel's ray to the printed board.
    H = np.column_stack([R[:, 0], R[:, 1], t])
    to_texture = np.array(
        [
            [pps / board.square_m, 0, 2 * pps - 0.5],
            [0, pps / board.square_m, 2 * pps - 0.5],
            [0, 0, 1],
        ]
    )
    Hinv = np.linalg.inv(H)
    uv = cv2.perspectiveTransform(rays.reshape(-1, 1, 2), to_texture @ Hinv).reshape(rays.shape)
    # The ray meets the plane in front of the camera where w = Hinv[2] . (x, y, 1) > 0; w is
    # affine, so checking the corners of the rays' bounding box is enough when all are positive.
    rim = np.concatenate([rays[0], rays[-1], rays[:, 0], rays[:, -1]])  # extremes lie on the rim
    lo, hi = rim.min(axis=0), rim.max(axis=0)
    box = np.array([[lo[0], lo[1], 1], [hi[0], lo[1], 1], [lo[0], hi[1], 1], [hi[0], hi[1], 1]])
    if float(np.dot(R[:, 2], t)) <= 0:  # the camera sees the back of the board
        uv[:] = -1e6
    elif np.any(box @ Hinv[2] <= 0):
        uv[Hinv[2, 0] * rays[..., 0] + Hinv[2, 1] * rays[..., 1] + Hinv[2, 2] <= 0] = -1e6
    printed = cv2.remap(
        texture.astype(np.float32) / 255.0,
        uv,
        None,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    )
    cover = cv2.remap(
        np.ones(texture.shape, np.float32),
        uv,
        None,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0.0,
    )
    albedo = cover * (0.06 + 0.84 * printed) + (1 - cover) * _background(printed.shape, rng)
    # The optics blur the image on the sensor before its pixels integrate it: blurring the
    # subpixels first also makes the area sum exact for edges at any subpixel phase.
    if rendering.blur_px > 0:
        albedo = cv2.GaussianBlur(albedo, (0, 0), rendering.blur_px * s)
    img = cv2.resize(albedo, (w, h), interpolation=cv2.INTER_AREA)
    img *= _illumination((h, w), rng, rendering.light) * 255.0
    sigma = np.sqrt(rendering.read_noise**2 + rendering.shot_noise**2 * np.clip(img, 0, None) / 255)
    img = img + sigma * rng.standard_normal(img.shape)
    grey = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return np.repeat(grey[..., None], 3, axis=2)


def render_board_sequence(
    board: Board,
    cameras: CameraGroup,
    poses: BoardPoses,
    seed: int,
    rendering: Rendering = Rendering(),
):
    """Render every camera's image of every pose.

    Parameters
    ----------
    board : Board
        The calibration board.
    cameras : CameraGroup
        The rig.
    poses : BoardPoses
        The board's poses.
    seed : int
        Seed of the sensor noise (each image gets its own, drawn from it).
    rendering : Rendering
        Supersampling, optical blur, noise and illumination.

    Yields
    ------
    camera_index : int
        The camera.
    view_index : int
        The pose.
    image : (h, w, 3) uint8
        Its image, camera by camera.
    """
    texture = board_image(board, 64)
    for ci, cam in enumerate(cameras):
        rays = _subpixel_rays(cam, rendering.supersample)
        for vi in range(len(poses)):
            img = render_board_view(
                board,
                cam,
                poses.rotations[vi],
                poses.translations[vi],
                seed=int(np.random.SeedSequence([seed, ci, vi]).generate_state(1)[0]),
                rendering=rendering,
                _rays=rays,
                _texture=texture,
            )
            yield ci, vi, img


def write_board_footage(
    root: str | os.PathLike,
    board: Board,
    cameras: CameraGroup,
    poses: BoardPoses,
    seed: int,
    rendering: Rendering = Rendering(),
    progress: Progress | None = None,
) -> Path:
    """Render a board sequence into ``root/footage/CAM/NNNNNN.png`` (the capture layout).

    Parameters
    ----------
    root : str or os.PathLike
        The capture folder.
    board : Board
        The calibration board.
    cameras : CameraGroup
        The rig.
    poses : BoardPoses
        The board's poses, one frame each.
    seed : int
        Seed of the sensor noise.
    rendering : Rendering
        Supersampling, optical blur, noise and illumination.
    progress : Progress, optional
        Told of each image written (``clothcap.progress``).

    Returns
    -------
    Path
        The footage folder.

    Raises
    ------
    OSError
        When an image cannot be written.
    """
    footage = Path(root) / "footage"
    for ci, vi, img in render_board_sequence(board, cameras, poses, seed, rendering):
        path = footage / cameras[ci].name / f"{vi:06d}.png"
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp:
            if not cv2.imwrite(str(tmp), img[..., 0]):
                raise OSError(f"{path}: could not write image")
        advance(progress)
    return footage


def _subpixel_rays(camera: Camera, s: int) -> np.ndarray:
    """(s h, s w, 2) float32 undistorted rays (x/z, y/z) through each subpixel's centre."""
    w, h = camera.size
    us = (np.arange(s * w) + 0.5) / s - 0.5
    vs = (np.arange(s * h) + 0.5) / s - 0.5
    uu, vv = np.meshgrid(us, vs)
    xy = camera.undistort(np.stack([uu.ravel(), vv.ravel()], axis=1))
    return xy.reshape(s * h, s * w, 2).astype(np.float32)


def _background(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """A dim, smoothly varying studio background (albedo)."""
    coarse = rng.uniform(0.15, 0.55, (6, 8)).astype(np.float32)
    return cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def _illumination(shape, rng: np.random.Generator, light) -> np.ndarray:
    """Light falling on the scene: a per-view level times a linear gradient of up to 20 %."""
    level = rng.uniform(*light)
    gx, gy = rng.uniform(-0.1, 0.1, 2)
    y, x = np.mgrid[-1 : 1 : shape[0] * 1j, -1 : 1 : shape[1] * 1j]
    return (level * (1 + gx * x + gy * y)).astype(np.float32)


def _unit(v: np.ndarray) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _tilt(n: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """``n`` turned by ``angle`` radians towards a random direction."""
    a = _unit(np.cross(n, rng.standard_normal(3)))
    return np.cos(angle) * n + np.sin(angle) * a


def _frame_facing(normal: np.ndarray, spin: float) -> np.ndarray:
    """(3, 3) board-to-world rotation whose printed face looks along ``normal``."""
    z = -normal  # board z points into the board
    helper = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    x = _unit(np.cross(helper, z))
    y = np.cross(z, x)
    c, s = np.cos(spin), np.sin(spin)
    x, y = c * x + s * y, -s * x + c * y
    return np.column_stack([x, y, z])
