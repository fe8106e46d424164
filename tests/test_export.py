"""Mesh sequence exports read back by each format's own library, vertex for vertex."""

import io
import struct

import numpy as np
import pytest

from clothcap import ClothcapError
from clothcap import export as ex
from clothcap.pattern import new_pattern

T, FPS, START = 5, 30.0, 10


@pytest.fixture(scope="module")
def clip():
    """A waving sheet: 5 frames of the sheet pattern's rest layout, float64, with flags."""
    garment = new_pattern("sheet").garment
    rest = garment.rest_vertices
    t = np.arange(T)[:, None]
    v = np.repeat(rest[None], T, axis=0)
    v[..., 2] = 0.05 * np.sin(9.0 * rest[None, :, 0] - 0.8 * t) + 0.5
    v[..., 1] += 0.01 * np.cos(7.0 * rest[None, :, 0] + 0.3 * t)
    flags = np.random.default_rng(3).integers(0, 4, (T, len(rest))).astype(np.uint8)
    return v, garment.faces, flags


def _y_up(v):
    return np.stack([v[..., 0], v[..., 2], -v[..., 1]], axis=-1)


def test_usd_mesh_has_time_sampled_points_extents_and_flags_primvar(clip, tmp_path):
    from pxr import Usd, UsdGeom

    v, faces, flags = clip
    path = ex.export_usd(tmp_path / "c.usd", v, faces, FPS, flags=flags, start_frame=START)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == FPS
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (START, START + T - 1)
    mesh = UsdGeom.Mesh(stage.GetDefaultPrim())
    assert stage.GetDefaultPrim().GetName() == "cloth"
    assert np.array_equal(np.asarray(mesh.GetFaceVertexIndicesAttr().Get()), faces.ravel())
    assert set(np.asarray(mesh.GetFaceVertexCountsAttr().Get())) == {3}
    codes = mesh.GetPointsAttr().GetTimeSamples()
    assert codes == [float(START + i) for i in range(T)]
    assert mesh.GetExtentAttr().GetTimeSamples() == codes
    primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("flags")
    assert primvar.GetInterpolation() == UsdGeom.Tokens.vertex
    v32 = v.astype(np.float32)
    for i, code in enumerate(codes):
        points = np.asarray(mesh.GetPointsAttr().Get(code))
        assert np.array_equal(points, v32[i])
        extent = np.asarray(mesh.GetExtentAttr().Get(code))
        assert np.array_equal(extent, [v32[i].min(0), v32[i].max(0)])
        assert np.array_equal(np.asarray(primvar.Get(code)), flags[i])


def test_alembic_stores_y_up_clockwise_and_reads_back_exactly(clip, tmp_path):
    import alembic3d

    v, faces, flags = clip
    path = ex.export_alembic(tmp_path / "c.abc", v, faces, FPS, flags=flags, start_frame=START)
    abc, geom = alembic3d.Abc, alembic3d.AbcGeom
    top = abc.IArchive(str(path)).getTop()
    xform = top.getChild("cloth")
    schema = geom.IPolyMesh(xform, "clothShape").getSchema()
    assert schema.getNumSamples() == T
    sampling = schema.getTimeSampling()
    assert sampling.getTimeSamplingType().getTimePerCycle() == pytest.approx(1 / FPS)
    times = [sampling.getSampleTime(i) for i in range(T)]
    assert times == pytest.approx([(START + i) / FPS for i in range(T)])
    sample = schema.getValue(
        abc.ISampleSelector(times[2], abc.ISampleSelector.TimeIndexType.kNearIndex)
    )
    raw = np.asarray(sample.getPositions())
    assert np.array_equal(raw, _y_up(v[2].astype(np.float32)))
    indices = np.asarray(sample.getFaceIndices()).reshape(-1, 3)
    assert np.array_equal(indices, faces[:, ::-1])

    seq = ex.read_alembic(path)
    assert np.array_equal(seq.vertices, v.astype(np.float32))
    assert np.array_equal(seq.faces, faces)
    assert np.array_equal(seq.flags, flags)
    assert seq.fps == pytest.approx(FPS)
    assert np.array_equal(seq.frames, START + np.arange(T))


def test_pc2_byte_layout_is_what_blender_mesh_cache_reads(clip, tmp_path):
    v, _, _ = clip
    path = ex.export_pc2(tmp_path / "c.pc2", v, FPS, start_frame=START)
    data = path.read_bytes()
    magic, version, n_points, start, rate, n_samples = struct.unpack_from("<12siiffi", data)
    assert (magic, version, n_points, n_samples) == (b"POINTCACHE2\0", 1, v.shape[1], T)
    assert (start, rate) == (START, 1.0)
    assert len(data) == 32 + T * v.shape[1] * 12
    body = np.frombuffer(data, "<f4", offset=32).reshape(v.shape)
    assert np.array_equal(body, v.astype(np.float32))
    seq = ex.read_pc2(path)
    assert np.array_equal(seq.vertices, body)
    assert np.array_equal(seq.frames, START + np.arange(T))


def test_mdd_byte_layout_is_big_endian_with_times_in_seconds(clip, tmp_path):
    v, _, _ = clip
    path = ex.export_mdd(tmp_path / "c.mdd", v, FPS, start_frame=START)
    data = path.read_bytes()
    assert struct.unpack_from(">ii", data) == (T, v.shape[1])
    times = np.frombuffer(data, ">f4", T, offset=8)
    assert np.array_equal(times, ((START + np.arange(T)) / FPS).astype(np.float32))
    assert len(data) == 8 + 4 * T + T * v.shape[1] * 12
    body = np.frombuffer(data, ">f4", offset=8 + 4 * T).reshape(v.shape)
    assert np.array_equal(body, v.astype(np.float32))
    seq = ex.read_mdd(path)
    assert np.array_equal(seq.vertices, body)
    assert np.array_equal(seq.times_s, times)


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_obj_and_ply_sequences_read_back_exactly_with_trimesh(clip, tmp_path, fmt):
    import trimesh

    v, faces, flags = clip
    folder = ex.export_mesh_sequence(tmp_path / fmt, fmt, v, faces, FPS, flags, start_frame=START)
    names = sorted(p.name for p in folder.iterdir())
    assert names == [f"cloth_{START + i:06d}.{fmt}" for i in range(T)]
    for i, name in enumerate(names):
        mesh = trimesh.load(folder / name, process=False, maintain_order=True)
        assert np.array_equal(mesh.vertices.astype(np.float32), v[i].astype(np.float32))
        assert np.array_equal(mesh.faces, faces)
        if fmt == "ply":
            raw = mesh.metadata["_ply_raw"]["vertex"]["data"]
            assert np.array_equal(raw["flags"], flags[i])
    seq = ex.read_mesh_sequence(folder, fmt)
    assert np.array_equal(seq.vertices, v.astype(np.float32))
    assert np.array_equal(seq.faces, faces)
    assert seq.fps == FPS
    assert np.array_equal(seq.frames, START + np.arange(T))
    assert (seq.flags is None) if fmt == "obj" else np.array_equal(seq.flags, flags)


def test_gltf_morph_targets_replay_every_frame(clip, tmp_path):
    import pygltflib
    import trimesh

    v, faces, flags = clip
    path = ex.export_gltf(tmp_path / "c.glb", v, faces, FPS, flags=flags, start_frame=START)
    gltf = pygltflib.GLTF2().load_binary(str(path))
    blob = gltf.binary_blob()

    def array(index, dtype, width):
        acc = gltf.accessors[index]
        off = gltf.bufferViews[acc.bufferView].byteOffset + acc.byteOffset
        return np.frombuffer(blob, dtype, acc.count * width, off).reshape(acc.count, width)

    prim = gltf.meshes[0].primitives[0]
    y_up = _y_up(v.astype(np.float32))
    base = array(prim.attributes.POSITION, "<f4", 3)
    assert np.array_equal(base, y_up[0])
    assert np.array_equal(array(prim.indices, "<u4", 1).reshape(-1, 3), faces)
    assert len(prim.targets) == T - 1
    for k, target in enumerate(prim.targets):
        assert np.array_equal(array(target["POSITION"], "<f4", 3), y_up[k + 1] - y_up[0])
    sampler = gltf.animations[0].samplers[0]
    assert sampler.interpolation == "LINEAR"
    assert gltf.animations[0].channels[0].target.path == "weights"
    times = array(sampler.input, "<f4", 1).ravel()
    assert np.array_equal(times, ((START + np.arange(T)) / FPS).astype(np.float32))
    weights = array(sampler.output, "<f4", 1).reshape(T, T - 1)
    assert np.array_equal(weights, np.eye(T, dtype=np.float32)[:, 1:])

    # trimesh parses the same file independently: the base mesh, y up
    scene = trimesh.load(path, process=False)
    (geometry,) = scene.geometry.values()
    assert np.array_equal(geometry.vertices.astype(np.float32), y_up[0])

    # frames replayed as base + deltas in float32: within one rounding of the coordinates
    seq = ex.read_gltf(path)
    ulp = np.spacing(np.abs(v).max().astype(np.float32))
    assert np.abs(seq.vertices - v.astype(np.float32)).max() <= ulp
    assert np.array_equal(seq.vertices[0], v[0].astype(np.float32))
    assert np.array_equal(seq.faces, faces)
    assert np.array_equal(seq.flags, flags)
    assert seq.fps == FPS
    assert np.array_equal(seq.frames, START + np.arange(T))


def test_gltf_refuses_clips_longer_than_max_frames(clip, tmp_path):
    v, faces, _ = clip
    with pytest.raises(ClothcapError, match="limit of 4"):
        ex.export_gltf(tmp_path / "c.glb", v, faces, FPS, max_frames=4)
    assert not (tmp_path / "c.glb").exists()


@pytest.mark.parametrize("fmt", sorted(ex.FORMATS))
@pytest.mark.parametrize("n_frames", [1, T])
def test_every_format_round_trips_through_the_dispatcher(clip, tmp_path, fmt, n_frames):
    v, faces, flags = clip
    v, flags = v[:n_frames], flags[:n_frames]
    suffix = {"obj": "", "ply": ""}.get(fmt, f".{fmt}")
    path = ex.export_mesh_sequence(tmp_path / f"out{suffix}", fmt, v, faces, 24.0, flags)
    seq = ex.read_mesh_sequence(path, fmt)
    assert seq.vertices.shape == v.shape
    tol = np.spacing(np.float32(np.abs(v).max())) if fmt == "glb" else 0.0
    assert np.abs(seq.vertices - v.astype(np.float32)).max() <= tol
    if fmt not in ("pc2", "mdd"):
        assert np.array_equal(seq.faces, faces)
    if fmt in ex.FLAG_FORMATS:
        assert np.array_equal(seq.flags, flags)
    else:
        assert seq.flags is None
    if seq.frames is not None:
        assert np.array_equal(seq.frames, np.arange(n_frames))
    if seq.times_s is not None:
        assert np.allclose(seq.times_s, np.arange(n_frames) / 24.0, rtol=0, atol=1e-7)


def test_bad_input_names_what_is_wrong(clip, tmp_path):
    v, faces, flags = clip
    cases = [
        (lambda: ex.export_usd(tmp_path / "a.usd", v[0], faces, FPS), "shape"),
        (lambda: ex.export_usd(tmp_path / "a.usd", v * np.nan, faces, FPS), "NaN"),
        (lambda: ex.export_usd(tmp_path / "a.usd", v, faces + v.shape[1], FPS), "index"),
        (lambda: ex.export_usd(tmp_path / "a.usd", v, faces * 1.0, FPS), "integer"),
        (lambda: ex.export_usd(tmp_path / "a.usd", v, faces, 0), "fps"),
        (lambda: ex.export_usd(tmp_path / "a.usd", v, faces, FPS, flags=flags[:2]), "flags"),
        (lambda: ex.export_usd(tmp_path / "a.usd", v, faces, FPS, name="a\nb"), "name"),
        (lambda: ex.export_usd(tmp_path / "a.usd", v, faces, FPS, name=" "), "name"),
        (lambda: ex.export_usd(tmp_path / "a.usd", v, faces, FPS, uvs=np.zeros((2, 3, 2))), "uvs"),
        (lambda: ex.export_usd(tmp_path / "a.obj", v, faces, FPS), "a.obj"),
        (lambda: ex.export_gltf(tmp_path / "a.gltf", v, faces, FPS), ".glb"),
        (lambda: ex.export_mesh_sequence(tmp_path / "a", "fbx", v, faces, FPS), "fbx"),
    ]
    for call, message in cases:
        with pytest.raises(ClothcapError, match=message):
            call()
    assert not list(tmp_path.iterdir())
    path = ex.export_pc2(tmp_path / "c.pc2", v)
    path.write_bytes(path.read_bytes()[:-4])
    with pytest.raises(ClothcapError, match="c.pc2.*holds"):
        ex.read_pc2(path)
    path.write_bytes(b"POINTCACHE3\0" + path.read_bytes()[12:])
    with pytest.raises(ClothcapError, match="not a PC2"):
        ex.read_pc2(path)


def test_sequence_folder_is_replaced_whole_and_foreign_files_are_kept(clip, tmp_path, monkeypatch):
    v, faces, _ = clip
    folder = ex.export_obj_sequence(tmp_path / "seq", v, faces, FPS)
    before = {p.name: p.read_bytes() for p in folder.iterdir()}

    # a write failing mid-sequence leaves the previous export untouched and no temporary folder
    calls = []
    real_write = type(folder).write_text

    def failing_write(self, *args, **kwargs):
        calls.append(self)
        if len(calls) == 3:
            raise OSError("disk full")
        return real_write(self, *args, **kwargs)

    monkeypatch.setattr(type(folder), "write_text", failing_write)
    with pytest.raises(OSError, match="disk full"):
        ex.export_obj_sequence(folder, v[:, ::-1] * 2, faces, FPS)
    monkeypatch.undo()
    assert {p.name: p.read_bytes() for p in folder.iterdir()} == before
    assert [p.name for p in tmp_path.iterdir()] == ["seq"]

    # a re-export with fewer frames replaces the folder: no stale frames remain
    ex.export_obj_sequence(folder, v[:2], faces, FPS)
    assert len(list(folder.iterdir())) == 2

    # a folder holding anything else is refused, not emptied
    (folder / "notes.txt").write_text("keep me")
    with pytest.raises(ClothcapError, match="notes.txt"):
        ex.export_obj_sequence(folder, v, faces, FPS)
    assert (folder / "notes.txt").read_text() == "keep me"


@pytest.fixture(scope="module")
def seamed():
    """3 frames of the pants pattern (seams: vertices with two UVs), its UVs and texture."""
    from clothcap.pattern.texture import pattern_texture

    pattern = new_pattern("pants", seed=0)
    tex = pattern_texture(pattern, dpi=10)
    rest = pattern.garment.rest_vertices
    v = np.stack([rest + [0.0, 0.0, 0.01 * t] for t in range(3)])
    flags = np.random.default_rng(5).integers(0, 4, v.shape[:2]).astype(np.uint8)
    return v, pattern.garment.faces, flags, tex


@pytest.mark.parametrize("fmt", sorted(ex.UV_FORMATS))
def test_uvs_round_trip_per_face_corner_across_seams(seamed, tmp_path, fmt):
    v, faces, flags, tex = seamed
    n_uv = len(np.unique(np.c_[faces.reshape(-1, 1), tex.face_uvs.reshape(-1, 2)], axis=0))
    assert n_uv > v.shape[1]  # the pants have seams: some vertices have two UVs
    out = tmp_path / ("seq" if fmt in ex.SEQUENCE_FORMATS else f"c.{fmt}")
    path = ex.export_mesh_sequence(
        out, fmt, v, faces, FPS, flags, name="take 1", uvs=tex.face_uvs, texture=tex.image
    )
    seq = ex.read_mesh_sequence(path, fmt)
    assert np.array_equal(seq.faces, faces)
    tol = np.spacing(np.float32(np.abs(v).max())) if fmt == "glb" else 0.0
    assert np.abs(seq.vertices - v.astype(np.float32)).max() <= tol
    uv_tol = np.spacing(np.float32(1)) if fmt == "glb" else 0.0  # glTF stores 1 - v
    assert np.abs(seq.uvs - tex.face_uvs.astype(np.float32)).max() <= uv_tol
    if fmt in ex.FLAG_FORMATS:
        assert np.array_equal(seq.flags, flags)


def test_gltf_splits_seam_vertices_and_embeds_the_texture(seamed, tmp_path):
    import pygltflib
    from PIL import Image

    v, faces, flags, tex = seamed
    path = ex.export_gltf(tmp_path / "c.glb", v, faces, FPS, uvs=tex.face_uvs, texture=tex.image)
    gltf = pygltflib.GLTF2().load_binary(str(path))
    prim = gltf.meshes[0].primitives[0]
    n_uv = len(np.unique(np.c_[faces.reshape(-1, 1), tex.face_uvs.reshape(-1, 2)], axis=0))
    assert gltf.accessors[prim.attributes.POSITION].count == n_uv
    assert all(gltf.accessors[t["POSITION"]].count == n_uv for t in prim.targets)
    material = gltf.materials[prim.material]
    assert material.doubleSided and material.pbrMetallicRoughness.baseColorTexture.index == 0
    image = gltf.images[gltf.textures[0].source]
    view = gltf.bufferViews[image.bufferView]
    data = gltf.binary_blob()[view.byteOffset : view.byteOffset + view.byteLength]
    assert np.array_equal(np.asarray(Image.open(io.BytesIO(data))), tex.image)


def test_usd_binds_a_preview_surface_reading_the_texture_beside_it(seamed, tmp_path):
    from PIL import Image
    from pxr import Usd, UsdGeom, UsdShade

    v, faces, _, tex = seamed
    path = ex.export_usd(
        tmp_path / "take 1.usda", v, faces, FPS, name="take 1", uvs=tex.face_uvs, texture=tex.image
    )
    assert np.array_equal(np.asarray(Image.open(tmp_path / "take 1_print.png")), tex.image)
    stage = Usd.Stage.Open(str(path))
    prim = stage.GetDefaultPrim()
    assert prim.GetName() == "take_1" and prim.GetDisplayName() == "take 1"
    st = UsdGeom.PrimvarsAPI(UsdGeom.Mesh(prim)).GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.faceVarying and st.IsIndexed()
    material, _ = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()
    shader = material.ComputeSurfaceSource()[0]
    assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
    image = shader.GetInput("diffuseColor").GetConnectedSources()[0][0].source
    assert UsdShade.Shader(image).GetInput("file").Get().path == "./take 1_print.png"


def test_obj_sequence_writes_vt_a_material_and_its_texture(seamed, tmp_path):
    v, faces, _, tex = seamed
    folder = ex.export_obj_sequence(
        tmp_path / "seq", v, faces, FPS, name="take 1", uvs=tex.face_uvs, texture=tex.image
    )
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["take 1.mtl"] + [f"take 1_{i:06d}.obj" for i in range(3)] + [
        "take 1_print.png"
    ]
    text = (folder / "take 1_000000.obj").read_text()
    assert "mtllib take 1.mtl\n" in text and "usemtl print\n" in text and "o take 1\n" in text
    assert "map_Kd take 1_print.png" in (folder / "take 1.mtl").read_text()
    # a re-export over its own folder (texture and material included) is allowed
    ex.export_obj_sequence(folder, v, faces, FPS, name="take 1", uvs=tex.face_uvs)


@pytest.mark.parametrize(
    ("name", "ident", "stem"),
    [
        ("take 1", "take_1", "take 1"),
        ("2024-05-01_take1", "_2024_05_01_take1", "2024-05-01_take1"),
        ("../../escaped", "______escaped", "___.._escaped"),
        ("prise été", "prise__t_", "prise été"),
    ],
)
def test_names_become_identifiers_and_file_stems_inside_the_folder(tmp_path, name, ident, stem):
    assert ex.export_identifier(name) == ident
    assert ex.export_file_stem(name) == stem
    for fmt in ex.FORMATS:
        path = ex.default_export_path(tmp_path, fmt, name)
        assert path.parent == tmp_path and path.name.startswith(stem)
    assert ex.default_export_path(tmp_path, "obj", name).name == f"{stem}_obj"
    assert ex.default_export_path(tmp_path, "ply", name).name == f"{stem}_ply"


def test_check_export_options_refuses_bad_options_up_front(tmp_path):
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir.usd").mkdir()
    cases = [
        (("fbx", "a"), "unknown export format"),
        (("usd", ""), "non-empty"),
        (("usd", "a\tb"), "control"),
        (("usd", "a", tmp_path / "a.obj"), "must end in"),
        (("usd", "a", tmp_path / "dir.usd"), "is a folder"),
        (("obj", "a", tmp_path / "file"), "not a folder"),
        (("abc", "a", tmp_path / "file" / "a.abc"), "is not a folder"),
    ]
    for args, message in cases:
        with pytest.raises(ClothcapError, match=message):
            ex.check_export_options(*args)
    assert ex.check_export_options("Alembic", "take 1", tmp_path / "x.abc") == ("abc", "take 1")
