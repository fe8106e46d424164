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

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from clothcap.camera.calibfile import load_calibration
from clothcap.camera.model import CameraGroup
from clothcap.errors import ClothcapError
from clothcap.io.captureinfo import (
    CaptureInfo,
    load_capture_info,
)
from clothcap.io.footage import (
    GREY_MODES,
    GREYSCALE,
    IMAGE_EXTS,
    VIDEO_EXTS,
    image_header,
    read_image,
    read_video_frame,
    video_shape,
)
from clothcap.pattern.design import Pattern
from clothcap.pattern.patternfile import load_pattern

__all__ = ["Capture", "open_capture"]


@dataclass(frozen=True)
class Capture:
    """An opened, validated capture folder.

    Attributes
    ----------
    root : Path
        The capture folder.
    info : CaptureInfo
        Its capture.toml.
    cameras : CameraGroup
        The calibrated cameras, ordered as ``info.camera_names``.
    pattern : Pattern
        Its pattern.json.
    """

    root: Path
    info: CaptureInfo
    cameras: CameraGroup
    pattern: Pattern

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras' names, in ``cameras``' order (``info.camera_names``)."""
        return self.info.camera_names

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


def open_capture(root: str | os.PathLike, check_footage: bool = True) -> Capture:
    """Open and validate a capture folder.

    Checks that capture.toml, calibration.toml and pattern.json read; that every camera has
    a calibration; and (``check_footage``) that every camera has footage, that image sizes
    match the calibration and that frame counts agree.

    Parameters
    ----------
    root : str or os.PathLike
        The capture folder.
    check_footage : bool
        Also check every camera's footage.

    Returns
    -------
    Capture
        The folder, its capture info, its cameras (in capture.toml's order) and its pattern.

    Raises
    ------
    ClothcapError
        Naming what is wrong.
    """
    root = Path(root)
    if not root.is_dir():
        raise ClothcapError(f"{root}: no such capture folder")
    info = load_capture_info(root)
    cameras = load_calibration(root / "calibration.toml")
    missing = [c for c in info.camera_names if c not in cameras.names]
    if missing:
        raise ClothcapError(
            f"{root / 'calibration.toml'}: no calibration for camera(s) {', '.join(missing)} "
            "named in capture.toml"
        )
    cameras = CameraGroup(tuple(cameras[c] for c in info.camera_names), cameras.metadata)
    pattern = load_pattern(root / "pattern.json")
    capture = Capture(root, info, cameras, pattern)
    if check_footage:
        _check_footage(capture)
    return capture


def _check_footage(capture: Capture) -> None:
    info, root = capture.info, capture.root
    for cam in capture.cameras:
        if info.footage == "video":
            path = capture.video_path(cam.name)
            if path is None:
                raise ClothcapError(f"{root / 'footage'}: camera {cam.name!r} has no video")
            w, h, n = video_shape(path)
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
            size, mode = image_header(frames[0])
            if mode in GREY_MODES:
                raise ClothcapError(f"{frames[0]}: {GREYSCALE}")
            if size != cam.size:
                raise ClothcapError(
                    f"{frames[0]}: image is {size[0]}x{size[1]}, the calibration of "
                    f"{cam.name!r} says {cam.size[0]}x{cam.size[1]}"
                )
