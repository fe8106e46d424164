"""The real camera's light against a path-traced reference (issue 16 part 1, docs/studio.md).

Renders one frame of a synthetic capture's scene (its cloth, print and props from truth/)
from one camera, undistorted, three ways, all linear and noiseless:

- Mitsuba 3 (``scalar_rgb``, path tracing, ``--spp`` samples, full global illumination):
  the point lights as spheres of ``REAL_LIGHT``'s radius, the ambient light as a uniform sky;
  the cloth's printed triangles and white gaps as separate faces, two-sided;
- the Embree renderer with the real camera's light (``REAL_LIGHT``: area-light samples,
  one bounce of indirect light gathered at the vertices);
- the Embree renderer with the clean studio's light (direct light plus uniform ambient).

(the Embree renderer's pixel value is albedo x irradiance, pi times a diffuse surface's
radiance, so Mitsuba's image is scaled by pi) and reports, over the markers visible in at
least 12 pixels, the mean colour of each marker's pixels: its error against Mitsuba
(relative RGB error, colour-plane distance), the mean and the sigma, and Mitsuba's render
time. Needs ``pip install mitsuba`` (not a
dependency of clothcap). Run:

    python benchmarks/mitsuba_reference.py CAPTURE --frame 0 --camera cam0 --spp 64
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import cv2
import mitsuba as mi
import numpy as np

from clothcap.camera.model import look_at
from clothcap.pattern.colour import linear_to_srgb, rgb_to_plane, srgb_to_linear
from clothcap.store.capture import open_capture
from clothcap.synth.render import (
    PointLight,
    RenderOptions,
    SceneGeometry,
    Surface,
    printed_cloth,
    render_view,
)
from clothcap.synth.studio import REAL_LIGHT, studio_lights


def _split_print(cloth):
    """The cloth as Mitsuba faces: each marker's printed inner triangle and its gap ring."""
    b = cloth.printed_barycentric_min
    p = cloth.vertices[cloth.faces]  # (M, 3, 3)
    w = np.array([[1 - 2 * b, b, b], [b, 1 - 2 * b, b], [b, b, 1 - 2 * b]])
    inner = np.einsum("ij,mjk->mik", w, p)
    verts, faces, colour = [], [], []
    for m in range(len(p)):
        base = len(verts)
        verts += list(p[m]) + list(inner[m])
        faces.append([base + 3, base + 4, base + 5])
        colour.append(cloth.printed_albedo[m])
        for k in range(3):
            a, c = k, (k + 1) % 3
            faces += [[base + a, base + c, base + 3 + c], [base + a, base + 3 + c, base + 3 + a]]
            colour += [cloth.fabric_albedo, cloth.fabric_albedo]
    return np.array(verts), np.array(faces), np.array(colour)


def _mitsuba_scene(geometry, studio, camera, spp):
    w, h = camera.size
    fov = np.rad2deg(2 * np.arctan(0.5 * w / camera.matrix[0, 0]))
    R, c = camera.R, camera.centre
    scene = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 8},
        "sensor": {
            "type": "perspective",
            "fov": float(fov),
            "fov_axis": "x",
            "to_world": mi.ScalarTransform4f().look_at(
                origin=c.tolist(), target=(c + R[2]).tolist(), up=(-R[1]).tolist()
            ),
            "film": {"type": "hdrfilm", "width": w, "height": h, "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": spp},
        },
        "sky": {
            "type": "constant",
            "radiance": {"type": "rgb", "value": (studio.ambient / np.pi).tolist()},
        },
    }
    r = studio.light_radius_m
    for i, light in enumerate(studio.lights):
        assert isinstance(light, PointLight)
        scene[f"light{i}"] = {
            "type": "sphere",
            "center": np.asarray(light.position_m).tolist(),
            "radius": r,
            "emitter": {
                "type": "area",
                "radiance": {"type": "rgb", "value": (light.intensity / (np.pi * r * r)).tolist()},
            },
        }
    v, f, colour = _split_print(geometry.cloth)
    fabric = {
        "type": "diffuse",
        "reflectance": {"type": "rgb", "value": geometry.cloth.fabric_albedo.tolist()},
    }
    front = {"type": "diffuse", "reflectance": {"type": "mesh_attribute", "name": "face_color"}}
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({"type": "twosided", "front": front, "back": fabric})
    mesh = mi.Mesh("cloth", len(v), len(f), props=props)
    params = mi.traverse(mesh)
    params["vertex_positions"] = v.astype(np.float32).ravel()
    params["faces"] = f.astype(np.uint32).ravel()
    params.update()
    mesh.add_attribute("face_color", 3, colour.astype(np.float32).ravel())
    scene["cloth"] = mesh
    for s in geometry.surfaces:
        grey = {"type": "rgb", "value": np.asarray(s.rgb).tolist()}
        sp = mi.Properties()
        sp["bsdf"] = mi.load_dict(
            {"type": "twosided", "material": {"type": "diffuse", "reflectance": grey}}
        )
        m = mi.Mesh(s.name, len(s.vertices), len(s.faces), props=sp)
        p = mi.traverse(m)
        p["vertex_positions"] = np.asarray(s.vertices, np.float32).ravel()
        p["faces"] = np.asarray(s.faces, np.uint32).ravel()
        p.update()
        scene[s.name] = m
    if geometry.floor_z is not None:
        a = studio.floor_half_size_m
        scene["floor"] = {
            "type": "rectangle",
            "to_world": mi.ScalarTransform4f().translate([0, 0, geometry.floor_z]).scale([a, a, 1]),
            "bsdf": {
                "type": "twosided",
                "material": {
                    "type": "diffuse",
                    "reflectance": {"type": "rgb", "value": studio.floor_rgb.tolist()},
                },
            },
        }
    return mi.load_dict(scene)


def _marker_means(linear, ids, keep):
    sel = ids >= 0
    n = ids.max() + 1
    counts = np.bincount(ids[sel], minlength=n)
    sums = np.stack([np.bincount(ids[sel], linear[..., k][sel], n) for k in range(3)], axis=1)
    return sums[keep] / counts[keep, None]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("capture", type=Path)
    parser.add_argument("--frame", type=int, default=0)
    parser.add_argument("--camera", default="cam0")
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--save", type=Path, help="write the three renders side by side here")
    args = parser.parse_args()
    mi.set_variant("scalar_rgb")
    cap = open_capture(args.capture)
    index = args.frame - cap.info.first_frame
    with np.load(args.capture / "truth" / "markers.npz") as f:
        vertices = f["vertices"][index]
    surfaces = []
    with np.load(args.capture / "truth" / "obstacles.npz") as f:
        for name in sorted({k.rsplit("_", 1)[0] for k in f.files}):
            surfaces.append(
                Surface(name, f[f"{name}_vertices"][index], f[f"{name}_faces"], np.full(3, 0.5))
            )
    synthetic = cap.info.extra["synthetic"]
    floor = synthetic.get("floor_z", "none")
    cloth = printed_cloth(cap.pattern, vertices, fabric=None, print_seed=int(synthetic["seed"]))
    geometry = SceneGeometry(cloth, tuple(surfaces), None if floor == "none" else float(floor))
    base = studio_lights(vertices.mean(axis=0) * 0 + (vertices.min(0) + vertices.max(0)) / 2)
    real = dataclasses.replace(base, **REAL_LIGHT)
    calib = cap.cameras[args.camera]
    w, h = (int(v) for v in args.size.split("x"))
    eye = calib.centre
    camera = look_at("ref", eye, eye + calib.R[2], size=(w, h), fov_x_deg=50.0)
    options = RenderOptions(supersample=2, noise_sigma=0.0, full_well=0.0)
    ids = render_view(camera, geometry, real, options).marker_ids
    counts = np.bincount(ids[ids >= 0], minlength=cap.pattern.n_markers)
    keep = np.flatnonzero(counts >= 12)
    start, cpu = time.perf_counter(), time.process_time()
    image = np.array(mi.render(_mitsuba_scene(geometry, real, camera, args.spp)))[..., :3]
    # The Embree renderer's pixel value is albedo x irradiance (a diffuse surface's radiance
    # times pi), Mitsuba's the radiance: put them on one scale.
    image = image * np.pi
    seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
    ref = _marker_means(image, ids, keep)
    out = {
        "markers": int(len(keep)),
        "mitsuba_seconds": round(seconds, 1),
        "mitsuba_cpu_seconds": round(cpu, 1),
        "spp": args.spp,
        "size": [w, h],
    }
    shown = [np.round(linear_to_srgb(np.clip(image, 0, 1)) * 255).astype(np.uint8)]
    for name, studio in (("real_light", real), ("clean_light", base)):
        img = render_view(camera, geometry, studio, options).image
        shown.append(img)
        ours = _marker_means(srgb_to_linear(img / 255.0), ids, keep)
        rel = np.linalg.norm(ours - ref, axis=1) / np.linalg.norm(ref, axis=1)
        plane = np.linalg.norm(
            rgb_to_plane(ours, encoded=False) - rgb_to_plane(ref, encoded=False), axis=1
        )
        ratio = ours.sum(axis=1) / ref.sum(axis=1)
        out[name] = {
            "relative_rgb_error_mean": round(float(rel.mean()), 4),
            "relative_rgb_error_sigma": round(float(rel.std()), 4),
            "plane_error_mean": round(float(plane.mean()), 4),
            "plane_error_sigma": round(float(plane.std()), 4),
            "brightness_ratio_mean": round(float(ratio.mean()), 4),
            "brightness_ratio_sigma": round(float(ratio.std()), 4),
        }
    if args.save is not None:
        cv2.imwrite(str(args.save), cv2.cvtColor(np.hstack(shown), cv2.COLOR_RGB2BGR))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
