"""Open every export of a capture in Blender (``bpy`` as a Python module) and compare it with
``mesh/meshes.npz``: vertex positions at every frame, UVs, flags and the frame range.

    python tools/blender_check.py CAPTURE [--bpy-python PY] [--name NAME] [--render PNG]

CAPTURE must be meshed (``clothcap mesh``). The exports are written to a temporary folder
(``--keep DIR`` keeps them) with ``clothcap.stages.export.export_capture``; then this same file
runs under the ``bpy`` interpreter (``--inner``), which needs only bpy and NumPy:

- USD (``wm.usd_import``), Alembic (``wm.alembic_import``), glTF (``import_scene.gltf``, the
  scene's fps set to the capture's first, as Blender maps key time t to frame t * fps), the
  OBJ sequence (``wm.obj_import`` of every frame, up axis Z), and PC2 and MDD through a Mesh
  Cache modifier on frame 0's OBJ;
- each frame is evaluated (``frame_set`` and the evaluated depsgraph mesh) and its world
  positions compared with meshes.npz (skipped frames held, as the export holds them);
- UVs per face corner against ``clothcap.pattern.texture``'s; flags (USD: the ``flags``
  point attribute; Alembic: the ``flags_rgb`` colour attribute) against the mesh file's.

It prints a Markdown table (docs/formats.md quotes it) and, with ``--json``, the numbers.
``--render PNG`` renders frame 0 of the USD import with its texture (Cycles, CPU).

The bpy interpreter: ``--bpy-python``, else ``$CLOTHCAP_BPY_PYTHON``, else ``.venv-blender``
beside the repository's ``.venv``. Make one with Python 3.13 (bpy 5.2.3 is built for 3.13
only)::

    /root/.pyenv/versions/3.13.0/bin/python3 -m venv .venv-blender
    .venv-blender/bin/pip install bpy==5.2.3 numpy
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
#: Formats in the table's order, with the Blender importer used for each.
IMPORTERS = {
    "usd": "wm.usd_import",
    "abc": "wm.alembic_import",
    "glb": "import_scene.gltf",
    "obj": "wm.obj_import (per frame)",
    "pc2": "Mesh Cache modifier (PC2) on frame 0's OBJ",
    "mdd": "Mesh Cache modifier (MDD) on frame 0's OBJ",
}


def find_bpy_python(explicit: str | None = None) -> Path | None:
    """The interpreter with ``bpy``: explicit, ``$CLOTHCAP_BPY_PYTHON``, or a .venv-blender.

    Parameters
    ----------
    explicit : a path given on the command line, or None

    Returns
    -------
    Path of an existing interpreter, or None
    """
    candidates = [explicit, os.environ.get("CLOTHCAP_BPY_PYTHON")]
    # beside the repository's .venv, and beside the running interpreter's venv
    candidates += [str(REPO / ".venv-blender/bin/python")]
    candidates += [str(Path(sys.prefix).parent / ".venv-blender/bin/python")]
    for c in candidates:
        if c and Path(c).is_file():
            return Path(c)
    return None


# --------------------------------------------------------------------------- outer (clothcap)
def export_all(capture_root: Path, out_dir: Path, name: str) -> dict:
    """Export every format into ``out_dir`` and write the reference arrays; returns the job."""
    from clothcap.export import default_export_path
    from clothcap.mesh import load_mesh_sequence
    from clothcap.pattern.texture import pattern_texture
    from clothcap.stages.export import export_capture, export_flags
    from clothcap.stages.export import hold_previous as _hold_previous
    from clothcap.store.capture import open_capture
    from clothcap.store.layout import mesh_path

    cap = open_capture(capture_root, check_footage=False)
    paths = {}
    for fmt in IMPORTERS:
        paths[fmt] = str(export_capture(cap, fmt, default_export_path(out_dir, fmt, name)))
    seq = load_mesh_sequence(mesh_path(cap.root))
    vertices = seq.vertices
    if np.isnan(vertices).any():
        vertices = _hold_previous(vertices)
    reference = out_dir / "reference.npz"
    np.savez(
        reference,
        vertices=vertices.astype(np.float32),
        faces=seq.faces,
        face_uvs=pattern_texture(cap.pattern).face_uvs.astype(np.float32),
        flags=export_flags(seq),
    )
    return {
        "paths": paths,
        "reference": str(reference),
        "first_frame": cap.info.first_frame,
        "fps": cap.info.fps,
    }


def table(rows: list[dict]) -> str:
    """The Markdown table of the inner run's results."""
    lines = [
        "| format | Blender importer | frames | max \\|Δ position\\| (m) | max \\|Δ UV\\| "
        "| flags | Blender frame range |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in rows:
        uv = "—" if r["uv_error"] is None else f"{r['uv_error']:.1e}"
        lines.append(
            f"| {r['format']} | {IMPORTERS[r['format']]} | {r['frames']} "
            f"| {r['position_error']:.1e} | {uv} | {r['flags']} | {r['frame_range']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("capture", type=Path)
    parser.add_argument("--bpy-python", default=None)
    parser.add_argument("--name", default="take 1", help="export name (default: 'take 1')")
    parser.add_argument("--keep", type=Path, default=None, help="write the exports here")
    parser.add_argument("--render", type=Path, default=None, help="render frame 0 to this PNG")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args(argv)
    python = find_bpy_python(args.bpy_python)
    if python is None:
        print("blender_check: no bpy interpreter (see --bpy-python)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        out_dir = args.keep or Path(tmp)
        out_dir.mkdir(parents=True, exist_ok=True)
        job = export_all(args.capture, out_dir, args.name)
        if args.render is not None:
            job["render"] = str(args.render.resolve())
        job_file = out_dir / "job.json"
        job_file.write_text(json.dumps(job))
        proc = subprocess.run(
            [str(python), __file__, "--inner", str(job_file)],
            capture_output=True,
            text=True,
        )
        results = [
            json.loads(line[len("RESULT ") :])
            for line in proc.stdout.splitlines()
            if line.startswith("RESULT ")
        ]
        if proc.returncode != 0 or len(results) != len(IMPORTERS):
            print(proc.stdout[-4000:], proc.stderr[-4000:], sep="\n", file=sys.stderr)
            print("blender_check: the Blender run failed", file=sys.stderr)
            return 1
    print(json.dumps(results, indent=1) if args.json else table(results))
    return 0


# --------------------------------------------------------------------------- inner (bpy)
def _glb_vertex_ids(path: str) -> np.ndarray | None:
    """The clothcap vertex of each glTF vertex (``mesh.extras.clothcap.vertex_ids_accessor``)."""
    data = Path(path).read_bytes()
    json_len = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20 : 20 + json_len])
    bin_offset = 20 + json_len + 8
    extras = (doc["meshes"][0].get("extras") or {}).get("clothcap", {})
    if "vertex_ids_accessor" not in extras:
        return None
    acc = doc["accessors"][extras["vertex_ids_accessor"]]
    view = doc["bufferViews"][acc["bufferView"]]
    offset = bin_offset + view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.frombuffer(data, "<u4", acc["count"], offset).astype(np.int64)


def _inner(job_file: str) -> None:
    import bpy

    job = json.loads(Path(job_file).read_text())
    ref = np.load(job["reference"])
    truth, faces, face_uvs, flags = ref["vertices"], ref["faces"], ref["face_uvs"], ref["flags"]
    first, fps = int(job["first_frame"]), float(job["fps"])
    n_frames = len(truth)
    frames = range(first, first + n_frames)

    def fresh():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        scene.render.fps, scene.render.fps_base = round(fps), round(fps) / fps

    def mesh_object():
        (obj,) = [o for o in bpy.context.scene.objects if o.type == "MESH"]
        return obj

    def evaluated(obj, frame):
        bpy.context.scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        me = obj.evaluated_get(depsgraph).to_mesh()
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        m = np.array(obj.matrix_world, dtype=np.float64)
        co = (co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
        return me, co

    def corners(me):
        loops = np.empty(len(me.loops), np.int64)
        me.loops.foreach_get("vertex_index", loops)
        return loops.reshape(-1, 3)

    def uv_error(me, vertex_ids):
        """Max |UV - pattern UV| per face corner, faces matched by their vertices."""
        if not me.uv_layers:
            return None
        uv = np.empty(len(me.loops) * 2, np.float32)
        me.uv_layers.active.data.foreach_get("uv", uv)
        uv = uv.reshape(-1, 3, 2)
        c = vertex_ids[corners(me)]  # (F, 3) clothcap vertex of each Blender corner
        if not np.array_equal(np.sort(c, axis=1), np.sort(faces, axis=1)):
            return float("inf")
        # corner k of Blender face f is the clothcap corner where faces[f] == c[f, k]
        match = np.argmax(faces[:, None, :] == c[:, :, None], axis=2)
        expected = np.take_along_axis(face_uvs, match[..., None], axis=1)
        return float(np.abs(uv - expected).max())

    def point_flags(me, vertex_ids):
        if "flags" in me.attributes:
            values = np.empty(len(me.vertices), np.int32)
            me.attributes["flags"].data.foreach_get("value", values)
            out = np.zeros(len(truth[0]), np.int64)
            out[vertex_ids] = values
            return out
        if "flags_rgb" in me.attributes:
            attr = me.attributes["flags_rgb"]
            rgba = np.empty(len(attr.data) * 4, np.float32)
            attr.data.foreach_get("color", rgba)
            rgb = np.rint(rgba.reshape(-1, 4)[:, :3]).astype(np.int64)
            code = np.where(rgb.any(axis=1), np.argmax(rgb, axis=1) + 1, 0)
            out = np.zeros(len(truth[0]), np.int64)
            if attr.domain == "CORNER":
                out[vertex_ids[corners(me).ravel()]] = code
            else:
                out[vertex_ids] = code
            return out
        return None

    def check(fmt, objects_at, vertex_ids=None, frame_range=None):
        """objects_at(frame) -> Blender object showing that frame."""
        pos_err, uv_err, flag_state = 0.0, None, "—"
        flag_ok = True
        for i, frame in enumerate(frames):
            obj = objects_at(frame)
            me, co = evaluated(obj, frame)
            ids = np.arange(len(co)) if vertex_ids is None else vertex_ids
            merged = np.full_like(truth[i], np.nan)
            merged[ids] = co
            pos_err = max(pos_err, float(np.abs(merged - truth[i]).max()))
            if i == 0:
                uv_err = uv_error(me, ids)
            got = point_flags(me, ids)
            if got is not None:
                flag_state = "equal"
                flag_ok &= bool(np.array_equal(got, flags[i]))
            obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh_clear()
        if flag_state == "equal" and not flag_ok:
            flag_state = "DIFFER"
        scene = bpy.context.scene
        row = {
            "format": fmt,
            "frames": n_frames,
            "position_error": pos_err,
            "uv_error": uv_err,
            "flags": flag_state,
            "frame_range": frame_range or f"scene {scene.frame_start}-{scene.frame_end}",
        }
        print("RESULT " + json.dumps(row), flush=True)

    paths = job["paths"]
    # USD
    fresh()
    bpy.ops.wm.usd_import(filepath=paths["usd"])
    usd = mesh_object()
    check("usd", lambda f: usd)
    if "render" in job:
        _render(bpy, usd, truth[0], job["render"])
    # Alembic
    fresh()
    bpy.ops.wm.alembic_import(filepath=paths["abc"])
    abc = mesh_object()
    check("abc", lambda f: abc)
    # glTF: its keys are times; Blender puts key t at frame t * scene fps
    fresh()
    bpy.ops.import_scene.gltf(filepath=paths["glb"])
    glb = mesh_object()
    action = glb.data.shape_keys.animation_data.action if glb.data.shape_keys else None
    span = "—" if action is None else "{:g}-{:g}".format(*action.frame_range)
    scene = bpy.context.scene
    check(
        "glb",
        lambda f: glb,
        _glb_vertex_ids(paths["glb"]),
        f"action {span} (scene stays {scene.frame_start}-{scene.frame_end})",
    )
    # OBJ sequence: one import per frame
    obj_files = sorted(Path(paths["obj"]).glob("*.obj"))
    fresh()
    for p in obj_files:
        bpy.ops.wm.obj_import(filepath=str(p), up_axis="Z", forward_axis="Y")
    objs = sorted((o for o in bpy.context.scene.objects if o.type == "MESH"), key=lambda o: o.name)
    by_frame = dict(zip(frames, objs, strict=True))
    check("obj", by_frame.__getitem__, frame_range=f"{len(obj_files)} files")
    # PC2 / MDD on frame 0's OBJ
    for fmt in ("pc2", "mdd"):
        fresh()
        bpy.ops.wm.obj_import(filepath=str(obj_files[0]), up_axis="Z", forward_axis="Y")
        base = mesh_object()
        mod = base.modifiers.new("cache", "MESH_CACHE")
        mod.cache_format = fmt.upper()
        mod.filepath = paths[fmt]
        mod.time_mode = "FRAME"
        mod.play_mode = "SCENE"
        mod.frame_start = first
        check(fmt, lambda f, b=base: b, frame_range=f"modifier from frame {first}")


def _render(bpy, obj, vertices, png: str) -> None:
    """Frame 0 of ``obj`` with its material, Cycles on the CPU, camera facing the cloth."""
    import mathutils

    scene = bpy.context.scene
    scene.frame_set(scene.frame_start)
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    centre, size = (lo + hi) / 2, float(np.linalg.norm(hi - lo))
    cam_data = bpy.data.cameras.new("camera")
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    cam.location = mathutils.Vector(centre) + mathutils.Vector((0.0, -1.2 * size, 0.9 * size))
    direction = mathutils.Vector(centre) - cam.location
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = cam.rotation_euler
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("world")
    world.color = (0.6, 0.6, 0.6)
    scene.world = world
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 16
    scene.render.resolution_x, scene.render.resolution_y = 640, 480
    scene.render.filepath = png
    bpy.ops.render.render(write_still=True)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--inner":
        _inner(sys.argv[2])
    else:
        sys.exit(main())
