"""The studio renderer: geometry, distortion, printed colours, shading, noise and encoding.

Scenes here are small analytic ones (a waved sheet, a plane under one light) rendered at
320x240, so every expected value is known exactly.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from clothcap.camera import look_at
from clothcap.pattern import new_pattern, plane_distance, rgb_to_plane
from clothcap.pattern.colour import linear_to_srgb
from clothcap.synth.render import (
    DirectionalLight,
    PointLight,
    RenderOptions,
    SceneGeometry,
    Studio,
    Surface,
    marker_pixel_counts,
    printed_cloth,
    projected_marker_area,
    render_view,
    shutter_path_px,
    unoccluded_marker_pixels,
    view_rays,
)

SIZE = (320, 240)
QUIET = RenderOptions(noise_sigma=0.0, full_well=0.0)


@pytest.fixture(scope="module")
def pattern():
    return new_pattern("sheet", seed=3, marker_edge_m=0.03, width_m=0.36, height_m=0.3)


@pytest.fixture(scope="module")
def waved(pattern):
    """The sheet waved along x (folds that hide parts of it from oblique views)."""
    v = pattern.garment.rest_vertices.copy()
    v[:, 2] = 0.3 + 0.05 * np.sin(v[:, 0] * 25.0)
    return SceneGeometry(printed_cloth(pattern, v), (), 0.0)


@pytest.fixture(scope="module")
def studio():
    lights = tuple(
        PointLight(np.array([1.8 * np.cos(a), 1.8 * np.sin(a), 2.0]), np.full(3, 0.35 * 7.24))
        for a in np.deg2rad([20.0, 140.0, 260.0])
    )
    return Studio(lights)


@pytest.fixture(scope="module")
def camera():
    # Aimed beside the sheet, so part of it lies where ignoring the distortion costs pixels.
    return look_at(
        "c", [0.55, -0.35, 0.75], [0.1, 0.08, 0.3], size=SIZE, distortions=[-0.2, 0.08, 0, 0, 0]
    )


@pytest.fixture(scope="module")
def rays(camera):
    return view_rays(camera, 2)


@pytest.fixture(scope="module")
def quiet_render(camera, waved, studio, rays):
    return render_view(camera, waved, studio, QUIET, rays=rays)


def _id_centroids(ids: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    yy, xx = np.indices(ids.shape)
    sel = ids.ravel() >= 0
    k = ids.ravel()[sel]
    n = np.bincount(k, minlength=m)
    cx = np.bincount(k, xx.ravel()[sel], minlength=m) / np.maximum(n, 1)
    cy = np.bincount(k, yy.ravel()[sel], minlength=m) / np.maximum(n, 1)
    return np.stack([cx, cy], axis=1), n


def _well_seen(camera, cloth, ids, rays, min_pixels=60, min_fraction=0.98):
    """Markers unoccluded and front-facing: (nearly) all their printed area is seen."""
    m = len(cloth.faces)
    counts = marker_pixel_counts(ids, m)
    expected = unoccluded_marker_pixels(camera, cloth, rays)
    fraction = np.divide(counts, expected, out=np.zeros(m), where=expected > 0)
    return (counts >= min_pixels) & (fraction > min_fraction), fraction


def test_marker_centre_projects_onto_centroid_of_its_id_pixels(camera, waved, rays, quiet_render):
    cloth = waved.cloth
    m = len(cloth.faces)
    good, _ = _well_seen(camera, cloth, quiet_render.marker_ids, rays)
    assert good.sum() > 30
    centres = cloth.vertices[cloth.faces].mean(axis=1)
    centroid, _ = _id_centroids(quiet_render.marker_ids, m)
    diff = camera.project(centres[good]) - centroid[good]
    err = np.linalg.norm(diff, axis=1)
    # What is left is the pixel grid's sampling (see test_synth_scenes): small, unbiased.
    assert err.max() < 0.5
    assert np.median(err) < 0.15
    assert np.abs(diff.mean(axis=0)).max() < 0.05
    # The images carry the lens distortion: the undistorted projection misses by pixels.
    pinhole = dataclasses.replace(camera, distortions=np.zeros(5))
    err_pinhole = np.linalg.norm(pinhole.project(centres[good]) - centroid[good], axis=1)
    assert err_pinhole.max() > 3.0


def test_folds_hide_markers_and_visible_fraction_stays_in_range(camera, waved, rays, quiet_render):
    ids = quiet_render.marker_ids
    _, fraction = _well_seen(camera, waved.cloth, ids, rays)
    expected = unoccluded_marker_pixels(camera, waved.cloth, rays)
    counts = marker_pixel_counts(ids, len(expected))
    _, front = projected_marker_area(camera, waved.cloth.vertices, waved.cloth.faces)
    assert fraction.min() >= 0 and fraction.max() <= 1.05
    assert np.all(expected[~front] == 0) and np.all(counts[~front] == 0)
    # Unoccluded, a marker's id pixels are exactly the pixel centres in its printed triangle.
    assert np.mean(fraction[expected >= 10] == 1.0) > 0.5
    assert np.all(counts <= expected)
    # Front-facing markers behind a fold crest are (partly) hidden.
    hidden = front & (expected > 20) & (fraction < 0.5)
    assert hidden.sum() >= 5


def test_printed_area_excludes_the_white_gap(pattern, studio):
    flat = pattern.garment.rest_vertices + [0.0, 0.0, 0.3]
    cam = look_at("top", [0.0, 0.0, 1.0], [0.0, 0.0, 0.3], size=SIZE, up=(0.0, 1.0, 0.0))
    for gap in (0.05, 0.15, 0.3):
        cloth = printed_cloth(pattern, flat, gap_fraction=gap)
        r = render_view(cam, SceneGeometry(cloth), studio, QUIET)
        area, _ = projected_marker_area(cam, cloth.vertices, cloth.faces)
        counts = marker_pixel_counts(r.marker_ids, pattern.n_markers)
        inside = area > 0
        ratio = counts[inside].sum() / area[inside].sum()
        assert ratio == pytest.approx((1 - 3 * gap / np.sqrt(3)) ** 2, rel=0.03)
    # Pixels in the (wide) gap, away from printed ones, are white fabric: unsaturated.
    no_ink = cv2.erode((r.marker_ids < 0).astype(np.uint8), np.ones((3, 3), np.uint8))
    gap_px = no_ink.astype(bool) & _cloth_mask(cam, cloth)
    assert gap_px.sum() > 500
    plane = rgb_to_plane(r.image[gap_px])
    assert np.percentile(np.hypot(plane[:, 0], plane[:, 1]), 90) < 0.05


def _cloth_mask(cam, cloth):
    """Pixels well inside the sheet's outline (eroded, so edges do not count)."""
    px = cam.project(cloth.vertices[cloth.faces].reshape(-1, 3)).reshape(-1, 3, 2)
    mask = np.zeros((cam.size[1], cam.size[0]), np.uint8)
    cv2.fillPoly(mask, [np.round(t).astype(np.int32) for t in px], 1)
    return cv2.erode(mask, np.ones((7, 7), np.uint8)).astype(bool)


def test_shading_keeps_printed_hue_and_saturation(pattern, camera, waved, studio, rays):
    r = render_view(camera, waved, studio, RenderOptions(), seed=5, rays=rays)
    ids = r.marker_ids
    # Interior pixels: the 3x3 neighbourhood holds one marker (no anti-aliased edge).
    same = np.ones(ids.shape, bool)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            same &= np.roll(ids, (dy, dx), axis=(0, 1)) == ids
    sel = same & (ids >= 0)
    k = ids[sel]
    n = np.bincount(k, minlength=pattern.n_markers)
    rgb = np.stack(
        [np.bincount(k, r.image[sel][:, c] / 255.0, pattern.n_markers) for c in range(3)], 1
    )
    seen = n >= 8
    mean_rgb = rgb[seen] / n[seen, None]
    d = plane_distance(rgb_to_plane(mean_rgb), rgb_to_plane(pattern.printed_rgb[seen]))
    assert seen.sum() > 60
    assert np.median(d) < 0.04
    assert np.percentile(d, 95) < 0.08
    # Far below the distance between neighbouring markers' colours (>= 0.4).
    assert d.max() < pattern.min_neighbour_distance / 2


def test_lambertian_shading_with_shadow_and_ambient(pattern):
    # The sheet's unprinted back, seen from below, lit from below by one distant light.
    flat = pattern.garment.rest_vertices + [0.0, 0.0, 0.5]
    cloth = printed_cloth(pattern, flat, fabric_albedo=0.8)
    cam = look_at("below", [0.0, 0.0, 0.0], [0.0, 0.0, 0.5], size=SIZE, up=(0.0, 1.0, 0.0))
    to_light = np.array([0.6, 0.0, -0.8])
    studio = Studio((DirectionalLight(to_light, np.full(3, 0.7)),), ambient=np.full(3, 0.1))
    lit = render_view(cam, SceneGeometry(cloth), studio, QUIET)
    assert (lit.marker_ids < 0).all()  # the back side is unprinted
    mask = _cloth_mask(cam, cloth)
    expected = np.round(255 * linear_to_srgb(0.8 * (0.1 + 0.7 * 0.8)))
    assert np.abs(lit.image[mask].astype(float) - expected).max() <= 1
    # A plate 10 cm under the cloth towards the light shadows the middle of the sheet (and
    # stays out of the camera's line of sight to it): ambient light only there.
    square = np.array(
        [[-0.03, -0.03, 0.5], [0.03, -0.03, 0.5], [0.03, 0.03, 0.5], [-0.03, 0.03, 0.5]]
    )
    plate = Surface(
        "plate",
        square + 0.1 / 0.8 * to_light,
        np.array([[0, 1, 2], [0, 2, 3]]),
        np.array([0.5, 0.5, 0.5]),
    )
    shadowed = render_view(cam, SceneGeometry(cloth, (plate,)), studio, QUIET)
    shadow_centre = np.array([0.0, 0.0, 0.5])
    px = np.round(cam.project(shadow_centre[None])[0]).astype(int)
    dark = np.round(255 * linear_to_srgb(0.8 * 0.1))
    patch = shadowed.image[px[1] - 2 : px[1] + 3, px[0] - 2 : px[0] + 3]
    assert np.abs(patch.astype(float) - dark).max() <= 1


def test_same_seed_same_image_different_seed_different_noise(camera, waved, studio, rays):
    a = render_view(camera, waved, studio, seed=11, rays=rays)
    b = render_view(camera, waved, studio, seed=11, rays=rays)
    c = render_view(camera, waved, studio, seed=12, rays=rays)
    assert np.array_equal(a.image, b.image)
    assert not np.array_equal(a.image, c.image)
    assert np.array_equal(a.marker_ids, c.marker_ids)  # noise does not move geometry
    diff = a.image.astype(float) - c.image.astype(float)
    assert 0.5 < diff.std() < 6.0  # a few 8-bit levels of sensor noise


def test_adaptive_antialiasing_matches_full_supersampling(camera, waved, studio, rays):
    adaptive = render_view(camera, waved, studio, QUIET, rays=rays)
    # Passing the same instant for every sample traces all 4 samples of every pixel.
    full = render_view(camera, waved, studio, QUIET, rays=rays, shutter=(waved,) * 4)
    d = np.abs(adaptive.image.astype(float) - full.image.astype(float))
    assert d.mean() < 0.05
    assert np.percentile(d, 99.9) <= 1
    # And anti-aliasing does something: edges differ from single pixel-centre samples.
    centre = render_view(camera, waved, studio, dataclasses.replace(QUIET, supersample=1))
    assert np.abs(centre.image.astype(float) - full.image.astype(float)).mean() > 0.5


def test_jpeg_footage_is_the_decoded_file(camera, waved, studio, rays):
    r = render_view(camera, waved, studio, dataclasses.replace(QUIET, jpeg_quality=80), rays=rays)
    assert r.encoded[:2] == b"\xff\xd8"
    decoded = cv2.cvtColor(cv2.imdecode(np.frombuffer(r.encoded, np.uint8), 1), cv2.COLOR_BGR2RGB)
    assert np.array_equal(decoded, r.image)
    png = render_view(camera, waved, studio, QUIET, rays=rays)
    assert 0 < np.abs(png.image.astype(float) - r.image.astype(float)).mean() < 4


def test_motion_blur_smears_a_moving_sheet(pattern, camera, waved, studio, rays):
    moved = dataclasses.replace(waved.cloth, vertices=waved.cloth.vertices + [0.02, 0.0, 0.0])
    later = dataclasses.replace(waved, cloth=moved)
    shutter = tuple(waved.lerp(later, t) for t in (0.125, 0.375, 0.625, 0.875))
    blurred = render_view(camera, waved, studio, QUIET, rays=rays, shutter=shutter)
    sharp = render_view(camera, waved.lerp(later, 0.5), studio, QUIET, rays=rays)
    lap = [cv2.Laplacian(x.image.astype(np.float32), cv2.CV_32F).var() for x in (blurred, sharp)]
    assert lap[0] < 0.8 * lap[1]


def test_a_long_shutter_is_a_smear_not_ghost_copies(camera, waved, studio, rays):
    moved = dataclasses.replace(waved.cloth, vertices=waved.cloth.vertices + [0.06, 0.0, 0.0])
    later = dataclasses.replace(waved, cloth=moved)
    path = shutter_path_px(camera, [waved.cloth.vertices, moved.vertices])
    assert path > 15  # the sheet moves this many pixels over the shutter

    def exposed(n: int) -> np.ndarray:
        shutter = tuple(waved.lerp(later, (k + 0.5) / n) for k in range(n))
        mid = waved.lerp(later, 0.5)
        return render_view(camera, mid, studio, QUIET, rays=rays, shutter=shutter).image

    reference = exposed(32).astype(float)
    # supersample^2 = 4 instants (ghost copies several pixels apart) against enough for
    # 1.5 px between two (what the studio traces, SHUTTER_STEP_PX).
    ghosts = np.abs(exposed(4) - reference).mean()
    smear = np.abs(exposed(int(np.ceil(path / 1.5))) - reference).mean()
    assert smear < 0.5 * ghosts, (smear, ghosts)
