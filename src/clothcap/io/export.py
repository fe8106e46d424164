"""Mesh sequence exports for other tools: USD, Alembic, PC2, MDD, OBJ/PLY sequences, glTF.

Every exporter takes plain arrays: ``vertices`` (T, V, 3) float, metres, in the clothcap world
(z up); ``faces`` (F, 3) int, counter-clockwise seen from the front; ``fps`` frames per second.
Frame ``i`` of a clip is frame number ``start_frame + i``, at ``(start_frame + i) / fps``
seconds. Positions are stored as float32 in every format.

Per-vertex ``flags`` (T, V) uint8 say where each vertex came from (``FLAG_OBSERVED``,
``FLAG_FILLED_LINEAR``, ``FLAG_FILLED_MESHIK``; 0 = unknown). USD, Alembic, PLY and glTF
carry them; PC2, MDD and OBJ cannot (``FLAG_FORMATS`` lists the ones that can).

``uvs`` (F, 3, 2) are per face corner, OpenGL convention (v up), as
``clothcap.pattern.texture.pattern_texture`` gives them; USD, Alembic, OBJ and glTF carry
them (``UV_FORMATS``), and USD, OBJ and glTF also write the ``texture`` image and a material
using it (``TEXTURE_FORMATS``).

An export's ``name`` is any text (``check_export_name``): formats that need an identifier get
``export_identifier(name)``, file names get ``export_file_stem(name)`` (never a path outside
the folder), and formats with free-text names keep it unchanged.

Each ``read_*`` function reads a file written here back into a ``MeshSequence`` in clothcap
conventions (z up, counter-clockwise faces); the tests use them with the formats' own
libraries (pxr, alembic3d, pygltflib).
"""

from __future__ import annotations

import contextlib
import io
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
    "obj": "a folder of STEM_NNNNNN.obj, one per frame, with STEM.mtl and STEM_print.png",
    "ply": "a folder of STEM_NNNNNN.ply, one per frame (binary)",
    "glb": "one binary glTF (.glb) with a morph target per frame",
}
#: Formats that carry the per-vertex flags.
FLAG_FORMATS = frozenset({"usd", "abc", "ply", "glb"})
#: Formats that carry per-face-corner UVs, and those that also write the texture.
UV_FORMATS = frozenset({"usd", "abc", "obj", "glb"})
TEXTURE_FORMATS = frozenset({"usd", "obj", "glb"})
_ALIASES = {"alembic": "abc", "gltf": "glb", "usda": "usd", "usdc": "usd"}

#: Alembic's ``flags_rgb`` colour of each flag (Blender reads colour params only): black
#: unknown, red observed, green filled by linear interpolation, blue filled by MeshIK.
_FLAG_RGB = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32)

#: Default frame limit of the glTF export: one morph target per frame.
GLTF_MAX_FRAMES = 300

_PC2_HEADER = struct.Struct("<12siiffi")
_PC2_MAGIC = b"POINTCACHE2\0"
_CONTROL_RE = re.compile(r"[\x00-\x1f\x7f]")
_NAME_MAX = 200
#: Formats that write a folder of one file per frame.
SEQUENCE_FORMATS = frozenset({"obj", "ply"})
_SUFFIXES = {
    "usd": (".usd", ".usda", ".usdc"),
    "abc": (".abc",),
    "pc2": (".pc2",),
    "mdd": (".mdd",),
    "glb": (".glb",),
}
_TITLES = {"usd": "USD", "abc": "Alembic", "pc2": "PC2", "mdd": "MDD", "glb": "glTF (binary)"}


@dataclass(frozen=True)
class MeshSequence:
    """An animated triangle mesh read back from an export.

    vertices : (T, V, 3) float32, metres, clothcap world (z up)
    faces : (F, 3) int64 or None (point caches have no faces)
    frames : (T,) float64 frame numbers, or None if the format has none
    times_s : (T,) float64 seconds, or None if the format has none
    fps : float or None, frames per second if the file records it
    flags : (T, V) uint8 or None if the format or file has none
    uvs : (F, 3, 2) float32 per face corner (OpenGL convention, v up) or None
    """

    vertices: np.ndarray
    faces: np.ndarray | None
    frames: np.ndarray | None
    times_s: np.ndarray | None
    fps: float | None
    flags: np.ndarray | None
    uvs: np.ndarray | None = None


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


def check_export_name(name) -> str:
    """The name of an export, as the user gave it (a capture's name, ``--name``).

    Parameters
    ----------
    name : str, any non-empty text without control characters (spaces, dashes, dots, slashes
        and non-ASCII letters are all fine: each format gets a form it can hold)

    Returns
    -------
    str, ``name`` unchanged
    """
    if not isinstance(name, str) or not name.strip():
        raise ClothcapError(f"an export name must be non-empty text, got {name!r}")
    if _CONTROL_RE.search(name):
        raise ClothcapError(f"an export name must not hold control characters, got {name!r}")
    if len(name) > _NAME_MAX:
        raise ClothcapError(f"an export name must be at most {_NAME_MAX} characters long")
    return name


def export_identifier(name: str) -> str:
    """``name`` as an identifier (``[A-Za-z_][A-Za-z0-9_]*``), for USD prim names.

    Every other character becomes ``_``; a leading digit gets a ``_`` prefix
    (``take 1`` -> ``take_1``, ``2024-05-01_take1`` -> ``_2024_05_01_take1``).

    Parameters
    ----------
    name : str, an export name (``check_export_name``)

    Returns
    -------
    str
    """
    ident = re.sub(r"[^A-Za-z0-9_]", "_", check_export_name(name))
    return "_" + ident if ident[0].isdigit() else ident


def export_file_stem(name: str) -> str:
    """``name`` as one file name component: no path separators, no leading dots.

    Letters (any script), digits, spaces, ``_``, ``-`` and ``.`` are kept; anything else
    becomes ``_``, so ``../../escaped`` -> ``___.._escaped`` names a file inside the folder.

    Parameters
    ----------
    name : str, an export name (``check_export_name``)

    Returns
    -------
    str, non-empty, without path separators
    """
    stem = re.sub(r"[^\w .-]", "_", check_export_name(name)).strip(" ")
    stem = re.sub(r"^\.+", lambda m: "_" * len(m.group()), stem)
    return stem or "_"


def _object_name(name: str) -> str:
    """``name`` for formats whose object names are free text but for ``/`` (Alembic)."""
    return check_export_name(name).replace("/", "_")


def format_key(fmt) -> str:
    """The ``FORMATS`` key of ``fmt`` (a key or an alias such as ``alembic``, ``gltf``).

    Parameters
    ----------
    fmt : str, a format name, any case

    Returns
    -------
    str, a key of ``FORMATS``
    """
    key = _ALIASES.get(str(fmt).lower(), str(fmt).lower())
    if key not in FORMATS:
        raise ClothcapError(f"unknown export format {fmt!r}; choose from {sorted(FORMATS)}")
    return key


def default_export_path(folder: str | os.PathLike, fmt: str, name: str) -> Path:
    """Where an export of ``fmt`` named ``name`` goes in ``folder`` by default.

    Files: ``FOLDER/STEM.EXT`` (``STEM = export_file_stem(name)``); the obj and ply
    sequences each get their own folder, ``FOLDER/STEM_obj/`` and ``FOLDER/STEM_ply/``, so
    both can be exported side by side. The path is always directly inside ``folder``.

    Parameters
    ----------
    folder : the export folder (``CAPTURE/export``)
    fmt : the format
    name : the export's name

    Returns
    -------
    Path
    """
    key, stem = format_key(fmt), export_file_stem(name)
    path = Path(folder) / (f"{stem}_{key}" if key in SEQUENCE_FORMATS else f"{stem}.{key}")
    if path.parent != Path(folder) or path.name in ("", ".", ".."):
        raise ClothcapError(f"export name {name!r} does not name a file inside {folder}")
    return path


def check_export_options(fmt, name, out: str | os.PathLike | None = None) -> tuple[str, str]:
    """Check an export's options before any work is done; raise ClothcapError if one is bad.

    Parameters
    ----------
    fmt : an export format (``FORMATS`` key or alias)
    name : the export's name (``check_export_name``)
    out : the file (folder for obj/ply) to write, or None for the default

    Returns
    -------
    (key, name) : the format's ``FORMATS`` key and the name unchanged
    """
    key, name = format_key(fmt), check_export_name(name)
    if out is not None:
        out = Path(out)
        if key in SEQUENCE_FORMATS:
            if out.exists() and not out.is_dir():
                raise ClothcapError(f"{out}: exists and is not a folder (a {key} export is one)")
        else:
            _check_suffix(out, _SUFFIXES[key], _TITLES[key])
            if out.is_dir():
                raise ClothcapError(f"{out}: is a folder; a {key} export is one file")
        for parent in out.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise ClothcapError(f"cannot write {out}: {parent} is not a folder")
                break
    return key, name


def _check_uvs(uvs, n_faces: int) -> np.ndarray | None:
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


def _check_texture(texture, uvs) -> np.ndarray | None:
    if texture is None:
        return None
    if uvs is None:
        raise ClothcapError("a texture needs uvs to map it onto the mesh")
    t = np.asarray(texture)
    if t.ndim != 3 or t.shape[2] != 3 or t.shape[0] < 1 or t.shape[1] < 1 or t.dtype != np.uint8:
        raise ClothcapError(f"texture must be an (h, w, 3) uint8 image, got {t.shape} {t.dtype}")
    return np.ascontiguousarray(t)


def _indexed_uvs(uvs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(K, 2) distinct UVs and (F * 3,) per-corner indices into them."""
    values, inverse = np.unique(uvs.reshape(-1, 2), axis=0, return_inverse=True)
    return np.ascontiguousarray(values, dtype=np.float32), inverse.ravel().astype(np.int64)


def _png_bytes(image: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(image, "RGB").save(buffer, format="PNG")
    return buffer.getvalue()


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
        check_export_name(name),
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
    uvs: ArrayLike | None = None,
    texture: ArrayLike | None = None,
) -> Path:
    """Write one ``UsdGeom.Mesh`` with time-sampled points and extents.

    Parameters
    ----------
    path : ``.usd`` / ``.usdc`` (binary crate) or ``.usda`` (text)
    vertices : (T, V, 3) float, metres, clothcap world
    faces : (F, 3) int, counter-clockwise
    fps : float; time code = frame number, ``timeCodesPerSecond = framesPerSecond = fps``
    flags : (T, V) uint8 or None, written as the time-sampled vertex primvar ``flags``
    name : str, the export's name: the mesh prim is ``/IDENT`` (``export_identifier``, the
        stage's default prim) and its ``displayName`` is ``name`` unchanged
    start_frame : int, time code of the first frame
    uvs : (F, 3, 2) float or None, per face corner (v up): the indexed faceVarying primvar
        ``primvars:st``
    texture : (h, w, 3) uint8 or None (needs ``uvs``): written beside ``path`` as
        ``STEM_print.png`` (``texture_file``) and bound through a ``UsdPreviewSurface``
        material ``/IDENT/print`` whose ``UsdUVTexture`` reads ``st``

    Returns
    -------
    Path, ``path``

    The stage has ``upAxis = Z`` and ``metersPerUnit = 1``, so points are clothcap coordinates
    unchanged; the mesh is ``rightHanded`` (counter-clockwise), ``subdivisionScheme = none``
    and double-sided; ``startTimeCode``/``endTimeCode`` span the frames exactly.
    """
    path = _check_suffix(path, _SUFFIXES["usd"], "USD")
    v, f, fps, flags, name, start = _check_all(vertices, faces, fps, flags, name, start_frame)
    uvs, texture = _check_uvs(uvs, len(f)), _check_texture(texture, uvs)
    from pxr import Sdf, Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + v.shape[0] - 1)
    prim_path = f"/{export_identifier(name)}"
    mesh = UsdGeom.Mesh.Define(stage, prim_path)
    stage.SetDefaultPrim(mesh.GetPrim())
    if name != export_identifier(name):
        mesh.GetPrim().SetDisplayName(name)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateDoubleSidedAttr(True)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(f), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(f.astype(np.int32).ravel()))
    points = mesh.CreatePointsAttr()
    extent = mesh.CreateExtentAttr()
    bounds = np.stack([v.min(axis=1), v.max(axis=1)], axis=1)  # (T, 2, 3)
    primvars = UsdGeom.PrimvarsAPI(mesh)
    primvar = None
    if flags is not None:
        primvar = primvars.CreatePrimvar(
            "flags", Sdf.ValueTypeNames.UCharArray, UsdGeom.Tokens.vertex
        )
    if uvs is not None:
        values, indices = _indexed_uvs(uvs)
        st = primvars.CreatePrimvar(
            "st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying
        )
        st.Set(Vt.Vec2fArray.FromNumpy(values))
        st.SetIndices(Vt.IntArray.FromNumpy(indices.astype(np.int32)))
    for i in range(v.shape[0]):
        code = Usd.TimeCode(start + i)
        points.Set(Vt.Vec3fArray.FromNumpy(v[i]), code)
        extent.Set(Vt.Vec3fArray.FromNumpy(bounds[i]), code)
        if primvar is not None:
            primvar.Set(Vt.UCharArray.FromNumpy(flags[i]), code)
    image_path = texture_file(path)
    with contextlib.ExitStack() as stack:
        if texture is not None:
            _usd_material(stage, mesh, prim_path, image_path.name)
            png = stack.enter_context(atomic_path(image_path))
            png.write_bytes(_png_bytes(texture))
        tmp = stack.enter_context(atomic_path(path))
        if not stage.GetRootLayer().Export(str(tmp)):
            raise ClothcapError(f"{path}: USD could not write the stage")
    return path


def texture_file(path: str | os.PathLike) -> Path:
    """The texture written beside a USD export ``path``: ``STEM_print.png`` in its folder.

    Parameters
    ----------
    path : the USD file

    Returns
    -------
    Path
    """
    path = Path(path)
    return path.with_name(f"{path.stem}_print.png")


def _usd_material(stage, mesh, prim_path: str, image_name: str) -> None:
    """A UsdPreviewSurface reading ``image_name`` through ``st``, bound to ``mesh``."""
    from pxr import Sdf, UsdShade

    material = UsdShade.Material.Define(stage, f"{prim_path}/print")
    surface = UsdShade.Shader.Define(stage, f"{prim_path}/print/surface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.9)
    surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)
    reader = UsdShade.Shader.Define(stage, f"{prim_path}/print/st")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    image = UsdShade.Shader.Define(stage, f"{prim_path}/print/image")
    image.CreateIdAttr("UsdUVTexture")
    image.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(f"./{image_name}"))
    image.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
    image.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("clamp")
    image.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("clamp")
    image.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
        reader.ConnectableAPI(), "result"
    )
    rgb = image.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)


def read_usd(path: str | os.PathLike) -> MeshSequence:
    """Read the default prim (or first) ``UsdGeom.Mesh`` of a USD file written by ``export_usd``.

    Parameters
    ----------
    path : the USD file

    Returns
    -------
    MeshSequence, with ``uvs`` from ``primvars:st`` (per face corner) if present
    """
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
    primvars = UsdGeom.PrimvarsAPI(mesh)
    primvar = primvars.GetPrimvar("flags")
    flags = None
    if primvar and primvar.HasValue():
        flags = np.stack([np.asarray(primvar.Get(c), dtype=np.uint8) for c in codes])
    st = primvars.GetPrimvar("st")
    uvs = None
    if st and st.HasValue():
        if st.GetInterpolation() != UsdGeom.Tokens.faceVarying:
            raise ClothcapError(f"{path}: primvars:st is not faceVarying")
        uvs = np.asarray(st.ComputeFlattened(), dtype=np.float32).reshape(-1, 3, 2)
    frames = None
    if points.GetTimeSamples():
        frames = np.asarray(codes, dtype=np.float64)
    fps = float(stage.GetTimeCodesPerSecond())
    return MeshSequence(
        vertices, faces, frames, None if frames is None else frames / fps, fps, flags, uvs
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
    uvs: ArrayLike | None = None,
) -> Path:
    """Write an Alembic (Ogawa) archive: ``/NAME`` (Xform) ``/NAMEShape`` (PolyMesh).

    Parameters
    ----------
    path : ``.abc``
    vertices : (T, V, 3) float, metres, clothcap world (written y-up, see below)
    faces : (F, 3) int, counter-clockwise
    fps : float; uniform time sampling, ``1 / fps`` seconds per sample
    flags : (T, V) uint8 or None, the vertex-scope arbitrary geometry param ``flags`` (uchar),
        and ``flags_rgb`` (C3f, one sample per frame: ``_FLAG_RGB``, which Blender imports as
        the colour attribute ``flags_rgb``)
    name : str, the object names (``/`` becomes ``_``; spaces and the like are kept)
    start_frame : int; the first sample is at ``start_frame / fps`` seconds
    uvs : (F, 3, 2) float or None, per face corner (v up): the schema's indexed, face-varying
        ``uv`` param

    Returns
    -------
    Path, ``path``

    Alembic's conventions are Maya's: y up and clockwise polygon winding. Points are written as
    ``(x, z, -y)`` and each triangle's corners reversed (its UVs with them), as Blender, Maya
    and Houdini expect; ``read_alembic`` undoes both.
    """
    path = _check_suffix(path, _SUFFIXES["abc"], "Alembic")
    v, f, fps, flags, name, start = _check_all(vertices, faces, fps, flags, name, start_frame)
    uvs = _check_uvs(uvs, len(f))
    uvs_cw = None if uvs is None else uvs[:, ::-1]
    with atomic_path(path) as tmp:
        _write_alembic(tmp, _to_y_up(v), f[:, ::-1], fps, flags, _object_name(name), start, uvs_cw)
    return path


def _write_alembic(tmp: Path, v_yup, faces_cw, fps, flags, name, start, uvs_cw) -> None:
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
    param = colour = None
    if flags is not None:
        arb, scope = schema.getArbGeomParams(), geom.GeometryScope.kVertexScope
        param = geom.OUcharGeomParam(arb, "flags", False, scope, 1)
        param.setTimeSampling(ts_index)
        colour = geom.OC3fGeomParam(arb, "flags_rgb", False, scope, 1)
        colour.setTimeSampling(ts_index)
    # imath's *FromBuffer reinterprets bytes, so the dtypes must match exactly.
    indices = imath.IntArrayFromBuffer(np.ascontiguousarray(faces_cw, dtype=np.int32).ravel())
    counts = imath.IntArrayFromBuffer(np.full(len(faces_cw), 3, np.int32))
    uv_sample = None
    if uvs_cw is not None:
        values, corner_ids = _indexed_uvs(uvs_cw)
        uv_ids = imath.UnsignedIntArray(len(corner_ids))  # np.asarray of it is a copy
        for k, index in enumerate(corner_ids.tolist()):
            uv_ids[k] = index
        uv_sample = geom.OV2fGeomParamSample(
            imath.V2fArrayFromBuffer(values), uv_ids, geom.GeometryScope.kFacevaryingScope
        )
    for i in range(v_yup.shape[0]):
        positions = imath.V3fArrayFromBuffer(np.ascontiguousarray(v_yup[i], dtype=np.float32))
        if uv_sample is not None and i == 0:
            sample = geom.OPolyMeshSchemaSample(positions, indices, counts, uv_sample)
        else:
            sample = geom.OPolyMeshSchemaSample(positions, indices, counts)
        schema.set(sample)
        if param is not None:
            values = imath.UnsignedCharArray(flags.shape[1])
            np.asarray(values)[:] = flags[i]
            param.set(geom.OUcharGeomParamSample(values, geom.GeometryScope.kVertexScope))
            rgb = imath.C3fArray(flags.shape[1])  # np.asarray of it is a copy: set by mask
            for code, c in enumerate(_FLAG_RGB[1:], start=1):
                rgb[imath.IntArrayFromBuffer((flags[i] == code).astype(np.int32))] = imath.Color3f(
                    *c.tolist()
                )
            colour.set(geom.OC3fGeomParamSample(rgb, geom.GeometryScope.kVertexScope))


def read_alembic(path: str | os.PathLike) -> MeshSequence:
    """Read the first PolyMesh of an Alembic archive written by ``export_alembic``.

    Parameters
    ----------
    path : the ``.abc`` file

    Returns
    -------
    MeshSequence in clothcap conventions, ``uvs`` from the ``uv`` param if present
    """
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
    uvs = None
    uv_param = schema.getUVsParam()
    if uv_param.valid() and uv_param.getNumSamples():
        if uv_param.getScope() != geom.GeometryScope.kFacevaryingScope:
            raise ClothcapError(f"{path}: the uv param is not face-varying")
        uv = uv_param.getIndexedValue(selectors[0])
        values = np.asarray(uv.getVals(), dtype=np.float32).reshape(-1, 2)
        corner_ids = np.asarray(uv.getIndices(), dtype=np.int64)
        uvs = values[corner_ids].reshape(-1, 3, 2)[:, ::-1].copy()
    fps = None
    kind = sampling.getTimeSamplingType()
    if kind.isUniform():
        fps = 1.0 / kind.getTimePerCycle()
    frames = None if fps is None else _snap_frames(times * fps)
    return MeshSequence(
        vertices.astype(np.float32), faces_cw[:, ::-1].copy(), frames, times, fps, flags, uvs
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
    v, f, fps, _, name, start = _check_all(vertices, faces, fps, None, name, start_frame)
    uvs, texture = _check_uvs(uvs, len(f)), _check_texture(texture, uvs)
    stem = export_file_stem(name)
    head, tail = f"o {name}\n", ""
    if uvs is None:
        face_text = ("f %d %d %d\n" * len(f)) % tuple((f + 1).ravel().tolist())
    else:
        values, corner_ids = _indexed_uvs(uvs)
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
            (tmp / f"{stem}_print.png").write_bytes(_png_bytes(texture))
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

    ``STEM = export_file_stem(name)``; PLY has no per-corner UVs, so it writes none.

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
    return None if m is None else _check_fps(m.group(1))


def read_obj_sequence(folder: str | os.PathLike) -> MeshSequence:
    """Read a folder written by ``export_obj_sequence``.

    Parameters
    ----------
    folder : the sequence's folder (``v``, ``vt`` and triangle ``f a b c`` or
        ``f a/ta b/tb c/tc`` lines; other lines are ignored)

    Returns
    -------
    MeshSequence, with ``uvs`` per face corner if the files have ``vt`` lines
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
    return MeshSequence(np.stack(vertices), faces, frames, times, fps, None, uvs)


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
    uvs: ArrayLike | None = None,
    texture: ArrayLike | None = None,
) -> Path:
    """Write a binary glTF 2.0 (``.glb``): one mesh whose morph targets are the frames.

    Parameters
    ----------
    path : ``.glb``
    vertices : (T, V, 3) float, metres, clothcap world; written y up as ``(x, z, -y)``
    faces : (F, 3) int, counter-clockwise (glTF's front faces too)
    fps : float; the animation sampler's input is the frame times ``(start_frame + i) / fps``
    flags : (T, V) uint8 or None; stored as an UNSIGNED_BYTE accessor of T * V values named
        in ``mesh.extras.clothcap.flags_accessor`` (glTF cannot animate a vertex attribute)
    name : str, the mesh, node and animation name (any text)
    start_frame : int
    max_frames : int; a clip longer than this is refused (each frame adds a V-vertex morph
        target, and viewers blend every target each frame)
    uvs : (F, 3, 2) float or None, per face corner (v up): ``TEXCOORD_0`` with ``1 - v``.
        glTF attributes are per vertex, so a vertex with several UVs (on a seam) is split
        into one glTF vertex per UV, its morph targets copied;
        ``mesh.extras.clothcap.vertex_ids_accessor`` holds each glTF vertex's clothcap vertex
    texture : (h, w, 3) uint8 or None (needs ``uvs``): embedded as a PNG image, the base
        colour texture of the double-sided material ``print``

    Returns
    -------
    Path, ``path``

    The base POSITION is frame 0; target ``k`` is ``frame k+1 - frame 0`` (float32); the
    LINEAR ``weights`` channel has weight 1 on frame t's target at time t, so a player
    interpolates linearly between frames, and its keys span exactly the clip's times (a
    player's frame range). ``scene.extras.clothcap`` records fps and the start frame.
    """
    path = _check_suffix(path, _SUFFIXES["glb"], "glTF (binary)")
    v, f, fps, flags, name, start = _check_all(vertices, faces, fps, flags, name, start_frame)
    uvs, texture = _check_uvs(uvs, len(f)), _check_texture(texture, uvs)
    if v.shape[0] > max_frames:
        raise ClothcapError(
            f"{path}: {v.shape[0]} frames exceed the glTF export's limit of {max_frames} "
            "(one morph target per frame); export a shorter clip, or use usd, abc or pc2"
        )
    import pygltflib as gl

    y_up = _to_y_up(v)
    vertex_ids = texcoords = None
    if uvs is not None:
        values, corner_ids = _indexed_uvs(uvs)
        keys = f.ravel() * len(values) + corner_ids
        unique_keys, inverse = np.unique(keys, return_inverse=True)
        vertex_ids = (unique_keys // len(values)).astype(np.int64)
        texcoords = values[unique_keys % len(values)] * [1, -1] + [0, 1]  # glTF: v down
        texcoords = np.ascontiguousarray(texcoords, dtype=np.float32)
        f = inverse.reshape(-1, 3)
        y_up = np.ascontiguousarray(y_up[:, vertex_ids])
    base = y_up[0]
    deltas = y_up[1:] - base  # (T-1, V, 3) float32
    n_targets = len(deltas)
    times = ((start + np.arange(v.shape[0])) / fps).astype(np.float32)
    weights = np.eye(v.shape[0], dtype=np.float32)[:, 1:]  # (T, T-1): one-hot per frame

    blob = bytearray()
    views: list = []
    accessors: list = []

    def add_view(data: bytes, target=None) -> int:
        blob.extend(b"\0" * (-len(blob) % 4))
        views.append(gl.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data)))
        if target is not None:
            views[-1].target = target
        blob.extend(data)
        return len(views) - 1

    def add(array: np.ndarray, component: int, kind: str, target=None, bounds=False) -> int:
        width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[kind]
        acc = gl.Accessor(
            bufferView=add_view(array.tobytes(), target),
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
    attributes = gl.Attributes(POSITION=position)
    if texcoords is not None:
        attributes.TEXCOORD_0 = add(texcoords, gl.FLOAT, "VEC2", gl.ARRAY_BUFFER)
    targets = [
        gl.Attributes(POSITION=add(d, gl.FLOAT, "VEC3", gl.ARRAY_BUFFER, True)) for d in deltas
    ]
    info: dict = {}
    if flags is not None:
        info["flags_accessor"] = add(flags.ravel(), gl.UNSIGNED_BYTE, "SCALAR")
        info["flags_shape"] = list(flags.shape)
        info["flag_values"] = {"unknown": 0, "observed": 1, "filled_linear": 2, "filled_meshik": 3}
    if vertex_ids is not None:
        info["vertex_ids_accessor"] = add(vertex_ids.astype("<u4"), gl.UNSIGNED_INT, "SCALAR")
        info["n_vertices"] = int(v.shape[1])
    primitive = gl.Primitive(attributes=attributes, indices=indices, mode=gl.TRIANGLES)
    primitive.targets = targets
    materials, images, samplers, textures = [], [], [], []
    if texture is not None:
        images = [gl.Image(bufferView=add_view(_png_bytes(texture)), mimeType="image/png")]
        samplers = [gl.Sampler(magFilter=gl.LINEAR, minFilter=gl.LINEAR_MIPMAP_LINEAR)]
        samplers[0].wrapS = samplers[0].wrapT = gl.CLAMP_TO_EDGE
        textures = [gl.Texture(sampler=0, source=0)]
        materials = [
            gl.Material(
                name="print",
                doubleSided=True,
                pbrMetallicRoughness=gl.PbrMetallicRoughness(
                    baseColorTexture=gl.TextureInfo(index=0),
                    metallicFactor=0.0,
                    roughnessFactor=0.9,
                ),
            )
        ]
        primitive.material = 0
    mesh = gl.Mesh(name=name, primitives=[primitive], extras={"clothcap": info} if info else {})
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
        materials=materials,
        images=images,
        samplers=samplers,
        textures=textures,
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
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[acc.type]
    if view.byteStride not in (None, np.dtype(dtype).itemsize * width):
        raise ClothcapError("interleaved glTF buffer views are not supported")
    offset = (view.byteOffset or 0) + (acc.byteOffset or 0)
    arr = np.frombuffer(blob, dtype, acc.count * width, offset)
    return arr.reshape(acc.count, width) if width > 1 else arr


def read_gltf(path: str | os.PathLike) -> MeshSequence:
    """Read a ``.glb`` written by ``export_gltf``; each frame is evaluated at its sampler key.

    Parameters
    ----------
    path : the ``.glb`` file

    Returns
    -------
    MeshSequence: frame t's vertices are ``base + weights[t] @ targets`` in float32, as a
    player computes them, converted back to z up; split seam vertices are merged back into
    clothcap vertices and ``uvs`` (per face corner, v up) come from ``TEXCOORD_0``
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
    extras = (mesh.extras or {}).get("clothcap", {})
    uvs = None
    if prim.attributes.TEXCOORD_0 is not None:
        texcoords = _gltf_array(gltf, blob, prim.attributes.TEXCOORD_0) * [1, -1] + [0, 1]
        uvs = texcoords.astype(np.float32)[faces]
    if "vertex_ids_accessor" in extras:  # merge split seam vertices back
        ids = _gltf_array(gltf, blob, extras["vertex_ids_accessor"]).astype(np.int64)
        merged = np.zeros((len(y_up), int(extras["n_vertices"]), 3), np.float32)
        merged[:, ids] = y_up
        y_up, faces = merged, ids[faces]
    flags = None
    if "flags_accessor" in extras:
        flags = _gltf_array(gltf, blob, extras["flags_accessor"]).reshape(extras["flags_shape"])
    frames = None
    if "start_frame" in info:  # exact, unlike the float32 key times
        frames = info["start_frame"] + np.arange(len(y_up), dtype=np.float64)
    return MeshSequence(_from_y_up(y_up), faces, frames, times, fps, flags, uvs)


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
    uvs: ArrayLike | None = None,
    texture: ArrayLike | None = None,
) -> Path:
    """Export a mesh sequence in format ``fmt`` (a key of ``FORMATS``, or alembic/gltf/usda/usdc).

    Parameters
    ----------
    path : the file, or for ``obj`` and ``ply`` the folder, to write
    fmt : the format
    vertices, faces, fps : the clip (see the module docstring)
    flags : (T, V) uint8 or None; dropped by formats not in ``FLAG_FORMATS``
    name : str, the export's name (any text; ``check_export_name``)
    start_frame : int, the first frame's number
    uvs : (F, 3, 2) or None, per face corner, v up; written by the ``UV_FORMATS``
    texture : (h, w, 3) uint8 or None; written by the ``TEXTURE_FORMATS`` (needs ``uvs``)

    Returns
    -------
    Path, the path written
    """
    key = format_key(fmt)
    if key == "pc2":
        return export_pc2(path, vertices, fps, start_frame=start_frame)
    if key == "mdd":
        return export_mdd(path, vertices, fps, start_frame=start_frame)
    common = {"name": name, "start_frame": start_frame, "uvs": uvs}
    if key == "obj":
        return export_obj_sequence(path, vertices, faces, fps, texture=texture, **common)
    if key == "ply":
        return export_ply_sequence(
            path, vertices, faces, fps, flags=flags, name=name, start_frame=start_frame
        )
    if key == "abc":
        return export_alembic(path, vertices, faces, fps, flags=flags, **common)
    writer = {"usd": export_usd, "glb": export_gltf}[key]
    return writer(path, vertices, faces, fps, flags=flags, texture=texture, **common)


def read_mesh_sequence(path: str | os.PathLike, fmt: str) -> MeshSequence:
    """Read back an export of format ``fmt`` (as ``export_mesh_sequence`` names them).

    Parameters
    ----------
    path : the file, or folder for obj/ply
    fmt : the format

    Returns
    -------
    MeshSequence
    """
    readers = {
        "usd": read_usd,
        "abc": read_alembic,
        "pc2": read_pc2,
        "mdd": read_mdd,
        "obj": read_obj_sequence,
        "ply": read_ply_sequence,
        "glb": read_gltf,
    }
    return readers[format_key(fmt)](path)
