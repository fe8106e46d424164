"""The studio's real camera (issue 16 part 1): the sensor functions, the print on fabric, the
lens distortion as calibration.toml states it, and a tiny ``real`` capture read back through
clothcap's footage readers for each delivery (PNG, JPEG 4:2:0, H.264 mp4)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from clothcap.camera.calibfile import load_calibration, save_calibration
from clothcap.camera.model import CameraGroup, look_at
from clothcap.io.footage import read_video_frame, read_video_frames
from clothcap.pattern import new_pattern
from clothcap.pattern.colour import srgb_to_linear
from clothcap.store.capture import open_capture
from clothcap.synth import render
from clothcap.synth.delivery import redeliver
from clothcap.synth.fabric import Fabric, printed_colours, weave
from clothcap.synth.render import (
    RenderOptions,
    SceneGeometry,
    printed_cloth,
    render_view,
)
from clothcap.synth.scenes import SCENES
from clothcap.synth.sensor import (
    REAL_K1_RANGE,
    RealCamera,
    camera_colour_response,
    demosaic,
    mosaic_rggb,
    optical_blur,
    poisson_gaussian_noise,
    real_sensor,
)
from clothcap.synth.studio import flat_layout, scene_rig, studio_lights, write_capture
from tests._cli_checks import _cli, _one_line_error
from tests._tiny_capture import _Motion, ripple


@pytest.mark.parametrize("method", ["bilinear", "ea", "vng"])
def test_demosaic_of_a_flat_colour_mosaic_returns_it(method):
    colour = np.array([200, 90, 30], dtype=np.uint8)
    rgb = np.broadcast_to(colour, (12, 16, 3))
    raw = mosaic_rggb(rgb)
    assert raw[0, 0] == 200 and raw[0, 1] == 90 and raw[1, 0] == 90 and raw[1, 1] == 30
    out = demosaic(raw, method)
    # Away from the border every interpolation sees only this colour.
    assert np.abs(out[2:-2, 2:-2].astype(int) - colour).max() <= 1
    if method != "vng":
        out16 = demosaic(raw.astype(np.uint16) * 16, method)
        assert np.abs(out16[2:-2, 2:-2].astype(int) - colour.astype(int) * 16).max() <= 16


def test_a_red_mosaic_site_is_red_not_blue():
    """OpenCV names Bayer codes by the second row: the RGGB sensor is its "BG" code."""
    rgb = np.zeros((8, 8, 3), dtype=np.uint8)
    rgb[..., 0] = 255
    out = demosaic(mosaic_rggb(rgb))
    assert out[3:5, 3:5, 0].min() == 255 and out[3:5, 3:5, 2].max() == 0


def test_gain_and_white_balance_are_recovered_from_a_grey_target():
    grey = np.full((64, 64, 3), 0.4)
    response_1 = camera_colour_response(7, 1)
    for camera in range(4):
        response = camera_colour_response(7, camera)
        assert abs(response.gain - 1) <= 0.07 and np.abs(response.white_balance - 1).max() <= 0.03
        image = real_sensor(grey, response, RealCamera(), 1.0, np.random.default_rng(camera))
        measured = srgb_to_linear(image[8:-8, 8:-8].reshape(-1, 3).mean(axis=0) / 255) / 0.4
        np.testing.assert_allclose(measured, response.factors, rtol=0.01)
    # Seeded: the same camera of the same scene always; another camera differs.
    np.testing.assert_array_equal(camera_colour_response(7, 1).factors, response_1.factors)
    assert camera_colour_response(7, 1).gain != camera_colour_response(7, 2).gain


def test_poisson_gaussian_noise_has_the_model_variance():
    rng = np.random.default_rng(0)
    signal = np.full(200_000, 0.3)
    out = poisson_gaussian_noise(signal, 4000.0, 0.002, rng)
    assert abs(out.mean() - 0.3) < 2e-4
    assert out.var() == pytest.approx(0.3 / 4000 + 0.002**2, rel=0.03)


def test_optical_blur_keeps_energy_and_spreads_a_point_by_sigma():
    image = np.zeros((31, 31))
    image[15, 15] = 1.0
    out = optical_blur(image, 0.5)
    assert out.sum() == pytest.approx(1.0)
    x = np.arange(31) - 15
    assert np.sqrt((out.sum(axis=0) * x**2).sum()) == pytest.approx(0.5, abs=0.05)
    assert np.array_equal(optical_blur(image, 0.0), image)


def test_printer_profile_shifts_colours_a_little_and_per_garment():
    srgb = np.random.default_rng(0).uniform(0, 1, (50, 3))
    a, b = printed_colours(srgb, 1), printed_colours(srgb, 2)
    assert np.array_equal(a, printed_colours(srgb, 1))
    assert 0.005 < np.abs(a - srgb).mean() < 0.08
    assert np.abs(a - b).mean() > 0.005
    w = weave(np.linspace(0, 0.03, 4001), np.linspace(0, 0.017, 4001), Fabric())
    assert abs(w.mean() - 1) < 0.01 and w.max() <= 1.06 + 1e-9


def _flat_scene(k1: float, fabric: Fabric | None = None):
    pattern = new_pattern("sheet", seed=3, marker_edge_m=0.05, width_m=0.5, height_m=0.35)
    cam = look_at("cam0", [0, 0, 1.0], [0, 0, 0], size=(160, 120), fov_x_deg=60)
    cam = dataclasses.replace(cam, distortions=np.array([k1, 0.0, 0.0, 0.0, 0.0]))
    m = pattern.n_markers
    corners = flat_layout(pattern, cam, fill=0.98)
    cloth = printed_cloth(
        pattern, corners.reshape(-1, 3), np.arange(3 * m).reshape(m, 3), fabric=fabric
    )
    return pattern, cam, corners, cloth


def test_distortion_in_calibration_toml_is_the_distortion_in_the_images(tmp_path):
    """Markers' pixel centroids in a k1 = -0.15 render land where the calibration written
    to calibration.toml and read back projects them (within 0.5 px); a pinhole model is off
    by pixels near the corners."""
    k1 = REAL_K1_RANGE[0]
    _, cam, corners, cloth = _flat_scene(k1)
    save_calibration(CameraGroup((cam,)), tmp_path / "calibration.toml")
    loaded = load_calibration(tmp_path / "calibration.toml")["cam0"]
    assert loaded.distortions[0] == pytest.approx(k1)
    options = RenderOptions(supersample=1, real=RealCamera())
    ids = render_view(cam, SceneGeometry(cloth), studio_lights([0, 0, 0]), options).marker_ids
    yy, xx = np.mgrid[0 : ids.shape[0], 0 : ids.shape[1]]
    counts = np.bincount(ids[ids >= 0], minlength=len(corners))
    full = np.flatnonzero(counts >= 12)
    # Only markers whole in the image (their projected corners inside, with a margin).
    px = loaded.project(corners.reshape(-1, 3)).reshape(-1, 3, 2)
    inside = (px.min(axis=1) > 1).all(axis=1) & (px[..., 0].max(axis=1) < 158)
    inside &= px[..., 1].max(axis=1) < 118
    full = full[inside[full]]
    assert len(full) > 20
    sel = ids >= 0
    cx = np.bincount(ids[sel], xx[sel], len(corners))[full] / counts[full]
    cy = np.bincount(ids[sel], yy[sel], len(corners))[full] / counts[full]
    seen = np.stack([cx, cy], axis=1)
    predicted = loaded.project(corners[full].mean(axis=1))
    assert np.median(np.linalg.norm(seen - predicted, axis=1)) < 0.5
    pinhole = dataclasses.replace(loaded, distortions=np.zeros(5)).project(
        corners[full].mean(axis=1)
    )
    assert np.linalg.norm(seen - pinhole, axis=1).max() > 2.0


def test_ink_bleeds_into_the_gaps_and_the_print_keeps_its_ids():
    _, cam, _, sharp = _flat_scene(-0.1)
    _, _, _, bled = _flat_scene(-0.1, Fabric(weave_amplitude=0.0))
    studio = studio_lights([0, 0, 0])
    options = RenderOptions(supersample=1, noise_sigma=0.0, full_well=0.0)
    a = render_view(cam, SceneGeometry(sharp), studio, options)
    b = render_view(cam, SceneGeometry(bled), studio, options)
    assert np.array_equal(a.marker_ids, b.marker_ids)
    gap = (a.marker_ids < 0) & (a.image.min(axis=2) > 100)  # the white gaps, not background
    printed = a.marker_ids >= 0
    assert np.array_equal(a.image[printed], b.image[printed])
    changed = np.abs(a.image.astype(int) - b.image)[gap].max(axis=1) > 3
    assert 0.05 < changed.mean() < 0.9


@pytest.fixture(scope="module")
def real_capture(tmp_path_factory):
    """A tiny real-camera capture: 3 frames x 2 cameras at 160x120, PNG."""
    pattern = new_pattern("sheet", seed=0, marker_edge_m=0.05, width_m=0.5, height_m=0.5)
    motion = _Motion(ripple(pattern.garment.rest_vertices, 3), (), 24.0, 0.0)
    spec = dataclasses.replace(SCENES["drop"], n_cameras=2, size=(160, 120))
    options = RenderOptions(supersample=1, real=RealCamera(), motion_blur=0.1)
    out = tmp_path_factory.mktemp("real") / "png"
    rig = scene_rig(spec, motion, 0, k1_range=REAL_K1_RANGE)
    write_capture(out, pattern, motion, rig, options, name="tiny", progress=False)
    return out


def test_a_real_capture_has_its_camera_in_capture_toml_and_calibration(real_capture):
    cap = open_capture(real_capture)
    synthetic = cap.info.extra["synthetic"]
    assert synthetic["camera"] == "real" and len(synthetic["camera_gain"]) == 2
    assert synthetic["indirect_samples"] > 0 and synthetic["light_radius_m"] > 0
    for cam in cap.cameras:
        assert REAL_K1_RANGE[0] <= cam.distortions[0] <= REAL_K1_RANGE[1]
    frame = cap.read_frame("cam0", 0)
    assert frame.shape == (120, 160, 3) and frame.std() > 10
    assert len(cap.read_flat("cam1")) >= 1


def test_jpeg_delivery_reads_back_as_the_same_sensor_images(real_capture, tmp_path):
    jpeg = redeliver(real_capture, tmp_path / "jpeg", jpeg_quality=80)
    png, cap = open_capture(real_capture), open_capture(jpeg)
    assert cap.frame_path("cam0", 1).suffix == ".jpg"
    assert all(p.suffix == ".jpg" for p in cap.flat_paths("cam0"))
    # 4:2:0: the JPEG's chroma planes are stored at half resolution.
    data = cap.frame_path("cam0", 1).read_bytes()
    sof = data.index(b"\xff\xc0")
    assert data[sof + 11] == 0x22 and data[sof + 14] == 0x11  # Y 2x2, Cb 1x1
    for frame in cap.info.frames:
        a, b = png.read_frame("cam1", frame).astype(float), cap.read_frame("cam1", frame)
        assert 25 < 10 * np.log10(255**2 / np.mean((a - b) ** 2)) < 60


def test_mp4_delivery_reads_back_frame_by_frame(real_capture, tmp_path):
    video = redeliver(real_capture, tmp_path / "mp4", video_bitrate=2_000_000)
    png, cap = open_capture(real_capture), open_capture(video)
    assert cap.info.footage == "video" and cap.video_path("cam0").suffix == ".mp4"
    sequential = dict(read_video_frames(cap.video_path("cam0")))
    assert sorted(sequential) == list(range(cap.info.n_frames))
    for frame in cap.info.frames:
        alone = cap.read_frame("cam0", frame)
        assert np.array_equal(alone, sequential[frame - cap.info.first_frame])
        assert np.array_equal(alone, read_video_frame(cap.video_path("cam0"), frame))
        a = png.read_frame("cam0", frame).astype(float)
        assert 22 < 10 * np.log10(255**2 / np.mean((a - alone) ** 2))


def test_mp4_written_by_the_studio_is_a_capture_clothcap_reads(tmp_path):
    pattern = new_pattern("sheet", seed=1, marker_edge_m=0.05, width_m=0.5, height_m=0.5)
    motion = _Motion(ripple(pattern.garment.rest_vertices, 2), (), 24.0, 0.0)
    spec = dataclasses.replace(SCENES["drop"], n_cameras=1, size=(96, 64))
    options = RenderOptions(supersample=1, real=RealCamera())
    rig = scene_rig(spec, motion, 1)
    out = write_capture(
        tmp_path / "v", pattern, motion, rig, options, name="v", progress=False, video_bitrate=10**6
    )
    cap = open_capture(out)
    assert cap.info.footage == "video" and cap.read_frame("cam0", 1).shape == (64, 96, 3)
    flats = cap.flat_paths("cam0")
    assert flats and {p.suffix for p in flats} == {".jpg"}
    assert not list((out / "footage").glob(".*tmp*"))


def test_cli_synth_real_mp4_reports_the_median_marker(tmp_path):
    out = tmp_path / "cap"
    args = ("synth", "drop", "-o", out, "--n-frames", "2", "--cameras", "2", "--size", "64x48")
    result = _cli(*args, "--camera", "real", "--shutter", "1/250", "--mp4", "--bitrate", "0.5")
    assert result.exit_code == 0, result.stderr
    assert "median visible marker" in result.output
    cap = open_capture(out)
    synthetic = cap.info.extra["synthetic"]
    assert cap.info.footage == "video" and synthetic["camera"] == "real"
    assert synthetic["motion_blur"] == pytest.approx(24 / 250)
    assert synthetic["video_bitrate"] == 500_000
    assert cap.read_frame("cam1", 1).shape == (48, 64, 3)


def test_cli_synth_refuses_a_shutter_longer_than_a_frame(tmp_path):
    out = tmp_path / "cap"
    _one_line_error(_cli("synth", "drop", "-o", out, "--shutter", "1/10"), "1/24 s")
    _one_line_error(_cli("synth", "drop", "-o", out, "--shutter", "fast"), "--shutter")
    _one_line_error(_cli("synth", "drop", "-o", out, "--mp4", "--jpeg", "80"), "--mp4")
    assert not out.exists()


def test_indirect_light_is_the_sky_in_the_open_and_less_under_the_cloth():
    pattern = new_pattern("sheet", seed=0, marker_edge_m=0.05, width_m=0.5, height_m=0.5)
    cloth = printed_cloth(pattern, pattern.garment.rest_vertices + [0.0, 0.0, 0.1])
    studio = dataclasses.replace(studio_lights([0, 0, 0]), indirect_samples=256)
    tracer = render._Tracer(SceneGeometry(cloth, (), 0.0), studio)
    points = np.array([[0.0, 0.0, 1e-3], [5.0, 5.0, 1e-3]], dtype=np.float32)
    up = np.array([[0, 0, 1.0], [0, 0, 1.0]], dtype=np.float32)
    got = render._indirect_light(tracer, cloth, studio, points, up, np.random.default_rng(0))
    np.testing.assert_allclose(got[1], studio.ambient, rtol=1e-5)  # every ray escapes
    # Under the middle of the sheet, 10 cm up, its unlit underside hides about 85% of the
    # (cosine-weighted) sky and returns 0.85 of it: 0.15 + 0.85 * 0.85 = 0.87 of the sky.
    assert got[0, 0] == pytest.approx(0.87 * studio.ambient[0], rel=0.03)
