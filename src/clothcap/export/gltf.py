"""glTF export: one binary ``.glb`` whose mesh has a morph target per frame.

Read back with ``read_gltf``, which evaluates each frame as a player does.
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
    check_texture,
    check_uvs,
    from_y_up,
    indexed_uvs,
    png_bytes,
    to_y_up,
)
from clothcap.export.options import check_suffix
from clothcap.io.atomic import write_bytes_atomic

__all__ = ["GLTF_MAX_FRAMES", "export_gltf", "read_gltf"]

#: Default frame limit of the glTF export: one morph target per frame.
GLTF_MAX_FRAMES = 300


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

    Raises
    ------
    ClothcapError
        When the clip has more frames than the glTF export's limit (one morph target per frame).
    """
    path = check_suffix(path, "glb")
    v, f, fps, flags, name, start = check_clip(vertices, faces, fps, flags, name, start_frame)
    uvs, texture = check_uvs(uvs, len(f)), check_texture(texture, uvs)
    if v.shape[0] > max_frames:
        raise ClothcapError(
            f"{path}: {v.shape[0]} frames exceed the glTF export's limit of {max_frames} "
            "(one morph target per frame); export a shorter clip, or use usd, abc or pc2"
        )
    import pygltflib as gl  # heavy: loaded only for this format

    y_up = to_y_up(v)
    vertex_ids = texcoords = None
    if uvs is not None:
        values, corner_ids = indexed_uvs(uvs)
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
        images = [gl.Image(bufferView=add_view(png_bytes(texture)), mimeType="image/png")]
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
    import pygltflib as gl  # heavy: loaded only for this format

    acc = gltf.accessors[index]
    view = gltf.bufferViews[acc.bufferView]
    dtype = {gl.FLOAT: "<f4", gl.UNSIGNED_INT: "<u4", gl.UNSIGNED_BYTE: "u1"}[acc.componentType]
    width = {"SCALAR": 1, "VEC2": 2, "VEC3": 3}[acc.type]
    if view.byteStride not in (None, np.dtype(dtype).itemsize * width):
        raise ClothcapError("interleaved glTF buffer views are not supported")
    offset = (view.byteOffset or 0) + (acc.byteOffset or 0)
    arr = np.frombuffer(blob, dtype, acc.count * width, offset)
    return arr.reshape(acc.count, width) if width > 1 else arr


def read_gltf(path: str | os.PathLike) -> ExportedSequence:
    """Read a ``.glb`` written by ``export_gltf``; each frame is evaluated at its sampler key.

    Parameters
    ----------
    path : the ``.glb`` file

    Returns
    -------
    ExportedSequence: frame t's vertices are ``base + weights[t] @ targets`` in float32, as a
    player computes them, converted back to z up; split seam vertices are merged back into
    clothcap vertices and ``uvs`` (per face corner, v up) come from ``TEXCOORD_0``

    Raises
    ------
    ClothcapError
        Naming the file when it is missing, not a readable .glb, or holds no mesh with a binary
        buffer.
    """
    path = Path(path)
    if not path.is_file():
        raise ClothcapError(f"{path}: no such glTF file")
    import pygltflib as gl  # heavy: loaded only for this format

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
    return ExportedSequence(from_y_up(y_up), faces, frames, times, fps, flags, uvs)
