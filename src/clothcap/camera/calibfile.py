"""The capture's calibration file, ``calibration.toml``, in the camera-group layout of
aniposelib, Pose2Sim and Caliscope (documented in docs/formats.md).

    [cam_0]
    name = "cam0"
    size = [640, 480]                  # width, height in pixels
    matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortions = [k1, k2, p1, p2, k3]  # or 4, 8, 12 or 14 of OpenCV's coefficients
    rotation = [rx, ry, rz]            # Rodrigues vector, world -> camera
    translation = [tx, ty, tz]         # metres, world -> camera
    [metadata]
"""

from __future__ import annotations

import json
import os
import tomllib
from pathlib import Path

import numpy as np

from clothcap.camera.model import Camera, CameraGroup, distortion_count_problem
from clothcap.errors import ClothcapError
from clothcap.io.atomic import write_text_atomic
from clothcap.io.textfile import read_toml


def save_calibration(cameras: CameraGroup, path: str | os.PathLike) -> Path:
    """Write a camera group as camera-group TOML, atomically.

    Parameters
    ----------
    cameras : CameraGroup
        The cameras and their metadata.
    path : str or os.PathLike
        The ``.toml`` file to write.

    Returns
    -------
    Path
        The file written.
    """
    # Written by hand rather than with tomli_w, which puts every array element on its own
    # line; this fixed layout keeps each camera to seven readable lines.
    lines = []
    for i, cam in enumerate(cameras.cameras):
        lines += [
            f"[cam_{i}]",
            f"name = {_toml_value(cam.name)}",
            f"size = [{int(cam.size[0])}, {int(cam.size[1])}]",
            f"matrix = {_toml_value(cam.matrix.tolist())}",
            f"distortions = {_toml_value(cam.distortions.tolist())}",
            f"rotation = {_toml_value(cam.rotation.tolist())}",
            f"translation = {_toml_value(cam.translation.tolist())}",
            "",
        ]
    lines.append("[metadata]")
    for key, value in (cameras.metadata or {}).items():
        lines.append(f"{key} = {_toml_value(value)}")
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # the writer's own check: what it wrote must read back
    return write_text_atomic(path, text)


def _toml_value(value) -> str:
    """A TOML literal for a string, bool, number or (nested) list of numbers."""
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not np.isfinite(v):
            return "nan" if np.isnan(v) else ("inf" if v > 0 else "-inf")
        return repr(v)
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to calibration TOML")


def load_calibration(path: str | os.PathLike) -> CameraGroup:
    """Read and validate camera-group TOML.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.toml`` file with one ``[cam_N]`` table per camera and an optional ``[metadata]``.

    Returns
    -------
    CameraGroup
        The cameras in the order of N.

    Raises
    ------
    ClothcapError
        When the file is unreadable, has no ``[cam_N]`` tables, or a camera is missing a key or
        is malformed (size, distortion count, matrix, pose); the message names file and problem.
    """
    path = Path(path)
    doc = read_toml(path, "calibration file", unreadable="not a readable TOML calibration")
    keys = sorted(
        (k for k in doc if k.startswith("cam_")),
        key=lambda k: int(k[4:]) if k[4:].isdigit() else 10**9,
    )
    if not keys:
        raise ClothcapError(f"{path}: no [cam_N] tables: not a camera-group calibration")
    cams = []
    for key in keys:
        t = doc[key]
        if not isinstance(t, dict):
            raise ClothcapError(f"{path}: {key} must be a table [{key}], not a {type(t).__name__}")
        try:
            size = t["size"]
            if (
                not isinstance(size, list)
                or len(size) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in size)
                or not all(0 < v <= 1 << 16 for v in size)
            ):
                raise ValueError(
                    f"size must be [width, height], a positive image size in pixels, "
                    f"got {size!r:.40}"
                )
            name = str(t.get("name", key))
            distortions = np.asarray(t.get("distortions", [0.0] * 5), dtype=np.float64)
            if distortions.ndim == 1 and distortion_count_problem(distortions.size):
                raise ClothcapError(
                    f"{path}: [{key}] (camera {name!r}) has "
                    f"{distortion_count_problem(distortions.size)}"
                )
            cam = Camera(
                name=name,
                size=(size[0], size[1]),
                matrix=np.asarray(t["matrix"], dtype=np.float64),
                distortions=distortions,
                rotation=np.asarray(t["rotation"], dtype=np.float64).ravel(),
                translation=np.asarray(t["translation"], dtype=np.float64).ravel(),
            )
        except KeyError as exc:
            raise ClothcapError(f"{path}: [{key}] is missing {exc.args[0]!r}") from None
        except (TypeError, ValueError) as exc:
            raise ClothcapError(f"{path}: [{key}] is malformed ({exc})") from None
        _validate_camera(path, key, cam)
        cams.append(cam)
    try:
        return CameraGroup(tuple(cams), doc.get("metadata", {}))
    except ValueError as exc:
        raise ClothcapError(f"{path}: {exc}") from None


def _validate_camera(path: Path, key: str, cam: Camera) -> None:
    arrays = (cam.matrix, cam.distortions, cam.rotation, cam.translation)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise ClothcapError(f"{path}: [{key}] holds NaN or infinite values")
    if cam.size[0] <= 0 or cam.size[1] <= 0:
        raise ClothcapError(f"{path}: [{key}] size {list(cam.size)} is not a positive image size")
    R = cam.R
    if not np.all(np.isfinite(R)) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ClothcapError(f"{path}: [{key}] rotation is not a valid Rodrigues vector")
    problem = intrinsics_problem(cam.matrix)
    if problem:
        raise ClothcapError(f"{path}: [{key}] (camera {cam.name!r}) matrix {problem}")


def intrinsics_problem(K: np.ndarray) -> str | None:
    """What is wrong with an intrinsic matrix, or None.

    Parameters
    ----------
    K : (3, 3) float
        ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``, pixels.

    Returns
    -------
    str or None
        A message fragment (``"is not a valid intrinsic matrix: ..."``) to follow the file
        and camera.
    """
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        return (
            "is not a valid intrinsic matrix: the focal length must be positive, got "
            f"fx = {K[0, 0]:g}, fy = {K[1, 1]:g} pixels"
        )
    if np.any(np.abs(K[2] - [0.0, 0.0, 1.0]) > 1e-9) or K[1, 0] != 0:
        return "is not a valid intrinsic matrix: it must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]]"
    return None
