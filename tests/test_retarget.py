"""Retargeting with MeshIK and joint proxies (paper section 6.2), on an analytic knee.

A tube (``new_pattern("tube", ...)``) bent at its middle plays a leg: a two-bone skeleton
(hip at the bottom ring's centre, knee at the bend, ankle at the top ring's centre) drives
it; the basis holds bends at a few angles, and retargeting must reproduce other angles under
any global position and orientation of the skeleton's root.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from clothcap.bench.shapes import bend_tube
from clothcap.errors import ClothcapError
from clothcap.pattern import new_pattern
from clothcap.pattern.garment import face_neighbours
from clothcap.retarget import basis as basis_module
from clothcap.retarget.basis import (
    Basis,
    cover_poses,
    farthest_poses,
    from_root_frame,
    load_basis,
    save_basis,
    select_basis,
    to_root_frame,
)
from clothcap.retarget.bvh import conform_bones
from clothcap.retarget.proxies import attach_proxies
from clothcap.retarget.retarget import POSE_PRIOR, Retargeter, retarget

JOINTS = ("hip", "knee", "ankle")
PARENTS = (-1, 0, 1)
BASIS_ANGLES = (0.0, 30.0, 60.0, 90.0, 120.0)


@pytest.fixture(scope="module")
def leg():
    g = new_pattern("tube", circumference_m=0.3, length_m=0.5, marker_edge_m=0.02).garment
    rest = g.rest_vertices
    z_max = float(rest[:, 2].max())
    axis = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, z_max / 2], [0.0, 0.0, z_max]])

    def pose(angle_deg, rotation=None, translation=None):
        """The tube bent by angle_deg and its skeleton, rigidly moved: (V, 3), (3, 3)."""
        both = bend_tube(np.concatenate([rest, axis]), np.radians(angle_deg))
        if rotation is not None:
            both = both @ rotation.T + translation
        return both[: len(rest)], both[len(rest) :]

    meshes, joints = (np.array(a) for a in zip(*[pose(a) for a in BASIS_ANGLES], strict=True))
    identity = np.broadcast_to(np.eye(3), (len(BASIS_ANGLES), 3, 3))
    basis = select_basis(meshes, g.faces, joints, JOINTS, PARENTS, identity, len(BASIS_ANGLES))
    # Static bends, not a motion: the paper's MeshIK, without the pose prior.
    return g, pose, basis, Retargeter(basis, pose_prior=0.0)


def _rmse_mm(a, b):
    return 1000 * float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def _random_roots(n, seed):
    rng = np.random.default_rng(seed)
    return Rotation.random(n, random_state=rng).as_matrix(), rng.uniform(-2, 2, (n, 3))


def test_retargeting_a_new_knee_angle_reproduces_the_bent_tube(leg):
    g, pose, basis, rt = leg
    angles = (15.0, 45.0, 75.0, 105.0)
    rotations, translations = _random_roots(len(angles), seed=1)
    truth, joints = (
        np.array(a)
        for a in zip(
            *[pose(a, r, t) for a, r, t in zip(angles, rotations, translations, strict=True)],
            strict=True,
        )
    )
    # The tube's "bones" are chords of a smooth bend, not rigid: keep the clip's lengths.
    result = retarget(basis, joints, rotations, fps=24.0, retargeter=rt, conform=False)
    for t, angle in enumerate(angles):
        # The best a basis pose can do without MeshIK: the nearest angle, rigidly placed.
        nearest = basis.meshes[np.argmin(np.abs(np.array(BASIS_ANGLES)[basis.frames] - angle))]
        nearest_world = nearest @ rotations[t].T + joints[t, 0]
        assert _rmse_mm(nearest_world, truth[t]) > 15.0
        assert _rmse_mm(result.vertices[t], truth[t]) < 0.5, angle
    assert np.all(np.abs(result.weights.sum(axis=1) - 1) < 0.01)


def test_locality_prior_keeps_meshik_on_the_basis_pose_nearest_the_skeleton(leg):
    g, pose, basis, _ = leg
    _, joints = pose(40.0)
    near = Retargeter(basis, locality=1e3)
    target = joints[near.proxy_index]
    penalty = near.weight_penalty(target)
    nearest = int(np.argmin(np.abs(np.array(BASIS_ANGLES)[basis.frames] - 40.0)))
    assert penalty[nearest] == 0 and np.all(np.delete(penalty, nearest) > 0)
    _, w_near = near.solve_local(target)
    _, w_free = Retargeter(basis).solve_local(target)
    # Without the prior the 40-degree knee blends the 30- and 60-degree poses; with it the
    # other poses get (almost) no weight.
    assert np.abs(np.delete(w_near, nearest)).max() < 0.01
    assert np.abs(np.delete(w_free, nearest)).max() > 0.2
    with pytest.raises(ValueError, match="locality"):
        Retargeter(basis, locality=-1.0)


def test_weight_target_pulls_meshik_to_the_prior_and_none_keeps_the_old_energy(leg):
    g, pose, basis, rt = leg
    _, joints = pose(40.0)
    target = joints[rt.proxy_index]
    k = basis.n_poses
    plain_v, plain_w = rt.system.solve(target, max_iterations=10)
    # A zero target is the old penalty on the weights themselves; no penalty ignores targets.
    p = np.full(k, 1e-3)
    a = rt.system.solve(target, max_iterations=10, weight_penalty=p)
    b = rt.system.solve(target, max_iterations=10, weight_penalty=p, weight_target=np.zeros(k))
    np.testing.assert_array_equal(a[1], b[1])
    c = rt.system.solve(target, max_iterations=10, weight_target=np.eye(k)[0])
    np.testing.assert_array_equal(c[1], plain_w)
    # A strong prior on the 120-degree pose (not the 30/60 blend the energy wants) holds there.
    far = int(np.argmax(np.array(BASIS_ANGLES)[basis.frames]))
    _, w = rt.system.solve(
        target, max_iterations=10, weight_penalty=np.full(k, 1e3), weight_target=np.eye(k)[far]
    )
    assert np.abs(w - np.eye(k)[far]).max() < 1e-3 and np.abs(plain_w[far]) < 0.1
    with pytest.raises(ValueError, match="weight_target"):
        rt.system.solve(target, weight_target=np.zeros(k + 1))


def test_pose_prior_tells_the_same_pose_apart_by_the_motion_before_it(leg):
    g, pose, _, _ = leg
    # A knee bending 0 -> 120 degrees and straightening back, one pose per frame.
    angles = np.concatenate([np.linspace(0, 120, 13), np.linspace(110, 0, 12)])
    meshes, joints = (np.array(a) for a in zip(*[pose(a) for a in angles], strict=True))
    identity = np.broadcast_to(np.eye(3), (len(angles), 3, 3))
    basis = select_basis(meshes, g.faces, joints, JOINTS, PARENTS, identity, 6)
    assert basis.history_lags.tolist() == [2, 4, 8] and basis.joint_history.shape == (6, 3, 3, 3)
    rt = Retargeter(basis)
    features = rt.motion_features(joints[:, rt.proxy_index], 24.0)
    for i, frame in enumerate(basis.frames):
        assert np.argmax(rt.prior_weights(features[frame])) == i
    # 60 degrees bending and 60 degrees straightening: the same joints, different motion.
    up, down = 6, len(angles) - 7
    np.testing.assert_allclose(joints[up], joints[down], atol=1e-12)
    assert np.linalg.norm(features[up] - features[down]) > 0.05
    solve = ~np.isin(np.arange(len(angles)), basis.frames)
    options = dict(fps=24.0, solve_frames=solve, conform=False)
    rt0 = Retargeter(basis, pose_prior=0.0)
    paper = retarget(basis, joints, identity, retargeter=rt0, **options)
    prior = retarget(basis, joints, identity, retargeter=rt, **options)
    assert paper.vertices.shape == prior.vertices.shape == (solve.sum(), g.n_vertices, 3)
    # Joints fix this tube's shape: MeshIK alone is exact, and the prior must not spoil it.
    assert _rmse_mm(paper.vertices, meshes[solve]) < 0.01
    assert _rmse_mm(prior.vertices, meshes[solve]) < 0.5
    # pose_prior 0 is the paper's MeshIK: warm-started solves with no penalty at all.
    w, old = None, []
    for t in np.flatnonzero(solve):
        v, w = rt0.system.solve(
            joints[t, rt0.proxy_index], weights0=w, max_iterations=10, tolerance=1e-2
        )
        old.append(v[: g.n_vertices])
    np.testing.assert_allclose(paper.vertices, np.array(old), atol=1e-12)
    with pytest.raises(ValueError, match="pose_prior"):
        Retargeter(basis, pose_prior=-1.0)
    with pytest.raises(ValueError, match="joint_history"):
        Retargeter(dataclasses.replace(basis, history_lags=None, joint_history=None))
    with pytest.raises(ValueError, match="solve_frames"):
        retarget(basis, joints, identity, fps=24.0, solve_frames=np.zeros(len(angles), bool))


def test_global_position_and_orientation_follow_the_skeleton_root(leg):
    g, pose, basis, rt = leg
    rotations, translations = _random_roots(3, seed=2)
    poses = [pose(70.0, r, t) for r, t in zip(rotations, translations, strict=True)]
    joints = np.array([j for _, j in poses])
    result = retarget(basis, joints, rotations, fps=24.0, retargeter=rt, conform=False)
    local = to_root_frame(result.vertices, joints[:, 0], rotations)
    # The same local shape everywhere, placed by the root's transform.
    assert _rmse_mm(local[1], local[0]) < 1e-3 and _rmse_mm(local[2], local[0]) < 1e-3
    for t, (truth, _) in enumerate(poses):
        assert _rmse_mm(result.vertices[t], truth) < 0.5
    # Ignoring the root's orientation (identity) would put the garment elsewhere.
    wrong = retarget(
        basis, joints[:1], np.eye(3)[None], fps=24.0, retargeter=rt, conform=False
    ).vertices[0]
    assert _rmse_mm(wrong, poses[0][0]) > 20.0


def test_conformed_skeleton_keeps_the_clip_joint_angles_and_the_basis_bone_lengths(leg):
    g, pose, basis, rt = leg
    _, joints = pose(50.0)
    taller = joints[0] + 1.3 * (joints - joints[0])  # the same angles, longer bones
    conformed = conform_bones(taller[None], np.array(PARENTS), rt.bone_lengths)[0]
    np.testing.assert_allclose(
        np.linalg.norm(np.diff(conformed, axis=0), axis=1), rt.bone_lengths[1:], rtol=1e-12
    )
    direction = np.diff(conformed, axis=0)
    clip = np.diff(joints, axis=0)
    cos = np.sum(direction * clip, 1) / np.linalg.norm(direction, axis=1)
    np.testing.assert_allclose(cos / np.linalg.norm(clip, axis=1), 1.0, atol=1e-12)
    a = retarget(basis, taller[None], np.eye(3)[None], fps=24.0, retargeter=rt).vertices[0]
    b = retarget(basis, joints[None], np.eye(3)[None], fps=24.0, retargeter=rt).vertices[0]
    assert _rmse_mm(a, b) < 1e-3


def test_proxies_join_each_joint_to_its_nearest_ring_and_keep_the_mesh_manifold(leg):
    g, pose, basis, rt = leg
    proxies = rt.proxies
    assert proxies.joint_names == ("knee", "ankle")
    extended = np.concatenate([g.faces, proxies.faces])
    face_neighbours(extended)  # raises if an edge borders more than two triangles
    v = g.n_vertices
    for p, name in enumerate(proxies.joint_names):
        j = JOINTS.index(name)
        d = np.linalg.norm(basis.meshes - basis.joints[:, j : j + 1], axis=2).mean(axis=0)
        others = np.setdiff1d(np.arange(v), proxies.attached[p])
        assert d[proxies.attached[p]].max() <= d[others].min() + 1e-12
        fan = proxies.faces[proxies.faces[:, 0] == v + p]
        assert len(fan) >= 5 and set(fan[:, 1:].ravel()) <= set(proxies.attached[p])
    # Rims never reuse a cloth edge.
    cloth = {tuple(sorted(e)) for f in g.faces for e in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}
    assert not any(tuple(sorted(f[1:])) in cloth for f in proxies.faces)
    with pytest.raises(ValueError, match="n_attached"):
        attach_proxies(g.faces, basis.meshes, basis.joints[:, 1:], ("k", "a"), n_attached=3)


def test_basis_picks_the_typical_pose_first_then_the_extremes_despite_rigid_motion(leg):
    g, pose, _, _ = leg
    angles = np.linspace(0.0, 120.0, 13)
    rotations, translations = _random_roots(len(angles), seed=3)
    meshes, joints = (
        np.array(a)
        for a in zip(
            *[pose(a, r, t) for a, r, t in zip(angles, rotations, translations, strict=True)],
            strict=True,
        )
    )
    basis = select_basis(
        meshes,
        g.faces,
        joints,
        JOINTS,
        PARENTS,
        rotations,
        3,
        frames=np.arange(100, 113),
        selection="extreme",
    )
    assert basis.frames[0] == 106  # 60 degrees: nearest the mean shape
    assert set(basis.frames[1:]) == {100, 112}  # 0 and 120 degrees
    # Stored in the root frame: the same angle from any root transform looks the same.
    np.testing.assert_allclose(basis.meshes[0], pose(60.0)[0], atol=1e-9)
    np.testing.assert_allclose(basis.world_meshes(), meshes[basis.frames - 100], atol=1e-9)
    # Frames with holes are never picked.
    holed = meshes.copy()
    holed[[0, 12], 5] = np.nan
    for selection in ("extreme", "cover"):
        b2 = select_basis(
            holed, g.faces, joints, JOINTS, PARENTS, rotations, 3, selection=selection
        )
        assert not {0, 12} & set(b2.frames)
    with pytest.raises(ValueError, match="selection"):
        select_basis(meshes, g.faces, joints, JOINTS, PARENTS, rotations, 3, selection="best")


def test_cover_basis_leaves_no_frame_as_far_from_a_basis_pose_as_the_extremes_do(leg):
    """Most frames bend 0-60 degrees, two 115-120: the extremes spend poses on those two, the
    cover keeps every frame near a basis pose (the paper's figure 12 against k-medoids)."""
    g, pose, _, _ = leg
    angles = np.concatenate([np.linspace(0.0, 60.0, 25), [115.0, 120.0]])
    rotations, translations = _random_roots(len(angles), seed=5)
    meshes, joints = (
        np.array(a)
        for a in zip(
            *[pose(a, r, t) for a, r, t in zip(angles, rotations, translations, strict=True)],
            strict=True,
        )
    )
    gap, picks = {}, {}
    for selection in ("extreme", "cover"):
        basis = select_basis(
            meshes, g.faces, joints, JOINTS, PARENTS, rotations, 4, selection=selection
        )
        picks[selection] = picked = angles[basis.frames]
        gap[selection] = np.abs(angles[:, None] - picked[None]).min(axis=1)
    assert 120.0 in picks["extreme"]
    # Long takes are clustered on an even subsample of their frames.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(basis_module, "COVER_FRAMES", 9)
        sub = select_basis(meshes, g.faces, joints, JOINTS, PARENTS, rotations, 4)
    assert np.all(sub.frames % 3 == 0)
    # Measured: mean gap 5.1 against 7.0 degrees, at most 10 against 17.5 over 0-60 degrees.
    assert gap["cover"].mean() < 0.8 * gap["extreme"].mean()
    assert gap["cover"][:25].max() < 0.7 * gap["extreme"][:25].max()


def test_cover_poses_weighs_each_feature_block_alike_whatever_its_units():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(60, 4)), rng.normal(size=(60, 3))
    picked = cover_poses([a, b], 7, seed=0)
    assert picked.shape == (7,) and len(set(picked.tolist())) == 7
    np.testing.assert_array_equal(cover_poses([1000.0 * a, 0.001 * b], 7, seed=0), picked)
    np.testing.assert_array_equal(cover_poses([a], 60), np.arange(60))
    # One block alone picks differently: both blocks count.
    assert not np.array_equal(cover_poses([a], 7, seed=0), picked)
    with pytest.raises(ValueError, match="k"):
        cover_poses([a], 61)


def test_farthest_point_sampling_picks_the_farthest_each_time():
    x = np.array([[0.0], [1.0], [10.0], [4.0], [6.0]])
    np.testing.assert_array_equal(farthest_poses(x, 4, first=1), [1, 2, 4, 3])


def test_basis_file_round_trips_and_bad_files_name_the_problem(leg, tmp_path):
    _, _, basis, _ = leg
    path = save_basis(basis, tmp_path / "retarget" / "basis.npz")
    back = load_basis(path)
    for field in ("faces", "meshes", "joints", "joint_parents", "frames", "root_rotation"):
        np.testing.assert_array_equal(getattr(back, field), getattr(basis, field))
    assert back.joint_names == basis.joint_names and back.fps == basis.fps
    np.testing.assert_array_equal(back.joint_history, basis.joint_history)
    np.testing.assert_array_equal(back.history_lags, basis.history_lags)
    # Files from before the joint history load without it (the pose prior then refuses them).
    bare = dataclasses.replace(basis, history_lags=None, joint_history=None)
    old = load_basis(save_basis(bare, tmp_path / "old.npz"))
    assert old.joint_history is None and old.history_lags is None
    with pytest.raises(ClothcapError, match="not found"):
        load_basis(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(ClothcapError, match="junk.npz: not a readable basis"):
        load_basis(tmp_path / "junk.npz")
    arrays = dict(np.load(path))
    arrays["joint_parents"] = np.array([-1, -1, 1], dtype=np.int32)
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ClothcapError, match="bad.npz: malformed basis file.*joint_parents"):
        load_basis(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match="joints"):
        Basis(**{**basis.__dict__, "joints": basis.joints[:, :2]})


def test_a_basis_pose_skeleton_gives_back_that_basis_pose(leg):
    g, pose, basis, rt = leg
    # No starting weights: the best single example is found first, then refined.
    for i in range(basis.n_poses):
        vertices, weights = rt.solve_local(basis.joints[i, rt.proxy_index])
        assert _rmse_mm(vertices, basis.meshes[i]) < 1e-3
        np.testing.assert_allclose(weights, np.eye(basis.n_poses)[i], atol=1e-6)


# --------------------------------------------------------------------------- the pants
ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def pants():
    """The studio's simulated pants (120 frames, cached) and a 27-pose basis of them."""
    from clothcap.synth.pants import simulated_pants

    pattern, cloth, skeleton = simulated_pants(ROOT / ".cache" / "pants")
    return pattern, cloth.vertices, skeleton, _studio_basis(pattern, cloth.vertices, skeleton)


def _studio_basis(pattern, vertices, skeleton, selection="cover"):
    """27 basis poses of the studio's simulated pants."""
    from clothcap.retarget.basis import LEG_PARENTS
    from clothcap.retarget.bvh import REQUIRED_JOINTS

    return select_basis(
        vertices,
        pattern.garment.faces,
        skeleton.positions[:, :7],
        REQUIRED_JOINTS,
        LEG_PARENTS,
        skeleton.root_rotation,
        27,
        selection=selection,
    )


@pytest.mark.slow
def test_pose_prior_and_cover_basis_retarget_the_studio_motion_closer_than_the_paper(pants):
    """Held-out frames of the studio's walk: this basis and prior against the paper's method
    (extreme poses, MeshIK alone), and against the paper's extreme poses with the prior."""
    pattern, truth, skeleton, basis = pants
    extreme = _studio_basis(pattern, truth, skeleton, "extreme")

    def held_out_rmse(b, pose_prior):
        # The basis frames' poses only give the motion before the held-out frames.
        solve = ~np.isin(np.arange(len(truth)), b.frames)
        result = retarget(
            b,
            skeleton.positions[:, :7],
            skeleton.root_rotation,
            fps=24,
            solve_frames=solve,
            retargeter=Retargeter(b, pose_prior=pose_prior),
        )
        return result, _rmse_mm(result.vertices, truth[solve])

    paper, paper_rmse = held_out_rmse(extreme, 0.0)
    _, extreme_rmse = held_out_rmse(extreme, POSE_PRIOR)
    _, rmse = held_out_rmse(basis, POSE_PRIOR)
    # Without MeshIK: each frame's nearest basis pose (by joints), placed by the root.
    rows = np.flatnonzero(~np.isin(np.arange(len(truth)), extreme.frames))
    local = to_root_frame(
        skeleton.positions[rows, :7], skeleton.positions[rows, 0], skeleton.root_rotation[rows]
    )
    near = np.argmin(np.linalg.norm(local[:, None] - extreme.joints[None], axis=3).sum(axis=2), 1)
    placed = from_root_frame(
        extreme.meshes[near], skeleton.positions[rows, 0], skeleton.root_rotation[rows]
    )
    # Bounds that hold on every trajectory of the chaotic simulation, not one machine's
    # (issue 14). Measured over seven perturbed simulations of the studio walk (mm; by
    # benchmarks/retarget_over_seeds.py: seeds 0-4, and with --trajectory a 1e-9 m jitter and a
    # 3.47 ms step): the paper's method 23.1-36.0, the extreme poses with the prior 20.9-30.0,
    # this basis with the prior 15.8-19.2, the nearest basis pose placed by the root
    # 55.8-74.3. Ratios: paper / placed 0.40-0.62, this / paper 0.49-0.70,
    # this / extreme-with-prior 0.59-0.77. After the pants' kicks took shorter steps (issue 14),
    # over four (the studio walk, a 1e-9 m jitter, seed 1's jitter, a 3.47 ms step): 26.8-36.7,
    # 21.0-30.5, 17.2-19.6, 56.1-64.2; ratios 0.42-0.65, 0.47-0.73, 0.58-0.82.
    # A MeshIK that did not follow the skeleton would stay near the placed poses (ratio ~1);
    # a prior or basis that did not help would stay near the paper's.
    assert paper_rmse < 0.75 * _rmse_mm(placed, truth[rows])
    assert rmse < 0.8 * paper_rmse
    assert rmse < 0.9 * extreme_rmse
    assert rmse < 22.0


@pytest.mark.slow
def test_retarget_commands_write_a_basis_and_an_animated_sequence(pants, tmp_path):
    from click.testing import CliRunner

    from clothcap.camera.calibfile import save_calibration
    from clothcap.cli import main
    from clothcap.export import read_pc2
    from clothcap.io.captureinfo import CaptureInfo, save_capture_info
    from clothcap.mesh import MeshSequence, save_mesh_sequence
    from clothcap.pattern.patternfile import save_pattern
    from clothcap.retarget.basis import save_skeleton
    from clothcap.retarget.bvh import read_bvh, resample
    from clothcap.synth.cloth import ClothMotion
    from clothcap.synth.pants import pants_rig
    from clothcap.synth.studio import SceneSpec

    pattern, truth, skeleton, _ = pants
    cap = tmp_path / "cap"
    t = 40  # a capture of the studio's first 40 frames, meshed exactly (the truth)
    save_capture_info(
        CaptureInfo(
            "pants",
            24.0,
            0,
            t,
            tuple(f"cam{i}" for i in range(8)),
            "images",
            {"synthetic": {"scene": "pants"}},
        ),
        cap,
    )
    spec = SceneSpec("pants", {}, 0.027, "simulate_pants", n_cameras=8)
    save_calibration(
        pants_rig(spec, ClothMotion(truth[:t], (), 24.0, 0.0), 0), cap / "calibration.toml"
    )
    save_pattern(pattern, cap / "pattern.json")
    v = truth[:t]
    save_mesh_sequence(
        MeshSequence(
            pattern.garment.faces,
            v,
            np.ones(v.shape[:2], bool),
            np.zeros(v.shape[:2], np.uint8),
            np.zeros(0, np.int64),
        ),
        cap / "mesh" / "meshes.npz",
    )
    save_skeleton(
        dataclasses.replace(
            skeleton, positions=skeleton.positions[:t], root_rotation=skeleton.root_rotation[:t]
        ),
        cap / "truth" / "skeleton.npz",
        np.arange(t),
    )
    np.savez(cap / "truth" / "markers.npz", vertices=v, frames=np.arange(t))
    runner = CliRunner()
    picked = {}
    for selection in ("extreme", "cover"):  # the default last: the basis the rest uses
        res = runner.invoke(
            main, ["retarget", "basis", str(cap), "--poses", "8", "--selection", selection]
        )
        assert res.exit_code == 0, res.output
        assert f"8 poses ({selection})" in res.output
        basis = load_basis(cap / "retarget" / "basis.npz")
        assert basis.n_poses == 8 and len(set(basis.frames)) == 8
        picked[selection] = set(basis.frames.tolist())
        # The poses drawn (the paper's figure 12): a sheet of shaded garments on white.
        sheet = cv2.imread(str(cap / "retarget" / "basis.png"))
        assert sheet is not None and sheet.shape[1] > 4 * sheet.shape[0] / 2
        drawn = sheet.min(axis=2) < 200
        assert 0.03 < drawn.mean() < 0.6
        # Every one of the 8 panels (one row) holds a garment.
        assert all(c.mean() > 0.01 for c in np.array_split(drawn, 8, axis=1))
    assert picked["cover"] != picked["extreme"]
    res = runner.invoke(main, ["retarget", "basis", str(cap), "--selection", "best"])
    assert res.exit_code == 2 and "best" in res.output
    # A clip of another subject, in centimetres (CMU 10_03, DAZ joint names).
    clip = Path("/work/shared/data/cmu-mocap/10_03.bvh")
    res = runner.invoke(
        main,
        [
            "retarget",
            str(cap),
            "--bvh",
            str(clip),
            "--out",
            str(tmp_path / "out"),
            "--format",
            "pc2",
        ],
    )
    assert res.exit_code == 0, res.output
    seq = read_pc2(tmp_path / "out" / "10_03.pc2")
    motion = resample(read_bvh(clip), 24.0)
    assert seq.vertices.shape == (motion.n_frames, pattern.garment.n_vertices, 3)
    # The garment follows the clip's root: its waist stays around the pelvis.
    waist = pattern.garment.face_panel == 2
    ring = np.unique(pattern.garment.faces[waist])
    centre = seq.vertices[:, ring].mean(axis=1)
    offset = np.linalg.norm(centre - motion.positions[:, 0], axis=1)
    assert offset.max() < 0.15
    assert np.ptp(motion.positions[:, 0, :2], axis=0).max() > 0.5  # the clip travels
    res = runner.invoke(main, ["retarget", "evaluate", str(cap), "--json"])
    assert res.exit_code == 0, res.output
    scores = json.loads(res.output)
    assert scores["frames_scored"] == t - 8 and scores["basis_rmse_mm"] < 1e-6
    # Where the error lies: per frame (plotted), by height and by panel.
    assert sorted(scores["frames"]) == sorted(set(range(t)) - set(basis.frames.tolist()))
    per_frame = np.asarray(scores["retarget_frame_rmse_mm"])
    assert abs(np.sqrt(np.mean(per_frame**2)) - scores["retarget_rmse_mm"]) < 1e-6
    # The frames with the whole 1/3 s (8 frames) of motion before them, scored apart too.
    late = np.asarray(scores["frames"]) >= 8
    assert scores["frames_with_history"] == late.sum() < scores["frames_scored"]
    with_history = np.sqrt(np.mean(per_frame[late] ** 2))
    assert abs(with_history - scores["retarget_rmse_mm_with_history"]) < 1e-6
    assert list(scores["retarget_rmse_mm_by_height"]) == ["top", "upper", "lower", "bottom"]
    assert set(scores["retarget_rmse_mm_by_panel"]) == {"leg_left", "leg_right", "waist"}
    assert (cap / "retarget" / "evaluation.svg").read_text().lstrip().startswith("<?xml")
    res = runner.invoke(
        main, ["retarget", str(tmp_path / "missing"), "--bvh", str(clip), "--out", str(tmp_path)]
    )
    assert res.exit_code == 2 and "missing" in res.output
