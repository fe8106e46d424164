"""Bad input, tried systematically (issue 8, part 4; the corpus is listed in
docs/reliability.md): every broken input gives one line ``clothcap: error: ...`` naming the
file and leaves the outputs as they were, or is reported and its view or frame skipped;
never a traceback."""

import json
import re
import shutil
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from clothcap.correspond.framefile import load_frame_result
from clothcap.pattern import new_pattern
from clothcap.pattern.patternfile import load_pattern, save_pattern
from clothcap.store.capture import open_capture
from clothcap.store.layout import frame_result_path, mesh_path
from clothcap.store.lock import capture_lock
from tests._cli_checks import _cli, _no_traceback, _one_line_error, _outputs, _reported
from tests._tiny_capture import copy_capture, tiny_capture

pytestmark = pytest.mark.slow

BVH = Path("/work/shared/data/cmu-mocap/131_01.bvh")
FUZZ = settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)


@pytest.fixture(scope="module")
def acquired(tmp_path_factory):
    """The tiny capture, acquired and meshed (read-only: tests copy it)."""
    root = copy_capture(tiny_capture(12), tmp_path_factory.mktemp("acq") / "cap")
    assert _cli("acquire", root).exit_code == 0
    assert _cli("mesh", root, "--window", "4").exit_code == 0
    return root


@pytest.fixture
def cap(acquired, tmp_path):
    """A private copy of the acquired capture, outputs included."""
    return Path(shutil.copytree(acquired, tmp_path / "cap"))


@pytest.fixture(scope="module")
def scratch(acquired, tmp_path_factory):
    """One copy for the fuzzing tests, which restore every file they corrupt."""
    return Path(shutil.copytree(acquired, tmp_path_factory.mktemp("fuzz") / "cap"))


def _image(root: Path, cam_index: int, frame: int) -> Path:
    cameras = open_capture(root, check_footage=False).camera_names
    return root / "footage" / cameras[cam_index] / f"{frame:06d}.png"


# --------------------------------------------------------------------------- footage
def test_truncated_image_is_reported_and_its_view_skipped(cap):
    path = _image(cap, 0, 5)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    before = _outputs(cap)
    line = _reported(_cli("acquire", cap), 5, path, "unreadable or corrupt image")
    assert "processed with the other cameras" in line
    result = load_frame_result(frame_result_path(cap, 5))
    assert np.all(result.observations[:, 0] == -1) and len(result.marker_ids) > 100
    problems = json.loads((cap / "correspond" / "summary.json").read_text())["problems"]
    assert list(problems) == ["5"] and str(path) in problems["5"][0]
    after = _outputs(cap)
    changed = {k for k in before if before[k] != after.get(k)}
    assert all("000005" in k or k.endswith("summary.json") for k in changed), changed


def test_first_image_with_a_broken_header_refuses_the_capture(cap):
    path = _image(cap, 1, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 20)
    before = _outputs(cap)
    _one_line_error(_cli("acquire", cap), path, "unreadable or corrupt image")
    assert _outputs(cap) == before


def test_empty_image_file_is_reported_and_its_view_skipped(cap):
    path = _image(cap, 2, 3)
    path.write_bytes(b"")
    _reported(_cli("acquire", cap), 3, path, "unreadable or corrupt image")


def test_all_black_frame_is_reported_and_yields_an_empty_frame_the_mesh_fills(cap):
    for c in range(3):
        path = _image(cap, c, 7)
        cv2.imwrite(str(path), np.zeros((240, 320, 3), np.uint8))
    _reported(_cli("acquire", cap), 7, "no markers detected")
    assert len(load_frame_result(frame_result_path(cap, 7)).marker_ids) == 0
    result = _cli("mesh", cap, "--window", "4")
    _no_traceback(result)
    assert result.exit_code == 0
    assert "0 skipped" in result.output  # filled from its neighbours


def test_image_of_the_wrong_size_is_reported_and_its_view_skipped(cap):
    path = _image(cap, 1, 4)
    cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path)), (160, 120)))
    _reported(_cli("acquire", cap), 4, "image is 160x120, calibration says 320x240")


def test_first_image_of_the_wrong_size_refuses_the_capture(cap):
    path = _image(cap, 1, 0)
    cv2.imwrite(str(path), cv2.resize(cv2.imread(str(path)), (160, 120)))
    before = _outputs(cap)
    _one_line_error(_cli("run", cap), path, "image is 160x120")
    assert _outputs(cap) == before


def test_camera_that_dropped_frames_refuses_the_capture(cap):
    for f in (6, 9):
        _image(cap, 2, f).unlink()
    before = _outputs(cap)
    line = _one_line_error(_cli("acquire", cap), cap / "footage" / "cam2", "2 of 12 frames missing")
    assert "(6, 9)" in line
    assert _outputs(cap) == before


def test_video_shorter_than_the_others_refuses_the_capture(cap):
    info = (cap / "capture.toml").read_text()
    (cap / "capture.toml").write_text(info.replace('footage = "images"', 'footage = "video"'))
    for c, cam in enumerate(open_capture(cap, check_footage=False).camera_names):
        video = cap / "footage" / f"{cam}.avi"
        writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 24, (320, 240))
        for f in range(12 if c != 1 else 9):
            writer.write(cv2.imread(str(_image(cap, c, f))))
        writer.release()
        shutil.rmtree(cap / "footage" / cam)
    before = _outputs(cap)
    _one_line_error(_cli("acquire", cap), cap / "footage" / "cam1.avi", "has 9 frames")
    assert _outputs(cap) == before


@FUZZ
@given(
    target=st.sampled_from([(0, 5), (1, 8), (2, 0)]),
    edits=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=6),
    cut=st.one_of(st.none(), st.floats(0, 1)),
)
def test_randomly_corrupted_image_is_an_error_or_a_reported_view(scratch, target, edits, cut):
    path = _image(scratch, *target)
    original = path.read_bytes()
    data = bytearray(original)
    for where, byte in edits:
        data[int(where * (len(data) - 1))] = byte
    if cut is not None:
        data = data[: int(cut * len(data))]
    path.write_bytes(bytes(data))
    try:
        before = _outputs(scratch)
        result = _cli("acquire", scratch, "--frames", str(target[1]), "--force")
        _no_traceback(result)
        if result.exit_code == 2:
            _one_line_error(result, path)
            assert _outputs(scratch) == before
        else:
            assert result.exit_code == 0
            load_frame_result(frame_result_path(scratch, target[1]))
    finally:
        path.write_bytes(original)


# --------------------------------------------------------------------------- calibration
def _edit_calibration(root: Path, old: str, new: str) -> None:
    path = root / "calibration.toml"
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


@pytest.mark.parametrize(
    "edit, words",
    [
        ("nan", "NaN or infinite"),
        ("singular", "not a valid intrinsic matrix"),
        ("rotation", "not a valid Rodrigues vector"),
        ("size", "size must be [width, height]"),
        ("table", "must be a table"),
        ("syntax", "not a readable TOML calibration"),
    ],
)
def test_broken_calibration_is_refused_naming_the_file(cap, edit, words):
    text = (cap / "calibration.toml").read_text()
    cam1 = text[text.index("[cam_1]") :]
    matrix = re.search(r"matrix = (.*)", cam1).group(1)
    if edit == "nan":
        _edit_calibration(cap, matrix, matrix.replace("[0.0,", "[nan,", 1))
    elif edit == "singular":
        _edit_calibration(cap, matrix, "[[0.0, 0.0, 160.0], [0.0, 0.0, 120.0], [0.0, 0.0, 1.0]]")
    elif edit == "rotation":
        rot = re.search(r"rotation = (.*)", cam1).group(1)
        _edit_calibration(cap, rot, "[1e308, 0.0, 0.0]")
    elif edit == "size":
        _edit_calibration(cap, "size = [320, 240]", "size = [320.5, 240]")
    elif edit == "table":
        (cap / "calibration.toml").write_text("cam_0 = 3\n" + text.split("[cam_1]")[1])
    else:
        _edit_calibration(cap, "[cam_1]", "[cam_1")
    before = _outputs(cap)
    _one_line_error(_cli("acquire", cap), cap / "calibration.toml", words)
    assert _outputs(cap) == before


# --------------------------------------------------------------------------- text files
_VALUES = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=False),
    st.sampled_from(["nan", "x", ""]),
    st.lists(st.integers(-3, 3), max_size=3),
    st.just({}),
)


def _leaves(doc, path=()):
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(doc, list) and doc and len(path) < 4:
        for i in sorted({0, len(doc) - 1}):
            yield from _leaves(doc[i], (*path, i))
    yield path


def _replace(doc, path, value):
    if not path:
        return value
    doc[path[0]] = _replace(doc[path[0]], path[1:], value)
    return doc


@FUZZ
@given(
    name=st.sampled_from(["pattern.json", "calibration.toml", "capture.toml"]),
    pick=st.floats(0, 1, exclude_max=True),
    value=_VALUES,
)
def test_text_file_with_a_wrong_value_is_refused_naming_it_or_runs(scratch, name, pick, value):
    import tomli_w

    path = scratch / name
    original = path.read_bytes()
    is_json = name.endswith(".json")
    doc = json.loads(original) if is_json else tomllib.loads(original.decode())
    leaves = [p for p in _leaves(doc) if p]
    doc = _replace(doc, leaves[int(pick * len(leaves))], value)
    try:
        text = json.dumps(doc) if is_json else tomli_w.dumps(doc)
    except (TypeError, ValueError):
        return  # not representable in that format
    path.write_text(text)
    try:
        before = _outputs(scratch)
        result = _cli("acquire", scratch, "--frames", "2", "--force")
        _no_traceback(result)
        if result.exit_code != 0:
            _one_line_error(result, scratch)
            assert _outputs(scratch) == before
    finally:
        path.write_bytes(original)


@FUZZ
@given(
    name=st.sampled_from(["pattern.json", "calibration.toml", "capture.toml"]),
    edits=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=4),
)
def test_text_file_with_corrupt_bytes_is_refused_naming_it_or_runs(scratch, name, edits):
    path = scratch / name
    original = path.read_bytes()
    data = bytearray(original)
    for where, byte in edits:
        data[int(where * (len(data) - 1))] = byte
    path.write_bytes(bytes(data))
    try:
        before = _outputs(scratch)
        result = _cli("acquire", scratch, "--frames", "2", "--force")
        _no_traceback(result)
        if result.exit_code != 0:
            _one_line_error(result, scratch)
            assert _outputs(scratch) == before
    finally:
        path.write_bytes(original)


# --------------------------------------------------------------------------- pattern
def test_pattern_of_another_seed_is_warned_about(cap):
    good = load_pattern(cap / "pattern.json")
    other = new_pattern("sheet", seed=1, marker_edge_m=0.05, width_m=0.5, height_m=0.5)
    save_pattern(
        other.with_reference(other.reference_plane, good.colour_sigma), cap / "pattern.json"
    )
    result = _cli("acquire", cap)
    _no_traceback(result)
    assert result.exit_code == 0
    warning = [ln for ln in result.stderr.splitlines() if ln.startswith("clothcap: warning:")]
    assert len(warning) == 1
    assert str(cap / "pattern.json") in warning[0] and "is this the pattern printed" in warning[0]


def test_measuring_a_pattern_of_another_seed_is_refused(cap):
    other = new_pattern("sheet", seed=1, marker_edge_m=0.05, width_m=0.5, height_m=0.5)
    save_pattern(other, cap / "pattern.json")
    _one_line_error(_cli("pattern", "measure", cap), cap / "flat", "is it this pattern?")


# --------------------------------------------------------------------------- stage outputs
@FUZZ
@given(
    edits=st.lists(st.tuples(st.floats(0, 1), st.integers(0, 255)), min_size=1, max_size=4),
    cut=st.one_of(st.none(), st.floats(0, 1)),
)
def test_corrupt_frame_result_is_named_by_mesh_and_recomputed_by_acquire(scratch, edits, cut):
    path = frame_result_path(scratch, 5)
    original = path.read_bytes()
    data = bytearray(original)
    for where, byte in edits:
        data[int(where * (len(data) - 1))] = byte
    if cut is not None:
        data = data[: int(cut * len(data))]
    path.write_bytes(bytes(data))
    try:
        result = _cli("mesh", scratch, "--window", "4")
        _no_traceback(result)
        if result.exit_code != 0:
            _one_line_error(result, path)
        result = _cli("acquire", scratch)
        _no_traceback(result)
        assert result.exit_code == 0
        load_frame_result(path)
    finally:
        path.write_bytes(original)


def test_corrupt_mesh_file_is_named_by_export_and_rebuilt_by_mesh(cap):
    path = mesh_path(cap)
    path.write_bytes(path.read_bytes()[:1000])
    _one_line_error(_cli("export", cap), path, "not a readable mesh file")
    result = _cli("mesh", cap, "--window", "4")
    assert result.exit_code == 0, result.stderr
    assert _cli("export", cap).exit_code == 0


@pytest.mark.skipif(not BVH.exists(), reason="CMU clip not available")
def test_bvh_with_missing_joints_is_refused_listing_them(cap, tmp_path):
    head, motion = BVH.read_text().split("MOTION")
    lines = [ln for ln in motion.splitlines() if ln.strip()]
    bad = tmp_path / "no_knees.bvh"
    body = "\n".join(["Frames: 10", lines[1], *lines[2:12]])
    bad.write_text(re.sub(r"(Left|Right)Knee", r"\1Kn", head) + "MOTION\n" + body + "\n")
    before = _outputs(cap)
    _one_line_error(
        _cli("retarget", "basis", cap, "--skeleton", bad), bad, "missing joints", "knee_l"
    )
    assert _outputs(cap) == before


# --------------------------------------------------------------------------- runs
def test_second_run_on_a_capture_being_written_is_refused(cap):
    with capture_lock(cap):
        before = _outputs(cap)
        _one_line_error(_cli("acquire", cap, "--force"), cap, "another clothcap run")
        assert _outputs(cap) == before


def test_unreachable_or_malformed_scheduler_is_a_one_line_error(cap):
    import dask
    import distributed  # noqa: F401 - loads its config defaults before the override below

    # (dask.config.set on a key that does not exist yet deletes the whole "distributed"
    # table on exit, defaults included, breaking every later Client in this process.)

    _one_line_error(_cli("acquire", cap, "--scheduler", "localhost:8786"), "tcp://HOST:PORT")
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        _one_line_error(
            _cli("acquire", cap, "--force", "--scheduler", "tcp://127.0.0.1:9"),
            "tcp://127.0.0.1:9",
            "cannot connect",
        )
