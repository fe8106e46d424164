"""Marker detection and image neighbours (paper appendix A), and the per-frame detection file.

``detect_frame`` runs both steps on one image; ``save_detections`` / ``load_detections`` write
and read ``CAPTURE/detect/CAM/NNNNNN.npz`` (docs/formats.md).
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from clothcap.detect.blobs import (
    COMPRESSED_DENOISE_PX,
    COMPRESSED_UNMIX_PX,
    DEFAULT_PARAMS,
    DetectParams,
    ImageMarkers,
    _detect,
    colour_plane,
    detect_markers,
)
from clothcap.detect.blur import MotionBlur, estimate_motion_blur
from clothcap.detect.links import _links, image_neighbours
from clothcap.detect.luma import detect_with_cells, unmix_colours
from clothcap.detect.white import balance_white
from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.io.npzfile import read_npz

__all__ = [
    "COMPRESSED_DENOISE_PX",
    "COMPRESSED_UNMIX_PX",
    "DetectParams",
    "ImageMarkers",
    "MotionBlur",
    "detect_frame",
    "detect_markers",
    "detections_path",
    "estimate_motion_blur",
    "image_neighbours",
    "is_greyscale",
    "load_detections",
    "prepare_image",
    "save_detections",
]

FORMAT = "clothcap.detections"
VERSION = 1


def detect_frame(image_rgb: np.ndarray, params: DetectParams = DEFAULT_PARAMS) -> ImageMarkers:
    """Markers and their image-neighbour links in one image.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        The image, sRGB.
    params : DetectParams
        The detector's settings (with ``white_balance``, the image is white-balanced first,
        and with ``denoise_px``, smoothed by an edge-preserving filter: ``prepare_image``;
        with ``luma_cells`` the markers are first found from luma, and with
        ``unmix_sigma_px`` their colours are unmixed: ``clothcap.detect.luma``).

    Returns
    -------
    ImageMarkers
        The blobs, with ``links`` filled in and ``blur`` measured (on the image as given).
    """
    blur = estimate_motion_blur(image_rgb)
    image = prepare_image(image_rgb, params)
    plane = colour_plane(image)
    markers = (
        detect_with_cells(image_rgb, plane, params) if params.luma_cells else _detect(plane, params)
    )
    if params.unmix_sigma_px:
        colours = unmix_colours(
            image_rgb,
            markers.centres,
            markers.ellipses,
            markers.areas,
            params.unmix_sigma_px,
            white_balance=params.white_balance,
        )
        markers = replace(markers, colours=colours)
    return replace(markers, links=_links(markers, params, plane), blur=blur)


def prepare_image(image_rgb: np.ndarray, params: DetectParams = DEFAULT_PARAMS) -> np.ndarray:
    """The image as detection sees it: white-balanced and denoised as ``params`` say.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB, as read from the footage.
    params : DetectParams
        ``white_balance``, ``denoise_px`` and ``denoise_levels``.

    Returns
    -------
    (h, w, 3) uint8
        sRGB (the input itself when neither step is on). Guided detection looks at this.
    """
    if params.white_balance:
        image_rgb = balance_white(image_rgb)[0]
    if params.denoise_px:
        k, image_rgb = params.denoise_px, np.ascontiguousarray(image_rgb)
        image_rgb = cv2.bilateralFilter(image_rgb, k, params.denoise_levels, k)
    return image_rgb


def is_greyscale(image_rgb: np.ndarray) -> bool:
    """Whether an image holds no colour although it has content: a greyscale picture.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB, e.g. a greyscale file that the reader expanded to three equal channels.

    Returns
    -------
    bool
        True when red, green and blue are equal at every pixel and the image is not one flat
        grey (a black or blank frame is blank, not greyscale).
    """
    image_rgb = np.asarray(image_rgb)
    if image_rgb.ndim == 2 or (image_rgb.ndim == 3 and image_rgb.shape[2] == 1):
        return True
    r, g, b = image_rgb[..., 0], image_rgb[..., 1], image_rgb[..., 2]
    return bool(np.array_equal(r, g) and np.array_equal(g, b) and r.min() != r.max())


def detections_path(capture_root: str | os.PathLike, camera: str, frame: int) -> Path:
    """``CAPTURE/detect/CAM/NNNNNN.npz``, the detection file of one camera and frame.

    Parameters
    ----------
    capture_root : str or os.PathLike
        The capture folder.
    camera : str
        The camera's name.
    frame : int
        The frame number.

    Returns
    -------
    Path
        The file's path (not checked to exist).

    Examples
    --------
    >>> detections_path("cap", "cam0", 7).as_posix()
    'cap/detect/cam0/000007.npz'
    """
    return Path(capture_root) / "detect" / camera / f"{int(frame):06d}.npz"


def save_detections(
    path: str | os.PathLike, det: ImageMarkers, *, inputs: str | None = None
) -> Path:
    """Write one image's detections to ``path`` (.npz) atomically.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` file to write.
    det : ImageMarkers
        The detections.
    inputs : str, optional
        Fingerprint of what the detections were made from (stored as the ``inputs`` entry; the
        stage runner recomputes detections whose inputs changed).

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    ClothcapError
        When ``path`` does not end in ``.npz``.
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ClothcapError(f"{path}: a detection file must end in .npz")
    arrays = {
        "format": np.array(FORMAT),
        "version": np.array(VERSION),
        "centres_px": np.asarray(det.centres, dtype=np.float64),
        "colours_plane": np.asarray(det.colours, dtype=np.float64),
        "ellipses_px2": np.asarray(det.ellipses, dtype=np.float64),
        "areas_px": np.asarray(det.areas, dtype=np.int64),
        "links": np.asarray(det.links, dtype=np.int64).reshape(-1, 2),
    }
    if inputs is not None:
        arrays["inputs"] = np.array(str(inputs))
    if det.blur is not None:
        b = det.blur
        arrays["blur_px"] = np.array([b.length_px, b.length_p90_px], dtype=np.float64)
        arrays["blur_direction_deg"] = np.array(b.direction_deg, dtype=np.float64)
        arrays["blur_tiles"] = np.array(b.n_tiles, dtype=np.int64)
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **arrays)
    return path


def load_detections(path: str | os.PathLike) -> ImageMarkers:
    """Read a detection file written by ``save_detections``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` detection file.

    Returns
    -------
    ImageMarkers
        The detections, links included.

    Raises
    ------
    ClothcapError
        Naming the file when it is missing, unreadable, of another format or version, or holds
        arrays of the wrong shape or non-finite values.
    """
    path = Path(path)
    arrays = read_npz(path, ".npz detection file")
    if str(arrays.get("format", "")) != FORMAT:
        raise ClothcapError(f"{path}: not a clothcap detection file (format {FORMAT!r} expected)")
    if int(arrays.get("version", -1)) != VERSION:
        raise ClothcapError(
            f"{path}: detection file version {arrays.get('version')} unsupported "
            f"(this clothcap reads version {VERSION})"
        )
    missing = {"centres_px", "colours_plane", "ellipses_px2", "areas_px", "links"} - arrays.keys()
    if missing:
        raise ClothcapError(f"{path}: detection file lacks {sorted(missing)}")
    for key in ("centres_px", "colours_plane", "ellipses_px2"):
        if not np.all(np.isfinite(arrays[key])):
            raise ClothcapError(f"{path}: {key} holds NaN or infinite values")
    blur = None
    if "blur_px" in arrays:
        lengths = np.asarray(arrays["blur_px"], dtype=np.float64).ravel()
        if lengths.shape != (2,) or not np.all(np.isfinite(lengths)) or lengths.min() < 0:
            raise ClothcapError(f"{path}: blur_px must hold two lengths >= 0")
        blur = MotionBlur(
            float(lengths[0]),
            float(lengths[1]),
            float(arrays.get("blur_direction_deg", np.nan)),
            int(arrays.get("blur_tiles", 0)),
        )
    try:
        return ImageMarkers(
            centres=arrays["centres_px"].astype(np.float64),
            colours=arrays["colours_plane"].astype(np.float64),
            ellipses=arrays["ellipses_px2"].astype(np.float64),
            areas=arrays["areas_px"].astype(np.int64),
            links=arrays["links"].astype(np.int64).reshape(-1, 2),
            blur=blur,
        )
    except ValueError as exc:
        raise ClothcapError(f"{path}: {exc}") from None
