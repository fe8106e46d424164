"""capture.toml: what a capture folder holds (its layout is in ``clothcap.store.capture``).

A capture's name, frame rate, frame range, camera names and kind of footage, plus free-form
tables (e.g. ``[synthetic]`` scene parameters). This module depends on nothing else of
clothcap's but the errors and atomic writes, so that calibration (``clothcap.camera``) can
read a capture's camera list below the capture folder itself.
"""

from __future__ import annotations

import json
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from clothcap.errors import ClothcapError
from clothcap.io.atomic import write_text_atomic
from clothcap.io.textfile import read_toml

FORMAT = "clothcap.capture"
VERSION = 1


@dataclass(frozen=True)
class CaptureInfo:
    """capture.toml: what a capture holds.

    Attributes
    ----------
    name : str
        The capture's name.
    fps : float, frames per second
        The footage's frame rate.
    first_frame : int
        Number of the first frame.
    n_frames : int
        Number of frames.
    camera_names : tuple of str
        Camera names in calibration order.
    footage : {"images", "video"}
        How each camera's footage is stored.
    extra : dict
        Free-form tables (e.g. ``[synthetic]`` scene parameters).
    frame_offset : dict of str to int
        Each camera's own frame number of the capture's frame ``first_frame``, minus
        ``first_frame`` (the ``[frame_offset]`` table; a camera not named has 0): for rigs
        whose cameras started recording at different times.
    """

    name: str
    fps: float
    first_frame: int
    n_frames: int
    camera_names: tuple[str, ...]
    footage: str = "images"
    extra: dict = field(default_factory=dict)
    frame_offset: dict = field(default_factory=dict)

    @property
    def frames(self) -> range:
        return range(self.first_frame, self.first_frame + self.n_frames)

    def offset(self, camera: str) -> int:
        """The camera's frame offset (0 unless ``[frame_offset]`` names it).

        Parameters
        ----------
        camera : str
            A camera name.

        Returns
        -------
        int
            Add it to a capture frame number to get the camera's own: the number of its
            image file, or (after subtracting ``first_frame``) the index of its video frame.
        """
        return int(self.frame_offset.get(camera, 0))


def save_capture_info(info: CaptureInfo, root: str | os.PathLike) -> Path:
    """Write ``root/capture.toml`` atomically.

    Parameters
    ----------
    info : CaptureInfo
        What the capture holds.
    root : str or os.PathLike
        The capture folder.

    Returns
    -------
    Path
        The file written.
    """
    lines = [
        "[capture]",
        f'format = "{FORMAT}"',
        f"version = {VERSION}",
        f"name = {json.dumps(info.name)}",
        f"fps = {float(info.fps)!r}",
        f"first_frame = {int(info.first_frame)}",
        f"n_frames = {int(info.n_frames)}",
        f"cameras = {json.dumps(list(info.camera_names))}",
        f'footage = "{info.footage}"',
    ]
    if any(info.frame_offset.values()):
        lines += ["", "[frame_offset]"]
        lines += [f"{json.dumps(c)} = {int(n)}" for c, n in info.frame_offset.items() if n]
    for table, values in info.extra.items():
        lines += ["", f"[{table}]"]
        lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)
    return write_text_atomic(Path(root) / "capture.toml", text)


def load_capture_info(root: str | os.PathLike) -> CaptureInfo:
    """Read and check ``root/capture.toml``.

    Parameters
    ----------
    root : str or os.PathLike
        The capture folder.

    Returns
    -------
    CaptureInfo
        ClothcapError naming the file if it is missing, not TOML or malformed.

    Raises
    ------
    ClothcapError
        Naming the file when it is unreadable or malformed, its footage kind is neither ``images``
        nor ``video``, or it lacks fps > 0, n_frames >= 1 or a camera.
    """
    path = Path(root) / "capture.toml"
    doc = read_toml(
        path,
        "capture file",
        not_found=f"not found: {root} is not a clothcap capture",
        unreadable="not readable TOML",
    )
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
            camera_names=tuple(str(c) for c in cap["cameras"]),
            footage=str(cap.get("footage", "images")),
            extra={k: v for k, v in doc.items() if k not in ("capture", "frame_offset")},
            frame_offset=_frame_offsets(doc.get("frame_offset", {}), cap["cameras"]),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise ClothcapError(f"{path}: malformed capture description ({exc})") from None
    if info.footage not in ("images", "video"):
        raise ClothcapError(f"{path}: footage must be 'images' or 'video', not {info.footage!r}")
    if not (info.fps > 0 and info.n_frames >= 1 and info.camera_names):
        raise ClothcapError(f"{path}: needs fps > 0, n_frames >= 1 and at least one camera")
    return info


def _integer(value, name: str) -> int:
    """A TOML integer (not a boolean, not a fraction) as int; ValueError otherwise."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    return value


def _frame_offsets(table, cameras: list) -> dict:
    """The ``[frame_offset]`` table checked: known cameras, integers >= 0; ValueError otherwise."""
    if not isinstance(table, dict):
        raise TypeError("[frame_offset] must be a table of camera = frames")
    unknown = [c for c in table if c not in cameras]
    if unknown:
        raise ValueError(f"[frame_offset] names camera(s) {', '.join(unknown)} not in cameras")
    offsets = {c: _integer(n, f"frame_offset.{c}") for c, n in table.items()}
    negative = [c for c, n in offsets.items() if n < 0]
    if negative:
        raise ValueError(
            f"[frame_offset] of {', '.join(negative)} is negative; offsets count the frames a "
            "camera recorded before the capture's first frame (choose first_frame so that "
            "every camera has it)"
        )
    return offsets
