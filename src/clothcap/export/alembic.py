"""Alembic export: an Ogawa archive with one PolyMesh, y up and clockwise as Maya's.

Read back with ``read_alembic``, which undoes both conventions.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from clothcap.errors import ClothcapError
from clothcap.export.clip import (
    ExportedSequence,
    check_clip,
    check_uvs,
    from_y_up,
    indexed_uvs,
    snap_frames,
    to_y_up,
)
from clothcap.export.options import check_export_name, check_suffix
from clothcap.io.atomic import atomic_path

__all__ = ["export_alembic", "read_alembic"]


#: Alembic's ``flags_rgb`` colour of each flag (Blender reads colour params only): black
#: unknown, red observed, green filled by linear interpolation, blue filled by MeshIK.
_FLAG_RGB = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=np.float32)


def _object_name(name: str) -> str:
    """``name`` for formats whose object names are free text but for ``/`` (Alembic)."""
    return check_export_name(name).replace("/", "_")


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
    path = check_suffix(path, "abc")
    v, f, fps, flags, name, start = check_clip(vertices, faces, fps, flags, name, start_frame)
    uvs = check_uvs(uvs, len(f))
    uvs_cw = None if uvs is None else uvs[:, ::-1]
    with atomic_path(path) as tmp:
        _write_alembic(tmp, to_y_up(v), f[:, ::-1], fps, flags, _object_name(name), start, uvs_cw)
    return path


def _write_alembic(tmp: Path, v_yup, faces_cw, fps, flags, name, start, uvs_cw) -> None:
    """Write and close the archive; it closes when its last object is freed, on return."""
    import alembic3d  # heavy: loaded only for this format
    import imath  # alembic3d's companion, loaded with it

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
        values, corner_ids = indexed_uvs(uvs_cw)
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


def read_alembic(path: str | os.PathLike) -> ExportedSequence:
    """Read the first PolyMesh of an Alembic archive written by ``export_alembic``.

    Parameters
    ----------
    path : the ``.abc`` file

    Returns
    -------
    ExportedSequence in clothcap conventions, ``uvs`` from the ``uv`` param if present

    Raises
    ------
    ClothcapError
        Naming the file when it is missing, not a readable Alembic archive, holds no PolyMesh or
        no triangle mesh, or its uv param is not face-varying.
    """
    path = Path(path)
    if not path.is_file():
        raise ClothcapError(f"{path}: no such Alembic file")
    import alembic3d  # heavy: loaded only for this format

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
    vertices = from_y_up(np.stack([np.asarray(s.getPositions()) for s in samples]))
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
    frames = None if fps is None else snap_frames(times * fps)
    return ExportedSequence(
        vertices.astype(np.float32), faces_cw[:, ::-1].copy(), frames, times, fps, flags, uvs
    )
