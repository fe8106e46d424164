"""Calibration files other tools use: OpenCV FileStorage (YAML/XML) and COLMAP text models.

All three formats (with the camera-group TOML of calibfile.py) hold the same cameras:
world-to-camera poses, Rodrigues vectors (OpenCV) or unit quaternions (COLMAP), metres, and
OpenCV's distortion coefficients. The TOML and OpenCV files keep every OpenCV model (4, 5, 8,
12 or 14 coefficients) as given; COLMAP's models hold up to 8 (k1 k2 p1 p2 k3 k4 k5 k6), so
a lens with thin-prism or tilt terms is refused there. Only the TOML keeps the rig's metadata.

OpenCV FileStorage (``.yaml``, ``.yml``, ``.xml``)::

    camera_count: 2
    camera_names: ["cam0", "cam1"]
    cam_0: {name, image_size: [w, h], K: 3x3, D: 1xN, R: 3x3 rotation matrix, T: 3x1 metres}

COLMAP text model (a folder): ``cameras.txt`` (model OPENCV, or FULL_OPENCV when k3..k6 are
not all 0; read back as 5 coefficients, or 8 when k4..k6 are not all 0),
``images.txt`` (one image per camera, ``CAM/000000.png``), ``rigs.txt`` (one rig, the first
camera its reference sensor), ``frames.txt`` (one frame) and an empty ``points3D.txt``.
COLMAP puts pixel (0, 0) at the top-left pixel's corner, OpenCV at its centre: COLMAP's
principal point is OpenCV's plus half a pixel.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from clothcap.camera.calibfile import intrinsics_problem, load_calibration, save_calibration
from clothcap.camera.model import (
    DISTORTION_TERMS,
    Camera,
    CameraGroup,
    distortion_count_problem,
)
from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path, write_text_atomic

OPENCV_EXTS = (".yaml", ".yml", ".xml")
FORMS = "a .toml file (camera-group TOML), a .yaml/.yml/.xml file (OpenCV) or a folder (COLMAP)"


def read_calibration(path: str | os.PathLike) -> CameraGroup:
    """Read a rig from any of the three formats, chosen by extension (a folder: COLMAP).

    Parameters
    ----------
    path : str or os.PathLike
        A ``.toml`` file (camera-group TOML), a ``.yaml``/``.yml``/``.xml`` file (OpenCV) or a
        folder (COLMAP text model).

    Returns
    -------
    CameraGroup
        The cameras.

    Raises
    ------
    ClothcapError
        When the path does not exist, its format is unknown, or the file is invalid.
    """
    path = Path(path)
    if path.is_dir():
        return load_colmap(path)
    suffix = path.suffix.lower()
    if suffix == ".toml":
        return load_calibration(path)
    if suffix in OPENCV_EXTS:
        return load_opencv(path)
    if not path.exists():
        raise ClothcapError(f"{path}: no such calibration file or folder")
    raise ClothcapError(f"{path}: unknown calibration format; expected {FORMS}")


def write_calibration(cameras: CameraGroup, path: str | os.PathLike) -> Path:
    """Write a rig in the format its path names.

    Parameters
    ----------
    cameras : CameraGroup
        The rig to write.
    path : str or os.PathLike
        ``.toml``, ``.yaml``/``.yml``/``.xml``, or a folder (no extension, or an existing
        folder) for COLMAP.

    Returns
    -------
    Path
        The file or folder written.

    Raises
    ------
    ClothcapError
        When the extension names no format, or the rig cannot be held by it (COLMAP).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if path.is_dir() or not suffix:
        return save_colmap(cameras, path)
    if suffix == ".toml":
        return save_calibration(cameras, path)
    if suffix in OPENCV_EXTS:
        return save_opencv(cameras, path)
    raise ClothcapError(f"{path}: unknown calibration format; expected {FORMS}")


# --------------------------------------------------------------------------- OpenCV


def save_opencv(cameras: CameraGroup, path: str | os.PathLike) -> Path:
    """Write the rig as an OpenCV FileStorage file (YAML or XML by extension), atomically.

    Parameters
    ----------
    cameras : CameraGroup
        The rig to write: per camera its name, image size, K, D, R (3 x 3) and T (metres).
    path : str or os.PathLike
        A ``.yaml``, ``.yml`` or ``.xml`` file.

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
        try:
            fs.write("camera_count", len(cameras))
            fs.startWriteStruct("camera_names", cv2.FILE_NODE_SEQ)
            for cam in cameras:
                fs.write("", cam.name)
            fs.endWriteStruct()
            for i, cam in enumerate(cameras):
                fs.startWriteStruct(f"cam_{i}", cv2.FILE_NODE_MAP)
                fs.write("name", cam.name)
                fs.write("image_size", np.array(cam.size, np.int32).reshape(1, 2))
                fs.write("K", cam.matrix)
                fs.write("D", cam.distortions.reshape(1, -1))
                fs.write("R", cam.R)
                fs.write("T", cam.translation.reshape(3, 1))
                fs.endWriteStruct()
        finally:
            fs.release()
    return path


def load_opencv(path: str | os.PathLike) -> CameraGroup:
    """Read a rig from an OpenCV FileStorage file.

    Either a rig written by ``save_opencv``, or one camera in the layout of OpenCV's
    calibration sample (``camera_matrix``, ``distortion_coefficients``, ``image_width``,
    ``image_height``; placed at the world origin).

    Parameters
    ----------
    path : str or os.PathLike
        A ``.yaml``, ``.yml`` or ``.xml`` file.

    Returns
    -------
    CameraGroup
        The cameras.

    Raises
    ------
    ClothcapError
        When the file is missing or unreadable, has neither layout, or a camera is invalid; the
        message names file and problem.
    """
    path = Path(path)
    if not path.is_file():
        raise ClothcapError(f"{path}: calibration file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # the binding raises SystemError on a parse error
        reason = (getattr(exc, "err", None) or str(exc.__cause__ or exc)).strip()
        raise ClothcapError(f"{path}: not a readable OpenCV file ({reason})") from None
    try:
        if not fs.isOpened():
            raise ClothcapError(f"{path}: not a readable OpenCV file")
        if not fs.getNode("camera_matrix").empty():
            return CameraGroup((_sample_camera(path, fs),))
        count = fs.getNode("camera_count")
        if count.empty():
            raise ClothcapError(
                f"{path}: has neither camera_count (a clothcap rig) nor camera_matrix "
                "(an OpenCV sample calibration)"
            )
        cams = [_opencv_camera(path, fs, i) for i in range(int(count.real()))]
    finally:
        fs.release()
    if not cams:
        raise ClothcapError(f"{path}: camera_count is 0")
    try:
        return CameraGroup(tuple(cams))
    except ValueError as exc:
        raise ClothcapError(f"{path}: {exc}") from None


def _opencv_camera(path: Path, fs: cv2.FileStorage, i: int) -> Camera:
    node = fs.getNode(f"cam_{i}")
    if node.empty():
        raise ClothcapError(f"{path}: camera_count says {i + 1} or more cameras, no cam_{i}")

    def mat(key: str, shape: tuple[int, ...]) -> np.ndarray:
        m = node.getNode(key)
        try:
            value = None if m.empty() else m.mat()
        except cv2.error:  # e.g. rows x cols not the number of data values
            raise ClothcapError(f"{path}: cam_{i} {key} is not a readable matrix") from None
        if value is None:
            raise ClothcapError(f"{path}: cam_{i} has no matrix {key!r}")
        value = np.asarray(value, np.float64)
        if -1 not in shape and value.size != int(np.prod(shape)):
            raise ClothcapError(f"{path}: cam_{i} {key} has {value.size} numbers, not {shape}")
        return value.reshape(shape)

    name = node.getNode("name").string() or f"cam{i}"
    R = mat("R", (3, 3))
    if abs(np.linalg.det(R) - 1) > 1e-6 or not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ClothcapError(f"{path}: cam_{i} R is not a rotation matrix")
    cam = _camera(
        path,
        f"cam_{i}",
        name,
        mat("image_size", (2,)),
        mat("K", (3, 3)),
        mat("D", (-1,)) if not node.getNode("D").empty() else np.zeros(5),  # no D: no lens
        cv2.Rodrigues(R)[0].ravel(),
        mat("T", (3,)),
    )
    return cam


def _sample_camera(path: Path, fs: cv2.FileStorage) -> Camera:
    K = fs.getNode("camera_matrix").mat()
    D = fs.getNode("distortion_coefficients")
    size = (fs.getNode("image_width").real(), fs.getNode("image_height").real())
    return _camera(
        path,
        "camera_matrix",
        path.stem,
        np.array(size),
        np.asarray(K, float),
        np.zeros(5) if D.empty() else np.asarray(D.mat(), float).ravel(),
        np.zeros(3),
        np.zeros(3),
    )


def _camera(path, where, name, size, K, D, rvec, t) -> Camera:
    D = np.asarray(D, float).ravel()
    problem = distortion_count_problem(len(D))
    if problem:
        raise ClothcapError(f"{path}: {where} (camera {str(name)!r}) has {problem}")
    try:
        cam = Camera(str(name), tuple(int(v) for v in np.ravel(size)), K, D, rvec, t)
    except (TypeError, ValueError) as exc:
        raise ClothcapError(f"{path}: {where} is malformed ({exc})") from None
    arrays = (cam.matrix, cam.distortions, cam.rotation, cam.translation)
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise ClothcapError(f"{path}: {where} holds NaN or infinite values")
    if min(cam.size) <= 0:
        raise ClothcapError(f"{path}: {where} image size {list(cam.size)} is not positive")
    problem = intrinsics_problem(cam.matrix)
    if problem:
        raise ClothcapError(f"{path}: {where} (camera {cam.name!r}) K {problem}")
    return cam


# --------------------------------------------------------------------------- COLMAP


def save_colmap(cameras: CameraGroup, folder: str | os.PathLike) -> Path:
    """Write the rig as a COLMAP text model into ``folder`` (each file atomically).

    Parameters
    ----------
    cameras : CameraGroup
        The rig to write: camera ``i`` becomes COLMAP camera and image ``i + 1`` (model OPENCV,
        or FULL_OPENCV when any of k3..k6 is set), all in one rig and one frame posed by
        camera 0.
    folder : str or os.PathLike
        The folder to write ``cameras.txt``, ``images.txt``, ``rigs.txt``, ``frames.txt`` and
        ``points3D.txt`` into; created if missing.

    Returns
    -------
    Path
        The folder.

    Raises
    ------
    ClothcapError
        When ``folder`` is a file, or a camera has thin-prism or tilt terms (checked before
        anything is written).
    """
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ClothcapError(f"{folder}: exists and is not a folder")
    for cam in cameras:  # all checked before anything is written
        d = cam.full_distortions
        if np.any(d[8:]):
            terms = [n for n, v in zip(DISTORTION_TERMS[8:], d[8:], strict=True) if v]
            raise ClothcapError(
                f"{folder}: camera {cam.name!r} has distortion terms {', '.join(terms)} "
                "(thin prism or tilted sensor), which no COLMAP camera model holds; write the "
                "rig as .toml or .yaml instead"
            )
    folder.mkdir(parents=True, exist_ok=True)
    cams, imgs, sensors, data = [], [], [], []
    ref = cameras[0]
    for i, cam in enumerate(cameras, start=1):
        K, d = cam.matrix, cam.full_distortions
        f_c = [K[0, 0], K[1, 1], K[0, 2] + 0.5, K[1, 2] + 0.5]
        if not np.any(d[4:8]):
            model, params = "OPENCV", [*f_c, *d[:4]]
        else:
            model, params = "FULL_OPENCV", [*f_c, *d[:8]]
        cams.append(f"{i} {model} {cam.size[0]} {cam.size[1]} " + _nums(params))
        q, t = _colmap_pose(cam.R, cam.translation)
        imgs += [f"{i} {_nums(q)} {_nums(t)} {i} {cam.name}/000000.png", ""]
        if i > 1:  # sensor_from_rig, the rig frame being the reference camera's
            R = cam.R @ ref.R.T
            q, t = _colmap_pose(R, cam.translation - R @ ref.translation)
            sensors.append(f"CAMERA {i} 1 {_nums(q)} {_nums(t)}")
        data.append(f"CAMERA {i} {i}")
    q, t = _colmap_pose(ref.R, ref.translation)
    n = len(cameras)
    files = {
        "cameras.txt": [
            "# Camera list with one line of data per camera:",
            "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
            f"# Number of cameras: {n}",
            *cams,
        ],
        "images.txt": [
            "# Image list with two lines of data per image:",
            "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
            "#   POINTS2D[] as (X, Y, POINT3D_ID)",
            f"# Number of images: {n}, mean observations per image: 0",
            *imgs,
        ],
        "rigs.txt": [
            "# Rig calib list with one line of data per calib:",
            "#   RIG_ID, NUM_SENSORS, REF_SENSOR_TYPE, REF_SENSOR_ID, SENSORS[] as "
            "(SENSOR_TYPE, SENSOR_ID, HAS_POSE, [QW, QX, QY, QZ, TX, TY, TZ])",
            "# Number of rigs: 1",
            " ".join([f"1 {n} CAMERA 1", *sensors]),
        ],
        "frames.txt": [
            "# Frame list with one line of data per frame:",
            "#   FRAME_ID, RIG_ID, RIG_FROM_WORLD[QW, QX, QY, QZ, TX, TY, TZ], NUM_DATA_IDS, "
            "DATA_IDS[] as (SENSOR_TYPE, SENSOR_ID, DATA_ID)",
            "# Number of frames: 1",
            " ".join([f"1 1 {_nums(q)} {_nums(t)} {n}", *data]),
        ],
        "points3D.txt": [
            "# 3D point list with one line of data per point:",
            "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)",
            "# Number of points: 0, mean track length: 0",
        ],
    }
    for name, lines in files.items():
        write_text_atomic(folder / name, "\n".join(lines) + "\n")
    return folder


def load_colmap(folder: str | os.PathLike) -> CameraGroup:
    """Read a rig from a COLMAP text model folder.

    One camera per COLMAP camera, posed by the first frame holding an image of every camera
    (``frames.txt``), or else by each camera's first image. Camera names are the first folder
    of their image names (``cam0/000000.png`` -> ``cam0``), else ``camera<ID>``.

    Parameters
    ----------
    folder : str or os.PathLike
        A folder with ``cameras.txt`` and ``images.txt`` (and optionally ``frames.txt``).

    Returns
    -------
    CameraGroup
        The cameras, in the order of their COLMAP ids.

    Raises
    ------
    ClothcapError
        When a file is missing or malformed, or a camera is invalid.
    """
    folder = Path(folder)
    if not (folder / "cameras.txt").is_file() or not (folder / "images.txt").is_file():
        raise ClothcapError(f"{folder}: not a COLMAP text model (needs cameras.txt, images.txt)")
    intrinsics = _read_colmap_cameras(folder / "cameras.txt")
    images = _read_colmap_images(folder / "images.txt", intrinsics)
    chosen = _colmap_snapshot(folder / "frames.txt", images, intrinsics)
    names = {}
    for cid, img in chosen.items():
        parts = Path(img["name"]).parts
        names[cid] = parts[0] if len(parts) > 1 else f"camera{cid}"
    if len(set(names.values())) != len(names):
        names = {cid: f"camera{cid}" for cid in chosen}
    cams = []
    for cid in sorted(chosen):
        img = chosen[cid]
        size, K, D = intrinsics[cid]
        R = Rotation.from_quat(np.roll(img["q"], -1)).as_matrix()  # COLMAP: w, x, y, z
        where = f"images.txt image {img['id']}"
        cams.append(
            _camera(folder, where, names[cid], size, K, D, cv2.Rodrigues(R)[0].ravel(), img["t"])
        )
    return CameraGroup(tuple(cams))


# COLMAP model -> number of parameters; they map onto fx, fy, cx, cy and OpenCV's k1 k2 p1 p2
# k3 (5 coefficients, k3 = 0 if the model has none), or k1..k6 (8) for FULL_OPENCV with any of
# k4..k6 not 0. Fisheye and thin-prism-fisheye models are another projection: refused.
_COLMAP_MODELS = {
    "SIMPLE_PINHOLE": 3,
    "PINHOLE": 4,
    "SIMPLE_RADIAL": 4,
    "RADIAL": 5,
    "OPENCV": 8,
    "FULL_OPENCV": 12,
}


def _read_colmap_cameras(path: Path) -> dict[int, tuple]:
    out = {}
    for lineno, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            cid, model, w, h = int(parts[0]), parts[1], int(parts[2]), int(parts[3])
            p = [float(v) for v in parts[4:]]
        except (IndexError, ValueError):
            raise ClothcapError(f"{path}:{lineno}: malformed camera line") from None
        if model not in _COLMAP_MODELS:
            raise ClothcapError(
                f"{path}:{lineno}: camera model {model} is not one clothcap can hold (it holds "
                f"{', '.join(_COLMAP_MODELS)})"
            )
        if len(p) != _COLMAP_MODELS[model]:
            raise ClothcapError(f"{path}:{lineno}: {model} takes {_COLMAP_MODELS[model]} params")
        D = np.zeros(8)
        if model == "SIMPLE_PINHOLE" or model.startswith("SIMPLE_RADIAL"):
            fx = fy = p[0]
            cx, cy = p[1], p[2]
            if model == "SIMPLE_RADIAL":
                D[0] = p[3]
        elif model == "RADIAL":
            fx = fy = p[0]
            cx, cy = p[1], p[2]
            D[:2] = p[3:5]
        else:
            fx, fy, cx, cy = p[:4]
            D[:4] = p[4:8]
            if model == "FULL_OPENCV":
                D[4:8] = p[8:12]
        if not np.any(D[5:]):
            D = D[:5]
        K = np.array([[fx, 0, cx - 0.5], [0, fy, cy - 0.5], [0, 0, 1]])
        out[cid] = ((w, h), K, D)
    if not out:
        raise ClothcapError(f"{path}: no cameras")
    return out


def _read_colmap_images(path: Path, cameras: dict) -> dict[int, dict]:
    lines = path.read_text(encoding="utf-8").splitlines()
    out = {}
    i = 0
    while i < len(lines):
        line = lines[i].strip()
        i += 1
        if not line or line.startswith("#"):
            continue
        parts = line.split()
        try:
            iid = int(parts[0])
            q = np.array([float(v) for v in parts[1:5]])
            t = np.array([float(v) for v in parts[5:8]])
            cid = int(parts[8])
            name = " ".join(parts[9:])
        except (IndexError, ValueError):
            raise ClothcapError(f"{path}:{i}: malformed image line") from None
        if cid not in cameras:
            raise ClothcapError(f"{path}:{i}: image {iid} names camera {cid}, not in cameras.txt")
        if not np.isclose(np.linalg.norm(q), 1.0, atol=1e-6):
            raise ClothcapError(f"{path}:{i}: image {iid} quaternion is not a unit quaternion")
        out[iid] = {"id": iid, "q": q, "t": t, "camera": cid, "name": name}
        i += 1  # the POINTS2D line that follows every image line, possibly empty
    if not out:
        raise ClothcapError(f"{path}: no images")
    return out


def _colmap_snapshot(frames: Path, images: dict, cameras: dict) -> dict[int, dict]:
    """camera id -> the image that poses it (see load_colmap)."""
    if frames.is_file():
        for line in frames.read_text(encoding="utf-8").splitlines():
            parts = line.split()
            if not parts or parts[0].startswith("#"):
                continue
            try:
                n = int(parts[9])
                triples = [parts[10 + 3 * k : 13 + 3 * k] for k in range(n)]
                ids = [int(d) for s, _, d in triples if s == "CAMERA"]
            except (IndexError, ValueError):
                raise ClothcapError(f"{frames}: malformed frame line {line[:40]!r}") from None
            snap = {images[d]["camera"]: images[d] for d in ids if d in images}
            if set(snap) == set(cameras):
                return snap
    snap: dict[int, dict] = {}
    for iid in sorted(images):
        snap.setdefault(images[iid]["camera"], images[iid])
    missing = sorted(set(cameras) - set(snap))
    if missing:
        raise ClothcapError(f"{frames.parent}: camera(s) {missing} have no image to pose them")
    return snap


def _colmap_pose(R: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(w, x, y, z) unit quaternion with w >= 0, and translation, of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    q = np.array([w, x, y, z])
    return (q if w >= 0 else -q), np.asarray(t, float)


def _nums(v) -> str:
    return " ".join(repr(float(x)) for x in v)


__all__ = [
    "load_colmap",
    "load_opencv",
    "read_calibration",
    "save_colmap",
    "save_opencv",
    "write_calibration",
]
