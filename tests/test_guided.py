"""Guided detection (not in the paper): a marker is looked for in the image where its recovered
cloth neighbours put it, on hand-built images and on a synthetic frame whose detector missed
markers in one view."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from clothcap.correspond import (
    CorrespondParams,
    correspond_frame,
    load_frame_result,
    save_frame_result,
)
from clothcap.correspond.colour_model import colour_affinity
from clothcap.correspond.guided import GuidedParams, blend_affinity, guided_markers
from clothcap.pattern.colour import linear_to_srgb, plane_to_rgb, rgb_to_plane, srgb_to_linear
from tests.test_correspond import _folded_sheet_corners, sheet_frame

GREY = np.array([0.19, 0.19, 0.2])  # the studio's dark background, sRGB
GAP = np.array([0.85, 0.85, 0.85])  # the white gap between printed triangles, lit
RED = np.array([0.9, 0.2, 0.3])
GREEN = np.array([0.3, 0.85, 0.25])


def _blend(rgb, alpha: float) -> np.ndarray:
    """uint8 sRGB of a pixel ``alpha`` covered by the colour, the rest by the white gap
    (mixed in linear light, as the camera integrates it)."""
    lin = alpha * srgb_to_linear(np.asarray(rgb)) + (1 - alpha) * srgb_to_linear(GAP)
    return np.round(255 * linear_to_srgb(lin)).astype(np.uint8)


def _canvas(h: int = 80, w: int = 100) -> np.ndarray:
    return np.tile(np.round(255 * GREY).astype(np.uint8), (h, w, 1))


def _sliver(img, x0: int, y0: int, n: int, rgb, alpha: float = 0.6) -> np.ndarray:
    """A diagonal line of n pixels from (x0, y0) (a marker seen edge-on); its pixel centroid."""
    i = np.arange(n)
    img[y0 + i, x0 + i] = _blend(rgb, alpha)
    return np.array([x0 + (n - 1) / 2, y0 + (n - 1) / 2])


def _no_blobs():
    return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2, 2))


def _blob(centre, rgb, var_px2: float = 9.0):
    """One detected blob: centre, colour and ellipse (the arguments ``guided_markers`` takes)."""
    return np.asarray(centre)[None], rgb_to_plane(np.asarray(rgb))[None], np.eye(2)[None] * var_px2


def test_guided_detection_finds_a_sliver_marker_at_its_predicted_spot():
    img = _canvas()
    centre = _sliver(img, 30, 40, 6, RED)
    reference = rgb_to_plane(RED)[None]
    found = guided_markers(img, centre[None] + [1.0, -0.8], [4.0], reference, *_no_blobs())
    assert found.request.tolist() == [0] and found.areas.tolist() == [6]
    assert np.allclose(found.centres[0], centre, atol=0.05)
    # Its colour is a blend with the background: the Gaussian colour model at a studio's sigma
    # rejects it, the blend affinity across the colour's ray does not.
    assert colour_affinity(found.colours, reference, 0.025)[0] < 1e-5
    assert blend_affinity(found.colours, reference, 0.025)[0] > 0.5


def test_guided_detection_ignores_a_wrong_colour_blob_and_blobs_beyond_the_radius():
    img = _canvas()
    near = _sliver(img, 30, 40, 6, GREEN)  # at the prediction, but the wrong colour
    _sliver(img, 60, 40, 6, RED)  # the right colour, 30 px away
    reference = rgb_to_plane(RED)[None]
    found = guided_markers(img, near[None], [5.0], reference, *_no_blobs())
    assert len(found.centres) == 0
    # Searched with the green reference, the green sliver is found.
    found = guided_markers(img, near[None], [5.0], rgb_to_plane(GREEN)[None], *_no_blobs())
    assert np.allclose(found.centres, near[None], atol=0.05)


def test_guided_detection_leaves_the_pixels_of_detected_blobs_alone():
    img = _canvas()
    centre = _sliver(img, 30, 40, 6, RED)
    reference = rgb_to_plane(RED)[None]
    # A detected red blob over the sliver explains its pixels (a marker's corner beyond the
    # blob's core, say); one further away, or of another colour, does not.
    owner = _blob(centre, RED)
    assert len(guided_markers(img, centre[None], [5.0], reference, *owner).centres) == 0
    elsewhere = _blob(centre + 20.0, RED)
    assert len(guided_markers(img, centre[None], [5.0], reference, *elsewhere).centres) == 1
    other_colour = _blob(centre, GREEN)
    assert len(guided_markers(img, centre[None], [5.0], reference, *other_colour).centres) == 1


def test_guided_detection_takes_the_region_nearest_the_prediction():
    img = _canvas()
    near = _sliver(img, 30, 40, 4, RED)
    _sliver(img, 40, 38, 5, RED)  # larger, further
    found = guided_markers(img, near[None] + 1.5, [9.0], rgb_to_plane(RED)[None], *_no_blobs())
    assert np.allclose(found.centres, near[None], atol=0.05) and found.areas.tolist() == [4]
    # Two stray pixels of the colour are not a marker (min_pixels).
    img = _canvas()
    img[40, 30:32] = _blend(RED, 0.8)
    p = np.array([[30.0, 40.0]])
    assert len(guided_markers(img, p, [4.0], rgb_to_plane(RED)[None], *_no_blobs()).centres) == 0


def test_guided_windows_of_one_image_are_searched_as_if_one_at_a_time():
    rng = np.random.default_rng(0)
    img = _canvas(240, 320)
    hue = rng.uniform(0, 2 * np.pi, 24)
    colours = plane_to_rgb(0.8 * np.stack([np.cos(hue), np.sin(hue)], 1), 0.9)
    corners = np.stack(np.meshgrid(np.arange(6) * 50 + 10, np.arange(4) * 55 + 10), -1)
    corners = corners.reshape(-1, 2)
    truth = np.array(
        [
            _sliver(img, x, y, int(n), c)
            for (x, y), n, c in zip(corners, rng.integers(3, 8, 24), colours, strict=True)
        ]
    )
    predicted = truth + rng.normal(0, 1.0, truth.shape)
    radius = rng.uniform(6, 9, 24)  # covers each sliver (at most 7 px on the diagonal)
    reference = rgb_to_plane(colours)
    blobs = _no_blobs()
    batch = guided_markers(img, predicted, radius, reference, *blobs)
    assert batch.request.tolist() == list(range(24))
    assert np.allclose(batch.centres, truth, atol=0.05)
    for k in range(0, 24, 5):
        one = guided_markers(
            img, predicted[k : k + 1], radius[k : k + 1], reference[k : k + 1], *blobs
        )
        assert np.allclose(one.centres, batch.centres[k : k + 1])
        assert np.allclose(one.ellipses, batch.ellipses[k : k + 1])


def test_blend_affinity_follows_the_ray_from_white_through_the_reference():
    ref = np.array([[0.6, 0.0]])
    p = GuidedParams()
    assert blend_affinity(np.array([[0.3, 0.0]]), ref, 0.02, p)[0] == pytest.approx(1.0)
    assert blend_affinity(np.array([[0.3, 0.02]]), ref, 0.02, p)[0] == pytest.approx(np.exp(-0.5))
    # Less than min_coverage of the colour (mostly gap), or more saturated than the colour:
    # the distance to the nearest blend counts.
    low = p.min_coverage * 0.6
    assert blend_affinity(np.array([[low - 0.02, 0.0]]), ref, 0.02, p)[0] == pytest.approx(
        np.exp(-0.5)
    )
    assert blend_affinity(np.array([[0.62, 0.0]]), ref, 0.02, p)[0] == pytest.approx(np.exp(-0.5))
    assert blend_affinity(np.array([[-0.3, 0.0]]), ref, 0.02, p)[0] < 1e-100
    with pytest.raises(ValueError):
        blend_affinity(np.zeros((2, 2)), ref, 0.02, p)
    with pytest.raises(ValueError):
        GuidedParams(min_coverage=0.9, max_coverage=0.5)


# --------------------------------------------------------------------------- in the loop
def _render(frame, tri: np.ndarray) -> list[np.ndarray]:
    """Each camera's image of the synthetic frame (marker corners ``tri``, (M, 3, 3)): printed
    triangles shrunk by the gap over grey, the unprinted back pale grey; painter's algorithm
    far to near (test scaffolding: one fill per marker)."""
    centres = tri.mean(axis=1)
    shrunk = centres[:, None] + 0.8 * (tri - centres[:, None])
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    rgb = np.round(255 * frame.pattern.printed_rgb).astype(np.uint8)
    images = []
    for cam in frame.cameras:
        w, h = cam.size
        img = _canvas(h, w)
        px = cam.project(shrunk.reshape(-1, 3)).reshape(-1, 3, 2)
        facing = np.einsum("ij,ij->i", normals, cam.centre - centres) > 0
        for f in np.argsort(-cam.depth(centres)):
            colour = rgb[f] if facing[f] else np.array([200, 200, 200], np.uint8)
            pts = np.round(px[f] * 16).astype(np.int32)
            cv2.fillConvexPoly(img, pts, [int(v) for v in colour], shift=4)
        images.append(img)
    return images


def test_guided_detection_recovers_markers_the_detector_missed_in_one_view(tmp_path):
    # The folded sheet, its colours as noisy as the studio's (sigma 0.0085 on the sleeve).
    frame = sheet_frame(seed=2, colour_sigma=0.01)
    images = _render(frame, _folded_sheet_corners(frame.pattern, 1.4, 0.2))
    # Markers in exactly two views lose their detection in one of them: the paper's method
    # cannot reconstruct them.
    two = np.flatnonzero(frame.visible.sum(axis=1) == 2)
    markers = list(frame.markers)
    for c in range(len(markers)):
        lost = np.isin(frame.truth_ids[c], two[frame.visible[two].argmax(axis=1) == c])
        mk = markers[c]
        keep = np.flatnonzero(~lost)
        slot = np.full(len(lost), -1)
        slot[keep] = np.arange(len(keep))
        links = slot[mk.links]
        markers[c] = type(mk)(
            mk.centres[keep],
            mk.colours[keep],
            mk.ellipses[keep],
            mk.areas[keep],
            links[(links >= 0).all(axis=1)],
        )
    assert len(two) > 30

    def run(params, imgs):
        res = correspond_frame(
            frame.pattern, frame.cameras, markers, sigma=0.01, params=params, images=imgs
        )
        err = np.linalg.norm(res.points - frame.points[res.marker_ids], axis=1)
        return res, np.isin(two, res.marker_ids[err < 0.01]).mean(), (err >= 0.01).mean()

    off, off_two, off_wrong = run(CorrespondParams(guided=None), images)
    plain, _, _ = run(CorrespondParams(), None)
    ours, ours_two, ours_wrong = run(CorrespondParams(), images)
    assert off_two < 0.05
    # (Most of the rest have too few recovered neighbours for a prediction.)
    assert ours_two > 0.6, ours_two
    assert ours_wrong <= 0.002 and off_wrong <= 0.002
    assert sum(s.guided for s in ours.iterations) > 0
    assert ours.reprojection_px.mean() <= 0.3
    # Switched off (or without images) it is the method without guided detection, exactly.
    for res in (off, plain):
        assert res.guided == () and all(s.guided == 0 for s in res.iterations)
    for name in ("marker_ids", "points", "observations"):
        assert np.array_equal(getattr(off, name), getattr(plain, name))
    # Its image markers extend each view's labels; their centres are in the result file.
    for c, mk in enumerate(markers):
        assert len(ours.labels[c]) == len(mk.centres) + len(ours.guided[c])
    back = load_frame_result(save_frame_result(ours, tmp_path / "000000.npz"))
    assert len(back.guided) == len(ours.guided)
    for a, b in zip(back.guided + back.labels, ours.guided + ours.labels, strict=True):
        assert np.array_equal(a, b)
    assert back.iterations == ours.iterations
    assert load_frame_result(save_frame_result(off, tmp_path / "000001.npz")).guided == ()


def test_guided_detection_widens_its_colour_ray_with_the_colour_models_sigma(monkeypatch):
    # A pixel 0.12 across the red ray: outside the default ray, inside one of 0.15.
    img = _canvas()
    plane = rgb_to_plane(RED)
    across = np.array([-plane[1], plane[0]]) / np.hypot(*plane)
    shifted = plane_to_rgb((0.8 * plane + 0.12 * across)[None])[0]
    centre = _sliver(img, 30, 40, 6, shifted, alpha=1.0)
    args = (img, centre[None], [4.0], plane[None], *_no_blobs())
    assert len(guided_markers(*args).centres) == 0
    assert len(guided_markers(*args, GuidedParams(max_offset=0.15)).centres) == 1
    with pytest.raises(ValueError):
        GuidedParams(max_offset_sigmas=-1.0)
    # In the loop: max_offset_sigmas x sigma where that is wider than max_offset (a real
    # camera's sigma), max_offset itself at a clean studio's sigma.
    seen = []

    def spy(*a):
        seen.append(a[-1].max_offset)
        return guided_markers(*a)

    monkeypatch.setattr("clothcap.correspond.iterate.guided_markers", spy)
    frame = sheet_frame(seed=2, colour_sigma=0.01)
    images = _render(frame, _folded_sheet_corners(frame.pattern, 1.4, 0.2))
    for sigma, offset in ((0.01, 0.1), (0.03, 4.5 * 0.03)):
        seen.clear()
        correspond_frame(frame.pattern, frame.cameras, frame.markers, sigma=sigma, images=images)
        assert seen and np.allclose(seen, offset)
