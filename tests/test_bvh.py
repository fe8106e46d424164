"""Reading BVH motion capture for retargeting (paper section 6.2) on the shared CMU clips."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from clothcap.errors import ClothcapError
from clothcap.retarget.bvh import (
    CLOTHCAP_FROM_BVH,
    REQUIRED_JOINTS,
    UNITS,
    joint_map,
    leg_segments,
    read_bvh,
    resample,
)

DATA = Path("/work/shared/data/cmu-mocap")
CLIPS = ("131_01", "131_03", "10_03")

pytestmark = pytest.mark.skipif(not DATA.is_dir(), reason="shared CMU clips not present")


@pytest.fixture(scope="module")
def clips():
    """Every other frame (60 fps) of each clip, auto unit."""
    return {c: read_bvh(DATA / f"{c}.bvh", frames=slice(None, None, 2)) for c in CLIPS}


def _fk(path: Path, frames: np.ndarray):
    """Independent forward kinematics from the BVH text, file units, BVH axes (y up).

    Each joint: world = parent world + parent rotation (offset + position channels); its
    rotation is the product of its rotation channels in the file's order.
    Returns names, (F, J, 3) positions, (F, 3, 3) root rotations.
    """
    head, motion = path.read_text().split("MOTION")
    tok = head.split()
    names, parents, offsets, channels, stack, current = [], [], [], [], [], None
    for k, t in enumerate(tok):
        if t in ("ROOT", "JOINT"):
            names.append(tok[k + 1])
            parents.append(stack[-1] if stack else -1)
            current = len(names) - 1
        elif t == "End":
            current = None
        elif t == "{":
            stack.append(current)
        elif t == "}":
            stack.pop()
        elif t == "OFFSET" and current is not None:
            offsets.append(np.array(tok[k + 1 : k + 4], float))
        elif t == "CHANNELS" and current is not None:
            channels.append(tok[k + 2 : k + 2 + int(tok[k + 1])])
    values = motion.split()
    data = np.array(values[5:], float).reshape(int(values[1]), -1)[frames]
    n = len(frames)
    world_r, world_p, col = [], [], 0
    for j, chans in enumerate(channels):
        local_r, shift = Rotation.identity(n), np.zeros((n, 3))
        for c in chans:
            axis = "xyz".index(c[0].lower())
            if c.endswith("position"):
                shift[:, axis] = data[:, col]
            else:
                local_r = local_r * Rotation.from_euler(
                    c[0].lower(), data[:, col, None], degrees=True
                )
            col += 1
        if parents[j] < 0:
            world_p.append(offsets[j] + shift)
            world_r.append(local_r)
        else:
            p = parents[j]
            world_p.append(world_p[p] + world_r[p].apply(offsets[j] + shift))
            world_r.append(world_r[p] * local_r)
    return names, np.stack(world_p, axis=1), world_r[0].as_matrix()


def _short_copy(tmp_path: Path, clip: str, n_frames: int, edit=lambda h: h) -> Path:
    """The clip's hierarchy (edited) with its first n_frames frames."""
    head, motion = (DATA / f"{clip}.bvh").read_text().split("MOTION")
    lines = [ln for ln in motion.splitlines() if ln.strip()]
    out = tmp_path / f"{clip}_short.bvh"
    body = "\n".join([f"Frames: {n_frames}", lines[1], *lines[2 : 2 + n_frames]])
    out.write_text(edit(head) + "MOTION\n" + body + "\n")
    return out


def test_auto_unit_picks_cmu_units_and_centimetres_by_leg_length(clips):
    assert clips["131_01"].metres_per_unit == pytest.approx(0.0254 / 0.45)
    assert clips["131_03"].metres_per_unit == pytest.approx(0.0254 / 0.45)
    assert clips["10_03"].metres_per_unit == pytest.approx(0.01)
    explicit = read_bvh(DATA / "10_03.bvh", unit="cm", frames=slice(0, 5))
    metres = read_bvh(DATA / "10_03.bvh", unit=1.0, frames=slice(0, 5))
    np.testing.assert_allclose(explicit.positions[::2], clips["10_03"].positions[:3], atol=1e-12)
    np.testing.assert_allclose(metres.positions * 0.01, explicit.positions, atol=1e-12)


def test_hips_at_standing_height_in_metres(clips):
    for c, m in clips.items():
        pelvis_z = m.joint("pelvis")[:, 2]
        assert 0.8 < pelvis_z[0] < 1.1, c
        assert 0.8 < np.median(pelvis_z) < 1.1, c


def test_feet_reach_the_floor_and_nothing_goes_below_it(clips):
    for c, m in clips.items():
        lowest_ankle = min(m.joint("ankle_l")[:, 2].min(), m.joint("ankle_r")[:, 2].min())
        assert 0.04 < lowest_ankle < 0.13, (c, lowest_ankle)
        assert m.positions[..., 2].min() > -0.01, c


def test_leg_bones_rigid_and_of_human_length(clips):
    for c, m in clips.items():
        segs = leg_segments(m)
        assert set(segs) == {"thigh_l", "shin_l", "thigh_r", "shin_r"}
        for name, (a, b) in segs.items():
            length = np.linalg.norm(b - a, axis=1)
            assert length.std() < 1e-3, (c, name)
            lo, hi = (0.35, 0.5) if name.startswith("thigh") else (0.33, 0.5)
            assert lo < length.mean() < hi, (c, name, length.mean())


def test_hip_is_the_joint_whose_child_is_the_knee(clips):
    m = clips["131_01"]
    files = dict(zip(m.joint_names, m.file_joint_names, strict=True))
    assert [files[j] for j in REQUIRED_JOINTS] == [
        "Hips", "LeftHip", "LeftKnee", "LeftAnkle", "RightHip", "RightKnee", "RightAnkle",
    ]  # fmt: skip
    # LHipJoint has zero offset: it sits at the pelvis and carries the pelvis-to-hip offset.
    np.testing.assert_allclose(m.joint("LHipJoint"), m.joint("pelvis"), atol=1e-6)
    gap = np.linalg.norm(m.joint("hip_l") - m.joint("pelvis"), axis=1)
    assert 0.08 < gap.mean() < 0.2
    d = clips["10_03"]
    files = dict(zip(d.joint_names, d.file_joint_names, strict=True))
    assert [files[j] for j in ("pelvis", "hip_l", "knee_l", "ankle_l")] == [
        "hip", "lThigh", "lShin", "lFoot",
    ]  # fmt: skip


def test_z_is_up_and_left_leg_on_the_left(clips):
    for c, m in clips.items():
        head = m.joint("Head" if "Head" in m.joint_names else "head")
        rise = head[:, 2] - m.joint("pelvis")[:, 2]
        assert rise.min() > 0 and np.median(rise) > 0.3, c
        # In the pelvis's own frame the left hip is at +x, the right at -x.
        rel_l = np.einsum("tji,tj->ti", m.root_rotation, m.joint("hip_l") - m.joint("pelvis"))
        rel_r = np.einsum("tji,tj->ti", m.root_rotation, m.joint("hip_r") - m.joint("pelvis"))
        assert np.all(rel_l[:, 0] > 0.05) and np.all(rel_r[:, 0] < -0.05), c


@pytest.mark.parametrize("clip", CLIPS)
def test_positions_match_independent_forward_kinematics(clip):
    frames = np.arange(0, 360, 53)
    m = read_bvh(DATA / f"{clip}.bvh", frames=slice(0, 360, 53))
    names, p_file, r_file = _fk(DATA / f"{clip}.bvh", frames)
    cols = [names.index(n) for n in m.file_joint_names]
    expected = m.metres_per_unit * p_file[:, cols] @ CLOTHCAP_FROM_BVH.T
    assert np.abs(m.positions - expected).max() < 1e-4
    expected_r = CLOTHCAP_FROM_BVH @ r_file @ CLOTHCAP_FROM_BVH.T
    assert np.abs(m.root_rotation - expected_r).max() < 1e-5
    assert m.fps == pytest.approx(120 / 53)


def test_frame_slice_matches_the_full_read(clips):
    part = read_bvh(DATA / "131_01.bvh", frames=slice(10, 50, 2))
    np.testing.assert_allclose(part.positions, clips["131_01"].positions[5:25], atol=1e-9)
    assert part.fps == 60.0 and clips["131_01"].fps == 60.0


def test_resample_halves_and_quarters_frame_count():
    m = read_bvh(DATA / "131_03.bvh", frames=slice(0, 401))
    assert m.fps == 120.0
    half, quarter = resample(m, 60), resample(m, 30)
    assert (half.n_frames, quarter.n_frames) == (201, 101)
    np.testing.assert_allclose(half.positions, m.positions[::2], atol=1e-12)
    np.testing.assert_allclose(quarter.root_rotation, m.root_rotation[::4], atol=1e-9)
    assert resample(m, 24).n_frames == 81 and resample(m, 24).fps == 24.0
    # At 48 fps odd frames fall half-way between two source frames.
    mid = resample(m, 48)
    assert mid.n_frames == 161
    np.testing.assert_allclose(
        mid.positions[1::2], 0.5 * (m.positions[2:-1:5] + m.positions[3::5]), atol=1e-12
    )
    a = Rotation.from_matrix(m.root_rotation[2:-1:5])
    b = Rotation.from_matrix(m.root_rotation[3::5])
    r = Rotation.from_matrix(mid.root_rotation[1::2])
    ab, ar, rb = (a.inv() * b).magnitude(), (a.inv() * r).magnitude(), (r.inv() * b).magnitude()
    assert ab.max() > 1e-3  # the root does turn between frames
    np.testing.assert_allclose(ar, ab / 2, atol=1e-9)
    np.testing.assert_allclose(rb, ab / 2, atol=1e-9)


def test_truncated_file_is_refused(tmp_path):
    text = (DATA / "131_01.bvh").read_text()
    in_hierarchy = tmp_path / "cut_hierarchy.bvh"
    in_hierarchy.write_text(text[:2000])
    with pytest.raises(ClothcapError, match=r"cut_hierarchy\.bvh: no MOTION"):
        read_bvh(in_hierarchy)
    lines = text.splitlines()
    at_line = tmp_path / "cut_frames.bvh"
    at_line.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    with pytest.raises(ClothcapError, match=r"cut_frames\.bvh: ends after \d+ of its 994 frames"):
        read_bvh(at_line)
    mid_line = tmp_path / "cut_line.bvh"
    mid_line.write_text(text[: len(text) // 2])
    with pytest.raises(ClothcapError, match=r"cut_line\.bvh: (ends after|frame \d+ has)"):
        read_bvh(mid_line)
    garbage = tmp_path / "garbage.bvh"
    garbage.write_text(text.replace("OFFSET 2.49329", "OFFSET x2.49329"))
    with pytest.raises(ClothcapError, match=r"garbage\.bvh: line 16: OFFSET value 1 is 'x2"):
        read_bvh(garbage)


def _corrupt_value(tmp_path: Path, line: int, value: str, blank_at: int | None = None) -> Path:
    """131_01 with its 4th value on file line ``line`` replaced (and a blank line inserted
    before line ``blank_at``: line numbers count blank lines too)."""
    lines = (DATA / "131_01.bvh").read_text().splitlines()
    tok = lines[line - 1].split()
    tok[3] = value
    lines[line - 1] = " ".join(tok)
    if blank_at is not None:
        lines.insert(blank_at - 1, "")
    out = tmp_path / f"bad_{line}.bvh"
    out.write_text("\n".join(lines) + "\n")
    return out


@pytest.mark.parametrize(
    "value, unit, what",
    [
        ("nan", "auto", "'nan', not a finite value"),
        ("nan", "cm", "'nan', not a finite value"),
        ("-inf", "auto", "'-inf', not a finite value"),
        ("1.2.3", "cmu", "'1.2.3', not a number"),
    ],
)
def test_bad_keyframe_value_is_refused_at_its_line(tmp_path, value, unit, what):
    motion = (DATA / "131_01.bvh").read_text().splitlines().index("MOTION") + 1
    line = motion + 50  # keyframe 47 of the file
    path = _corrupt_value(tmp_path, line, value, blank_at=line - 10)
    with pytest.raises(ClothcapError) as err:
        read_bvh(path, unit=unit)
    assert str(err.value) == f"{path}: line {line + 1}: frame 47 value 4 is {what}"


def test_bad_offset_and_frame_time_are_refused_at_their_line(tmp_path):
    path = _corrupt_value(tmp_path, 16, "inf")  # OFFSET 2.49329 -6.85026 0.00000
    with pytest.raises(ClothcapError, match=r"bad_16\.bvh: line 16: OFFSET value 3 is 'inf'"):
        read_bvh(path)
    text = (DATA / "131_01.bvh").read_text()
    path.write_text(text.replace("Frame Time: .0083333", "Frame Time: nan"))
    with pytest.raises(ClothcapError, match=r"line 187: Frame Time value 1 is 'nan', not a"):
        read_bvh(path)


def test_file_with_knees_renamed_lists_missing_joints(tmp_path):
    path = _short_copy(tmp_path, "131_01", 20, lambda h: re.sub(r"(Left|Right)Knee", r"\1Kn", h))
    with pytest.raises(ClothcapError) as err:
        read_bvh(path)
    msg = str(err.value)
    assert msg.startswith(str(path))
    missing = msg.split("missing joints needed for retargeting:")[1].split("[")[0]
    assert "knee_l (LeftKnee)" in missing and "knee_r (RightKnee)" in missing
    assert not any(j in missing for j in ("pelvis", "hip_l", "ankle_l", "hip_r", "ankle_r"))
    assert "LeftKn," in msg.split("joints found:")[1]
    daz = _short_copy(tmp_path, "10_03", 20, lambda h: h.replace("lShin", "lCalf"))
    with pytest.raises(ClothcapError, match=r"missing joints .*: knee_l \(lShin\) \[.*daz-poser"):
        read_bvh(daz)


def test_leg_chain_must_run_hip_knee_ankle(tmp_path):
    def swap(h):
        return h.replace("LeftKnee", "@").replace("LeftAnkle", "LeftKnee").replace("@", "LeftAnkle")

    path = _short_copy(tmp_path, "131_01", 10, swap)
    with pytest.raises(ClothcapError, match=r"LeftAnkle \(ankle_l\) is not below LeftKnee"):
        read_bvh(path)
    ok = read_bvh(_short_copy(tmp_path, "131_01", 10))
    assert ok.n_frames == 10


def test_joint_map_covers_cmu_and_daz_conventions():
    cmu = ["Hips", "LHipJoint", "LeftHip", "LeftKnee", "LeftAnkle", "LeftToe"]
    cmu += ["RHipJoint", "RightHip", "RightKnee", "RightAnkle", "lowerback"]
    assert joint_map(cmu) == {
        "pelvis": "Hips", "hip_l": "LeftHip", "knee_l": "LeftKnee", "ankle_l": "LeftAnkle",
        "hip_r": "RightHip", "knee_r": "RightKnee", "ankle_r": "RightAnkle",
    }  # fmt: skip
    daz = ["hip", "abdomen", "lButtock", "lThigh", "lShin", "lFoot", "rButtock", "rthigh"]
    assert joint_map(daz + ["rShin", "rFoot"])["hip_r"] == "rthigh"  # case-insensitive
    mb = ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot"]
    assert joint_map(mb)["knee_l"] == "LeftLeg"
    assert joint_map(["Hips", "LeftHip"]) == {"pelvis": "Hips", "hip_l": "LeftHip"}


def test_unit_must_be_positive_or_named(tmp_path):
    path = _short_copy(tmp_path, "131_01", 3)
    for bad in ("furlong", -1.0, 0, "nan"):
        with pytest.raises(ClothcapError, match="unit"):
            read_bvh(path, unit=bad)
    inch = read_bvh(path, unit="inch")
    assert inch.metres_per_unit == UNITS["inch"]
    np.testing.assert_allclose(read_bvh(path, unit="0.0254").positions, inch.positions, atol=1e-12)
    with pytest.raises(ClothcapError, match="step must be positive"):
        read_bvh(path, frames=slice(None, None, -1))
    with pytest.raises(ClothcapError, match="selects none"):
        read_bvh(path, frames=slice(5, 9))
