"""Mesh file sequences: a folder of one Wavefront OBJ or one binary PLY per frame.

Each folder is written whole to a temporary name and renamed, and a re-export replaces only a
folder holding nothing but an exported sequence.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from clothcap.errors import ClothcapError
from clothcap.export.clip import (
    ExportedSequence,
    check_clip,
    check_fps,
    check_texture,
    check_uvs,
    indexed_uvs,
    png_bytes,
)
from clothcap.export.options import export_file_stem

__all__ = [
    "export_obj_sequence",
    "export_ply_sequence",
    "read_obj_sequence",
    "read_ply_sequence",
]


@contextlib.contextmanager
def _atomic_folder(target: Path, pattern: re.Pattern) -> Iterator[Path]:
    """Yield a temporary folder beside ``target``; on success it replaces ``target``.

    An existing ``target`` is only replaced if every file in it matches ``pattern`` (so a
    re-export never deletes anything it did not write).
    """
    target = Path(target)
    if target.exists():
        if not target.is_dir():
            raise ClothcapError(f"{target}: exists and is not a folder")
        foreign = [p.name for p in target.iterdir() if not pattern.fullmatch(p.name)]
        if foreign:
            raise ClothcapError(
                f"{target}: holds files other than an exported sequence ({foreign[0]}, ...); "
                "choose an empty or new folder"
            )
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.tmp-", dir=target.parent))
    umask = os.umask(0)
    os.umask(umask)
    tmp.chmod(0o777 & ~umask)  # mkdtemp makes it private; give it a normal folder's mode
    try:
        yield tmp
        old = None
        if target.exists():
            old = Path(tempfile.mkdtemp(prefix=f".{target.name}.old-", dir=target.parent))
            os.replace(target, old / target.name)
        os.replace(tmp, target)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _sequence_pattern(stem: str, ext: str, extra: tuple[str, ...] = ()) -> re.Pattern:
    names = "|".join(re.escape(n) for n in extra)
    return re.compile(rf"{re.escape(stem)}_(-?\d+)\.{ext}" + (f"|{names}" if names else ""))


def _frame_file(stem: str, frame: int, ext: str) -> str:
    return f"{stem}_{frame:06d}.{ext}"


def export_obj_sequence(
    folder: str | os.PathLike,
    vertices: ArrayLike,
    faces: ArrayLike,
    fps: float,
    *,
    name: str = "cloth",
    start_frame: int = 0,
    uvs: ArrayLike | None = None,
    texture: ArrayLike | None = None,
) -> Path:
    """Write one Wavefront OBJ per frame: ``FOLDER/STEM_NNNNNN.obj`` (NNNNNN = frame number).

    Parameters
    ----------
    folder : the folder to write (replaced whole, see ``_atomic_folder``)
    vertices : (T, V, 3) float, metres, clothcap world (unchanged: import with up axis Z)
    faces : (F, 3) int, counter-clockwise
    fps : float, recorded in each file's comment
    name : str; ``STEM = export_file_stem(name)``; the ``o`` line holds ``name`` unchanged
    start_frame : int, the first frame's number
    uvs : (F, 3, 2) float or None, per face corner (v up): ``vt u v`` lines (9 significant
        digits) and faces ``f v/vt v/vt v/vt``
    texture : (h, w, 3) uint8 or None (needs ``uvs``): ``FOLDER/STEM_print.png``, referenced
        by ``FOLDER/STEM.mtl`` (material ``print``, ``map_Kd``) through every frame's
        ``mtllib``/``usemtl``

    Returns
    -------
    Path, ``folder``

    Each file: a comment ``# clothcap frame N fps F``, [``mtllib``], ``o NAME``, V lines
    ``v x y z`` (float32 values to 9 significant digits, so they read back exactly), [``vt``
    lines, ``usemtl print``], F lines ``f a b c`` (1-based, counter-clockwise). OBJ cannot
    carry the flags.
    """
    v, f, fps, _, name, start = check_clip(vertices, faces, fps, None, name, start_frame)
    uvs, texture = check_uvs(uvs, len(f)), check_texture(texture, uvs)
    stem = export_file_stem(name)
    head, tail = f"o {name}\n", ""
    if uvs is None:
        face_text = ("f %d %d %d\n" * len(f)) % tuple((f + 1).ravel().tolist())
    else:
        values, corner_ids = indexed_uvs(uvs)
        pairs = np.stack([f.ravel() + 1, corner_ids + 1], axis=-1)
        face_text = ("f %d/%d %d/%d %d/%d\n" * len(f)) % tuple(pairs.ravel().tolist())
        tail = ("vt %.9g %.9g\n" * len(values)) % tuple(values.ravel().tolist())
        if texture is not None:
            head = f"mtllib {stem}.mtl\n" + head
            tail += "usemtl print\n"
    vertex_format = "v %.9g %.9g %.9g\n" * v.shape[1]
    folder = Path(folder)
    extra = (f"{stem}.mtl", f"{stem}_print.png")
    with _atomic_folder(folder, _sequence_pattern(stem, "obj", extra)) as tmp:
        if texture is not None:
            (tmp / f"{stem}_print.png").write_bytes(png_bytes(texture))
            (tmp / f"{stem}.mtl").write_text(
                "# clothcap pattern print\nnewmtl print\nKa 0 0 0\nKd 1 1 1\nKs 0 0 0\n"
                f"d 1\nillum 1\nmap_Kd {stem}_print.png\n",
                encoding="utf-8",
            )
        for i in range(v.shape[0]):
            frame = start + i
            text = (
                f"# clothcap frame {frame} fps {fps!r}\n"
                + head
                + vertex_format % tuple(v[i].ravel().tolist())
                + tail
                + face_text
            )
            (tmp / _frame_file(stem, frame, "obj")).write_text(text, encoding="utf-8")
    return folder


def export_ply_sequence(
    folder: str | os.PathLike,
    vertices: ArrayLike,
    faces: ArrayLike,
    fps: float,
    *,
    flags: ArrayLike | None = None,
    name: str = "cloth",
    start_frame: int = 0,
) -> Path:
    """Write one binary little-endian PLY per frame: ``FOLDER/STEM_NNNNNN.ply``.

    Parameters
    ----------
    folder : the folder to write (replaced whole, see ``_atomic_folder``)
    vertices : (T, V, 3) float, metres, clothcap world
    faces : (F, 3) int, counter-clockwise
    fps : float, recorded in each file's header comment
    flags : (T, V) uint8 or None, the vertex property ``flags``
    name : str; ``STEM = export_file_stem(name)``
    start_frame : int, the first frame's number

    Returns
    -------
    Path, ``folder``

    PLY has no per-corner UVs, so it writes none.

    Header comment ``clothcap frame N fps F``; ``element vertex V`` with ``float x, y, z``
    (clothcap world, z up, metres) and, given flags, ``uchar flags``; ``element face F`` with
    ``list uchar int vertex_indices`` (counter-clockwise).
    """
    v, f, fps, flags, name, start = check_clip(vertices, faces, fps, flags, name, start_frame)
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    props = "property float x\nproperty float y\nproperty float z\n"
    if flags is not None:
        fields.append(("flags", "u1"))
        props += "property uchar flags\n"
    face_rec = np.empty(len(f), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    face_rec["n"] = 3
    face_rec["v"] = f
    face_bytes = face_rec.tobytes()
    vertex_rec = np.empty(v.shape[1], dtype=fields)
    folder = Path(folder)
    stem = export_file_stem(name)
    with _atomic_folder(folder, _sequence_pattern(stem, "ply")) as tmp:
        for i in range(v.shape[0]):
            frame = start + i
            vertex_rec["x"], vertex_rec["y"], vertex_rec["z"] = v[i].T
            if flags is not None:
                vertex_rec["flags"] = flags[i]
            header = (
                "ply\nformat binary_little_endian 1.0\n"
                f"comment clothcap frame {frame} fps {fps!r}\n"
                f"element vertex {v.shape[1]}\n{props}"
                f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n"
            )
            data = header.encode("ascii") + vertex_rec.tobytes() + face_bytes
            (tmp / _frame_file(stem, frame, "ply")).write_bytes(data)
    return folder


def _sequence_files(folder: Path, ext: str) -> tuple[list[Path], np.ndarray]:
    if not folder.is_dir():
        raise ClothcapError(f"{folder}: no such folder")
    found = []
    for p in folder.iterdir():
        m = re.fullmatch(rf"(.+)_(-?\d+)\.{ext}", p.name)
        if m:
            found.append((int(m.group(2)), p))
    if not found:
        raise ClothcapError(f"{folder}: holds no NAME_NNNNNN.{ext} files")
    found.sort()
    return [p for _, p in found], np.array([n for n, _ in found], dtype=np.float64)


def _comment_fps(text: str, path: Path) -> float | None:
    m = re.search(r"clothcap frame -?\d+ fps (\S+)", text)
    return None if m is None else check_fps(m.group(1))


def read_obj_sequence(folder: str | os.PathLike) -> ExportedSequence:
    """Read a folder written by ``export_obj_sequence``.

    Parameters
    ----------
    folder : the sequence's folder (``v``, ``vt`` and triangle ``f a b c`` or
        ``f a/ta b/tb c/tc`` lines; other lines are ignored)

    Returns
    -------
    ExportedSequence, with ``uvs`` per face corner if the files have ``vt`` lines

    Raises
    ------
    ClothcapError
        Naming the file when it holds other or malformed lines, or its faces or vertex count
        differ from the first frame's.
    """
    files, frames = _sequence_files(Path(folder), "obj")
    vertices, faces, uvs, fps = [], None, None, None
    for p in files:
        text = p.read_text(encoding="utf-8")
        kinds = np.char.partition(np.array(text.splitlines() or [""]), " ")
        try:
            v = np.array(" ".join(kinds[kinds[:, 0] == "v", 2]).split(), dtype=np.float32)
            vt = np.array(" ".join(kinds[kinds[:, 0] == "vt", 2]).split(), dtype=np.float32)
            corners = " ".join(kinds[kinds[:, 0] == "f", 2]).split()
            ids = np.array([c.split("/")[:2] for c in corners], dtype=np.int64)
        except ValueError:
            raise ClothcapError(f"{p}: holds malformed 'v', 'vt' or 'f' lines") from None
        if v.size % 3 or vt.size % 2 or len(corners) % 3 or ids.ndim != 2:
            raise ClothcapError(f"{p}: expected 'v x y z', 'vt u v' and triangle 'f' lines only")
        f = ids[:, 0].reshape(-1, 3) - 1
        if faces is None:
            faces, fps = f, _comment_fps(text, p)
            if ids.shape[1] == 2 and vt.size:
                uvs = vt.reshape(-1, 2)[ids[:, 1] - 1].reshape(-1, 3, 2)
        elif not np.array_equal(f, faces):
            raise ClothcapError(f"{p}: faces differ from the first frame's")
        vertices.append(v.reshape(-1, 3))
    if len({len(v) for v in vertices}) != 1:
        raise ClothcapError(f"{folder}: frames have different vertex counts")
    times = None if fps is None else frames / fps
    return ExportedSequence(np.stack(vertices), faces, frames, times, fps, None, uvs)


def read_ply_sequence(folder: str | os.PathLike) -> ExportedSequence:
    """Read a folder written by ``export_ply_sequence`` (its exact binary layout).

    Parameters
    ----------
    folder : the sequence's folder

    Returns
    -------
    ExportedSequence, with ``flags`` if every file has the ``flags`` property

    Raises
    ------
    ClothcapError
        Naming the file when it is not a binary little-endian PLY triangle mesh of the size its
        header gives, or its vertex count differs from the first frame's.
    """
    files, frames = _sequence_files(Path(folder), "ply")
    vertices, flags, faces, fps = [], [], None, None
    for p in files:
        data = p.read_bytes()
        end = data.find(b"end_header\n")
        if not data.startswith(b"ply\n") or end < 0:
            raise ClothcapError(f"{p}: not a PLY file")
        header = data[:end].decode("ascii")
        m_v = re.search(r"element vertex (\d+)", header)
        m_f = re.search(r"element face (\d+)", header)
        if "binary_little_endian" not in header or m_v is None or m_f is None:
            raise ClothcapError(f"{p}: not a binary little-endian PLY mesh")
        has_flags = "property uchar flags" in header
        fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")] + ([("flags", "u1")] * has_flags)
        n_v, n_f = int(m_v.group(1)), int(m_f.group(1))
        offset = end + len(b"end_header\n")
        face_dtype = np.dtype([("n", "u1"), ("v", "<i4", (3,))])
        if len(data) != offset + n_v * np.dtype(fields).itemsize + n_f * face_dtype.itemsize:
            raise ClothcapError(f"{p}: size does not match its header")
        vrec = np.frombuffer(data, fields, n_v, offset)
        frec = np.frombuffer(data, face_dtype, n_f, offset + vrec.nbytes)
        if (frec["n"] != 3).any():
            raise ClothcapError(f"{p}: faces are not all triangles")
        if faces is None:
            faces, fps = frec["v"].astype(np.int64), _comment_fps(header, p)
        vertices.append(np.stack([vrec["x"], vrec["y"], vrec["z"]], axis=-1))
        if has_flags:
            flags.append(vrec["flags"].copy())
    if len({len(v) for v in vertices}) != 1:
        raise ClothcapError(f"{folder}: frames have different vertex counts")
    times = None if fps is None else frames / fps
    return ExportedSequence(
        np.stack(vertices),
        faces,
        frames,
        times,
        fps,
        np.stack(flags) if len(flags) == len(files) else None,
    )
