"""The pants studio scene (paper section 6.1, figure 8): pants on legs driven by mocap.

A short capture (4 frames, 8 cameras at 640x480) is simulated, rendered and cached once under
.cache/tests/, keyed by its parameters and by the source of the synth package.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

import clothcap.synth.pants as pants_module
from clothcap.correspond.iterate import CorrespondParams
from clothcap.io.capture import open_capture
from clothcap.pattern import new_pattern
from clothcap.retarget.basis import load_skeleton, to_root_frame
from clothcap.retarget.bvh import read_bvh
from clothcap.synth.cloth import ClothMotion, ObstacleTrack, penetration_depth
from clothcap.synth.pants import (
    PANTS_MARKER_EDGE_M,
    PANTS_SIZE_M,
    default_clip,
    make_pants_scene,
    pants_rest_shape,
    studio_motion,
)

ROOT = Path(__file__).resolve().parents[1]
CLIP = {"n_frames": 4, "n_cameras": 8, "seed": 3}

pytestmark = pytest.mark.slow


def _cached_capture(**params) -> Path:
    package = Path(pants_module.__file__).parent
    names = ("cloth.py", "pants.py", "render.py", "rig.py", "scenes.py")
    src = b"".join((package / n).read_bytes() for n in names)
    key = hashlib.sha256(json.dumps(params, sort_keys=True).encode() + src).hexdigest()[:16]
    out = ROOT / ".cache" / "tests" / f"pants-{key}"
    if not (out / "truth" / "skeleton.npz").exists():
        tmp = out.with_name(out.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        make_pants_scene(tmp, progress=False, workers=2, **params)
        shutil.rmtree(out, ignore_errors=True)
        tmp.rename(out)
    return out


@pytest.fixture(scope="module")
def studio():
    root = _cached_capture(**CLIP)
    cap = open_capture(root)
    with np.load(root / "truth" / "markers.npz") as z:
        vertices = z["vertices"]
    with np.load(root / "truth" / "visibility.npz") as z:
        visible = z["visible_fraction"]
        expected = z["expected_pixels"]
    skeleton, frames = load_skeleton(root / "truth" / "skeleton.npz")
    return cap, vertices, visible, expected, skeleton, frames


def _edges(faces):
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def _waist_ring(garment) -> np.ndarray:
    waist = garment.face_panel == garment.panel_names.index("waist")
    top = garment.face_uv[waist][:, :, 1].max()
    return np.unique(garment.faces[waist][np.abs(garment.face_uv[waist][:, :, 1] - top) < 1e-9])


def test_pants_studio_has_about_3000_markers_and_8_cameras_at_640x480(studio):
    cap = studio[0]
    # Paper 6.1: 3060 markers, 8 cameras at 640x480.
    assert 2900 <= cap.pattern.n_markers <= 3200
    assert len(cap.calibration) == 8
    assert all(cam.size == (640, 480) for cam in cap.calibration)


def test_relaxed_rest_shape_has_the_flat_panels_edge_lengths():
    g = new_pattern("pants", marker_edge_m=PANTS_MARKER_EDGE_M, **PANTS_SIZE_M).garment
    e = _edges(g.faces)

    def strain(x):
        return np.linalg.norm(x[e[:, 0]] - x[e[:, 1]], axis=1) / g.marker_edge_m - 1

    rough, relaxed = strain(g.rest_vertices), strain(pants_rest_shape(g))
    assert np.abs(rough).max() > 0.5  # the template's layout near the crotch
    assert np.percentile(np.abs(relaxed), 99) < 0.02 and np.abs(relaxed).max() < 0.06


def test_truth_records_the_skeleton_joint_positions_per_frame(studio):
    cap, vertices, _, _, skeleton, frames = studio
    np.testing.assert_array_equal(frames, np.arange(cap.info.n_frames))
    motion = studio_motion(read_bvh(default_clip()), cap.info.n_frames, cap.info.fps)
    np.testing.assert_allclose(skeleton.positions, motion.positions, atol=1e-12)
    np.testing.assert_allclose(skeleton.root_rotation, motion.root_rotation, atol=1e-12)
    # In place: the pelvis stays above where it starts.
    travel = skeleton.positions[:, 0, :2] - skeleton.positions[0, 0, :2]
    np.testing.assert_allclose(travel, 0.0, atol=1e-12)


def test_waist_is_attached_to_the_pelvis(studio):
    cap, vertices, _, _, skeleton, _ = studio
    ring = _waist_ring(cap.pattern.garment)
    local = to_root_frame(vertices[:, ring], skeleton.positions[:, 0], skeleton.root_rotation)
    drift = np.linalg.norm(local - local[:1], axis=2)
    assert drift.max() < 0.01
    # The pelvis really moves (and turns) over the clip, so the test is not vacuous.
    assert np.linalg.norm(vertices[:, ring] - vertices[:1, ring], axis=2).max() > 0.01


def test_pants_neither_sink_into_the_legs_nor_overstretch(studio):
    cap, vertices, _, _, _, _ = studio
    with np.load(cap.root / "truth" / "obstacles.npz") as z:
        names = sorted({k.rsplit("_", 1)[0] for k in z.files})
        obstacles = tuple(
            ObstacleTrack(n, z[f"{n}_faces"], z[f"{n}_vertices"], (0.5, 0.5, 0.5)) for n in names
        )
    assert set(names) == {"hips", "shin_l", "shin_r", "thigh_l", "thigh_r"}
    depth = penetration_depth(ClothMotion(vertices, obstacles, cap.info.fps, 0.0))
    assert depth.max() < 0.006  # the cloth's collision radius plus contact softness
    g = cap.pattern.garment
    e = _edges(g.faces)
    stretch = np.linalg.norm(vertices[:, e[:, 0]] - vertices[:, e[:, 1]], axis=2) / g.marker_edge_m
    # Within the correspondence's strain constraint everywhere, and nearly flat mostly.
    assert stretch.max() - 1 < CorrespondParams().max_strain
    assert np.percentile(stretch - 1, 99) < 0.08


def test_legs_hide_each_others_inner_sides(studio):
    cap, _, visible, expected, _, _ = studio
    g = cap.pattern.garment
    n = int(round(g.panel_period_m[0] / g.marker_edge_m))
    k = max(1, n // 4)  # the crotch seam sews the first k edges of each leg's top ring
    inner_angle = np.pi * k / n
    angle = 2 * np.pi * g.face_uv.mean(axis=1)[:, 0] / g.panel_period_m[g.face_panel]
    off = np.abs(np.angle(np.exp(1j * (angle - inner_angle))))
    legs = g.face_panel < 2
    facing = expected > 0  # (T, C, M): the marker faces the camera, in view
    hidden = []
    for lo in (0, 45, 90, 135):  # sectors of each leg, from the crotch side round to the outside
        sel = legs & (off >= np.radians(lo)) & (off < np.radians(lo + 45))
        hidden.append(float((visible[:, :, sel] < 0.5)[facing[:, :, sel]].mean()))
    # Figure 8: the nearer a marker is to the other leg, the more often that leg hides it
    # (a facing marker less than half visible); folds hide some markers on every side.
    assert all(a > b for a, b in zip(hidden, hidden[1:], strict=False))
    assert hidden[0] > 1.5 * hidden[-1]


def test_scene_rejects_other_templates():
    from clothcap.errors import ClothcapError
    from clothcap.synth.pants import simulate_pants

    motion = studio_motion(read_bvh(default_clip()), 2, 24.0)
    sheet = new_pattern("sheet")
    with pytest.raises(ClothcapError, match="pants pattern"):
        simulate_pants(sheet, motion)
    pants = new_pattern("pants", marker_edge_m=0.05)
    with pytest.raises(ClothcapError, match="fps"):
        simulate_pants(pants, dataclasses.replace(motion, fps=30.0))
    with pytest.raises(ClothcapError, match="timestep"):
        simulate_pants(pants, motion, timestep=0.01)
