"""Point caches: PC2 (3ds Max Point Cache 2) and MDD (LightWave), positions only.

Both are read by Blender's Mesh Cache modifier on a mesh with the clip's vertex order.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from clothcap.errors import ClothcapError
from clothcap.export.clip import ExportedSequence, check_fps, check_start_frame, check_vertices
from clothcap.io.atomic import write_bytes_atomic

__all__ = ["export_mdd", "export_pc2", "read_mdd", "read_pc2"]


_PC2_HEADER = struct.Struct("<12siiffi")
_PC2_MAGIC = b"POINTCACHE2\0"


def export_pc2(
    path: str | os.PathLike, vertices: ArrayLike, fps: float | None = None, start_frame: int = 0
) -> Path:
    """Write a PC2 point cache (3ds Max Point Cache 2, read by Blender's Mesh Cache modifier).

    Parameters
    ----------
    path : the ``.pc2`` file
    vertices : (T, V, 3) float, metres, clothcap world unchanged (z up, as in Blender)
    fps : unused: PC2 counts time in frames and has no field for a frame rate (accepted so
        every exporter takes the same arguments)
    start_frame : int, the first sample's frame number

    Returns
    -------
    Path, ``path``

    Layout, little-endian::

        char[12] "POINTCACHE2\\0"
        int32    version = 1
        int32    numPoints = V
        float32  startFrame = start_frame
        float32  sampleRate = 1.0     (frames between samples)
        int32    numSamples = T
        float32  positions[T][V][3]
    """
    v = check_vertices(vertices)
    if fps is not None:
        check_fps(fps)
    start = check_start_frame(start_frame)
    header = _PC2_HEADER.pack(_PC2_MAGIC, 1, v.shape[1], float(start), 1.0, v.shape[0])
    return write_bytes_atomic(path, header + v.astype("<f4").tobytes())


def read_pc2(path: str | os.PathLike) -> ExportedSequence:
    """Read a PC2 point cache.

    Parameters
    ----------
    path : the ``.pc2`` file

    Returns
    -------
    ExportedSequence, ``frames`` = startFrame + i * sampleRate, no faces, times or fps

    Raises
    ------
    ClothcapError
        Naming the file when it is too short, not a PC2 file, or its size does not match its
        header.
    """
    path = Path(path)
    data = _read_bytes(path, "PC2")
    if len(data) < _PC2_HEADER.size:
        raise ClothcapError(f"{path}: too short for a PC2 header")
    magic, version, n_points, start, rate, n_samples = _PC2_HEADER.unpack_from(data)
    if magic != _PC2_MAGIC or version != 1:
        raise ClothcapError(f"{path}: not a PC2 file (magic {magic!r}, version {version})")
    body = len(data) - _PC2_HEADER.size
    if n_points < 1 or n_samples < 1 or body != n_samples * n_points * 12:
        raise ClothcapError(
            f"{path}: header says {n_samples} samples of {n_points} points "
            f"but holds {body} bytes of positions"
        )
    v = np.frombuffer(data, "<f4", offset=_PC2_HEADER.size).reshape(n_samples, n_points, 3)
    frames = start + rate * np.arange(n_samples, dtype=np.float64)
    return ExportedSequence(v.astype(np.float32), None, frames, None, None, None)


def export_mdd(
    path: str | os.PathLike, vertices: ArrayLike, fps: float, start_frame: int = 0
) -> Path:
    """Write an MDD point cache (LightWave's, read by Blender's Mesh Cache modifier).

    Parameters
    ----------
    path : the ``.mdd`` file
    vertices : (T, V, 3) float, metres, clothcap world unchanged (z up, as in Blender)
    fps : float; frame i's time is ``(start_frame + i) / fps`` seconds
    start_frame : int

    Returns
    -------
    Path, ``path``

    Layout, big-endian::

        int32    frames = T
        int32    points = V
        float32  times[T]             (seconds)
        float32  positions[T][V][3]
    """
    v = check_vertices(vertices)
    fps = check_fps(fps)
    start = check_start_frame(start_frame)
    times = (start + np.arange(v.shape[0], dtype=np.float64)) / fps
    header = struct.pack(">ii", v.shape[0], v.shape[1])
    return write_bytes_atomic(
        path, header + times.astype(">f4").tobytes() + v.astype(">f4").tobytes()
    )


def read_mdd(path: str | os.PathLike) -> ExportedSequence:
    """Read an MDD point cache.

    Parameters
    ----------
    path : the ``.mdd`` file

    Returns
    -------
    ExportedSequence, ``times_s`` from the file (float32 seconds), no faces, frames or fps

    Raises
    ------
    ClothcapError
        Naming the file when it is too short or its size does not match its header.
    """
    path = Path(path)
    data = _read_bytes(path, "MDD")
    if len(data) < 8:
        raise ClothcapError(f"{path}: too short for an MDD header")
    n_frames, n_points = struct.unpack_from(">ii", data)
    if n_frames < 1 or n_points < 1 or len(data) != 8 + 4 * n_frames * (1 + 3 * n_points):
        raise ClothcapError(
            f"{path}: header says {n_frames} frames of {n_points} points "
            f"but the file has {len(data)} bytes"
        )
    times = np.frombuffer(data, ">f4", n_frames, offset=8).astype(np.float64)
    v = np.frombuffer(data, ">f4", offset=8 + 4 * n_frames).reshape(n_frames, n_points, 3)
    return ExportedSequence(v.astype(np.float32), None, None, times, None, None)


def _read_bytes(path: Path, fmt: str) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise ClothcapError(f"{path}: cannot read the {fmt} file ({exc.strerror})") from None
