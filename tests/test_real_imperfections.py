"""The real camera's imperfections one at a time (``RealImperfections``, ``--imperfections``).

Each switch is checked for switching its imperfection and nothing else, on a 1-frame render
of the tiny sheet by 2 cameras at 160x120 (about a second each): with none on, the real
camera renders the clean studio's files byte for byte; each one alone is compared with the
clean render where the others would show.
"""

import dataclasses
import inspect
import tomllib
from pathlib import Path

import cv2
import numpy as np
import pytest

from clothcap.camera.calibfile import load_calibration
from clothcap.errors import ClothcapError
from clothcap.io.footage import read_image
from clothcap.pattern import new_pattern
from clothcap.pattern.colour import srgb_to_linear
from clothcap.synth.render import RenderOptions
from clothcap.synth.rig import ring_rig
from clothcap.synth.scenes import SCENES, make_scene
from clothcap.synth.sensor import REAL_K1_RANGE, RealCamera, RealImperfections, scene_exposure
from clothcap.synth.studio import REAL_LIGHT, scene_rig, studio_lights, write_capture
from tests._cli_checks import _cli, _one_line_error
from tests._tiny_capture import _Motion, ripple

ALL = RealImperfections.names()


@pytest.fixture(scope="module")
def scene():
    """The tiny sheet, one rippling frame, and a 2-camera 160x120 rig."""
    pattern = new_pattern("sheet", seed=0, marker_edge_m=0.05, width_m=0.5, height_m=0.5)
    motion = _Motion(ripple(pattern.garment.rest_vertices, 1), (), 24.0, 0.0)
    spec = dataclasses.replace(SCENES["drop"], n_cameras=2, size=(160, 120))
    return pattern, motion, scene_rig(spec, motion, 0)


@pytest.fixture(scope="module")
def render(scene, tmp_path_factory):
    """``render(name, options, studio=None)``: the capture folder (rendered once per name)."""
    pattern, motion, cameras = scene
    done = {}

    def _render(name: str, options: RenderOptions, studio=None) -> Path:
        if name not in done:
            out = tmp_path_factory.mktemp(name) / "cap"
            write_capture(
                out, pattern, motion, cameras, options, name=name, studio=studio, progress=False
            )
            done[name] = out
        return done[name]

    return _render


def _real(*names, **options) -> RenderOptions:
    return RenderOptions(
        supersample=1, real=RealCamera(), imperfections=RealImperfections.only(names), **options
    )


def _files(root: Path) -> dict:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for sub in ("footage", "flat", "truth")
        for p in sorted((root / sub).rglob("*"))
        if p.is_file()
    }


def _synthetic(root: Path) -> dict:
    return tomllib.loads((root / "capture.toml").read_text())["synthetic"]


def _frame(root: Path, cam: str = "cam0") -> np.ndarray:
    return read_image(root / "footage" / cam / "000000.png")


def _away_from_cloth(root: Path, cam: str = "cam0", margin_px: int = 4) -> np.ndarray:
    """Pixels at least ``margin_px`` from every marker (the floor and the background)."""
    ids = cv2.imread(str(root / "truth" / "ids" / cam / "000000.png"), cv2.IMREAD_UNCHANGED)
    cloth = (ids > 0).astype(np.uint8)
    return cv2.dilate(cloth, np.ones((2 * margin_px + 1,) * 2, np.uint8)) == 0


def test_names_and_bad_names():
    assert RealImperfections().enabled == ALL
    assert RealImperfections.only(["lens", "colour-response"]).enabled == (
        "colour_response",
        "lens",
    )
    with pytest.raises(ClothcapError, match="unknown imperfection 'ligth'"):
        RealImperfections.only(["ligth"])


def test_real_camera_with_no_imperfections_renders_the_clean_studio(render):
    clean = render("clean", RenderOptions(supersample=1))
    none = render("none", _real())
    assert _files(none) == _files(clean)
    synthetic = _synthetic(none)
    assert synthetic["camera"] == "real" and synthetic["imperfections"] == []
    assert not [k for k in synthetic if k.startswith(("sensor_", "fabric_", "camera_"))]
    assert not set(REAL_LIGHT) & set(synthetic)


def test_light_alone_is_the_clean_camera_under_the_real_light(render, scene):
    vertices = scene[1].vertices.reshape(-1, 3)
    studio = studio_lights((vertices.min(axis=0) + vertices.max(axis=0)) / 2)
    by_hand = render(
        "clean_real_light",
        RenderOptions(supersample=1),
        studio=dataclasses.replace(studio, **REAL_LIGHT),
    )
    light = render("light", _real("light"))
    assert _files(light) == _files(by_hand)
    assert _files(light) != _files(render("clean", RenderOptions(supersample=1)))
    synthetic = _synthetic(light)
    assert synthetic["imperfections"] == ["light"]
    assert {k: synthetic[k] for k in REAL_LIGHT} == REAL_LIGHT


def test_fabric_alone_changes_the_cloth_and_nothing_around_it(render):
    clean = render("clean", RenderOptions(supersample=1))
    fabric = render("fabric", _real("fabric"))
    a, b = _frame(clean).astype(int), _frame(fabric).astype(int)
    away = _away_from_cloth(clean)
    assert away.mean() > 0.2
    np.testing.assert_array_equal(a[away], b[away])  # no other light, sensor or colour
    ids = cv2.imread(str(clean / "truth" / "ids" / "cam0" / "000000.png"), cv2.IMREAD_UNCHANGED)
    markers = ids > 0
    assert np.abs(a - b)[markers].mean() > 3  # printer profile, weave (8-bit levels)
    synthetic = _synthetic(fabric)
    assert synthetic["imperfections"] == ["fabric"] and synthetic["fabric_bleed"] > 0
    assert "camera_gain" not in synthetic and "sensor_full_well" not in synthetic


def test_colour_response_alone_scales_each_channel_by_the_recorded_factors(render):
    noiseless = {"noise_sigma": 0.0, "full_well": 0.0}
    clean = render("clean_noiseless", RenderOptions(supersample=1, **noiseless))
    exposure = scene_exposure(0)
    colour = render("colour", _real("colour_response", exposure=exposure, **noiseless))
    synthetic = _synthetic(colour)
    assert synthetic["imperfections"] == ["colour_response"]
    assert synthetic["exposure"] == exposure
    factors = [
        exposure * g * np.asarray(wb)
        for g, wb in zip(synthetic["camera_gain"], synthetic["camera_white_balance"], strict=True)
    ]
    assert np.abs(factors[0] - factors[1]).max() > 0.01  # the cameras differ
    for ci, want in enumerate(factors):
        a = _frame(clean, f"cam{ci}").reshape(-1, 3)
        b = _frame(colour, f"cam{ci}").reshape(-1, 3)
        use = ((a > 40) & (a < 215) & (b < 250)).all(axis=1)
        ratio = srgb_to_linear(b[use] / 255.0) / srgb_to_linear(a[use] / 255.0)
        np.testing.assert_allclose(np.median(ratio, axis=0), want, rtol=0.005)
        # One factor per channel over the whole image: no other light, print or sensor.
        spread = np.quantile(ratio, 0.95, axis=0) - np.quantile(ratio, 0.05, axis=0)
        assert (spread < 0.03).all(), spread


def test_sensor_alone_adds_noise_and_blur_but_no_colour(render):
    clean = render("clean", RenderOptions(supersample=1))
    sensor = render("sensor", _real("sensor"))
    a, b = _frame(clean).astype(float), _frame(sensor).astype(float)
    away = _away_from_cloth(clean)
    assert (a[away] != b[away]).any(axis=1).mean() > 0.5  # its own noise and demosaicing
    # Flat regions keep their colour (no exposure, gain or white balance).
    np.testing.assert_allclose(b[away].mean(axis=0), a[away].mean(axis=0), atol=1.5)
    # The 0.5 px optical blur and the demosaicing soften the markers' edges.
    sharp = [
        np.abs(cv2.Laplacian(cv2.cvtColor(x.astype(np.uint8), cv2.COLOR_RGB2GRAY), 5))
        for x in (a, b)
    ]
    assert sharp[1].mean() < 0.9 * sharp[0].mean()
    synthetic = _synthetic(sensor)
    assert synthetic["imperfections"] == ["sensor"] and synthetic["sensor_full_well"] == 4000.0
    assert "fabric_bleed" not in synthetic and "camera_gain" not in synthetic


def test_the_cli_switches_the_lens_alone_and_rejects_bad_names(tmp_path):
    common = ["drop", "--n-frames", 1, "--cameras", 2, "--size", "160x120", "--supersample", 1]
    runs = {}
    for parts in ("none", "lens"):
        out = tmp_path / parts
        result = _cli("synth", *common, "-o", out, "--camera", "real", "--imperfections", parts)
        assert result.exit_code == 0, result.output + result.stderr
        runs[parts] = out
    k = {
        p: np.array([c.distortions[0] for c in load_calibration(r / "calibration.toml")])
        for p, r in runs.items()
    }
    # The same seeded draw through the real lenses' range instead of the clean rig's.
    lo, hi = inspect.signature(ring_rig).parameters["k1_range"].default
    u = (k["none"] - lo) / (hi - lo)
    np.testing.assert_allclose(k["lens"], REAL_K1_RANGE[0] + u * np.diff(REAL_K1_RANGE), atol=1e-9)
    assert _frame(runs["lens"]).tolist() != _frame(runs["none"]).tolist()
    assert _synthetic(runs["lens"])["imperfections"] == ["lens"]

    bad = _cli(
        "synth",
        *common,
        "-o",
        tmp_path / "bad",
        "--camera",
        "real",
        "--imperfections",
        "light,ligth",
    )
    _one_line_error(bad, "--imperfections", "ligth", "colour_response")
    assert not (tmp_path / "bad").exists()
    clean = _cli("synth", *common, "-o", tmp_path / "bad", "--imperfections", "light")
    _one_line_error(clean, "--imperfections", "--camera real")


def test_render_frames_renders_part_of_the_clip_numbered_as_in_it(tmp_path):
    small = {"n_cameras": 1, "size": (64, 48), "supersample": 1, "progress": False}
    for bad in (range(40, 50), range(3, 3), range(0, 4, 2)):
        with pytest.raises(ClothcapError, match="render frames"):
            make_scene("drop", tmp_path / "c", render_frames=bad, **small)
    assert not (tmp_path / "c").exists()
    a = make_scene("drop", tmp_path / "a", render_frames=range(2, 4), **small)
    info = tomllib.loads((a / "capture.toml").read_text())["capture"]
    assert (info["first_frame"], info["n_frames"]) == (2, 2)
    truth = np.load(a / "truth" / "markers.npz")
    assert truth["frames"].tolist() == [2, 3]
    assert sorted(p.name for p in (a / "footage" / "cam0").iterdir()) == [
        "000002.png",
        "000003.png",
    ]
    # Frames 2 and 3 of the falling sheet (it falls ~26 mm between them), not its start.
    drop = truth["vertices"][0, :, 2] - truth["vertices"][1, :, 2]
    assert 0.01 < float(np.mean(drop)) < 0.05
