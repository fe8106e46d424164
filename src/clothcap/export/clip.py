"""The clip every exporter takes, checked, and the sequence every reader gives back.

A clip is plain arrays: ``vertices`` (T, V, 3) float, metres, in the clothcap world (z up);
``faces`` (F, 3) int, counter-clockwise seen from the front; ``fps`` frames per second;
optional per-vertex ``flags`` (T, V) uint8 (``FLAG_OBSERVED``, ``FLAG_FILLED_LINEAR``,
``FLAG_FILLED_MESHIK``; 0 = unknown); optional ``uvs`` (F, 3, 2) per face corner (OpenGL
convention, v up) and a ``texture`` (h, w, 3) uint8 image they map.

Reading an export back gives an ``ExportedSequence``: not the mesh stage's
``clothcap.mesh.MeshSequence`` (which holds how each vertex was placed, ``observed`` and
``filled_by``, and the skipped frames), but what a file of another tool holds: frame numbers,
times, fps, the flags and UVs if the format carries them, and no faces for point caches.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike
from PIL import Image

from clothcap.errors import ClothcapError
from clothcap.export.options import check_export_name

__all__ = [
    "FLAG_FILLED_LINEAR",
    "FLAG_FILLED_MESHIK",
    "FLAG_OBSERVED",
    "FLAG_UNKNOWN",
    "ExportedSequence",
    "check_clip",
    "check_faces",
    "check_flags",
    "check_fps",
    "check_start_frame",
    "check_texture",
    "check_uvs",
    "check_vertices",
    "from_y_up",
    "indexed_uvs",
    "png_bytes",
    "snap_frames",
    "to_y_up",
]

FLAG_UNKNOWN = 0
FLAG_OBSERVED = 1
FLAG_FILLED_LINEAR = 2
FLAG_FILLED_MESHIK = 3


@dataclass(frozen=True)
class ExportedSequence:
    """An animated triangle mesh read back from an export.

    Attributes
    ----------
    vertices : (T, V, 3) float32, metres
        Clothcap world (z up).
    faces : (F, 3) int64 or None
        The triangles (None: point caches have no faces).
    frames : (T,) float64 or None
        Frame numbers; None if the format has none.
    times_s : (T,) float64 or None, seconds
        Frame times; None if the format has none.
    fps : float or None, frames per second
        The frame rate, if the file records it.
    flags : (T, V) uint8 or None
        Per-vertex flags; None if the format or file has none.
    uvs : (F, 3, 2) float32 or None
        Texture coordinates per face corner (OpenGL convention, v up).
    """

    vertices: np.ndarray
    faces: np.ndarray | None
    frames: np.ndarray | None
    times_s: np.ndarray | None
    fps: float | None
    flags: np.ndarray | None
    uvs: np.ndarray | None = None


def check_vertices(vertices: ArrayLike) -> np.ndarray:
    """A clip's vertices as float32, or ClothcapError.

    Parameters
    ----------
    vertices : (T, V, 3) numbers, T, V >= 1, finite in float32

    Returns
    -------
    (T, V, 3) float32, C-contiguous

    Raises
    ------
    ClothcapError
        When the array is not (T, V, 3) with T, V >= 1, not numeric, or not finite in float32.
    """
    v = np.asarray(vertices)
    if v.ndim != 3 or v.shape[2] != 3 or v.shape[0] < 1 or v.shape[1] < 1:
        raise ClothcapError(f"vertices must have shape (T, V, 3) with T, V >= 1, got {v.shape}")
    if not np.issubdtype(v.dtype, np.number):
        raise ClothcapError(f"vertices must be numeric, got dtype {v.dtype}")
    v32 = np.ascontiguousarray(v, dtype=np.float32)
    if not np.isfinite(v32).all():
        raise ClothcapError("vertices hold NaN or infinite values (or overflow float32)")
    return v32


def check_faces(faces: ArrayLike, n_vertices: int) -> np.ndarray:
    """A clip's triangles as int64, or ClothcapError.

    Parameters
    ----------
    faces : (F, 3) integer vertex indices, F >= 1
    n_vertices : int, V

    Returns
    -------
    (F, 3) int64, C-contiguous

    Raises
    ------
    ClothcapError
        When the array is not (F, 3) integer indices of the vertices, F >= 1.
    """
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1:
        raise ClothcapError(f"faces must have shape (F, 3) with F >= 1, got {f.shape}")
    if not np.issubdtype(f.dtype, np.integer):
        raise ClothcapError(f"faces must be integer vertex indices, got dtype {f.dtype}")
    if f.min() < 0 or f.max() >= n_vertices:
        raise ClothcapError(
            f"faces index vertices {f.min()}..{f.max()} but there are {n_vertices} vertices"
        )
    return np.ascontiguousarray(f, dtype=np.int64)


def check_fps(fps) -> float:
    """A frame rate as a float, or ClothcapError.

    Parameters
    ----------
    fps : a positive finite number (or text of one)

    Returns
    -------
    float

    Raises
    ------
    ClothcapError
        When ``fps`` is not a positive finite number.
    """
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ClothcapError(f"fps must be a number, got {fps!r}") from None
    if not np.isfinite(fps) or fps <= 0:
        raise ClothcapError(f"fps must be positive and finite, got {fps}")
    return fps


def check_flags(flags: ArrayLike | None, shape: tuple[int, int]) -> np.ndarray | None:
    """Per-vertex flags as uint8, or ClothcapError.

    Parameters
    ----------
    flags : (T, V) integers in 0..255 (or bool), or None
    shape : (T, V) of the clip

    Returns
    -------
    (T, V) uint8, or None

    Raises
    ------
    ClothcapError
        When the flags are not (T, V) integers in 0..255.
    """
    if flags is None:
        return None
    f = np.asarray(flags)
    if f.shape != shape:
        raise ClothcapError(f"flags must have shape (T, V) = {shape}, got {f.shape}")
    if not (np.issubdtype(f.dtype, np.integer) or f.dtype == bool):
        raise ClothcapError(f"flags must be integers, got dtype {f.dtype}")
    if f.size and (f.min() < 0 or f.max() > 255):
        raise ClothcapError(f"flags must fit uint8 (0..255), got {f.min()}..{f.max()}")
    return np.ascontiguousarray(f, dtype=np.uint8)


def check_uvs(uvs: ArrayLike | None, n_faces: int) -> np.ndarray | None:
    """Per-face-corner UVs as float32, or ClothcapError.

    Parameters
    ----------
    uvs : (F, 3, 2) finite numbers, or None
    n_faces : int, F

    Returns
    -------
    (F, 3, 2) float32, or None

    Raises
    ------
    ClothcapError
        When the uvs are not (F, 3, 2) finite numbers.
    """
    if uvs is None:
        return None
    u = np.asarray(uvs)
    if u.shape != (n_faces, 3, 2):
        raise ClothcapError(f"uvs must have shape (F, 3, 2) = ({n_faces}, 3, 2), got {u.shape}")
    if not np.issubdtype(u.dtype, np.number):
        raise ClothcapError(f"uvs must be numeric, got dtype {u.dtype}")
    u32 = np.ascontiguousarray(u, dtype=np.float32)
    if not np.isfinite(u32).all():
        raise ClothcapError("uvs hold NaN or infinite values")
    return u32


def check_texture(texture: ArrayLike | None, uvs: ArrayLike | None) -> np.ndarray | None:
    """A texture image, or ClothcapError (also when there are no ``uvs`` to map it).

    Parameters
    ----------
    texture : (h, w, 3) uint8 image, or None
    uvs : the clip's UVs, or None

    Returns
    -------
    (h, w, 3) uint8, C-contiguous, or None

    Raises
    ------
    ClothcapError
        When a texture comes without uvs, or is not an (h, w, 3) uint8 image.
    """
    if texture is None:
        return None
    if uvs is None:
        raise ClothcapError("a texture needs uvs to map it onto the mesh")
    t = np.asarray(texture)
    if t.ndim != 3 or t.shape[2] != 3 or t.shape[0] < 1 or t.shape[1] < 1 or t.dtype != np.uint8:
        raise ClothcapError(f"texture must be an (h, w, 3) uint8 image, got {t.shape} {t.dtype}")
    return np.ascontiguousarray(t)


def check_start_frame(start_frame) -> int:
    """The first frame's number as an int, or ClothcapError.

    Parameters
    ----------
    start_frame : int or NumPy integer (not bool)

    Returns
    -------
    int

    Raises
    ------
    ClothcapError
        When ``start_frame`` is not an integer.
    """
    if isinstance(start_frame, bool) or not isinstance(start_frame, int | np.integer):
        raise ClothcapError(f"start_frame must be an integer, got {start_frame!r}")
    return int(start_frame)


def check_clip(
    vertices: ArrayLike,
    faces: ArrayLike,
    fps,
    flags: ArrayLike | None,
    name,
    start_frame,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray | None, str, int]:
    """Check a whole clip as the mesh writers take it.

    Parameters
    ----------
    vertices, faces, fps, flags : the clip (``check_vertices``, ``check_faces``, ...)
    name : the export's name (``check_export_name``)
    start_frame : the first frame's number

    Returns
    -------
    (vertices, faces, fps, flags, name, start_frame), each checked and converted
    """
    v = check_vertices(vertices)
    f = check_faces(faces, v.shape[1])
    return (
        v,
        f,
        check_fps(fps),
        check_flags(flags, v.shape[:2]),
        check_export_name(name),
        check_start_frame(start_frame),
    )


def indexed_uvs(uvs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-corner UVs as distinct values and indices into them.

    Parameters
    ----------
    uvs : (F, 3, 2) float

    Returns
    -------
    (K, 2) float32 distinct UVs, and (F * 3,) int64 per-corner indices into them
    """
    values, inverse = np.unique(uvs.reshape(-1, 2), axis=0, return_inverse=True)
    return np.ascontiguousarray(values, dtype=np.float32), inverse.ravel().astype(np.int64)


def png_bytes(image: np.ndarray) -> bytes:
    """An RGB image encoded as PNG.

    Parameters
    ----------
    image : (h, w, 3) uint8

    Returns
    -------
    bytes
    """
    buffer = io.BytesIO()
    Image.fromarray(image, "RGB").save(buffer, format="PNG")
    return buffer.getvalue()


def snap_frames(frames: np.ndarray) -> np.ndarray:
    """Round frame numbers computed from times to integers where they are within 1e-6.

    Parameters
    ----------
    frames : (T,) float

    Returns
    -------
    (T,) float
    """
    nearest = np.rint(frames)
    return np.where(np.abs(frames - nearest) < 1e-6, nearest, frames)


def to_y_up(v: np.ndarray) -> np.ndarray:
    """Clothcap z-up (x, y, z) -> y-up (x, z, -y): a rotation, so exact and winding-preserving.

    Parameters
    ----------
    v : (..., 3) float

    Returns
    -------
    (..., 3), same dtype, C-contiguous
    """
    return np.ascontiguousarray(np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1))


def from_y_up(v: np.ndarray) -> np.ndarray:
    """Y-up (x, y, z) -> clothcap z-up (x, -z, y), the inverse of ``to_y_up``.

    Parameters
    ----------
    v : (..., 3) float

    Returns
    -------
    (..., 3), same dtype, C-contiguous
    """
    return np.ascontiguousarray(np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1))
