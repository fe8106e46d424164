"""The pants studio scene (paper section 6.1, figure 8): pants on legs driven by mocap.

A short capture (4 frames, 8 cameras at 640x480) is simulated, rendered and cached once under
.cache/tests/, keyed by its parameters and by the source of the synth package; its simulation
is kept in .cache/tests/pants-sim/ for the CLI test to reuse.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

import clothcap.synth.cloth as cloth_module
import clothcap.synth.pants as pants_module
from clothcap.cli import main
from clothcap.correspond.iterate import CorrespondParams
from clothcap.pattern import new_pattern
from clothcap.retarget.basis import load_skeleton, to_root_frame
from clothcap.retarget.bvh import read_bvh
from clothcap.store.capture import open_capture
from clothcap.synth.cloth import ClothMotion, ObstacleTrack, penetration_depth
from clothcap.synth.pants import (
    PANTS_MARKER_EDGE_M,
    PANTS_MATERIAL,
    PANTS_SIZE_M,
    default_clip,
    floor_height,
    make_pants_scene,
    pants_rest_shape,
    simulated_pants,
    studio_motion,
)

ROOT = Path(__file__).resolve().parents[1]
CLIP = {"n_frames": 4, "n_cameras": 8, "seed": 3}
SIM_CACHE = ROOT / ".cache" / "tests" / "pants-sim"

pytestmark = pytest.mark.slow


def _cached_capture(**params) -> Path:
    package = Path(pants_module.__file__).parent
    names = ("cloth.py", "pants.py", "render.py", "rig.py", "scenes.py", "studio.py")
    src = b"".join((package / n).read_bytes() for n in names)
    key = hashlib.sha256(json.dumps(params, sort_keys=True).encode() + src).hexdigest()[:16]
    out = ROOT / ".cache" / "tests" / f"pants-{key}"
    if not (out / "truth" / "skeleton.npz").exists():
        tmp = out.with_name(out.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        make_pants_scene(tmp, progress=False, workers=2, cache_dir=SIM_CACHE, **params)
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


@pytest.fixture(scope="module")
def clip():
    """The studio clip simulated (120 frames: steps, kicks, a kneel), cached in .cache/pants/
    and shared with the retargeting tests."""
    return simulated_pants(ROOT / ".cache" / "pants")


#: How deep a cloth vertex (the centre of the cloth's collision sphere) may lie below the
#: floor: the cloth's collision radius. The simulation is chaotic (floating point changes the
#: trajectory), so the bound must hold on every trajectory: over perturbed runs of the studio
#: clip (benchmarks/penetration.py) at most 0.15 mm below the floor (1.0 mm before the kicks'
#: substeps); before the floor made room under the kneeling knee (and the contacts had the
#: cloth's stiffness), 1.6-9.1 mm below it.
MAX_FLOOR_DEPTH_M = PANTS_MATERIAL.radius_m
#: How deep a vertex of the 4-frame capture may lie inside the legs (the convex meshes'
#: depth): half the collision radius. Perturbed runs of its simulation (benchmarks/
#: penetration.py --frames 4: seed3, seed3+jitter, seed3+step35): no vertex inside, the
#: nearest 2.2-2.6 mm off the exact capsules; before the kicks' substeps (the clip starts in
#: a fast step) and the stiffer contacts, 1.5-3.2 mm inside (6.2 mm before the contacts had the
#: cloth's stiffness, issue 14).
MAX_LEG_DEPTH_M = PANTS_MATERIAL.radius_m / 2
#: How deep a vertex may lie inside the legs (the exact capsules) over the 120-frame studio
#: clip, kicks included: half the collision radius. Perturbed runs (benchmarks/penetration.py
#: base, jitter, seed1, step35): at most 0.2 mm; before the frames' steps followed the body's
#: speed (``pants.body_substeps``), 10.7-16.7 mm in the kicks.
MAX_KICK_DEPTH_M = PANTS_MATERIAL.radius_m / 2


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
    assert len(cap.cameras) == 8
    assert all(cam.size == (640, 480) for cam in cap.cameras)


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
    depth = penetration_depth(ClothMotion(vertices, obstacles, cap.info.fps, None))
    assert depth.max() < MAX_LEG_DEPTH_M, depth
    g = cap.pattern.garment
    e = _edges(g.faces)
    stretch = np.linalg.norm(vertices[:, e[:, 0]] - vertices[:, e[:, 1]], axis=2) / g.marker_edge_m
    # Within the correspondence's strain constraint everywhere, and nearly flat mostly.
    assert stretch.max() - 1 < CorrespondParams().max_strain
    assert np.percentile(stretch - 1, 99) < 0.08


def test_hems_rest_on_the_floor_in_the_crouch_instead_of_passing_through_it(clip):
    _, cloth, motion = clip
    # The floor lies below z = 0 by as much as the kneeling knee needs to leave the cloth
    # under it room (two rest clearances of the cloth)...
    capsules = pants_module.leg_capsules(motion)
    lowest_body = min(np.minimum(a[:, 2], b[:, 2]).min() - r for a, b, r in capsules.values())
    assert cloth.floor_z == floor_height(capsules, PANTS_MATERIAL) < 0.0
    assert lowest_body - cloth.floor_z >= 4 * MAX_FLOOR_DEPTH_M
    lowest = cloth.vertices[:, :, 2].min(axis=1) - cloth.floor_z  # (T,) metres
    # ...the clip's crouch brings the hems down to the floor (without it, 74 mm through it)...
    assert lowest.min() < 0.01
    # ...which they rest on: at most the cloth's collision radius below it.
    assert lowest.min() > -MAX_FLOOR_DEPTH_M, lowest.min()


def _capsule_depth(points: np.ndarray, a: np.ndarray, b: np.ndarray, r: float) -> np.ndarray:
    """Depth (m, > 0 inside) of points (T, V, 3) in the exact capsules a-b (T, 3) of radius r."""
    d = b - a
    t = np.einsum("tvk,tk->tv", points - a[:, None], d) / np.einsum("tk,tk->t", d, d)[:, None]
    near = a[:, None] + np.clip(t, 0, 1)[..., None] * d[:, None]
    return r - np.linalg.norm(points - near, axis=2)


def test_pants_stay_out_of_the_legs_through_the_kicks(clip):
    _, cloth, motion = clip
    capsules = pants_module.leg_capsules(motion)
    depth = np.max([_capsule_depth(cloth.vertices, *c) for c in capsules.values()], axis=0)
    # The kicks are fast (the body's surface at up to 7.7 m/s: the clip's fastest frame takes
    # 107 steps), so the test sees the contacts where tunnelling would happen...
    steps = pants_module.body_substeps(capsules, 11)
    assert steps.max() > 5 * 11
    # ...and no cloth vertex (its collision sphere's centre) lies deeper inside a leg than
    # half the collision radius on any frame (before issue 14's substeps: 10-17 mm).
    assert depth.max() < MAX_KICK_DEPTH_M, depth.max(axis=1)


def test_a_fast_body_takes_steps_of_at_most_the_contact_margin():
    t = np.arange(3.0)[:, None]
    start = np.array([0.0, 0.0, 1.0]) + t * [0.0, 0.0, 0.0]
    still = {"thigh": (start, start - [0.0, 0.0, 0.4], 0.05)}
    np.testing.assert_array_equal(pants_module.body_substeps(still, 11), [11, 11])
    # Sliding 0.1 m a frame, then swinging a quarter turn about its top.
    end = start - [0.0, 0.0, 0.4]
    end[1] = start[1] + [0.0, 0.1, 0.1]
    start[1] += [0.0, 0.1, 0.0]
    end[2] = start[2] + [0.4, 0.1, 0.0]
    start[2] = start[1]
    moving = {"thigh": (start, end, 0.05)}
    sweep = [0.1, (0.4 + 0.05) * np.pi / 2]  # metres the surface moves in each frame
    expected = np.ceil(np.array(sweep) / pants_module.MAX_SWEEP_M)
    np.testing.assert_array_equal(pants_module.body_substeps(moving, 11), expected)
    assert pants_module.MAX_SWEEP_M == cloth_module.CONTACT_MARGIN_M


def test_floor_lies_two_cloth_clearances_below_a_body_that_comes_near_it():
    clearance = 2 * (PANTS_MATERIAL.radius_m + cloth_module.CONTACT_MARGIN_M)
    knee = np.array([[0.0, 0.0, 0.3], [0.0, 0.0, 0.04]])  # (T, 3): standing, then kneeling
    ankle = np.array([[0.0, 0.0, 0.1], [0.0, -0.4, 0.06]])
    kneeling = {"shin": (knee, ankle, 0.042), "thigh": (knee + [0, 0, 0.4], knee, 0.05)}
    assert floor_height(kneeling, PANTS_MATERIAL) == pytest.approx(0.04 - 0.05 - clearance)
    standing = {"shin": (knee[:1], ankle[:1], 0.042)}
    assert floor_height(standing, PANTS_MATERIAL) == 0.0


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


def test_synth_pants_cli_writes_a_capture_with_the_skeleton(studio, tmp_path):
    cap = studio[0]
    out = tmp_path / "pants"
    args = ["synth", "pants", "--out", str(out), "--n-frames", "4", "--cameras", "2"]
    args += ["--size", "160x120", "--seed", "3", "--supersample", "1", "--noise", "0"]
    result = CliRunner().invoke(main, [*args, "--sim-cache", str(SIM_CACHE)])
    assert result.exit_code == 0, result.output
    assert "pants, 4 frames x 2 cameras, 3096 markers" in result.output
    small = open_capture(out)
    assert [c.size for c in small.cameras] == [(160, 120)] * 2
    assert small.info.extra["synthetic"]["clip"] == "131_01.bvh"
    assert len(list((out / "footage" / "cam1").glob("*.png"))) == 4
    assert small.read_flat("cam0")  # the flat cloth, for ``pattern measure``
    # The same simulation (cached) as the 8-camera capture, and its skeleton.
    with (
        np.load(out / "truth" / "markers.npz") as a,
        np.load(cap.root / "truth" / "markers.npz") as b,
    ):
        np.testing.assert_array_equal(a["vertices"], b["vertices"])
    skeleton, frames = load_skeleton(out / "truth" / "skeleton.npz")
    np.testing.assert_array_equal(skeleton.positions, studio[4].positions)


def test_synth_cli_refuses_bad_pants_options(tmp_path):
    bvh = tmp_path / "arm.bvh"
    bvh.write_text(
        "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition "
        "Zrotation Xrotation Yrotation\n JOINT Chest\n {\n  OFFSET 0 5 0\n  CHANNELS 3 "
        "Zrotation Xrotation Yrotation\n  End Site\n  {\n   OFFSET 0 5 0\n  }\n }\n}\n"
        "MOTION\nFrames: 1\nFrame Time: 0.0083333\n0 17 0 0 0 0 0 0 0\n"
    )
    out = str(tmp_path / "out")
    cases = {
        ("pants", "--bvh", str(bvh)): "missing",
        ("pants", "--marker-edge", "0.02"): "marker edge is fixed",
        ("pants", "--unit", "furlong"): "unit 'furlong'",
        ("pants", "--size", "640by480"): "WxH",
        ("pants", "--size", "64x48", "--width", "64", "--height", "48"): "not both",
        ("drop", "--bvh", str(bvh)): "for the pants scene",
    }
    for args, message in cases.items():
        result = CliRunner().invoke(main, ["synth", *args, "--out", out, "--n-frames", "1"])
        assert result.exit_code == 2, (args, result.output)
        assert message in result.output, (args, result.output)
    assert not (tmp_path / "out" / "footage").exists()


def test_flat_shots_identify_every_panel_of_the_pants_with_true_ids(studio):
    """Reference colours (paper 3.2) need the flat pants measured panel by panel."""
    from clothcap.correspond.reference import identify_flat_markers
    from clothcap.detect import detect_frame

    cap = studio[0]
    g = cap.pattern.garment
    with np.load(cap.root / "truth" / "flat.npz") as z:
        truth_ids, shot_cams = z["ids"], z["cameras"]
    seen, wrong, total = [], 0, 0
    for cam in list(cap.cameras)[:2]:
        shots = np.flatnonzero(shot_cams == cam.name)
        for k, image in zip(shots, cap.read_flat(cam.name), strict=True):
            ids, colours = identify_flat_markers(cap.pattern, cam, image)
            det = detect_frame(image)
            px = np.round(det.centres).astype(int)
            blob_id = truth_ids[k][px[:, 1], px[:, 0]]
            colour_of = np.full((cap.pattern.n_markers, 2), np.nan)
            colour_of[blob_id[blob_id >= 0]] = det.colours[blob_id >= 0]
            ok = np.all(np.abs(colour_of[ids] - colours) < 1e-12, axis=1)
            wrong += int((~ok).sum())
            total += int((blob_id >= 0).sum())
            seen.append(ids[ok])
    # Every blob of a printed marker is identified, and none wrongly; two cameras' shots
    # cover every panel.
    assert wrong == 0
    assert sum(len(x) for x in seen) > 0.98 * total
    seen = np.unique(np.concatenate(seen))
    for panel in range(len(g.panel_names)):
        members = np.flatnonzero(g.face_panel == panel)
        assert np.isin(members, seen).mean() > 0.98, g.panel_names[panel]
    # The pants of another colour draw are not these: nothing is identified.
    other = new_pattern("pants", seed=4, marker_edge_m=PANTS_MARKER_EDGE_M, **PANTS_SIZE_M)
    cam = cap.cameras[0]
    assert all(len(identify_flat_markers(other, cam, im)[0]) == 0 for im in cap.read_flat(cam.name))


#: Frames of the 120-frame studio clip the visibility test renders: outside the every-10th
#: frames the rig's elevations were chosen on, one of them in the clip's deep crouch.
VISIBILITY_FRAMES = (45, 95)


@pytest.fixture(scope="module")
def studio_visibility():
    """Visible and unoccluded pixels (F, C, M) of the studio rig at ``VISIBILITY_FRAMES``.

    The rig is framed on the whole 120-frame simulation (cached in .cache/pants/, shared with
    the retargeting tests); the pixel counts are cached in .cache/tests/, keyed by the synth
    package's source.
    """
    from clothcap.synth.pants import pants_lights, pants_rig
    from clothcap.synth.render import (
        RenderOptions,
        SceneGeometry,
        Surface,
        marker_pixel_counts,
        printed_cloth,
        render_view,
        unoccluded_marker_pixels,
        view_rays,
    )
    from clothcap.synth.scenes import SCENES

    package = Path(pants_module.__file__).parent
    names = ("pants.py", "render.py", "scenes.py", "studio.py")
    src = b"".join((package / n).read_bytes() for n in names)
    key = hashlib.sha256(repr(VISIBILITY_FRAMES).encode() + src).hexdigest()[:16]
    path = ROOT / ".cache" / "tests" / f"pants-visibility-{key}.npz"
    pattern, cloth, _ = simulated_pants(ROOT / ".cache" / "pants")
    if not path.exists():
        cameras = pants_rig(SCENES["pants"], cloth, 0)
        points = cloth.vertices.reshape(-1, 3)
        studio = pants_lights((points.min(axis=0) + points.max(axis=0)) / 2)
        rays = [view_rays(cam, 1) for cam in cameras]
        visible, expected = [], []
        for t in VISIBILITY_FRAMES:
            geometry = SceneGeometry(
                printed_cloth(pattern, cloth.vertices[t]),
                tuple(
                    Surface(o.name, o.vertices[t], o.faces, np.array(o.rgb))
                    for o in cloth.obstacles
                ),
                cloth.floor_z,
            )
            options = RenderOptions(supersample=1)
            for cam, r in zip(cameras, rays, strict=True):
                ids = render_view(cam, geometry, studio, options, rays=r).marker_ids
                visible.append(marker_pixel_counts(ids, pattern.n_markers))
                expected.append(unoccluded_marker_pixels(cam, geometry.cloth, r))
        shape = (len(VISIBILITY_FRAMES), len(cameras), pattern.n_markers)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(
            path,
            visible=np.reshape(visible, shape),
            expected=np.reshape(expected, shape),
        )
    with np.load(path) as z:
        return pattern, z["visible"], z["expected"]


def test_studio_rig_sees_most_pants_markers_twice_at_a_detectable_size(studio_visibility):
    """Paper 6.1: 8 cameras at 640x480 recover 79% of the pants' markers; markers average
    56 pixels per image."""
    pattern, visible, expected = studio_visibility
    fraction = np.divide(visible, expected, out=np.zeros(visible.shape), where=expected > 0)
    seen = fraction >= 0.5  # (F, C, M): a camera sees at least half of the marker
    # Reconstruction needs two views: the ceiling of the recovered fraction. Frame 45 is in
    # the clip's deep crouch (59% here; the rig's every-10th frames: 57-94%, mean 79%).
    assert (seen.sum(axis=1) >= 2).mean() > 0.6
    # The detector keeps blobs of 20 pixels or more; the markers a camera sees cover about
    # twice that.
    assert np.median(visible[seen]) >= 30
