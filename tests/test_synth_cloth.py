"""Cloth simulation for the synthetic studio (MuJoCo flex): stretch, contact, motion, seeds.

The two clips below (a 1 s drop at 3 cm markers, a 2 s sleeve at 2 cm markers) are simulated
once and cached under .cache/synth_cloth/, keyed by their parameters and by the source of
clothcap/synth/cloth.py; the determinism tests simulate again and compare.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import clothcap.synth.cloth as cloth_module
from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.pattern.design import new_pattern
from clothcap.pattern.garment import face_neighbours
from clothcap.progress import RecordedProgress
from clothcap.synth.cloth import (
    CUP_HEIGHT_M,
    CUP_RADIUS_M,
    ClothMotion,
    ObstacleTrack,
    edge_strain,
    penetration_depth,
    simulate_drop,
    simulate_sleeve,
)

ROOT = Path(__file__).resolve().parents[1]
DROP = {"scene": "drop", "size_m": {}, "marker_edge_m": 0.03, "n_frames": 24, "seed": 0}
SLEEVE = {"scene": "sleeve", "size_m": {}, "marker_edge_m": 0.02, "n_frames": 48, "seed": 0}
#: Cloth vertices rest 5 mm off surfaces (2 mm collision radius + 3 mm contact margin), so
#: a vertex centre 2 mm inside an obstacle at the end of a clip means its contact failed.
MAX_END_PENETRATION_M = 0.002
#: While the cloth moves, impacts at about 2 m/s sink the soft contacts a few millimetres for
#: a step; cloth tunnelling through the cup, the arm or the floor is centimetres deep.
MAX_PENETRATION_M = 0.005
#: Edge stretch bound (the cloth is a 3000 N/m membrane; tunnelling or a bend-only shell
#: stretches 25%).
MAX_STRETCH = 0.05


def _pattern(params: dict):
    template = "sheet" if params["scene"] == "drop" else "tube"
    return new_pattern(template, seed=0, marker_edge_m=params["marker_edge_m"], **params["size_m"])


def _simulate(params: dict, **kwargs) -> ClothMotion:
    run = simulate_drop if params["scene"] == "drop" else simulate_sleeve
    return run(_pattern(params), n_frames=params["n_frames"], seed=params["seed"], **kwargs)


def _cached(params: dict) -> ClothMotion:
    source = Path(cloth_module.__file__).read_bytes()
    key = hashlib.sha256(json.dumps(params, sort_keys=True).encode() + source).hexdigest()[:16]
    path = ROOT / ".cache" / "synth_cloth" / f"{params['scene']}-{key}.npz"
    if not path.exists():
        motion = _simulate(params)
        arrays = {"vertices": motion.vertices, "fps": motion.fps}
        arrays["floor_z"] = np.nan if motion.floor_z is None else motion.floor_z
        for i, o in enumerate(motion.obstacles):
            arrays.update({f"o{i}_faces": o.faces, f"o{i}_vertices": o.vertices})
            arrays.update({f"o{i}_rgb": np.array(o.rgb), f"o{i}_name": np.array(o.name)})
        with atomic_path(path) as tmp:
            np.savez(tmp, **arrays)
    with np.load(path) as z:
        n = len([k for k in z.files if k.endswith("_faces")])
        obstacles = tuple(
            ObstacleTrack(
                str(z[f"o{i}_name"]), z[f"o{i}_faces"], z[f"o{i}_vertices"], tuple(z[f"o{i}_rgb"])
            )
            for i in range(n)
        )
        floor = float(z["floor_z"])
        return ClothMotion(
            z["vertices"], obstacles, float(z["fps"]), None if np.isnan(floor) else floor
        )


@pytest.fixture(scope="module")
def drop() -> ClothMotion:
    return _cached(DROP)


@pytest.fixture(scope="module")
def sleeve() -> ClothMotion:
    return _cached(SLEEVE)


# --------------------------------------------------------------------------- measures
def test_edge_strain_measures_stretch_and_compression_of_known_edges():
    garment = new_pattern("sheet", seed=0).garment
    rest = garment.rest_vertices
    frames = np.stack([rest, rest * [1.03, 1.0, 1.0], rest * [0.96, 1.0, 1.0]])
    worst = edge_strain(rest, garment.faces, frames)
    stretch = edge_strain(rest, garment.faces, frames, stretch_only=True)
    # Edges along x stretch by exactly the scale; slanted edges by less.
    np.testing.assert_allclose(worst, [0.0, 0.03, 0.04], atol=1e-12)
    np.testing.assert_allclose(stretch, [0.0, 0.03, 0.0], atol=1e-12)


def test_penetration_depth_finds_a_vertex_inside_the_cup_at_its_depth():
    faces, cup = cloth_module._cylinder_mesh(CUP_RADIUS_M, CUP_HEIGHT_M)
    inside = [[0.0, 0.0, CUP_HEIGHT_M - 0.004], [CUP_RADIUS_M - 0.01, 0.0, 0.05]]
    outside = [[0.0, 0.0, CUP_HEIGHT_M + 0.005], [CUP_RADIUS_M + 0.002, 0.0, 0.05]]
    vertices = np.array([outside, [inside[0], outside[1]], [outside[0], inside[1]]])
    track = ObstacleTrack("cup", faces, np.repeat(cup[None], 3, axis=0), (1.0, 1.0, 1.0))
    depth = penetration_depth(ClothMotion(vertices, (track,), 24.0, None))
    # 64-gon sides: the mesh is inscribed in the cylinder, 0.1 mm inside it at most.
    np.testing.assert_allclose(depth, [0.0, 0.004, 0.01], atol=1.5e-4)


def test_penetration_depth_counts_the_floor():
    vertices = np.array([[[0.0, 0.0, 0.01]], [[0.0, 0.0, -0.003]]])
    np.testing.assert_allclose(penetration_depth(ClothMotion(vertices, (), 24.0, 0.0)), [0, 0.003])


# --------------------------------------------------------------------------- drop
def test_drop_cloth_edges_stretch_less_than_5_percent(drop):
    garment = _pattern(DROP).garment
    stretch = edge_strain(garment.rest_vertices, garment.faces, drop.vertices, stretch_only=True)
    assert stretch.max() < MAX_STRETCH, stretch.round(3)


def test_drop_cloth_ends_outside_the_cup_and_floor(drop):
    depth = penetration_depth(drop)
    assert depth[-1] < MAX_END_PENETRATION_M and depth.max() < MAX_PENETRATION_M, depth


def test_drop_cloth_falls_and_drapes_over_the_cup_top(drop):
    v = drop.vertices
    assert v[-1, :, 2].mean() < v[0, :, 2].mean() - 0.05
    near_axis = np.hypot(v[-1, :, 0], v[-1, :, 1]) < 0.5 * CUP_RADIUS_M
    assert near_axis.sum() >= 3
    # Resting on the top: the lowest vertex there is the collision radius and contact margin
    # (5 mm) above it, give or take 3 mm; the rest lie flat or in low folds.
    z = v[-1, near_axis, 2] - CUP_HEIGHT_M
    assert 0.002 < z.min() < 0.008 and z.max() < 0.03, z
    # The rest of the sheet hangs down the cup's side to the floor.
    assert (v[-1, :, 2] < 0.01).mean() > 0.1
    assert drop.floor_z == 0.0 and [o.name for o in drop.obstacles] == ["cup"]


def test_drop_folds_the_cloth_out_of_plane(drop):
    garment = _pattern(DROP).garment
    assert _dihedral_deg(garment, drop.vertices[0]).max() < 1.0
    assert np.percentile(_dihedral_deg(garment, drop.vertices[-1]), 95) > 20.0


# --------------------------------------------------------------------------- sleeve
def test_sleeve_cloth_edges_stretch_less_than_5_percent(sleeve):
    garment = _pattern(SLEEVE).garment
    stretch = edge_strain(garment.rest_vertices, garment.faces, sleeve.vertices, stretch_only=True)
    assert stretch.max() < MAX_STRETCH, stretch.round(3)


def test_sleeve_cloth_ends_outside_the_arm(sleeve):
    depth = penetration_depth(sleeve)
    assert depth[-1] < MAX_END_PENETRATION_M and depth.max() < MAX_PENETRATION_M, depth


def test_sleeve_rests_on_the_forearm_as_it_rises(sleeve):
    fore = next(o for o in sleeve.obstacles if o.name == "forearm")
    # The forearm's far end rises by most of its length (bend 92-108 degrees).
    tip0, tip1 = fore.vertices[0, :, 0].argmax(), fore.vertices[-1, :, 2].argmax()
    assert fore.vertices[-1, tip1, 2] - fore.vertices[0, tip0, 2] > 0.15
    # The cloth touches it: some vertex within 1 cm of its surface, none inside.
    from scipy.spatial import ConvexHull

    planes = ConvexHull(fore.vertices[-1]).equations
    outside = (sleeve.vertices[-1] @ planes[:, :3].T + planes[:, 3]).max(axis=1)
    assert 0 <= outside.min() < 0.01


def test_sleeve_folds_at_the_elbow(sleeve):
    garment = _pattern(SLEEVE).garment
    axial = garment.rest_vertices[:, 2] - garment.rest_vertices[:, 2].min()
    length = axial.max()
    face_axial = axial[garment.faces].mean(axis=1)
    elbow = np.abs(face_axial - 0.5 * length) < 0.1 * length
    shoulder = face_axial < 0.3 * length
    start = _dihedral_deg(garment, sleeve.vertices[0], per_face=True)
    end = _dihedral_deg(garment, sleeve.vertices[-1], per_face=True)
    # Rolled tube: neighbours meet at 360/columns degrees; the elbow wrinkles far beyond it.
    assert np.percentile(end[elbow], 90) > 3 * np.percentile(start[elbow], 90)
    assert np.percentile(end[elbow], 90) > 2 * np.percentile(end[shoulder], 90)
    # The sleeve beyond the elbow rises with the forearm.
    moved = np.linalg.norm(sleeve.vertices[-1] - sleeve.vertices[0], axis=1)
    assert np.median(moved[(axial > 0.65 * length) & (axial < 0.95 * length)]) > 0.1
    # The shoulder ring is pinned.
    ring = axial < 1e-9
    np.testing.assert_array_equal(
        sleeve.vertices[:, ring], sleeve.vertices[:1, ring].repeat(len(sleeve.vertices), 0)
    )


def _dihedral_deg(garment, vertices: np.ndarray, per_face: bool = False) -> np.ndarray:
    """Angles between the normals of edge-neighbouring faces (degrees), per edge or per face
    (the largest of its edges)."""
    p = vertices[garment.faces]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    nb = face_neighbours(garment.faces)
    a = np.repeat(np.arange(len(nb)), 3)
    b = nb.ravel()
    keep = b > a
    angle = np.degrees(np.arccos(np.clip(np.sum(n[a[keep]] * n[b[keep]], axis=1), -1, 1)))
    if not per_face:
        return angle
    out = np.zeros(len(nb))
    np.maximum.at(out, a[keep], angle)
    np.maximum.at(out, b[keep], angle)
    return out


# --------------------------------------------------------------------------- seeds, input
def test_same_seed_gives_identical_drop_and_a_different_seed_another(drop):
    frames = RecordedProgress()
    again = _simulate({**DROP, "n_frames": 8}, progress=frames)
    assert [done for _, done, *_ in frames.records] == list(range(1, 9))
    np.testing.assert_array_equal(again.vertices, drop.vertices[:8])
    other = _simulate({**DROP, "n_frames": 8, "seed": 1})
    assert np.abs(other.vertices - drop.vertices[:8]).max() > 0.01


def test_same_seed_gives_identical_sleeve_and_a_different_seed_another():
    params = {**SLEEVE, "n_frames": 3}
    first, second = _simulate(params), _simulate(params)
    np.testing.assert_array_equal(first.vertices, second.vertices)
    for a, b in zip(first.obstacles, second.obstacles, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    other = _simulate({**params, "seed": 1})
    assert np.abs(other.vertices - first.vertices).max() > 0.01


def test_scenes_reject_wrong_garments_and_long_steps():
    with pytest.raises(ClothcapError, match="sheet"):
        simulate_drop(new_pattern("tube", seed=0, marker_edge_m=0.03), n_frames=2)
    with pytest.raises(ClothcapError, match="tube"):
        simulate_sleeve(new_pattern("sheet", seed=0), n_frames=2)
    with pytest.raises(ClothcapError, match="timestep"):
        simulate_drop(new_pattern("sheet", seed=0), n_frames=2, timestep=1 / 48)
    with pytest.raises(ClothcapError, match="material"):
        bad = dataclasses.replace(cloth_module.DROP_MATERIAL, young_pa=-1.0)
        simulate_drop(new_pattern("sheet", seed=0), n_frames=2, material=bad)
