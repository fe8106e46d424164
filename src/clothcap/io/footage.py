"""Reading footage: image files and videos as RGB arrays, with one-line errors.

The capture folder (``clothcap.store.capture``) and calibration (``clothcap.camera.observe``)
read their images through these. Images are returned as (h, w, 3) uint8 RGB; a greyscale
file is refused, since the markers differ only in colour.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
from PIL import Image, UnidentifiedImageError

from clothcap.errors import ClothcapError

#: File name extensions of images and of videos, lower case.
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
VIDEO_EXTS = (".mp4", ".avi", ".mkv", ".mov")
#: What is wrong with a greyscale image (after its file name).
GREYSCALE = "image is greyscale; clothcap needs colour images (the markers differ only in colour)"
#: Pillow's single-channel and grey-plus-alpha modes.
GREY_MODES = frozenset({"1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N", "F"})


def read_image(path: str | os.PathLike, *, require_colour: bool = True) -> np.ndarray:
    """Read an image file as RGB.

    Parameters
    ----------
    path : str or os.PathLike
        An image file (any format OpenCV reads).
    require_colour : bool
        Refuse a greyscale file (capture footage and flat shots: the markers differ only in
        colour). False accepts it, as three equal channels (calibration boards may be
        filmed in grey).

    Returns
    -------
    (h, w, 3) uint8 ndarray
        RGB. ClothcapError naming the file if it is unreadable (or greyscale when colour
        is required).

    Raises
    ------
    ClothcapError
        Naming the file when it is unreadable or corrupt, or greyscale.
    """
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ClothcapError(f"{path}: unreadable or corrupt image")
    if require_colour and image_header(Path(path))[1] in GREY_MODES:  # imread made it RGB
        raise ClothcapError(f"{path}: {GREYSCALE}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


class VideoReader:
    """Frame-accurate reading of one video by sequential decoding, one decoder kept open.

    Frames are decoded in order and never seeked to: a seek in a compressed video lands on
    a key frame and its index is not reliable, so moving forward decodes (and drops) the
    frames in between, and moving back reopens the file and decodes from its start. Reading
    frames in increasing order (as the acquire stage does) costs one decode per frame;
    memory holds one decoded frame, whatever the video's length.

    Parameters
    ----------
    path : str or os.PathLike
        A video file.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._cap: cv2.VideoCapture | None = None
        self._next = 0  # the index of the frame the decoder yields next

    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` of the video.

        Parameters
        ----------
        index : int
            Frame number, 0-based.

        Returns
        -------
        (h, w, 3) uint8 ndarray
            RGB.

        Raises
        ------
        ClothcapError
            Naming the file when the video is unreadable or has no such frame (the reader
            stays usable).
        """
        if index < 0:
            raise ClothcapError(f"{self.path}: has no frame {index}")
        if self._cap is None or index < self._next:
            self._open()
        while self._next < index:
            if not self._cap.grab():
                self.close()
                raise ClothcapError(f"{self.path}: has no frame {index}")
            self._next += 1
        ok, img = self._cap.read()
        if not ok:
            self.close()
            raise ClothcapError(f"{self.path}: has no frame {index}")
        self._next += 1
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        """Release the decoder (a later ``read`` reopens the file)."""
        if self._cap is not None:
            self._cap.release()
        self._cap, self._next = None, 0

    def _open(self) -> None:
        self.close()
        cap = cv2.VideoCapture(str(self.path))
        if not cap.isOpened():
            raise ClothcapError(f"{self.path}: unreadable video")
        self._cap = cap


def read_video_frame(path: str | os.PathLike, index: int) -> np.ndarray:
    """One frame of a video file as RGB, decoded from the start (frame-accurate, no seek).

    To read many frames of a video, keep a ``VideoReader``: this opens the file each time.

    Parameters
    ----------
    path : str or os.PathLike
        A video file.
    index : int
        Frame number, 0-based.

    Returns
    -------
    (h, w, 3) uint8 ndarray
        RGB. ClothcapError naming the file if it is unreadable or has no such frame.

    Raises
    ------
    ClothcapError
        Naming the file when the video is unreadable or has no such frame.
    """
    reader = VideoReader(path)
    try:
        return reader.read(index)
    finally:
        reader.close()


def read_video_frames(
    path: str | os.PathLike, step: int = 1, count: int | None = None
) -> Iterator[tuple[int, np.ndarray]]:
    """Every ``step``-th frame of a video, read in order (no seeking).

    Parameters
    ----------
    path : str or os.PathLike
        A video file.
    step : int
        Yield frames 0, step, 2 step, ...
    count : int or None
        Stop after this many yielded frames (None: at the end of the video).

    Returns
    -------
    iterator of (int, (h, w, 3) uint8 ndarray)
        The index among the yielded frames (frame number // step) and the RGB frame; it
        ends early, without an error, where the video does.
    """
    cap = cv2.VideoCapture(str(path))
    try:
        frame = 0
        while count is None or frame // step < count:
            ok, img = cap.read()
            if not ok:
                break
            if frame % step == 0:
                yield frame // step, cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
            frame += 1
    finally:
        cap.release()


def video_shape(path: str | os.PathLike) -> tuple[int, int, int]:
    """The frame size and length of a video, from its header.

    Parameters
    ----------
    path : str or os.PathLike
        A video file.

    Returns
    -------
    (int, int, int)
        Width and height, pixels, and the number of frames. ClothcapError naming the file
        if it does not open.

    Raises
    ------
    ClothcapError
        Naming the file when the video is unreadable.
    """
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise ClothcapError(f"{path}: unreadable video")
        w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
        h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        return w, h, n
    finally:
        cap.release()


def image_header(path: str | os.PathLike) -> tuple[tuple[int, int], str]:
    """The size and pixel mode of an image file, from its header alone (Pillow opens lazily).

    Parameters
    ----------
    path : str or os.PathLike
        An image file.

    Returns
    -------
    ((int, int), str)
        (width, height), pixels, and Pillow's mode (``RGB``, ``L``, ...; see
        ``GREY_MODES``). ClothcapError naming the file if it is not an image.

    Raises
    ------
    ClothcapError
        Naming the file when it is unreadable or corrupt.
    """
    try:
        with Image.open(path) as im:
            return im.size, im.mode
    except (OSError, UnidentifiedImageError):
        raise ClothcapError(f"{path}: unreadable or corrupt image") from None
