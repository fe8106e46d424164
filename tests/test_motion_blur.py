"""Motion blur measured from the images alone (issue 16): the estimate against images blurred
by a known line kernel, its storage with the detections, and the warning acquire prints."""

import html
import json
import shutil

import cv2
import numpy as np
import pytest

from clothcap.analysis.capture_report import report_capture
from clothcap.detect import detect_frame, load_detections, save_detections
from clothcap.detect.blur import blur_warnings, estimate_motion_blur, frame_ranges
from clothcap.stages.acquire import acquire_capture
from clothcap.store.capture import open_capture
from clothcap.store.layout import acquire_summary_path
from tests._cli_checks import _cli
from tests._tiny_capture import copy_capture, tiny_capture


def _print(seed: int = 0, size=(320, 240), edge_px: float = 16.0) -> np.ndarray:
    """A printed sheet: rows of coloured triangles with white gaps, turned and tilted."""
    rng = np.random.default_rng(seed)
    w, h = size
    img = np.full((h, w, 3), 235, np.uint8)
    turn = np.deg2rad(rng.uniform(0, 60))
    rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
    row = edge_px * np.sqrt(3) / 2
    n = int(np.hypot(w, h) / 2 / row) + 2  # rows and columns around the centre that show
    for j in range(-n, n):
        for i in range(-n, n):
            x0, y0 = (i - 0.5) * edge_px + (j % 2) * edge_px / 2, (j - 0.5) * row
            for up in (0, 1):
                if up:
                    tri = [(x0, y0), (x0 + edge_px, y0), (x0 + edge_px / 2, y0 + row)]
                else:
                    tri = [(x0 + edge_px / 2, y0 + row), (x0 + 1.5 * edge_px, y0 + row)]
                    tri.append((x0 + edge_px, y0))
                tri = np.asarray(tri)
                tri = (tri - tri.mean(0)) * 0.82 + tri.mean(0)  # the white gap
                pts = tri @ rot.T + (w / 2, h / 2)
                hsv = np.uint8([[[rng.integers(0, 180), rng.integers(120, 256), 230]]])
                colour = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].tolist()
                cv2.fillPoly(img, [np.round(pts * 8).astype(np.int32)], colour, cv2.LINE_AA, 3)
    # Seen by a camera: in perspective, the sheet tilted away (no print is a perfect
    # lattice in an image), through a lens of 0.5 px blur.
    corners = np.float32([[0, 0], [w, 0], [w, h], [0, h]])
    shrink = rng.uniform(0.15, 0.3) * w
    tilted = corners + np.float32([[shrink, 0], [-shrink, 0], [0, 0], [0, 0]])
    warp = cv2.getPerspectiveTransform(corners, tilted)
    img = cv2.warpPerspective(img, warp, (w, h), flags=cv2.INTER_AREA, borderValue=(235,) * 3)
    return cv2.GaussianBlur(img, (0, 0), 0.5)


def _line_kernel(length: float, angle_deg: float) -> np.ndarray:
    """A line of ``length`` pixels at ``angle_deg`` (image x = 0, y down), area-sampled."""
    n = int(np.ceil(length)) + 3
    n += 1 - n % 2
    fine = np.zeros((8 * n, 8 * n), np.float32)
    t = np.deg2rad(angle_deg)
    for s in np.linspace(-length / 2, length / 2, 50 * n):
        fine[int(round(4 * n + 8 * s * np.sin(t))), int(round(4 * n + 8 * s * np.cos(t)))] += 1
    k = cv2.resize(fine, (n, n), interpolation=cv2.INTER_AREA)
    return k / k.sum()


def _noisy(img: np.ndarray, seed: int = 1) -> np.ndarray:
    """Sensor noise after the blur (as a camera adds it)."""
    noise = np.random.default_rng(seed).normal(0, 2.0, img.shape)
    return np.clip(img + noise, 0, 255).astype(np.uint8)


@pytest.mark.parametrize(("length", "angle"), [(10, 40), (12, 0), (16, 110), (24, 75)])
def test_blur_length_and_direction_of_a_known_line_kernel(length, angle):
    # Three prints (turns, tilts and colours): the median estimate.
    found = []
    for seed in range(3):
        blurred = _noisy(
            cv2.filter2D(_print(seed=10 * length + seed), -1, _line_kernel(length, angle))
        )
        found.append(estimate_motion_blur(blurred))
    assert min(b.n_tiles for b in found) >= 4
    lengths = sorted(b.length_px for b in found)
    assert abs(lengths[1] - length) <= 0.2 * length + 1, found
    off = [abs((b.direction_deg - angle + 90) % 180 - 90) for b in found]
    assert sorted(off)[1] <= 20, found


def test_sharp_print_reads_no_blur():
    for seed in range(3):
        b = estimate_motion_blur(_noisy(_print(seed=seed)))
        assert b.n_tiles >= 4 and b.length_px < 2.0, b  # "blurred" starts at 3 px


def test_no_print_no_tiles():
    grey = np.full((240, 320, 3), 128, np.uint8)
    b = estimate_motion_blur(_noisy(grey))
    assert b.n_tiles == 0 and b.length_px == 0


def test_detections_carry_blur_through_their_file(tmp_path):
    img = _noisy(cv2.filter2D(_print(seed=3), -1, _line_kernel(12, 30)))
    det = detect_frame(img)
    assert det.blur is not None and det.blur.length_px > 8
    back = load_detections(save_detections(tmp_path / "000000.npz", det))
    assert back.blur == det.blur


def test_frame_ranges_bridge_one_missing_frame():
    assert frame_ranges([1, 2, 3, 5, 6, 9]) == ((1, 6), (9, 9))
    assert frame_ranges([4]) == ((4, 4),)


def test_blur_warning_names_cameras_frames_and_a_shutter():
    blurred = {f: (8.0, 10.0) for f in range(3, 7)}
    sharp = {f: (0.0, 0.5) for f in range(10)}
    table = {
        "cam0": {**sharp, **blurred},
        "cam1": dict(sharp),
        "cam2": {**sharp, **blurred, 9: (6.0, 7.0)},
        # What sharp footage of small markers can read (the print, not blur): no warning.
        "cam3": {**sharp, 4: (4.2, 6.0)},
    }
    speed = {c: {f: 16.0 for f in range(10)} for c in table}
    (line,) = blur_warnings({c: table[c] for c in ("cam0", "cam1")}, speed, 24.0)
    assert line.startswith("cam0: frames 3-6 blurred by 8 px (median), up to 10 px;"), line
    # 8 px of 16 px per frame: the shutter is open half of 1/24 s; 10 px -> 2 px: 1/240 s.
    assert "1/250 s or shorter" in line and "about 1/48 s" in line, line
    lines = blur_warnings(table, speed, 24.0)
    assert len(lines) == 2 and lines[0].startswith("cam0: frames 3-6 "), lines
    assert lines[1].startswith("cam2: frames 3-6, 9 "), lines
    assert not any("cam1" in ln or "cam3" in ln for ln in lines)
    # Without the markers' speed: how many times shorter.
    (line,) = blur_warnings({"cam0": table["cam0"]})
    assert line.endswith("a shutter 5 times shorter would keep it under 2 px"), line
    assert blur_warnings({"cam1": sharp}, speed, 24.0) == []


def test_acquire_stores_blur_per_camera_and_frame(tmp_path):
    root = copy_capture(tiny_capture(), tmp_path / "cap")
    shutil.rmtree(root / "detect", ignore_errors=True)
    cap = open_capture(root)
    summary = acquire_capture(cap, cap.info.frames[:3], progress=False)
    assert not any("motion blur" in w for w in summary.warnings), summary.warnings
    doc = json.loads(acquire_summary_path(root).read_text())["motion_blur"]
    assert sorted(doc) == sorted(cap.camera_names)
    for cam in cap.camera_names:
        assert sorted(doc[cam]) == [str(f) for f in cap.info.frames[:3]]
        for cell in doc[cam].values():
            assert 0 <= cell["median_px"] < 2 and cell["speed_px_per_frame"] > 0, cell


def test_acquire_warns_which_cameras_and_frames_are_blurred(tmp_path):
    root = copy_capture(tiny_capture(), tmp_path / "cap")
    cap = open_capture(root)
    names = cap.camera_names
    kernel = _line_kernel(12, 30)
    for cam in (names[0], names[2]):
        for f in (1, 2):
            path = root / "footage" / cam / f"{f:06d}.png"
            cv2.imwrite(str(path), cv2.filter2D(cv2.imread(str(path)), -1, kernel))
    result = _cli("acquire", root, "--frames", "0:4", "--workers", "1")
    assert result.exit_code == 0, (result.output, result.stderr)
    lines = [ln for ln in result.stderr.splitlines() if "motion blur" in ln]
    assert len(lines) == 1, result.stderr
    assert f"warning: motion blur: {names[0]}, {names[2]}: frames 1-2 blurred by" in lines[0]
    assert "shorter would keep it under 2 px" in lines[0], lines[0]
    doc = json.loads(acquire_summary_path(root).read_text())["motion_blur"]
    assert doc[names[0]]["1"]["median_px"] > 8 and doc[names[1]]["1"]["median_px"] < 2
    # The report shows it: a plot per camera over the frames, and the same warning.
    page = report_capture(open_capture(root)).read_text()
    assert 'id="section-motion-blur"' in page
    assert lines[0].split("motion blur: ", 1)[1] in html.unescape(page)
