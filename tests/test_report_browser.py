"""The HTML report in a real headless Chromium (Debian's chromium + chromium-driver, Selenium).

Skipped, with the reason, only where Chromium or its driver is not installed (``.ci/run``
installs them when apt can). Screenshots go to ``.cache/report-screens/``.
"""

from __future__ import annotations

import shutil
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import pytest

from clothcap.analysis import report as report_mod
from clothcap.analysis.overlay import overlay_png
from clothcap.analysis.report import FLAG_LEGEND, TEXTURE_DPI, build_report
from clothcap.camera.model import CameraGroup, look_at
from clothcap.pattern.design import new_pattern
from clothcap.pattern.texture import pattern_texture

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"
SCREENS = Path(__file__).resolve().parents[1] / ".cache" / "report-screens"
# Runs before the page's scripts: records console.error, uncaught errors and rejections.
_ERROR_HOOK = """
window.__errors = [];
const _error = console.error.bind(console);
const _push = (msg) => window.__errors.push(msg);
console.error = (...a) => { _push(a.map(String).join(" ")); _error(...a); };
addEventListener("error", (e) => _push("uncaught: " + e.message));
addEventListener("unhandledrejection", (e) => _push("rejection: " + e.reason));
"""
BACKGROUND = np.array([244, 244, 244])  # the viewer's clear colour, sRGB 0xf4f4f4

webdriver = pytest.importorskip("selenium.webdriver", reason="selenium (dev extra) not installed")
if not (Path(CHROMIUM).exists() and Path(DRIVER).exists()):
    pytest.skip(
        "headless Chromium tests need Debian's chromium and chromium-driver "
        "(apt-get install chromium chromium-driver; .ci/run does this when apt is usable)",
        allow_module_level=True,
    )


def _waving_sheet(n_frames: int = 40, fps: float = 20.0) -> dict:
    """A sheet hung in the x-z plane with a travelling wave, wearing its print; flags change
    over time."""
    pattern = new_pattern("sheet", seed=0)
    g = pattern.garment
    rest = g.rest_vertices
    t = np.arange(n_frames)[:, None] / n_frames
    x, y = rest[:, 0][None], rest[:, 1][None]
    wave = 0.08 * np.sin(2 * np.pi * (1.5 * x / 0.6 - 2 * t)) * (y + 0.3)
    verts = np.stack(
        [np.broadcast_to(x, wave.shape), wave, 1.0 + np.broadcast_to(y, wave.shape)], -1
    )
    rng = np.random.default_rng(3)
    flags = np.ones((n_frames, len(rest)), np.uint8)
    hole = (x - 0.25 * np.cos(2 * np.pi * t)) ** 2 + y**2 < 0.12**2
    flags[hole] = 3
    flags[rng.random(flags.shape) < 0.05] = 2
    tex = pattern_texture(pattern, TEXTURE_DPI)
    return {
        "vertices": verts.astype(np.float32),
        "faces": g.faces,
        "flags": flags,
        "fps": fps,
        "texture": tex.image,
        "face_uvs": tex.face_uvs,
    }


def _rig() -> CameraGroup:
    cams = [
        look_at(f"cam{i}", [2.2 * np.cos(a), 2.2 * np.sin(a), 1.6], [0, 0, 1.0], (640, 480))
        for i, a in enumerate(np.deg2rad([-120, -90, -60, 90]))
    ]
    return CameraGroup(tuple(cams))


def _canvas(driver) -> np.ndarray:
    """The viewer canvas as the browser composited it: (h, w, 3) uint8 RGB."""
    png = driver.find_element("id", "viewer-canvas").screenshot_as_png
    return cv2.cvtColor(
        cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )


def _near(img: np.ndarray, rgb) -> np.ndarray:
    return np.abs(img.astype(int) - np.asarray(rgb)).max(axis=2) < 60


def _cloth(img: np.ndarray) -> np.ndarray:
    """Pixels of the cloth: coloured (HSV saturation over 0.15), where the background, the
    floor grid and the camera frusta are grey."""
    return cv2.cvtColor(img, cv2.COLOR_RGB2HSV)[..., 1] > 0.15 * 255


def _hue_near(img: np.ndarray, rgb, degrees: float = 10.0) -> np.ndarray:
    """Cloth pixels within ``degrees`` of the hue of ``rgb`` (sRGB in [0, 1]): shading changes
    a colour's value, not its hue."""
    hue = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)[..., 0].astype(int)
    ref = cv2.cvtColor(np.uint8([[np.round(np.asarray(rgb) * 255)]]), cv2.COLOR_RGB2HSV)[0, 0, 0]
    diff = np.abs(hue - int(ref))
    return _cloth(img) & (np.minimum(diff, 180 - diff) <= degrees / 2)


def _hues(img: np.ndarray) -> int:
    """How many of 36 ten-degree hue bins hold at least 1% of the cloth's pixels."""
    hue = cv2.cvtColor(img, cv2.COLOR_RGB2HSV)[..., 0][_cloth(img)].astype(int)  # 0..179
    counts = np.bincount(hue // 5, minlength=36)
    return int((counts >= 0.01 * max(len(hue), 1)).sum())


@pytest.fixture(scope="module", params=["float32", "int16"])
def report(tmp_path_factory, request) -> tuple[Path, str]:
    """The report, with its vertices embedded as float32 or quantised to int16."""
    mesh = _waving_sheet()
    cams = _rig()
    image = np.full((120, 160, 3), 90, np.uint8)
    px = np.array([[30.0, 40.0], [60.0, 42.0], [45.0, 70.0]])
    png = overlay_png(image, px, links=np.array([[0, 1], [1, 2]]), identities=np.array([5, -1, 7]))
    out = tmp_path_factory.mktemp("report") / "report.html"
    limit = report_mod.FLOAT32_BYTES_LIMIT if request.param == "float32" else 0
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(report_mod, "FLOAT32_BYTES_LIMIT", limit)
        path = build_report(
            out,
            title="Browser test",
            summary={"total_markers": 472, "recovered": 430.0, "colour_bits": 5.1},
            per_frame={"recovered_percentage": np.linspace(80, 95, 40)},
            reprojection_px=np.abs(np.random.default_rng(0).normal(0, 0.4, 500)),
            overlays=[("cam0 frame 0", png)],
            mesh=mesh,
            cameras=cams,
        )
    assert f'"dtype":"{request.param}"' in path.read_text()
    return path, request.param


@pytest.fixture(scope="module")
def driver():
    from selenium.webdriver.chrome.service import Service

    profile = tempfile.mkdtemp(prefix="clothcap-chromium-")
    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--window-size=1280,1000",
        f"--user-data-dir={profile}",
    ):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(options=opts, service=Service(executable_path=DRIVER))
    drv.execute_cdp_cmd(
        "Page.addScriptToEvaluateOnNewDocument",
        {"source": _ERROR_HOOK},
    )
    yield drv
    drv.quit()
    shutil.rmtree(profile, ignore_errors=True)


def _wait(predicate, timeout: float = 20.0, step: float = 0.1):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(step)
    return predicate()


def test_report_viewer_renders_and_plays_in_headless_chromium(report, driver):
    path, dtype = report
    SCREENS.mkdir(parents=True, exist_ok=True)
    driver.get(path.as_uri())
    counter = lambda: driver.find_element("id", "viewer-frame").text  # noqa: E731
    assert _wait(lambda: counter().startswith("frame 0 (1 / 40)")), counter()
    time.sleep(0.5)  # a few animation-loop renders
    viewer = driver.find_element("id", "viewer")
    driver.execute_script("arguments[0].scrollIntoView();", viewer)
    viewer.screenshot(str(SCREENS / f"viewer-frame0-{dtype}.png"))
    before = _canvas(driver)

    # Framed on the cloth, not the rig: the sheet covers much of the canvas (39% here; the old
    # framing, a sphere 2.2 times the cloth's seen from the rig's side, drew it on 3%), and
    # wears its print: every hue (36 bins here), where the flag colouring fills 7.
    drawn = ~_near(before, BACKGROUND)
    cloth = _cloth(before)
    assert drawn.mean() > 0.25, f"only {drawn.mean():.1%} of the canvas is drawn"
    assert cloth.mean() > 0.2, f"the cloth covers only {cloth.mean():.1%} of the canvas"
    assert _hues(before) >= 18, f"the cloth shows {_hues(before)} hues: no print"
    assert before.std() > 10

    # The reconstruction colouring: the observed vertices' colour, and the legend.
    colour = driver.find_element("id", "viewer-colour")
    assert not driver.find_element("id", "viewer-legend").is_displayed()
    colour.find_element("css selector", "option[value=flags]").click()
    assert _wait(lambda: driver.find_element("id", "viewer-legend").is_displayed(), timeout=5)
    time.sleep(0.5)
    flagged = _canvas(driver)
    viewer.screenshot(str(SCREENS / f"viewer-flags-{dtype}.png"))
    observed = _hue_near(flagged, FLAG_LEGEND[1][2])
    assert observed.mean() > 0.15, f"observed-colour pixels cover {observed.mean():.2%}"
    assert _hues(flagged) < 18, _hues(flagged)
    colour.find_element("css selector", "option[value=print]").click()

    # Zoomed out, the cloth shrinks; "Frame the cloth" brings the first view back.
    driver.execute_script(
        "arguments[0].dispatchEvent(new WheelEvent('wheel', {deltaY: 2000, bubbles: true,"
        " cancelable: true, clientX: 300, clientY: 200}));",
        driver.find_element("id", "viewer-canvas"),
    )
    assert _wait(lambda: _cloth(_canvas(driver)).mean() < 0.5 * cloth.mean(), timeout=5, step=0.3)
    driver.find_element("id", "viewer-fit").click()
    refit = lambda: np.abs(_cloth(_canvas(driver)).mean() - cloth.mean()) < 0.01  # noqa: E731
    assert _wait(refit, timeout=5, step=0.3), _cloth(_canvas(driver)).mean()

    driver.find_element("id", "viewer-play").click()
    assert driver.find_element("id", "viewer-play").text == "Pause"
    assert _wait(lambda: not counter().startswith("frame 0 "), timeout=10), counter()

    # The compositor may hand back its previous frame for a moment on a loaded machine (CI once
    # saw an unchanged canvas just after the counter moved), so poll while the sheet plays.
    fractions = []

    def canvas_changed() -> bool:
        after = _canvas(driver)
        fractions.append((np.abs(after.astype(int) - before.astype(int)).max(axis=2) > 30).mean())
        return fractions[-1] > 0.005

    changed = _wait(canvas_changed, timeout=10, step=0.3)
    viewer.screenshot(str(SCREENS / f"viewer-playing-{dtype}.png"))
    driver.find_element("id", "viewer-play").click()
    assert changed, f"10 s of playing changed at most {max(fractions):.2%} of the canvas"

    # A click on a camera image enlarges it in the lightbox.
    img = driver.find_element("css selector", "#section-overlays img.zoom")
    driver.execute_script("arguments[0].scrollIntoView();", img)
    img.click()
    box = driver.find_element("id", "lightbox")
    assert _wait(lambda: box.is_displayed(), timeout=5)
    driver.save_screenshot(str(SCREENS / f"lightbox-{dtype}.png"))
    box.click()
    driver.execute_script("window.scrollTo(0, 0);")
    driver.save_screenshot(str(SCREENS / f"report-top-{dtype}.png"))

    page_errors = driver.execute_script("return window.__errors;")
    console = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    assert page_errors == [] and console == [], (page_errors, console)


def test_report_first_screen_at_1280x800_shows_the_framed_cloth_beside_the_summary(report, driver):
    path, dtype = report
    SCREENS.mkdir(parents=True, exist_ok=True)
    metrics = {"width": 1280, "height": 800, "deviceScaleFactor": 1, "mobile": False}
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", metrics)
    try:
        driver.get(path.as_uri())
        counter = lambda: driver.find_element("id", "viewer-frame").text  # noqa: E731
        assert _wait(lambda: counter().startswith("frame 0 ")), counter()
        time.sleep(0.5)
        assert driver.execute_script("return [innerWidth, innerHeight, scrollY]") == [1280, 800, 0]
        rect = (
            "const r = arguments[0].getBoundingClientRect(); return [r.x, r.y, r.right, r.bottom];"
        )
        canvas = driver.execute_script(rect, driver.find_element("id", "viewer-canvas"))
        table = driver.execute_script(rect, driver.find_element("id", "summary-table"))
        png = driver.get_screenshot_as_png()
        (SCREENS / f"first-screen-{dtype}.png").write_bytes(png)
    finally:
        driver.execute_cdp_cmd("Emulation.clearDeviceMetricsOverride", {})
    # The whole viewer canvas, a good part of the screen, is on the first screen; the summary
    # table starts beside it.
    left, top, right, bottom = canvas
    assert 0 <= top and bottom <= 800 and (right - left) * (bottom - top) > 0.25 * 1280 * 800, (
        canvas
    )
    assert table[0] >= right and table[1] < 400, (table, canvas)
    shot = cv2.cvtColor(
        cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )
    on_screen = shot[int(top) + 2 : int(bottom) - 2, int(left) + 2 : int(right) - 2]
    assert _cloth(on_screen).mean() > 0.2 and _hues(on_screen) >= 18
