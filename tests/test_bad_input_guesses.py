"""Bad input that clothcap used to guess about (issue 18, parts 6, 9 and 10; the corpus is
listed in docs/reliability.md): a lens model cut or padded, a greyscale image taken for a
blank one, a negative focal length called singular, a BVH's NaN blamed on its unit or a bad
value reported at the wrong line, smoothing that adds jitter to a short clip. Each case gives
one line ``clothcap: error: ...`` naming the file and the problem, or runs and says what it
did; never a traceback, and no earlier result is lost."""

import re
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from clothcap.camera.formats import read_calibration
from clothcap.correspond.framefile import load_frame_result
from clothcap.store.capture import open_capture
from clothcap.store.layout import frame_result_path
from tests._cli_checks import _cli, _no_traceback, _one_line_error, _outputs, _reported
from tests._tiny_capture import copy_capture, tiny_capture

pytestmark = pytest.mark.slow

CMU = Path("/work/shared/data/cmu-mocap")
BVH = CMU / "131_01.bvh"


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


def _image(root: Path, cam_index: int, frame: int) -> Path:
    cameras = open_capture(root, check_footage=False).camera_names
    return root / "footage" / cameras[cam_index] / f"{frame:06d}.png"


def _set_distortions(root: Path, cam: int, values) -> None:
    path = root / "calibration.toml"
    text = path.read_text()
    head, rest = text.split(f"[cam_{cam}]")
    old = re.search(r"distortions = .*", rest).group(0)
    path.write_text(head + f"[cam_{cam}]" + rest.replace(old, f"distortions = {list(values)}", 1))


def _distortions(root: Path, cam: int) -> list:
    return open_capture(root, check_footage=False).cameras[cam].distortions.tolist()


# --------------------------------------------------------------------------- lens models
def test_calibration_with_8_coefficients_is_used_whole(cap):
    """OpenCV's rational model: its terms reach the cameras, none dropped or padded."""
    five = _distortions(cap, 1)
    before = load_frame_result(frame_result_path(cap, 3)).points
    _set_distortions(cap, 1, [*five, 0.0, 0.0, 0.0])  # the same lens, rational model
    result = _cli("acquire", cap, "--frames", "3:4")
    _no_traceback(result)
    assert result.exit_code == 0, result.stderr
    assert len(_distortions(cap, 1)) == 8
    after = load_frame_result(frame_result_path(cap, 3)).points
    np.testing.assert_allclose(after, before, rtol=0, atol=1e-9)
    # A rational lens whose k4..k6 are not 0 projects differently: they are used.
    cams = open_capture(cap, check_footage=False).cameras
    lens = [*five, 0.02, -0.01, 0.005]
    _set_distortions(cap, 1, lens)
    moved = open_capture(cap, check_footage=False).cameras[1]
    assert moved.distortions.tolist() == lens
    assert np.abs(moved.project(after) - cams[1].project(after)).max() > 0.01


@pytest.mark.parametrize("count", [3, 6])
def test_calibration_with_a_count_opencv_has_no_model_for_is_refused(cap, count):
    _set_distortions(cap, 1, [0.01] * count)
    before = _outputs(cap)
    line = _one_line_error(
        _cli("acquire", cap, "--force"), cap / "calibration.toml", f"{count} distortion coeff"
    )
    assert "[cam_1] (camera 'cam1')" in line and "4, 5, 8, 12 or 14" in line
    assert _outputs(cap) == before


def test_rational_calibration_converts_through_every_format_and_back(cap, tmp_path):
    lens = [*_distortions(cap, 1), 0.02, -0.01, 0.005]
    _set_distortions(cap, 1, lens)
    src = cap / "calibration.toml"
    for dst in ("rig.yaml", "rig.xml", "colmap", "back.toml"):
        result = _cli("calibration", "convert", src, tmp_path / dst)
        _no_traceback(result)
        assert result.exit_code == 0, result.output
        assert read_calibration(tmp_path / dst)[1].distortions.tolist() == lens
        src = tmp_path / dst


def test_thin_prism_calibration_is_refused_by_colmap_writing_nothing(cap, tmp_path):
    _set_distortions(cap, 2, [*_distortions(cap, 2), 0, 0, 0, 0.001, 0, 0, 0])
    result = _cli("calibration", "convert", cap / "calibration.toml", tmp_path / "model")
    _one_line_error(result, tmp_path / "model", "camera 'cam2' has distortion terms s1")
    assert not (tmp_path / "model").exists()
    ok = _cli("calibration", "convert", cap / "calibration.toml", tmp_path / "rig.yaml")
    assert ok.exit_code == 0 and len(read_calibration(tmp_path / "rig.yaml")[2].distortions) == 12


@pytest.mark.parametrize("axis", ["fx", "fy"])
def test_negative_focal_length_is_refused_naming_file_and_camera(cap, axis):
    path = cap / "calibration.toml"
    text = path.read_text()
    head, rest = text.split("[cam_2]")
    matrix = re.search(r"matrix = (.*)", rest).group(1)
    K = np.array(eval(matrix))  # noqa: S307 - our own numbers
    K[(0, 0) if axis == "fx" else (1, 1)] *= -1
    path.write_text(head + "[cam_2]" + rest.replace(matrix, repr(K.tolist()), 1))
    before = _outputs(cap)
    line = _one_line_error(_cli("acquire", cap, "--force"), path, "[cam_2] (camera 'cam2')")
    assert "the focal length must be positive" in line and f"{axis} = -" in line
    assert "singular" not in line
    assert _outputs(cap) == before


# --------------------------------------------------------------------------- greyscale footage
def test_greyscale_image_is_reported_as_greyscale_and_its_view_skipped(cap):
    path = _image(cap, 0, 5)
    cv2.imwrite(str(path), cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2GRAY))
    before = _outputs(cap)
    line = _reported(_cli("acquire", cap), 5, path, "image is greyscale", "colour images")
    assert "no markers" not in line and "blank" not in line
    after = _outputs(cap)
    changed = {k for k in before if before[k] != after.get(k)}
    assert all("000005" in k or k.endswith("summary.json") for k in changed), changed


def test_greyscale_image_stored_as_rgb_is_reported_as_greyscale(cap):
    path = _image(cap, 1, 7)
    grey = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2GRAY)
    cv2.imwrite(str(path), cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR))  # three equal channels
    line = _reported(_cli("acquire", cap), 7, path, "image is greyscale")
    assert "blank" not in line


def test_first_image_greyscale_refuses_the_capture(cap):
    path = _image(cap, 2, 0)
    cv2.imwrite(str(path), cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2GRAY))
    before = _outputs(cap)
    _one_line_error(_cli("acquire", cap, "--force"), path, "image is greyscale", "colour")
    assert _outputs(cap) == before


# --------------------------------------------------------------------------- BVH values
def _bad_bvh(tmp_path: Path, value: str, blank_lines: int = 3) -> tuple[Path, int]:
    """A copy of the clip with ``value`` as the 5th number of its 40th keyframe and blank
    lines in its hierarchy; returns it and that value's line in the file."""
    lines = BVH.read_text().splitlines()
    k = lines.index("MOTION") + 3 + 40
    tok = lines[k].split()
    tok[4] = value
    lines[k] = " ".join(tok)
    for _ in range(blank_lines):
        lines.insert(10, "")
    out = tmp_path / "bad.bvh"
    out.write_text("\n".join(lines) + "\n")
    return out, k + 1 + blank_lines


@pytest.mark.skipif(not BVH.exists(), reason="CMU clip not available")
@pytest.mark.parametrize(
    "value, unit, words",
    [
        ("nan", None, "frame 40 value 5 is 'nan', not a finite value"),
        ("nan", "cm", "frame 40 value 5 is 'nan', not a finite value"),
        ("inf", "cmu", "frame 40 value 5 is 'inf', not a finite value"),
        ("12.5x", None, "frame 40 value 5 is '12.5x', not a number"),
    ],
)
def test_bad_bvh_value_is_named_at_its_line(cap, tmp_path, value, unit, words):
    bad, line = _bad_bvh(tmp_path, value)
    before = _outputs(cap)
    args = ["retarget", "basis", cap, "--skeleton", bad] + (["--unit", unit] if unit else [])
    msg = _one_line_error(_cli(*args), bad, f"line {line}: {words}")
    assert "unit" not in msg
    assert _outputs(cap) == before


# --------------------------------------------------------------------------- short clips
def test_clip_too_short_to_smooth_is_meshed_unsmoothed_and_says_so(cap):
    info = (cap / "capture.toml").read_text()
    (cap / "capture.toml").write_text(info.replace("n_frames = 12", "n_frames = 6"))
    before = {k: v for k, v in _outputs(cap).items() if not k.startswith("mesh")}
    result = _cli("mesh", cap, "--window", "4")
    _no_traceback(result)
    assert result.exit_code == 0, result.stderr
    lines = [ln for ln in result.output.splitlines() if "smoothing skipped" in ln]
    assert len(lines) == 1, result.output
    assert "smoothing skipped on 6 frame(s) (0-5): runs of fewer than 11 frames" in lines[0]
    assert lines[0].startswith(str(cap / "mesh" / "meshes.npz"))
    after = {k: v for k, v in _outputs(cap).items() if not k.startswith("mesh")}
    assert after == before
    # The whole 12 frames are smoothed, and nothing is said.
    (cap / "capture.toml").write_text(info)
    result = _cli("mesh", cap, "--window", "4")
    assert result.exit_code == 0 and "smoothing skipped" not in result.output
