"""Pinhole cameras with OpenCV's lens distortion, and the rig they form.

Conventions (the OpenCV and aniposelib ones): a camera maps world points X (metres) to camera
coordinates ``R X + t`` with ``R = Rodrigues(rotation)``; +z looks forward, +x right, +y down;
pixel coordinates have their origin at the centre of the top-left pixel. Distortion is
OpenCV's full model, kept at the length it was given: 4 coefficients ``[k1, k2, p1, p2]``,
5 (``+ k3``, OpenCV's default), 8 (``+ k4, k5, k6``, the rational model), 12 (``+ s1..s4``,
thin prism) or 14 (``+ tau_x, tau_y``, tilted sensor). Projection (``cv2.projectPoints``)
and undistortion (``cv2.undistortPoints``) use every coefficient; any other count is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: The lengths of OpenCV's distortion models, and the names of their coefficients.
DISTORTION_COUNTS = (4, 5, 8, 12, 14)
DISTORTION_TERMS = (
    "k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x", "tau_y",
)  # fmt: skip


def distortion_count_problem(count: int) -> str | None:
    """What is wrong with ``count`` distortion coefficients, or None if OpenCV has that model.

    Parameters
    ----------
    count : int
        Number of coefficients in a calibration.

    Returns
    -------
    str or None
        A message fragment such as ``"3 distortion coefficients; OpenCV's models have 4, 5,
        8, 12 or 14 (...)"``, for the caller to prefix with the file and camera.
    """
    if count in DISTORTION_COUNTS:
        return None
    return (
        f"{count} distortion coefficients; OpenCV's models have 4, 5, 8, 12 or 14 "
        "(k1 k2 p1 p2 [k3 [k4 k5 k6 [s1 s2 s3 s4 [tau_x tau_y]]]])"
    )


@dataclass(frozen=True)
class Camera:
    """One calibrated camera.

    Attributes
    ----------
    name : str
        The camera's name (unique in its group).
    size : (width, height) int, pixels
        Image size.
    matrix : (3, 3) float, pixels
        Intrinsics K.
    distortions : (n,) float
        OpenCV's coefficients, n in ``DISTORTION_COUNTS`` ([k1, k2, p1, p2, k3] for n = 5; see
        the module docstring).
    rotation : (3,) float
        Rodrigues vector, world to camera.
    translation : (3,) float, metres
        World to camera.
    """

    name: str
    size: tuple[int, int]
    matrix: np.ndarray
    distortions: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "size", (int(self.size[0]), int(self.size[1])))
        d = np.asarray(self.distortions, dtype=np.float64)
        problem = distortion_count_problem(d.size)
        if d.ndim != 1:
            problem = "distortions must be a flat list of numbers"
        if problem:
            raise ValueError(f"camera {self.name!r}: {problem}")
        for field, shape in (
            ("matrix", (3, 3)),
            ("distortions", d.shape),
            ("rotation", (3,)),
            ("translation", (3,)),
        ):
            arr = np.asarray(getattr(self, field), dtype=np.float64)
            if arr.shape != shape:
                raise ValueError(f"camera {self.name!r}: {field} must have shape {shape}")
            arr.setflags(write=False)
            object.__setattr__(self, field, arr)

    @property
    def R(self) -> np.ndarray:
        """(3, 3) world-to-camera rotation matrix."""
        return cv2.Rodrigues(self.rotation)[0]

    @property
    def full_distortions(self) -> np.ndarray:
        """(14,) OpenCV's coefficients padded with zeros: the same lens in the longest model."""
        return np.concatenate([self.distortions, np.zeros(14 - len(self.distortions))])

    @property
    def centre(self) -> np.ndarray:
        """(3,) camera centre in world coordinates, metres."""
        return -self.R.T @ self.translation

    @property
    def projection(self) -> np.ndarray:
        """(3, 4) projection matrix K [R | t] of the undistorted camera."""
        return self.matrix @ np.hstack([self.R, self.translation[:, None]])

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """points : (n, 3) world, metres -> (n, 3) camera coordinates, metres."""
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.translation

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel positions of world points, lens distortion included.

        points : (n, 3) float, metres
        returns : (n, 2) float, pixels (points behind the camera project too: check depth)
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if len(points) == 0:
            return np.zeros((0, 2))
        px, _ = cv2.projectPoints(
            points, self.rotation, self.translation, self.matrix, self.distortions
        )
        return px.reshape(-1, 2)

    def depth(self, points: np.ndarray) -> np.ndarray:
        """(n,) camera-space z of world points, metres (positive in front)."""
        return self.world_to_camera(points)[:, 2]

    def undistort(self, pixels: np.ndarray) -> np.ndarray:
        """Normalised image coordinates (x/z, y/z) of distorted pixels.

        pixels : (n, 2) float -> (n, 2) float
        """
        pixels = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        if len(pixels) == 0:
            return np.zeros((0, 2))
        # Iterative inverse of the distortion model (OpenCV default is 5 iterations).
        crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        return cv2.undistortPoints(
            pixels, self.matrix, self.distortions, None, None, criteria=crit
        ).reshape(-1, 2)

    def rays(self, pixels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Eye rays through distorted pixels, in world coordinates.

        returns : origins (n, 3) metres (the camera centre), directions (n, 3) unit vectors
        """
        xy = self.undistort(pixels)
        d_cam = np.hstack([xy, np.ones((len(xy), 1))])
        d = d_cam @ self.R
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        return np.broadcast_to(self.centre, d.shape).copy(), d


@dataclass(frozen=True)
class CameraGroup:
    """A calibrated rig: the cameras of one capture, in one world frame (metres).

    Attributes
    ----------
    cameras : tuple of Camera
        The cameras, with distinct names; indexable by position or name.
    metadata : dict or None
        Free-form ``[metadata]`` of the calibration file.
    """

    cameras: tuple[Camera, ...]
    metadata: dict | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "cameras", tuple(self.cameras))
        names = [c.name for c in self.cameras]
        if len(set(names)) != len(names):
            raise ValueError(f"camera names must be unique, got {names}")

    def __len__(self) -> int:
        return len(self.cameras)

    def __iter__(self):
        return iter(self.cameras)

    def __getitem__(self, key: int | str) -> Camera:
        if isinstance(key, str):
            for cam in self.cameras:
                if cam.name == key:
                    return cam
            raise KeyError(key)
        return self.cameras[key]

    @property
    def names(self) -> list[str]:
        return [c.name for c in self.cameras]


def look_at(
    name: str,
    eye: np.ndarray,
    target: np.ndarray,
    size: tuple[int, int] = (640, 480),
    fov_x_deg: float = 50.0,
    up: np.ndarray = (0.0, 0.0, 1.0),
    distortions: np.ndarray = (0.0, 0.0, 0.0, 0.0, 0.0),
) -> Camera:
    """A camera at ``eye`` looking at ``target`` with world ``up`` on screen up.

    Parameters
    ----------
    name : str
        The camera's name.
    eye : (3,) float, metres
        The camera's centre.
    target : (3,) float, metres
        The point on the optical axis.
    size : (width, height) int, pixels
        The image size; the principal point is at its centre.
    fov_x_deg : float, degrees
        Horizontal field of view.
    up : (3,) float
        World direction shown up on screen (any length).
    distortions : (n,) float
        OpenCV distortion coefficients.

    Returns
    -------
    Camera
        The camera.

    Examples
    --------
    >>> cam = look_at("cam0", eye=(0.0, -3.0, 1.0), target=(0.0, 0.0, 1.0))
    >>> cam.centre.round(6).tolist()
    [0.0, -3.0, 1.0]
    """
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross(z, [0.0, 1.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    w, h = size
    f = 0.5 * w / np.tan(np.deg2rad(fov_x_deg) / 2)
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1]])
    rvec = cv2.Rodrigues(R)[0].ravel()
    return Camera(name, size, K, np.asarray(distortions, float), rvec, -R @ eye)
