"""Mesh sequence exports for other tools: USD, Alembic, PC2, MDD, OBJ/PLY sequences, glTF.

Every exporter takes plain arrays: ``vertices`` (T, V, 3) float, metres, in the clothcap world
(z up); ``faces`` (F, 3) int, counter-clockwise seen from the front; ``fps`` frames per second.
Frame ``i`` of a clip is frame number ``start_frame + i``, at ``(start_frame + i) / fps``
seconds. Positions are stored as float32 in every format.

Per-vertex ``flags`` (T, V) uint8 say where each vertex came from (``FLAG_OBSERVED``,
``FLAG_FILLED_LINEAR``, ``FLAG_FILLED_MESHIK``; 0 = unknown). USD, Alembic, PLY and glTF
carry them; PC2, MDD and OBJ cannot (``FLAG_FORMATS`` lists the ones that can).

Each ``read_*`` function reads a file written here back into a ``MeshSequence`` in clothcap
conventions (z up, counter-clockwise faces); the tests use them with the formats' own
libraries (pxr, alembic3d, pygltflib).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import struct
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path, write_bytes_atomic

FLAG_UNKNOWN = 0
FLAG_OBSERVED = 1
FLAG_FILLED_LINEAR = 2
FLAG_FILLED_MESHIK = 3

#: Export formats by name, with the files they write.
FORMATS = {
    "usd": "one .usd/.usda/.usdc file",
    "abc": "one Alembic .abc file (Ogawa)",
    "pc2": "one PC2 point cache (.pc2), positions only",
    "mdd": "one MDD point cache (.mdd), positions only",
    "obj": "a folder of NAME_NNNNNN.obj, one per frame",
    "ply": "a folder of NAME_NNNNNN.ply, one per frame (binary)",
    "glb": "one binary glTF (.glb) with a morph target per frame",
}
#: Formats that carry the per-vertex flags.
FLAG_FORMATS = frozenset({"usd", "abc", "ply", "glb"})
_ALIASES = {"alembic": "abc", "gltf": "glb", "usda": "usd", "usdc": "usd"}

#: Default frame limit of the glTF export: one morph target per frame.
GLTF_MAX_FRAMES = 300

_PC2_HEADER = struct.Struct("<12siiffi")
_PC2_MAGIC = b"POINTCACHE2\0"
_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@dataclass(frozen=True)
class MeshSequence:
    """An animated triangle mesh read back from an export.

    vertices : (T, V, 3) float32, metres, clothcap world (z up)
    faces : (F, 3) int64 or None (point caches have no faces)
    frames : (T,) float64 frame numbers, or None if the format has none
    times_s : (T,) float64 seconds, or None if the format has none
    fps : float or None, frames per second if the file records it
    flags : (T, V) uint8 or None if the format or file has none
    """

    vertices: np.ndarray
    faces: np.ndarray | None
    frames: np.ndarray | None
    times_s: np.ndarray | None
    fps: float | None
    flags: np.ndarray | None


# --------------------------------------------------------------------------- validation


def _check_vertices(vertices) -> np.ndarray:
    v = np.asarray(vertices)
    if v.ndim != 3 or v.shape[2] != 3 or v.shape[0] < 1 or v.shape[1] < 1:
        raise ClothcapError(f"vertices must have shape (T, V, 3) with T, V >= 1, got {v.shape}")
    if not np.issubdtype(v.dtype, np.number):
        raise ClothcapError(f"vertices must be numeric, got dtype {v.dtype}")
    v32 = np.ascontiguousarray(v, dtype=np.float32)
    if not np.isfinite(v32).all():
        raise ClothcapError("vertices hold NaN or infinite values (or overflow float32)")
    return v32


def _check_faces(faces, n_vertices: int) -> np.ndarray:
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


def _check_fps(fps) -> float:
    try:
        fps = float(fps)
    except (TypeError, ValueError):
        raise ClothcapError(f"fps must be a number, got {fps!r}") from None
    if not np.isfinite(fps) or fps <= 0:
        raise ClothcapError(f"fps must be positive and finite, got {fps}")
    return fps


def _check_flags(flags, shape: tuple[int, int]) -> np.ndarray | None:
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


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME_RE.fullmatch(name):
        raise ClothcapError(f"name must be an identifier (letters, digits, _), got {name!r}")
    return name


def _check_start(start_frame) -> int:
    if isinstance(start_frame, bool) or not isinstance(start_frame, int | np.integer):
        raise ClothcapError(f"start_frame must be an integer, got {start_frame!r}")
    return int(start_frame)


def _check_suffix(path, suffixes: tuple[str, ...], fmt: str) -> Path:
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ClothcapError(f"{path}: a {fmt} export must end in {' or '.join(suffixes)}")
    return path


def _check_all(vertices, faces, fps, flags, name, start_frame):
    v = _check_vertices(vertices)
    f = _check_faces(faces, v.shape[1])
    return (
        v,
        f,
        _check_fps(fps),
        _check_flags(flags, v.shape[:2]),
        _check_name(name),
        _check_start(start_frame),
    )


def _snap_frames(frames: np.ndarray) -> np.ndarray:
    """Round frame numbers computed from times to integers where they are within 1e-6."""
    nearest = np.rint(frames)
    return np.where(np.abs(frames - nearest) < 1e-6, nearest, frames)


def _to_y_up(v: np.ndarray) -> np.ndarray:
    """Clothcap z-up (x, y, z) -> y-up (x, z, -y): a rotation, so exact and winding-preserving."""
    return np.ascontiguousarray(np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1))


def _from_y_up(v: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(np.stack([v[..., 0], -v[..., 2], v[..., 1]], axis=-1))


# --------------------------------------------------------------------------- USD


def export_usd(
    path: str | os.PathLike,
    vertices: ArrayLike,
    faces: ArrayLike,
    fps: float,
    *,
    flags: ArrayLike | None = None,
    name: str = "cloth",
    start_frame: int = 0,
) -> Path:
    """Write one ``UsdGeom.Mesh`` at ``/NAME`` with time-sampled points and extents.

    path : ``.usd`` / ``.usdc`` (binary crate) or ``.usda`` (text)
    vertices : (T, V, 3) float, metres, clothcap world
    faces : (F, 3) int, counter-clockwise
    fps : float; time code = frame number, ``timeCodesPerSecond = framesPerSecond = fps``
    flags : (T, V) uint8 or None, written as the time-sampled vertex primvar ``flags``
    name : str, the mesh prim's name (the stage's default prim)
    start_frame : int, time code of the first frame

    The stage has ``upAxis = Z`` and ``metersPerUnit = 1``, so points are clothcap coordinates
    unchanged; the mesh is ``rightHanded`` (counter-clockwise), ``subdivisionScheme = none``
    and double-sided.
    """
    path = _check_suffix(path, (".usd", ".usda", ".usdc"), "USD")
    v, f, fps, flags, name, start = _check_all(vertices, faces, fps, flags, name, start_frame)
    from pxr import Sdf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + v.shape[0] - 1)
    mesh = UsdGeom.Mesh.Define(stage, f"/{name}")
    stage.SetDefaultPrim(mesh.GetPrim())
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateDoubleSidedAttr(True)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.astype(np.int32).ravel()))
    points = mesh.CreatePointsAttr()
    extent = mesh.CreateExtentAttr()
    bounds = np.stack([v.min(axis=1), v.max(axis=1)], axis=1)  # (T, 2, 3)
    primvar = None
    if flags is not None:
        primvar = UsdGeom.PrimvarsAPI(mesh).CreatePrimvar(
            "flags", Sdf.ValueTypeNames.UCharArray, UsdGeom.Tokens.vertex
        )
    for i in range(v.shape[0]):
        code = Usd.TimeCode(start + i)
        points.Set(Vt.Vec3fArray.FromNumpy(v[i]), code)
        extent.Set(Vt.Vec3fArray.FromNumpy(bounds[i]), code)
        if primvar is not None:
            primvar.Set(Vt.UCharArray.FromNumpy(flags[i]), code)
    with atomic_path(path) as tmp:
        if not stage.GetRootLayer().Export(str(tmp)):
            raise ClothcapError(f"{path}: USD could not write the stage")
    return path


def read_usd(path: str | os.PathLike) -> MeshSequence:
    """Read the default prim (or first) ``UsdGeom.Mesh`` of a USD file written by ``export_usd``."""
    path = Path(path)
    if not path.is_file():
        raise ClothcapError(f"{path}: no such USD file")
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.Open(str(path))
    if stage is None:
        raise ClothcapError(f"{path}: USD could not open the file")
    prim = stage.GetDefaultPrim()
    if not prim or not prim.IsA(UsdGeom.Mesh):
        prim = next((p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)), None)
    if prim is None:
        raise ClothcapError(f"{path}: holds no UsdGeom.Mesh")
    mesh = UsdGeom.Mesh(prim)
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get())
    if counts.size == 0 or (counts != 3).any():
        raise ClothcapError(f"{path}: the mesh is not all triangles")
    faces = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(), dtype=np.int64).reshape(-1, 3)
    points = mesh.GetPointsAttr()
    codes = points.GetTimeSamples() or [Usd.TimeCode.Default()]
    vertices = np.stack([np.asarray(points.Get(c), dtype=np.float32) for c in codes])
    primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("flags")
    flags = None
    if primvar and primvar.HasValue():
        flags = np.stack([np.asarray(primvar.Get(c), dtype=np.uint8) for c in codes])
    frames = None
    if points.GetTimeSamples():
        frames = np.asarray(codes, dtype=np.float64)
    fps = float(stage.GetTimeCodesPerSecond())
    return MeshSequence(
        vertices, faces, frames, None if frames is None else frames / fps, fps, flags
    )


# --------------------------------------------------------------------------- Alembic


def export_alembic(
    path: str | os.PathLike,
    vertices: ArrayLike,
    faces: ArrayLike,
    fps: float,
    *,
    flags: ArrayLike | None = None,
    name: str = "cloth",
    start_frame: int = 0,
) -> Path:
    """Write an Alembic (Ogawa) archive: ``/NAME`` (Xform) ``/NAMEShape`` (PolyMesh).

    path : ``.abc``
    vertices : (T, V, 3) float, metres, clothcap world (written y-up, see below)
    faces : (F, 3) int, counter-clockwise
    fps : float; uniform time sampling, ``1 / fps`` seconds per sample
    flags : (T, V) uint8 or None, the vertex-scope arbitrary geometry param ``flags``
    start_frame : int; the first sample is at ``start_frame / fps`` seconds

    Alembic's conventions are Maya's: y up and clockwise polygon winding. Points are written as
    ``(x, z, -y)`` and each triangle's corners reversed, as Blender, Maya and Houdini expect;
    ``read_alembic`` undoes both.
    """
    path = _check_suffix(path, (".abc",), "Alembic")
    v, f, fps, flags, name, start = _check_all(vertices, faces, fps, flags, name, start_frame)
    with atomic_path(path) as tmp:
        _write_alembic(tmp, _to_y_up(v), f[:, ::-1], fps, flags, name, start)
    return path


def _write_alembic(tmp: Path, v_yup, faces_cw, fps, flags, name, start) -> None:
    """Write and close the archive; it closes when its last object is freed, on return."""
    import alembic3d
    import imath

    abc, geom = alembic3d.Abc, alembic3d.AbcGeom
    archive = abc.OArchive(str(tmp))
    ts_index = archive.addTimeSampling(
        alembic3d.AbcCoreAbstract.TimeSampling(1.0 / fps, start / fps)
    )
    xform = geom.OXform(archive.getTop(), name, ts_index)
    xform.getSchema().set(geom.XformSample())
    mesh = geom.OPolyMesh(xform, f"{name}Shape", ts_index)
    schema = mesh.getSchema()
    param = None
    if flags is not None:
        param = geom.OUcharGeomParam(
            schema.getArbGeomParams(), "flags", False, geom.GeometryScope.kVertexScope, 1
        )
        param.setTimeSampling(ts_index)
    # imath's *FromBuffer reinterprets bytes, so the dtypes must match exactly.
    indices = imath.IntArrayFromBuffer(np.ascontiguousarray(faces_cw, dtype=np.int32).ravel())
    counts = imath.IntArrayFromBuffer(np.full(len(faces_cw), 3, np.int32))
    for i in range(v_yup.shape[0]):
        positions = imath.V3fArrayFromBuffer(np.ascontiguousarray(v_yup[i], dtype=np.float32))
        schema.set(geom.OPolyMeshSchemaSample(positions, indices, counts))
        if param is not None:
            values = imath.UnsignedCharArray(flags.shape[1])
            np.asarray(values)[:] = flags[i]
            param.set(geom.OUcharGeomParamSample(values, geom.GeometryScope.kVertexScope))


def read_alembic(path: str | os.PathLike) -> MeshSequence:
    """Read the first PolyMesh of an Alembic archive written by ``export_alembic``."""
    path = Path(path)
    if not path.is_file():
        raise ClothcapError(f"{path}: no such Alembic file")
    import alembic3d

    abc, geom = alembic3d.Abc, alembic3d.AbcGeom
    try:
        archive = abc.IArchive(str(path))
    except Exception as exc:  # the binding raises bare RuntimeErrors
        raise ClothcapError(f"{path}: not a readable Alembic archive ({exc})") from None
    stack, obj = [archive.getTop()], None
    while stack and obj is None:
        node = stack.pop()
        if geom.IPolyMesh.matches(node.getHeader()):
            obj = node
        stack.extend(node.getChild(i) for i in range(node.getNumChildren()))
    if obj is None:
        raise ClothcapError(f"{path}: holds no PolyMesh")
    schema = geom.IPolyMesh(obj.getParent(), obj.getName()).getSchema()
    sampling = schema.getTimeSampling()
    n = schema.getNumSamples()
    times = np.array([sampling.getSampleTime(i) for i in range(n)], dtype=np.float64)
    # ISampleSelector(int) is taken as a time in seconds, so select samples by their times.
    selectors = [
        abc.ISampleSelector(t, abc.ISampleSelector.TimeIndexType.kNearIndex) for t in times
    ]
    samples = [schema.getValue(s) for s in selectors]
    counts = np.asarray(samples[0].getFaceCounts())
    if (counts != 3).any():
        raise ClothcapError(f"{path}: the mesh is not all triangles")
    faces_cw = np.asarray(samples[0].getFaceIndices(), dtype=np.int64).reshape(-1, 3)
    vertices = _from_y_up(np.stack([np.asarray(s.getPositions()) for s in samples]))
    flags = None
    arb = schema.getArbGeomParams()
    if arb.valid() and arb.getPropertyHeader("flags") is not None:
        param = geom.IUcharGeomParam(arb, "flags")
        flags = np.stack(
            [np.asarray(param.getExpandedValue(s).getVals(), dtype=np.uint8) for s in selectors]
        )
    fps = None
    kind = sampling.getTimeSamplingType()
    if kind.isUniform():
        fps = 1.0 / kind.getTimePerCycle()
    frames = None if fps is None else _snap_frames(times * fps)
    return MeshSequence(
        vertices.astype(np.float32), faces_cw[:, ::-1].copy(), frames, times, fps, flags
    )


# --------------------------------------------------------------------------- point caches


def export_pc2(
    path: str | os.PathLike, vertices: ArrayLike, fps: float | None = None, start_frame: int = 0
) -> Path:
    """Write a PC2 point cache (3ds Max Point Cache 2, read by Blender's Mesh Cache modifier).

    vertices : (T, V, 3) float, metres, clothcap world unchanged (z up, as in Blender)
    fps : unused: PC2 counts time in frames and has no field for a frame rate (accepted so
        every exporter takes the same arguments)
    start_frame : int, the first sample's frame number

    Layout, little-endian::

        char[12] "POINTCACHE2\\0"
        int32    version = 1
        int32    numPoints = V
        float32  startFrame = start_frame
        float32  sampleRate = 1.0     (frames between samples)
        int32    numSamples = T
        float32  positions[T][V][3]
    """
    v = _check_vertices(vertices)
    if fps is not None:
        _check_fps(fps)
    start = _check_start(start_frame)
    header = _PC2_HEADER.pack(_PC2_MAGIC, 1, v.shape[1], float(start), 1.0, v.shape[0])
    return write_bytes_atomic(path, header + v.astype("<f4").tobytes())


def read_pc2(path: str | os.PathLike) -> MeshSequence:
    """Read a PC2 point cache; ``frames`` = startFrame + i * sampleRate."""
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
    return MeshSequence(v.astype(np.float32), None, frames, None, None, None)


def export_mdd(
    path: str | os.PathLike, vertices: ArrayLike, fps: float, start_frame: int = 0
) -> Path:
    """Write an MDD point cache (LightWave's, read by Blender's Mesh Cache modifier).

    vertices : (T, V, 3) float, metres, clothcap world unchanged (z up, as in Blender)
    fps : float; frame i's time is ``(start_frame + i) / fps`` seconds
    start_frame : int

    Layout, big-endian::

        int32    frames = T
        int32    points = V
        float32  times[T]             (seconds)
        float32  positions[T][V][3]
    """
    v = _check_vertices(vertices)
    fps = _check_fps(fps)
    start = _check_start(start_frame)
    times = (start + np.arange(v.shape[0], dtype=np.float64)) / fps
    header = struct.pack(">ii", v.shape[0], v.shape[1])
    return write_bytes_atomic(
        path, header + times.astype(">f4").tobytes() + v.astype(">f4").tobytes()
    )


def read_mdd(path: str | os.PathLike) -> MeshSequence:
    """Read an MDD point cache; ``times_s`` from the file (float32 seconds)."""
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
    return MeshSequence(v.astype(np.float32), None, None, times, None, None)


def _read_bytes(path: Path, fmt: str) -> bytes:
    try:
        return path.read_bytes()
    except OSError as exc:
        raise ClothcapError(f"{path}: cannot read the {fmt} file ({exc.strerror})") from None


# --------------------------------------------------------------------------- OBJ / PLY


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


def _sequence_pattern(name: str, ext: str) -> re.Pattern:
    return re.compile(rf"{re.escape(name)}_(-?\d+)\.{ext}")


def _frame_file(name: str, frame: int, ext: str) -> str:
    return f"{name}_{frame:06d}.{ext}"


def export_obj_sequence(
    folder: str | os.PathLike,
    vertices: ArrayLike,
    faces: ArrayLike,
    fps: float,
    *,
    name: str = "cloth",
    start_frame: int = 0,
) -> Path:
    """Write one Wavefront OBJ per frame: ``FOLDER/NAME_NNNNNN.obj`` (NNNNNN = frame number).

    Each file: a comment ``# clothcap frame N fps F``, ``o NAME``, V lines ``v x y z`` (float32
    values to 9 significant digits, so they read back exactly), F lines ``f a b c`` (1-based,
    counter-clockwise). Coordinates are the clothcap world unchanged (z up, metres): import
    with up axis Z. OBJ cannot carry the flags.
    """
    v, f, fps, _, name, start = _check_all(vertices, faces, fps, None, name, start_frame)
    face_text = ("f %d %d %d\n" * len(f)) % tuple((f + 1).ravel().tolist())
    vertex_format = "v %.9g %.9g %.9g\n" * v.shape[1]
    folder = Path(folder)
    with _atomic_folder(folder, _sequence_pattern(name, "obj")) as tmp:
        for i in range(v.shape[0]):
            frame = start + i
            text = (
                f"# clothcap frame {frame} fps {fps!r}\no {name}\n"
                + vertex_format % tuple(v[i].ravel().tolist())
                + face_text
            )
            (tmp / _frame_file(name, frame, "obj")).write_text(text, encoding="ascii")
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
    """Write one binary little-endian PLY per frame: ``FOLDER/NAME_NNNNNN.ply``.

    Header comment ``clothcap frame N fps F``; ``element vertex V`` with ``float x, y, z``
    (clothcap world, z up, metres) and, given flags, ``uchar flags``; ``element face F`` with
    ``list uchar int vertex_indices`` (counter-clockwise).
    """
    v, f, fps, flags, name, start = _check_all(vertices, faces, fps, flags, name, start_frame)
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
    with _atomic_folder(folder, _sequence_pattern(name, "ply")) as tmp:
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
            (tmp / _frame_file(name, frame, "ply")).write_bytes(data)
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
    return None if m is None else _check_fps(m.group(1))


def read_obj_sequence(folder: str | os.PathLike) -> MeshSequence:
    """Read a folder written by ``export_obj_sequence`` (``v`` and triangle ``f`` lines only)."""
    files, frames = _sequence_files(Path(folder), "obj")
    vertices, faces, fps = [], None, None
    for p in files:
        text = p.read_text(encoding="ascii")
        lines = np.array(text.splitlines())
        kinds = np.char.partition(lines, " ")
        v = np.array(" ".join(kinds[kinds[:, 0] == "v", 2]).split(), dtype=np.float32)
        f = np.array(" ".join(kinds[kinds[:, 0] == "f", 2]).split(), dtype=np.int64)
        if v.size % 3 or f.size % 3:
            raise ClothcapError(f"{p}: expected 'v x y z' and triangle 'f a b c' lines only")
        f = f.reshape(-1, 3) - 1
        if faces is None:
            faces, fps = f, _comment_fps(text, p)
        elif not np.array_equal(f, faces):
            raise ClothcapError(f"{p}: faces differ from the first frame's")
        vertices.append(v.reshape(-1, 3))
    if len({len(v) for v in vertices}) != 1:
        raise ClothcapError(f"{folder}: frames have different vertex counts")
    times = None if fps is None else frames / fps
    return MeshSequence(np.stack(vertices), faces, frames, times, fps, None)


def read_ply_sequence(folder: str | os.PathLike) -> MeshSequence:
    """Read a folder written by ``export_ply_sequence`` (its exact binary layout)."""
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
    return MeshSequence(
        np.stack(vertices),
        faces,
        frames,
        times,
        fps,
        np.stack(flags) if len(flags) == len(files) else None,
    )


# --------------------------------------------------------------------------- glTF


def export_gltf(
    path: str | os.PathLike,
    vertices: ArrayLike,
    faces: ArrayLike,
    fps: float,
    *,
    flags: ArrayLike | None = None,
    name: str = "cloth",
    start_frame: int = 0,
    max_frames: int = GLTF_MAX_FRAMES,
) -> Path:
    """Write a binary glTF 2.0 (``.glb``): one mesh whose morph targets are the frames.

    vertices : (T, V, 3) float, metres, clothcap world; written y up as ``(x, z, -y)``
    faces : (F, 3) int, counter-clockwise (glTF's front faces too)
    fps : float; the animation sampler's input is the frame times ``(start_frame + i) / fps``
    flags : (T, V) uint8 or None; stored as an UNSIGNED_BYTE accessor of T * V values named
        in ``mesh.extras.clothcap.flags_accessor`` (glTF cannot animate a vertex attribute)
    max_frames : int; a clip longer than this is refused (each frame adds a V-vertex morph
        target, and viewers blend every target each frame)

    The base POSITION is frame 0; target ``k`` is ``frame k+1 - frame 0`` (float32); the
    LINEAR ``weights`` channel has weight 1 on frame t's target at time t, so a player
    interpolates linearly between frames. ``scene.extras.clothcap`` records fps and the
    start frame.
    """
    path = _check_suffix(path, (".glb",), "glTF (binary)")
    v, f, fps, flags, name, start = _check_all(vertices, faces, fps, flags, name, start_frame)
    if v.shape[0] > max_frames:
        raise ClothcapError(
            f"{path}: {v.shape[0]} frames exceed the glTF export's limit of {max_frames} "
            "(one morph target per frame); export a shorter clip, or use usd, abc or pc2"
        )
    import pygltflib as gl

    y_up = _to_y_up(v)
    base = y_up[0]
    deltas = y_up[1:] - base  # (T-1, V, 3) float32
    n_targets = len(deltas)
    times = ((start + np.arange(v.shape[0])) / fps).astype(np.float32)
    weights = np.eye(v.shape[0], dtype=np.float32)[:, 1:]  # (T, T-1): one-hot per frame

    blob = bytearray()
    views: list = []
    accessors: list = []

    def add(array: np.ndarray, component: int, kind: str, target=None, bounds=False) -> int:
        blob.extend(b"\0" * (-len(blob) % 4))
        views.append(gl.BufferView(buffer=0, byteOffset=len(blob), byteLength=array.nbytes))
        if target is not None:
            views[-1].target = target
        blob.extend(array.tobytes())
        width = {"SCALAR": 1, "VEC3": 3}[kind]
        acc = gl.Accessor(
            bufferView=len(views) - 1,
            componentType=component,
            count=array.size // width,
            type=kind,
        )
        if bounds:
            flat = array.reshape(-1, width)
            acc.min = flat.min(axis=0).tolist()
            acc.max = flat.max(axis=0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    indices = add(f.astype("<u4").ravel(), gl.UNSIGNED_INT, "SCALAR", gl.ELEMENT_ARRAY_BUFFER)
    position = add(base, gl.FLOAT, "VEC3", gl.ARRAY_BUFFER, bounds=True)
    targets = [
        gl.Attributes(POSITION=add(d, gl.FLOAT, "VEC3", gl.ARRAY_BUFFER, True)) for d in deltas
    ]
    mesh_extras: dict = {}
    if flags is not None:
        mesh_extras["clothcap"] = {
            "flags_accessor": add(flags.ravel(), gl.UNSIGNED_BYTE, "SCALAR"),
            "flags_shape": list(flags.shape),
            "flag_values": {"unknown": 0, "observed": 1, "filled_linear": 2, "filled_meshik": 3},
        }
    primitive = gl.Primitive(
        attributes=gl.Attributes(POSITION=position), indices=indices, mode=gl.TRIANGLES
    )
    primitive.targets = targets
    mesh = gl.Mesh(name=name, primitives=[primitive], extras=mesh_extras)
    animations = []
    if n_targets:
        mesh.weights = [0.0] * n_targets
        sampler = gl.AnimationSampler(
            input=add(times, gl.FLOAT, "SCALAR", bounds=True),
            output=add(weights.ravel(), gl.FLOAT, "SCALAR"),
            interpolation=gl.ANIM_LINEAR,
        )
        channel = gl.AnimationChannel(
            sampler=0, target=gl.AnimationChannelTarget(node=0, path="weights")
        )
        animations = [gl.Animation(name=name, samplers=[sampler], channels=[channel])]
    gltf = gl.GLTF2(
        asset=gl.Asset(version="2.0", generator="clothcap"),
        scene=0,
        scenes=[gl.Scene(nodes=[0], extras={"clothcap": {"fps": fps, "start_frame": start}})],
        nodes=[gl.Node(mesh=0, name=name)],
        meshes=[mesh],
        accessors=accessors,
        bufferViews=views,
        buffers=[gl.Buffer(byteLength=len(blob))],
        animations=animations,
    )
    gltf.set_binary_blob(bytes(blob))
    return write_bytes_atomic(path, b"".join(gltf.save_to_bytes()))


def _gltf_array(gltf, blob: bytes, index: int) -> np.ndarray:
    import pygltflib as gl

    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {gl.FLOAT: "<f4", gl.UNSIGNED_INT: "<u4", gl.UNSIGNED_BYTE: "u1"}[acc.componentType]
    width = {"SCALAR": 1, "VEC3": 3}[acc.type]
    if view.byteStride not in (None, np.dtype(dtype).itemsize * width):
        raise ClothcapError("interleaved glTF buffer views are not supported")
    offset = (view.byteOffset or 0) + (acc.byteOffset or 0)
    arr = np.frombuffer(blob, dtype, acc.count * width, offset)
    return arr.reshape(acc.count, width) if width > 1 else arr


def read_gltf(path: str | os.PathLike) -> MeshSequence:
    """Read a ``.glb`` written by ``export_gltf``; each frame is evaluated at its sampler key.

    Frame t's vertices are ``base + weights[t] @ targets`` in float32, as a player computes
    them, converted back to z up.
    """
    path = Path(path)
    if not path.is_file():
        raise ClothcapError(f"{path}: no such glTF file")
    import pygltflib as gl

    try:
        gltf = gl.GLTF2().load_binary(str(path))
    except Exception as exc:  # pygltflib raises assorted errors on a bad file
        raise ClothcapError(f"{path}: not a readable .glb ({exc})") from None
    blob = gltf.binary_blob()
    if not gltf.meshes or blob is None:
        raise ClothcapError(f"{path}: holds no mesh with a binary buffer")
    mesh = gltf.meshes[0]
    prim = mesh.primitives[0]
    faces = _gltf_array(gltf, blob, prim.indices).astype(np.int64).reshape(-1, 3)
    base = _gltf_array(gltf, blob, prim.attributes.POSITION)
    # pygltflib loads morph targets as plain dicts
    targets = [_gltf_array(gltf, blob, t["POSITION"]) for t in prim.targets or []]
    targets = np.stack(targets) if targets else np.zeros((0,) + base.shape, np.float32)
    info = (gltf.scenes[gltf.scene or 0].extras or {}).get("clothcap", {})
    fps = info.get("fps")
    if gltf.animations:
        sampler = gltf.animations[0].samplers[0]
        times = _gltf_array(gltf, blob, sampler.input).astype(np.float64)
        weights = _gltf_array(gltf, blob, sampler.output).reshape(len(times), len(targets))
        y_up = base[None] + np.einsum("tk,kvc->tvc", weights, targets, dtype=np.float32)
    else:  # a single frame: no targets, no animation
        y_up = base[None]
        times = None if fps is None else np.array([info.get("start_frame", 0) / fps])
    flags = None
    extras = (mesh.extras or {}).get("clothcap", {})
    if "flags_accessor" in extras:
        flags = _gltf_array(gltf, blob, extras["flags_accessor"]).reshape(extras["flags_shape"])
    frames = None
    if "start_frame" in info:  # exact, unlike the float32 key times
        frames = info["start_frame"] + np.arange(len(y_up), dtype=np.float64)
    return MeshSequence(_from_y_up(y_up), faces, frames, times, fps, flags)


# --------------------------------------------------------------------------- dispatch


def export_mesh_sequence(
    path: str | os.PathLike,
    fmt: str,
    vertices: ArrayLike,
    faces: ArrayLike,
    fps: float,
    flags: ArrayLike | None = None,
    *,
    name: str = "cloth",
    start_frame: int = 0,
) -> Path:
    """Export a mesh sequence in format ``fmt`` (a key of ``FORMATS``, or alembic/gltf/usda/usdc).

    path : the file, or for ``obj`` and ``ply`` the folder, to write
    flags : (T, V) uint8 or None; dropped by formats not in ``FLAG_FORMATS``
    Returns the path written.
    """
    key = _ALIASES.get(str(fmt).lower(), str(fmt).lower())
    if key not in FORMATS:
        raise ClothcapError(f"unknown export format {fmt!r}; choose from {sorted(FORMATS)}")
    if key == "pc2":
        return export_pc2(path, vertices, fps, start_frame=start_frame)
    if key == "mdd":
        return export_mdd(path, vertices, fps, start_frame=start_frame)
    if key == "obj":
        return export_obj_sequence(path, vertices, faces, fps, name=name, start_frame=start_frame)
    writer = {
        "usd": export_usd,
        "abc": export_alembic,
        "ply": export_ply_sequence,
        "glb": export_gltf,
    }[key]
    return writer(path, vertices, faces, fps, flags=flags, name=name, start_frame=start_frame)


def read_mesh_sequence(path: str | os.PathLike, fmt: str) -> MeshSequence:
    """Read back an export of format ``fmt`` (as ``export_mesh_sequence`` names them)."""
    key = _ALIASES.get(str(fmt).lower(), str(fmt).lower())
    readers = {
        "usd": read_usd,
        "abc": read_alembic,
        "pc2": read_pc2,
        "mdd": read_mdd,
        "obj": read_obj_sequence,
        "ply": read_ply_sequence,
        "glb": read_gltf,
    }
    if key not in readers:
        raise ClothcapError(f"unknown export format {fmt!r}; choose from {sorted(FORMATS)}")
    return readers[key](path)
