"""Cameras: the pinhole + distortion model, the rig, and calibration files.

The names below are imported on first use (PEP 562), so that importing one light module
of the package (``clothcap.camera.defaults``, for ``--help``) does not load OpenCV.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from clothcap.camera.calibfile import load_calibration, save_calibration
    from clothcap.camera.model import Camera, CameraGroup, look_at

__all__ = ["Camera", "CameraGroup", "load_calibration", "look_at", "save_calibration"]

#: The module of each name of ``__all__``.
_HOME = {
    "Camera": "model",
    "CameraGroup": "model",
    "look_at": "model",
    "load_calibration": "calibfile",
    "save_calibration": "calibfile",
}


def __getattr__(name: str) -> object:
    if name not in _HOME:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_HOME[name]}"), name)
    globals()[name] = value
    return value
