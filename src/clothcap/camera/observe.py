"""Board observations: finding a calibration board in synchronized footage of a rig.

The footage is a capture folder's ``footage/`` or a plain folder: one sub-folder of images per
camera (synchronized by file name) or one video per camera (synchronized by frame number).
Every image is searched for the board (``clothcap.camera.board.detect_board``) and the corners
found are flattened into ``BoardObservations``, one row per corner seen, the input of
calibration (``clothcap.camera.calibrate``).
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clothcap.camera.board import Board, BoardDetection, detect_board
from clothcap.camera.defaults import BOARD_FOOTAGE_STEP
from clothcap.errors import ClothcapError
from clothcap.io.captureinfo import load_capture_info
from clothcap.io.footage import IMAGE_EXTS, VIDEO_EXTS, read_image, read_video_frames, video_shape
from clothcap.progress import Progress, advance


@dataclass(frozen=True)
class BoardObservations:
    """Board corners seen by the cameras of a rig over a sequence of synchronized views.

    Attributes
    ----------
    camera_names : tuple of str
        Camera names.
    sizes : tuple of (width, height) int, pixels
        One per camera.
    views : tuple of str
        A label per view (frame number or image name).
    camera, view, corner : (n,) int
        Which camera saw which corner id in which view.
    pixels : (n, 2) float, pixels
        Where.
    skipped : tuple of str
        Images (``CAM/VIEW``) in which no board was found.
    """

    camera_names: tuple[str, ...]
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
        if len(self.sizes) != len(self.camera_names):
            raise ValueError("need one image size per camera")

    def seen(self) -> np.ndarray:
        """(n_cameras, n_views) bool: the camera found the board in the view."""
        out = np.zeros((len(self.camera_names), len(self.views)), bool)
        out[self.camera, self.view] = True
        return out

    def subset(self, keep: np.ndarray) -> BoardObservations:
        """The observations (rows) where ``keep`` (n,) bool is true."""
        return BoardObservations(
            self.camera_names,
            self.sizes,
            self.views,
            self.camera[keep],
            self.view[keep],
            self.corner[keep],
            self.pixels[keep],
            self.skipped,
        )


def observe_board(
    board: Board,
    camera_names: Sequence[str],
    views: Sequence[str],
    images: Iterable[tuple[int, int, np.ndarray]],
    progress: Progress | None = None,
) -> BoardObservations:
    """Find the board in every image of a synchronized sequence.

    Parameters
    ----------
    board : Board
    camera_names : sequence of str
        Camera names.
    views : sequence of str
        View labels (frame numbers or image names).
    images : iterable of (int, int, ndarray)
        (camera index, view index, (h, w[, 3]) uint8 image) triples, in any order.
    progress : Progress or None
        Told of each image (``clothcap.progress``).

    Returns
    -------
    BoardObservations
        The corners found; images without a board are listed in ``skipped``. ClothcapError
        if a camera's images differ in size or a camera has none.
    """
    camera_names, views = tuple(camera_names), tuple(str(v) for v in views)
    sizes: list[tuple[int, int] | None] = [None] * len(camera_names)
    dets: list[tuple[int, int, BoardDetection]] = []
    skipped = []
    for ci, vi, image in images:
        size = (int(image.shape[1]), int(image.shape[0]))
        if sizes[ci] is None:
            sizes[ci] = size
        elif sizes[ci] != size:
            raise ClothcapError(
                f"camera {camera_names[ci]!r}: image {views[vi]} is {size[0]}x{size[1]}, "
                f"earlier ones are {sizes[ci][0]}x{sizes[ci][1]}"
            )
        det = detect_board(board, image)
        if det is None:
            skipped.append(f"{camera_names[ci]}/{views[vi]}")
        else:
            dets.append((ci, vi, det))
        advance(progress)
    missing = [c for c, s in zip(camera_names, sizes, strict=True) if s is None]
    if missing:
        raise ClothcapError(f"camera(s) {', '.join(missing)} have no images")
    return observations_from_detections(board, camera_names, sizes, views, dets, skipped)


def observations_from_detections(
    board: Board,
    camera_names: Sequence[str],
    sizes: Sequence[tuple[int, int]],
    views: Sequence[str],
    detections: Iterable[tuple[int, int, BoardDetection]],
    skipped: Sequence[str] = (),
) -> BoardObservations:
    """Flatten per-image board detections into observations.

    Parameters
    ----------
    board : Board
    camera_names : sequence of str
        Camera names.
    sizes : sequence of (int, int)
        Each camera's image (width, height), pixels.
    views : sequence of str
        View labels.
    detections : iterable of (int, int, BoardDetection)
        (camera index, view index, detection).
    skipped : sequence of str
        Images (``CAM/VIEW``) in which no board was found.

    Returns
    -------
    BoardObservations
        ClothcapError if there are no detections at all.
    """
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
        tuple(camera_names),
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

    Attributes
    ----------
    camera_names : tuple of str
        Camera names.
    views : tuple of str
        View labels (image file stems, or video frame numbers).
    sources : tuple
        Per camera a dict view label -> image path, or a video path.
    step : int
        Every step-th video frame is a view.
    """

    camera_names: tuple[str, ...]
    views: tuple[str, ...]
    sources: tuple
    step: int = 1

    @property
    def n_images(self) -> int:
        return sum(len(s) if isinstance(s, dict) else len(self.views) for s in self.sources)

    def images(self) -> Iterator[tuple[int, int, np.ndarray]]:
        """Yield (camera index, view index, RGB uint8 image), camera by camera."""
        index = {v: i for i, v in enumerate(self.views)}
        for ci, src in enumerate(self.sources):
            if isinstance(src, dict):
                for view, path in src.items():
                    # A board is black and white: greyscale images are fine here.
                    yield ci, index[view], read_image(path, require_colour=False)
                continue
            for vi, image in read_video_frames(src, self.step, len(self.views)):
                yield ci, vi, image


def read_board_footage(root: str | os.PathLike, step: int = BOARD_FOOTAGE_STEP) -> BoardFootage:
    """Find the board footage of a capture folder or of a plain folder.

    A capture (``capture.toml``) uses ``footage/`` and its cameras; otherwise ``root/footage``
    or ``root`` itself holds one sub-folder of images per camera (synchronized by file name)
    or one video per camera (``CAM.mp4``, synchronized by frame number).

    Parameters
    ----------
    root : str or os.PathLike
        The folder.
    step : int
        Every step-th video frame is a view.

    Returns
    -------
    BoardFootage
        ClothcapError naming the folder if there is no footage, a camera of the capture has
        none, image folders and videos are mixed, or a video is unreadable.
    """
    root = Path(root)
    if not root.is_dir():
        raise ClothcapError(f"{root}: no such folder")
    if step < 1:
        raise ValueError("step must be >= 1")
    wanted = None
    if (root / "capture.toml").exists():
        wanted = load_capture_info(root).camera_names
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
            counts[cam] = video_shape(path)[2]
            if counts[cam] <= 0:
                raise ClothcapError(f"{path}: unreadable video")
        n = (max(counts.values()) + step - 1) // step
        views = tuple(f"{i * step:06d}" for i in range(n))
    else:
        stems = set().union(*(s.keys() for s in found.values()))
        views = tuple(sorted(stems, key=lambda v: (len(v), v)))
    return BoardFootage(tuple(found), views, tuple(found.values()), step)
