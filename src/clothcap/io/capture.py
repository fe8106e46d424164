"""The capture folder (documented in docs/formats.md).

    CAPTURE/
      capture.toml              what the capture is: fps, frame range, cameras, footage kind
      calibration.toml          the rig, camera-group TOML (clothcap.camera.calibfile)
      pattern.json              the garment pattern (clothcap.pattern.patternfile)
      footage/CAM/NNNNNN.png    synchronized images, one folder per camera (or .jpg) ...
      footage/CAM.mp4           ... or one video per camera (.mp4, .avi, .mkv, .mov)
      flat/CAM.png              each camera's image of the flat, unworn cloth (optional),
      flat/CAM/NN.png           or several, each showing part of it
      truth/                    ground truth, for synthetic captures (clothcap.synth)
      <stage>/                  what each later stage writes (detect/, correspond/, ...)

Frame numbers in file names are absolute (``first_frame`` .. ``first_frame + n_frames - 1``).
"""

from __future__ import annotations

import json
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from clothcap.camera.calibfile import load_calibration
from clothcap.camera.model import CameraGroup
from clothcap.errors import ClothcapError
from clothcap.io.atomic import write_text_atomic
from clothcap.pattern.design import Pattern
from clothcap.pattern.patternfile import load_pattern

FORMAT = "clothcap.capture"
VERSION = 1
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
VIDEO_EXTS = (".mp4", ".avi", ".mkv", ".mov")
#: What is wrong with a greyscale image (after its file name).
GREYSCALE = "image is greyscale; clothcap needs colour images (the markers differ only in colour)"
# Pillow's single-channel and grey-plus-alpha modes.
_GREY_MODES = {"1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N", "F"}


@dataclass(frozen=True)
class CaptureInfo:
    """capture.toml: what a capture holds.

    name : str
    fps : float, frames per second
    first_frame : int, number of the first frame
    n_frames : int
    cameras : tuple of str, camera names in calibration order
    footage : ``images`` or ``video``
    extra : dict, free-form tables (e.g. ``[synthetic]`` scene parameters)
    """

    name: str
    fps: float
    first_frame: int
    n_frames: int
    cameras: tuple[str, ...]
    footage: str = "images"
    extra: dict = field(default_factory=dict)

    @property
    def frames(self) -> range:
        return range(self.first_frame, self.first_frame + self.n_frames)


def save_capture_info(info: CaptureInfo, root: str | os.PathLike) -> Path:
    """Write ``root/capture.toml`` atomically."""
    lines = [
        "[capture]",
        f'format = "{FORMAT}"',
        f"version = {VERSION}",
        f"name = {json.dumps(info.name)}",
        f"fps = {float(info.fps)!r}",
        f"first_frame = {int(info.first_frame)}",
        f"n_frames = {int(info.n_frames)}",
        f"cameras = {json.dumps(list(info.cameras))}",
        f'footage = "{info.footage}"',
    ]
    for table, values in info.extra.items():
        lines += ["", f"[{table}]"]
        lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)
    return write_text_atomic(Path(root) / "capture.toml", text)


def load_capture_info(root: str | os.PathLike) -> CaptureInfo:
    path = Path(root) / "capture.toml"
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ClothcapError(f"{path}: not found: {root} is not a clothcap capture") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ClothcapError(f"{path}: not readable TOML ({exc})") from None
    try:
        cap = doc["capture"]
        if not isinstance(cap, dict):
            raise TypeError("[capture] must be a table")
        cams = cap["cameras"]
        if not isinstance(cams, list) or not all(isinstance(c, str) and c for c in cams):
            raise TypeError("cameras must be a list of camera names")
        if cap.get("format") != FORMAT:
            raise ValueError(f"format is {cap.get('format')!r}, expected {FORMAT!r}")
        info = CaptureInfo(
            name=str(cap["name"]),
            fps=float(cap["fps"]),
            first_frame=_integer(cap["first_frame"], "first_frame"),
            n_frames=_integer(cap["n_frames"], "n_frames"),
            cameras=tuple(str(c) for c in cap["cameras"]),
            footage=str(cap.get("footage", "images")),
            extra={k: v for k, v in doc.items() if k != "capture"},
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ClothcapError(f"{path}: malformed capture description ({exc})") from None
    if info.footage not in ("images", "video"):
        raise ClothcapError(f"{path}: footage must be 'images' or 'video', not {info.footage!r}")
    if not (info.fps > 0 and info.n_frames >= 1 and info.cameras):
        raise ClothcapError(f"{path}: needs fps > 0, n_frames >= 1 and at least one camera")
    return info


def _integer(value, name: str) -> int:
    """A TOML integer (not a boolean, not a fraction) as int; ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return value


@dataclass(frozen=True)
class Capture:
    """An opened, validated capture folder.

    root : Path
    info : CaptureInfo
    calibration : CameraGroup, ordered as ``info.cameras``
    pattern : Pattern
    """

    root: Path
    info: CaptureInfo
    calibration: CameraGroup
    pattern: Pattern

    @property
    def cameras(self) -> tuple[str, ...]:
        return self.info.cameras

    def stage_dir(self, stage: str) -> Path:
        """The folder a pipeline stage writes into (created on demand)."""
        d = self.root / stage
        d.mkdir(parents=True, exist_ok=True)
        return d

    def frame_path(self, camera: str, frame: int) -> Path | None:
        """The image file of ``camera`` at ``frame`` (images footage), or None if missing."""
        folder = self.root / "footage" / camera
        for ext in IMAGE_EXTS:
            p = folder / f"{frame:06d}{ext}"
            if p.exists():
                return p
        return None

    def video_path(self, camera: str) -> Path | None:
        for ext in VIDEO_EXTS:
            p = self.root / "footage" / f"{camera}{ext}"
            if p.exists():
                return p
        return None

    def read_frame(self, camera: str, frame: int) -> np.ndarray:
        """The RGB image (h, w, 3) uint8 of ``camera`` at absolute ``frame``.

        Raises ClothcapError naming the file when it is missing or unreadable.
        """
        if frame not in self.info.frames:
            raise ClothcapError(f"{self.root}: frame {frame} is outside {self.info.frames}")
        if self.info.footage == "images":
            path = self.frame_path(camera, frame)
            if path is None:
                raise ClothcapError(f"{self.root / 'footage' / camera}: frame {frame} is missing")
            return read_image(path)
        path = self.video_path(camera)
        if path is None:
            raise ClothcapError(f"{self.root / 'footage'}: no video for camera {camera!r}")
        return read_video_frame(path, frame - self.info.first_frame)

    def flat_paths(self, camera: str) -> list[Path]:
        """The camera's images of the flat, unworn cloth: ``flat/CAM.png`` and/or the tiles
        ``flat/CAM/*.png`` (a large garment is photographed in parts), sorted."""
        paths = [self.root / "flat" / f"{camera}{ext}" for ext in IMAGE_EXTS]
        paths = [p for p in paths if p.exists()]
        folder = self.root / "flat" / camera
        if folder.is_dir():
            paths += sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_EXTS)
        return paths

    def read_flat(self, camera: str) -> list[np.ndarray]:
        """The camera's images of the flat cloth (RGB uint8), possibly none."""
        return [read_image(p) for p in self.flat_paths(camera)]


def read_image(path: str | os.PathLike, *, require_colour: bool = True) -> np.ndarray:
    """Read an image file as RGB uint8 (h, w, 3).

    Parameters
    ----------
    path : image file
    require_colour : bool, refuse a greyscale file (capture footage and flat shots: markers
        differ only in colour); False for calibration boards, which may be filmed in grey

    Returns
    -------
    (h, w, 3) uint8 RGB; ClothcapError if unreadable (or greyscale when colour is required)
    """
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise ClothcapError(f"{path}: unreadable or corrupt image")
    if (
        require_colour and _image_header(Path(path))[1] in _GREY_MODES
    ):  # imread made it RGB: the header tells
        raise ClothcapError(f"{path}: {GREYSCALE}")
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def read_video_frame(path: str | os.PathLike, index: int) -> np.ndarray:
    """Frame ``index`` (0-based) of a video file as RGB uint8; ClothcapError if it fails."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            raise ClothcapError(f"{path}: unreadable video")
        if index > 0:
            cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, img = cap.read()
        if not ok:
            raise ClothcapError(f"{path}: has no frame {index}")
        return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    finally:
        cap.release()


def _video_shape(path: Path) -> tuple[int, int, int]:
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


def _image_header(path: Path) -> tuple[tuple[int, int], str]:
    """(width, height) and Pillow's mode (``RGB``, ``L``, ...) of an image file."""
    # Reading the header is enough: Pillow opens lazily.
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return im.size, im.mode
    except (OSError, UnidentifiedImageError):
        raise ClothcapError(f"{path}: unreadable or corrupt image") from None


def open_capture(root: str | os.PathLike, check_footage: bool = True) -> Capture:
    """Open and validate a capture folder.

    Checks that capture.toml, calibration.toml and pattern.json read; that every camera has
    a calibration; and (``check_footage``) that every camera has footage, that image sizes
    match the calibration and that frame counts agree. Raises ClothcapError naming what is
    wrong.
    """
    root = Path(root)
    if not root.is_dir():
        raise ClothcapError(f"{root}: no such capture folder")
    info = load_capture_info(root)
    calib = load_calibration(root / "calibration.toml")
    missing = [c for c in info.cameras if c not in calib.names]
    if missing:
        raise ClothcapError(
            f"{root / 'calibration.toml'}: no calibration for camera(s) {', '.join(missing)} "
            "named in capture.toml"
        )
    calib = CameraGroup(tuple(calib[c] for c in info.cameras), calib.metadata)
    pattern = load_pattern(root / "pattern.json")
    capture = Capture(root, info, calib, pattern)
    if check_footage:
        _check_footage(capture)
    return capture


def _check_footage(capture: Capture) -> None:
    info, root = capture.info, capture.root
    for cam in capture.calibration:
        if info.footage == "video":
            path = capture.video_path(cam.name)
            if path is None:
                raise ClothcapError(f"{root / 'footage'}: camera {cam.name!r} has no video")
            w, h, n = _video_shape(path)
            if n < info.n_frames:
                raise ClothcapError(f"{path}: has {n} frames, the capture declares {info.n_frames}")
            if (w, h) != cam.size:
                raise ClothcapError(
                    f"{path}: frames are {w}x{h}, the calibration of {cam.name!r} says "
                    f"{cam.size[0]}x{cam.size[1]}"
                )
            continue
        folder = root / "footage" / cam.name
        if not folder.is_dir():
            raise ClothcapError(f"{folder}: camera {cam.name!r} has no footage folder")
        frames = [capture.frame_path(cam.name, f) for f in info.frames]
        absent = [f for f, p in zip(info.frames, frames, strict=True) if p is None]
        if absent:
            shown = ", ".join(map(str, absent[:5])) + (" ..." if len(absent) > 5 else "")
            raise ClothcapError(
                f"{folder}: {len(absent)} of {info.n_frames} frames missing ({shown}); "
                "all cameras must have the same frames"
            )
        if frames:
            size, mode = _image_header(frames[0])
            if mode in _GREY_MODES:
                raise ClothcapError(f"{frames[0]}: {GREYSCALE}")
            if size != cam.size:
                raise ClothcapError(
                    f"{frames[0]}: image is {size[0]}x{size[1]}, the calibration of "
                    f"{cam.name!r} says {cam.size[0]}x{cam.size[1]}"
                )
