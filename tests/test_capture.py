"""The capture folder: validation names what is wrong; writes are atomic."""

import shutil

import cv2
import numpy as np
import pytest

from clothcap import ClothcapError
from clothcap.camera import CameraGroup, look_at, save_calibration
from clothcap.io.atomic import atomic_path, write_text_atomic
from clothcap.io.captureinfo import CaptureInfo, save_capture_info
from clothcap.pattern import new_pattern, save_pattern
from clothcap.store.capture import open_capture


def _make_capture(root, n_frames=3, cams=("cam0", "cam1"), size=(64, 48), video=False):
    root.mkdir(parents=True, exist_ok=True)
    cameras = CameraGroup(
        tuple(look_at(c, [1 + i, 1, 1], [0, 0, 0], size=size) for i, c in enumerate(cams))
    )
    save_calibration(cameras, root / "calibration.toml")
    save_pattern(new_pattern("sheet"), root / "pattern.json")
    info = CaptureInfo(
        "t",
        24.0,
        10,
        n_frames,
        tuple(cams),
        "video" if video else "images",
        {"synthetic": {"seed": 1}},
    )
    save_capture_info(info, root)
    rng = np.random.default_rng(0)
    for c in cams:
        frames = [
            rng.integers(0, 255, (size[1], size[0], 3), dtype=np.uint8) for _ in range(n_frames)
        ]
        if video:
            (root / "footage").mkdir(exist_ok=True)
            out = cv2.VideoWriter(
                str(root / "footage" / f"{c}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 24, size
            )
            for f in frames:
                out.write(f)
            out.release()
        else:
            d = root / "footage" / c
            d.mkdir(parents=True, exist_ok=True)
            for k, f in enumerate(frames):
                cv2.imwrite(str(d / f"{10 + k:06d}.png"), f)
    return root


def test_valid_capture_opens_and_reads_frames(tmp_path):
    cap = open_capture(_make_capture(tmp_path / "c"))
    assert cap.camera_names == ("cam0", "cam1")
    assert list(cap.info.frames) == [10, 11, 12]
    assert cap.info.extra == {"synthetic": {"seed": 1}}
    assert cap.read_frame("cam1", 12).shape == (48, 64, 3)
    with pytest.raises(ClothcapError, match="outside"):
        cap.read_frame("cam1", 13)


def test_video_footage_is_readable(tmp_path):
    cap = open_capture(_make_capture(tmp_path / "v", video=True))
    assert cap.read_frame("cam0", 11).shape == (48, 64, 3)


def test_missing_camera_footage_is_named(tmp_path):
    root = _make_capture(tmp_path / "c")
    shutil.rmtree(root / "footage" / "cam1")
    with pytest.raises(ClothcapError, match="cam1.*no footage"):
        open_capture(root)


def test_camera_without_calibration_is_named(tmp_path):
    root = _make_capture(tmp_path / "c")
    save_calibration(
        CameraGroup((look_at("cam0", [1, 1, 1], [0, 0, 0], size=(64, 48)),)),
        root / "calibration.toml",
    )
    with pytest.raises(ClothcapError, match="no calibration for camera.*cam1"):
        open_capture(root)


def test_image_size_that_differs_from_calibration_is_refused(tmp_path):
    root = _make_capture(tmp_path / "c")
    for f in (root / "footage" / "cam0").iterdir():
        cv2.imwrite(str(f), np.zeros((40, 64, 3), np.uint8))
    with pytest.raises(ClothcapError, match="64x40.*64x48"):
        open_capture(root)


def test_frame_counts_that_differ_between_cameras_are_refused(tmp_path):
    root = _make_capture(tmp_path / "c")
    (root / "footage" / "cam1" / "000012.png").unlink()
    with pytest.raises(ClothcapError, match="1 of 3 frames missing \\(12\\)"):
        open_capture(root)


def test_short_video_is_refused(tmp_path):
    root = _make_capture(tmp_path / "v", video=True)
    info = CaptureInfo("t", 24.0, 10, 5, ("cam0", "cam1"), "video")
    save_capture_info(info, root)
    with pytest.raises(ClothcapError, match="has 3 frames, the capture declares 5"):
        open_capture(root)


def test_unreadable_image_is_named(tmp_path):
    root = _make_capture(tmp_path / "c")
    bad = root / "footage" / "cam0" / "000010.png"
    bad.write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    with pytest.raises(ClothcapError, match="000010.png: unreadable"):
        open_capture(root)
    cap = open_capture(root, check_footage=False)
    with pytest.raises(ClothcapError, match="000010.png: unreadable"):
        cap.read_frame("cam0", 10)


def test_folder_that_is_not_a_capture_says_so(tmp_path):
    with pytest.raises(ClothcapError, match="not a clothcap capture"):
        open_capture(tmp_path)
    (tmp_path / "capture.toml").write_text("[capture]\nformat = 'x'\n")
    with pytest.raises(ClothcapError, match="malformed capture description"):
        open_capture(tmp_path)


def test_atomic_write_leaves_nothing_when_interrupted(tmp_path):
    target = tmp_path / "out.txt"
    write_text_atomic(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("killed")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]
