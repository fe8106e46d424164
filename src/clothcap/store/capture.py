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

Frame numbers in file names are absolute (``first_frame`` .. ``first_frame + n_frames - 1``),
plus the camera's ``[frame_offset]`` (capture.toml) for rigs whose cameras started at
different times. Videos are decoded sequentially, one ``VideoReader`` per camera kept open
by the Capture (so one per camera and worker process), never seeked.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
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
    VideoReader,
    image_header,
    read_image,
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
    _videos: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_videos"] = {}  # open decoders stay with their process
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)

    @property
    def camera_names(self) -> tuple[str, ...]:
        """The cameras' names, in ``cameras``' order (``info.camera_names``)."""
        return self.info.camera_names

    @property
    def compressed(self) -> bool:
        """Whether the footage is lossy: video, or JPEG images (judged by the first
        camera's first frame)."""
        if self.info.footage == "video":
            return True
        path = self.frame_path(self.camera_names[0], self.info.first_frame)
        return path is not None and path.suffix.lower() in (".jpg", ".jpeg")

    def stage_dir(self, stage: str) -> Path:
        """The folder a pipeline stage writes into (created on demand)."""
        d = self.root / stage
        d.mkdir(parents=True, exist_ok=True)
        return d

    def frame_path(self, camera: str, frame: int) -> Path | None:
        """The image file of ``camera`` at capture ``frame`` (images footage: numbered
        ``frame`` plus the camera's frame offset), or None if missing."""
        folder = self.root / "footage" / camera
        number = frame + self.info.offset(camera)
        for ext in IMAGE_EXTS:
            p = folder / f"{number:06d}{ext}"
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
        reader = self._videos.get(camera)
        if reader is None or reader.path != path:
            reader = self._videos[camera] = VideoReader(path)
        return reader.read(frame - self.info.first_frame + self.info.offset(camera))

    def close(self) -> None:
        """Release the video decoders the capture keeps open (reading reopens them)."""
        for reader in self._videos.values():
            reader.close()
        self._videos.clear()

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
            offset = info.offset(cam.name)
            if n < offset + info.n_frames:
                shifted = f" from its frame {offset} (its frame_offset)" if offset else ""
                raise ClothcapError(
                    f"{path}: has {n} frames, the capture declares {info.n_frames}{shifted}"
                )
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
