"""Cameras: the pinhole + distortion model, the rig, and calibration files."""

from clothcap.camera.calibfile import load_calibration, save_calibration
from clothcap.camera.model import Camera, CameraGroup, look_at

__all__ = ["Camera", "CameraGroup", "load_calibration", "look_at", "save_calibration"]
