"""The capture folder: validation names what is wrong; writes are atomic."""

import shutil

import cv2
import imageio_ffmpeg
import numpy as np
import pytest

from clothcap import ClothcapError
from clothcap.camera import CameraGroup, look_at, save_calibration
from clothcap.detect import COMPRESSED_DENOISE_PX, COMPRESSED_UNMIX_PX, DetectParams
from clothcap.io.atomic import atomic_path, write_text_atomic
from clothcap.io.captureinfo import CaptureInfo, load_capture_info, save_capture_info
from clothcap.io.footage import VideoReader, read_video_frame
from clothcap.pattern import new_pattern, save_pattern
from clothcap.stages.acquire import footage_detect_params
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


def _bars(k: int, size=(64, 48)) -> np.ndarray:
    """Frame k of a test video: two bars that move with k (every frame differs)."""
    w, h = size
    img = np.full((h, w, 3), 40, np.uint8)
    img[:, (5 * k) % w :][:, :6] = (230, 60, 30)
    img[(3 * k) % h :][:5] = (20, 200, 90)
    return img


def _write_h264(path, n: int, size=(64, 48)) -> list[np.ndarray]:
    """An H.264 mp4 of n frames (key frame every 7, B-frames) and its frames as FFmpeg itself
    decodes them (rgb24): the reference a reader must reproduce."""
    writer = imageio_ffmpeg.write_frames(
        str(path), size, fps=24, codec="libx264", output_params=["-g", "7", "-bf", "2"]
    )
    writer.send(None)
    for k in range(n):
        writer.send(_bars(k, size).tobytes())
    writer.close()
    frames = imageio_ffmpeg.read_frames(str(path))
    next(frames)  # the metadata
    return [np.frombuffer(b, np.uint8).reshape(size[1], size[0], 3) for b in frames]


def test_sequential_video_reading_is_frame_accurate(tmp_path):
    path = tmp_path / "cam0.mp4"
    reference = _write_h264(path, 30)
    assert len(reference) == 30
    reader = VideoReader(path)
    # forward, skipping, back (reopens), the last frame, and frame n read alone
    for n in (0, 1, 5, 17, 3, 29, 28, 12):
        assert np.array_equal(reader.read(n), reference[n]), n
    for n in (0, 13, 29):
        assert np.array_equal(read_video_frame(path, n), reference[n]), n
    assert not np.array_equal(reference[12], reference[13])  # the check can fail
    with pytest.raises(ClothcapError, match="cam0.mp4: has no frame 30"):
        reader.read(30)
    assert np.array_equal(reader.read(2), reference[2])  # usable after the error


def _video_capture(root, n_frames, lengths, offsets):
    """A capture of mp4 footage, cam0 and cam1 with videos of ``lengths`` frames; returns
    the folder and each camera's reference frames."""
    root = _make_capture(root, n_frames=n_frames)
    reference = {}
    for c, n in lengths.items():
        shutil.rmtree(root / "footage" / c)
        reference[c] = _write_h264(root / "footage" / f"{c}.mp4", n)
    info = CaptureInfo("t", 24.0, 10, n_frames, ("cam0", "cam1"), "video", frame_offset=offsets)
    save_capture_info(info, root)
    return root, reference


def test_frame_offset_shifts_a_cameras_video(tmp_path):
    root, ref = _video_capture(tmp_path / "v", 4, {"cam0": 4, "cam1": 7}, {"cam1": 3})
    assert '[frame_offset]\n"cam1" = 3' in (root / "capture.toml").read_text()
    cap = open_capture(root)
    assert (cap.info.offset("cam0"), cap.info.offset("cam1")) == (0, 3)
    for f in (13, 10, 12, 11):  # capture frame f is video frame f - first_frame + offset
        assert np.array_equal(cap.read_frame("cam0", f), ref["cam0"][f - 10]), f
        assert np.array_equal(cap.read_frame("cam1", f), ref["cam1"][f - 10 + 3]), f
    cap.close()
    info = load_capture_info(root)
    save_capture_info(
        CaptureInfo("t", 24.0, 10, 4, info.camera_names, "video", frame_offset={"cam1": 4}), root
    )
    with pytest.raises(
        ClothcapError, match="cam1.mp4: has 7 frames, the capture declares 4 from its frame 4"
    ):
        open_capture(root)


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ("cam9 = 2", "names camera\\(s\\) cam9 not in cameras"),
        ("cam1 = -1", "cam1 is negative"),
        ("cam1 = 1.5", "frame_offset.cam1 must be an integer"),
    ],
)
def test_bad_frame_offset_is_named(tmp_path, table, message):
    root = _make_capture(tmp_path / "c")
    path = root / "capture.toml"
    path.write_text(path.read_text() + f"\n[frame_offset]\n{table}\n")
    with pytest.raises(ClothcapError, match=f"capture.toml: malformed.*{message}"):
        open_capture(root)


def test_frame_offset_of_image_footage_shifts_file_numbers(tmp_path):
    root = _make_capture(tmp_path / "c", n_frames=2)
    info = load_capture_info(root)
    folder = root / "footage" / "cam1"
    for k in (11, 10):
        (folder / f"{k:06d}.png").rename(folder / f"{k + 5:06d}.png")
    with pytest.raises(ClothcapError, match="cam1: 2 of 2 frames missing"):
        open_capture(root)
    shifted = CaptureInfo("t", 24.0, 10, 2, info.camera_names, frame_offset={"cam1": 5})
    save_capture_info(shifted, root)
    cap = open_capture(root)
    assert cap.frame_path("cam1", 11).name == "000016.png"
    assert cap.read_frame("cam1", 11).shape == (48, 64, 3)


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


def test_detection_denoises_jpeg_footage_only(tmp_path):
    """The bilateral filter smooths JPEG blocks; H.264 frames are deblocked already and the
    filter blends small markers (wide real-camera drop as H.264: 0.909 -> 0.960 recovered
    without it), lossless frames only lose by it."""
    jpeg_root = _make_capture(tmp_path / "j")
    for path in sorted((jpeg_root / "footage").rglob("*.png")):
        cv2.imwrite(str(path.with_suffix(".jpg")), cv2.imread(str(path)))
        path.unlink()
    chosen = {
        name: footage_detect_params(open_capture(root), DetectParams()).denoise_px
        for name, root in (
            ("png", _make_capture(tmp_path / "p")),
            ("video", _make_capture(tmp_path / "v", video=True)),
            ("jpeg", jpeg_root),
        )
    }
    assert chosen == {"png": 0, "video": 0, "jpeg": COMPRESSED_DENOISE_PX}
    given = DetectParams(denoise_px=3)
    assert footage_detect_params(open_capture(jpeg_root), given).denoise_px == 3

    # Luma cells and chroma unmixing (issue 16): JPEG's 4:2:0 chroma only.
    def steps(root, given=None):
        p = footage_detect_params(open_capture(root), given or DetectParams())
        return p.luma_cells, p.unmix_sigma_px

    roots = {"png": tmp_path / "p", "video": tmp_path / "v", "jpeg": jpeg_root}
    chosen = {name: steps(root) for name, root in roots.items()}
    assert chosen == {"png": (False, 0), "video": (False, 0), "jpeg": (True, COMPRESSED_UNMIX_PX)}
    assert steps(jpeg_root, DetectParams(luma_cells=False, unmix_sigma_px=0)) == (False, 0)
