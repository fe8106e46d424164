"""USD export: one ``UsdGeom.Mesh`` with time-sampled points, flags and a print texture.

Read back with ``read_usd`` (the tests also check the file with pxr itself).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from clothcap.errors import ClothcapError
from clothcap.export.clip import (
    ExportedSequence,
    check_clip,
    check_texture,
    check_uvs,
    indexed_uvs,
    png_bytes,
)
from clothcap.export.options import check_suffix, export_identifier
from clothcap.io.atomic import atomic_path

__all__ = ["export_usd", "read_usd", "texture_file"]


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

    Raises
    ------
    ClothcapError
        When USD could not write the stage.
    """
    path = check_suffix(path, "usd")
    v, f, fps, flags, name, start = check_clip(vertices, faces, fps, flags, name, start_frame)
    uvs, texture = check_uvs(uvs, len(f)), check_texture(texture, uvs)
    from pxr import Sdf, Usd, UsdGeom, Vt  # heavy: loaded only for this format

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
        values, indices = indexed_uvs(uvs)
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
            png.write_bytes(png_bytes(texture))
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
    from pxr import Sdf, UsdShade  # heavy: loaded only for this format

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


def read_usd(path: str | os.PathLike) -> ExportedSequence:
    """Read the default prim (or first) ``UsdGeom.Mesh`` of a USD file written by ``export_usd``.

    Parameters
    ----------
    path : the USD file

    Returns
    -------
    ExportedSequence, with ``uvs`` from ``primvars:st`` (per face corner) if present

    Raises
    ------
    ClothcapError
        Naming the file when it is missing, USD cannot open it, it holds no UsdGeom.Mesh or no
        triangle mesh, or its ``primvars:st`` is not faceVarying.
    """
    path = Path(path)
    if not path.is_file():
        raise ClothcapError(f"{path}: no such USD file")
    from pxr import Usd, UsdGeom  # heavy: loaded only for this format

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
    return ExportedSequence(
        vertices, faces, frames, None if frames is None else frames / fps, fps, flags, uvs
    )
