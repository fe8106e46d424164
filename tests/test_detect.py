"""Marker detection and image neighbours (paper appendix A) on drawn marker lattices.

The test images are drawn here: a garment pattern's triangle lattice with white gaps between
the triangles, under a perspective map (so blobs are tilted ellipses of varying size), on a
grey background, with smooth shading that scales the colours' linear RGB (V changes, hue and
saturation do not), Gaussian blur and noise. Every marker's true centre is the perspective
image of its triangle's centroid, and its true image neighbours are its lattice neighbours.
One test also runs on the synthetic studio's render of a bent sheet (cached in .cache/).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from clothcap.detect import (
    DetectParams,
    ImageMarkers,
    detect_frame,
    detect_markers,
    detections_path,
    image_neighbours,
    load_detections,
    save_detections,
)
from clothcap.detect.blobs import colour_plane
from clothcap.detect.links import _links
from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.pattern import new_pattern, plane_distance, rgb_to_plane
from clothcap.pattern.colour import linear_to_srgb, srgb_to_linear

SUPERSAMPLE = 4
WHITE_LINEAR = 0.85
GREY_LINEAR = 0.18


@dataclass(frozen=True)
class Drawn:
    """A drawn lattice image and its ground truth."""

    image: np.ndarray  # (h, w, 3) uint8 sRGB
    centres: np.ndarray  # (m, 2) float, pixels: true centre of every marker
    visible: np.ndarray  # (m,) bool: the marker is wholly in view (in the image, not hidden)
    lattice_links: np.ndarray  # (e, 2) int, lattice neighbour pairs i < j
    colours_linear: np.ndarray  # (m, 3) float, linear RGB of each marker
    id_image: np.ndarray  # (h, w) int: marker printed at each pixel centre, -1 none


def _lattice_links(neighbours: np.ndarray) -> np.ndarray:
    a = np.repeat(np.arange(len(neighbours)), neighbours.shape[1])
    b = neighbours.reshape(-1)
    keep = b > a
    return np.stack([a[keep], b[keep]], 1)


def _apply_homography(h: np.ndarray, points: np.ndarray) -> np.ndarray:
    return cv2.perspectiveTransform(points.reshape(-1, 1, 2).astype(np.float64), h).reshape(
        points.shape
    )


@dataclass(frozen=True)
class Layer:
    """One cloth lattice to draw.

    pattern : Pattern; homography : (3, 3), its flat layout (metres) -> pixels
    clip : (p, 2) pixels, polygon the layer is cut to (an occluding contour), or None
    fold : (2, 2) pixels, a line along which the cloth turns away from the camera: drawn as
        a strip ``fold_px`` wide of markers foreshortened to slivers, or None
    """

    pattern: object
    homography: np.ndarray
    clip: np.ndarray | None = None
    fold: np.ndarray | None = None
    fold_px: float = 2.5


def draw_layers(
    layers: list[Layer],
    size: tuple[int, int] = (640, 480),
    shrink: float = 0.8,
    blur_px: float = 0.7,
    noise: float = 2.0,
    seed: int = 0,
    touching: np.ndarray | None = None,
    floor_linear: tuple[float, float, float] = (GREY_LINEAR,) * 3,
) -> list[Drawn]:
    """Draw lattices back to front into one image; one Drawn per layer (same image).

    shrink : each printed triangle's size relative to its lattice cell (the rest is white gap)
    touching : (m,) bool, markers of the first layer printed at full size (no gap)
    floor_linear : linear RGB of the background
    """
    w, h = size
    ss = SUPERSAMPLE
    ids = np.zeros((h * ss, w * ss), dtype=np.int32)  # 0 grey background, 1 white cloth
    luts = [np.array([floor_linear, [WHITE_LINEAR] * 3])]
    drawn, offsets = [], []
    offset = 2
    rng = np.random.default_rng(seed)

    def to_ss(p):
        return np.rint(((np.asarray(p, float) + 0.5) * ss - 0.5) * 16).astype(np.int32)

    for k, lay in enumerate(layers):
        corners = lay.pattern.garment.face_uv
        centre = corners.mean(axis=1, keepdims=True)
        scale = np.full((len(corners), 1, 1), shrink)
        if k == 0 and touching is not None:
            scale[touching] = 1.0
        full_px = _apply_homography(lay.homography, corners)
        printed_px = _apply_homography(lay.homography, centre + scale * (corners - centre))
        centres_px = _apply_homography(lay.homography, centre[:, 0])
        layer = np.zeros_like(ids)
        # The cloth: white lattice cells, then each printed triangle with its own label.
        cv2.fillPoly(layer, list(to_ss(full_px)), 1, shift=4)
        for i, tri in enumerate(to_ss(printed_px)):
            cv2.fillPoly(layer, [tri], offset + i, shift=4)
        inside = np.all((full_px >= 1) & (full_px <= np.array([w - 2, h - 2])), axis=(1, 2))
        if lay.clip is not None:
            mask = np.zeros(layer.shape, np.uint8)
            cv2.fillPoly(mask, [to_ss(lay.clip)], 1, shift=4)
            layer[mask == 0] = 0
            clip_path = np.asarray(lay.clip, np.float32).reshape(-1, 1, 2)
            corner_dist = [
                cv2.pointPolygonTest(clip_path, (float(x), float(y)), True)
                for x, y in full_px.reshape(-1, 2)
            ]
            inside &= np.asarray(corner_dist).reshape(-1, 3).min(axis=1) > 1
        if lay.fold is not None:
            # Foreshortened markers: slivers 3-6 px long, each the colour of a random marker.
            p0, p1 = np.asarray(lay.fold, float)
            length = np.linalg.norm(p1 - p0)
            cuts = np.cumsum(rng.uniform(3, 6, int(length / 3) + 2))
            cuts = np.concatenate([[0], cuts[cuts < length], [length]]) / length
            along, normal = (p1 - p0) / length, np.array([-(p1 - p0)[1], (p1 - p0)[0]]) / length
            for t0, t1 in zip(cuts[:-1], cuts[1:], strict=True):
                a, b = p0 + t0 * (p1 - p0), p0 + t1 * (p1 - p0) - 0.6 * along
                half = 0.5 * lay.fold_px * normal
                quad = np.array([a - half, b - half, b + half, a + half])
                cv2.fillPoly(
                    layer, [to_ss(quad)], offset + int(rng.integers(len(corners))), shift=4
                )
        own = layer[ss // 2 :: ss, ss // 2 :: ss] - offset
        own = np.bincount(own[(own >= 0) & (own < len(corners))], minlength=len(corners))
        ids = np.where(layer > 0, layer, ids)
        luts.append(srgb_to_linear(lay.pattern.printed_rgb))
        drawn.append((centres_px, inside, own, _lattice_links(lay.pattern.neighbours), luts[-1]))
        offsets.append(offset)
        offset += len(corners)
    lut = np.concatenate(luts).astype(np.float32)
    linear = cv2.resize(lut[ids], (w, h), interpolation=cv2.INTER_AREA)
    yy, xx = np.mgrid[0:h, 0:w] / max(w, h)
    shading = 0.72 + 0.25 * np.sin(5.0 * xx + 1.0) * np.cos(4.0 * yy - 0.5)
    linear *= shading[..., None].astype(np.float32)
    if blur_px > 0:
        linear = cv2.GaussianBlur(linear, (0, 0), blur_px)
    srgb = linear_to_srgb(linear) * 255 + rng.normal(0, noise, linear.shape)
    image = np.clip(np.rint(srgb), 0, 255).astype(np.uint8)
    at_centres = ids[ss // 2 :: ss, ss // 2 :: ss]
    out = []
    for (centres_px, inside, own, links, lin), off in zip(drawn, offsets, strict=True):
        local = at_centres - off
        local = np.where((local >= 0) & (local < len(centres_px)), local, -1)
        # A marker partly hidden by a later layer is not counted as visible.
        shown = np.bincount(local[local >= 0], minlength=len(own)) >= np.maximum(own, 1)
        out.append(Drawn(image, centres_px, inside & shown, links, lin, local))
    return out


def sheet_homography(pattern, quad: np.ndarray) -> np.ndarray:
    """Homography taking the sheet's flat layout (metres) onto pixel quadrilateral ``quad``."""
    uv = pattern.garment.face_uv.reshape(-1, 2)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    src = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]], np.float32)
    return cv2.getPerspectiveTransform(src, np.asarray(quad, np.float32))


TILTED_QUAD = np.array([[-30, 10], [660, -20], [600, 500], [40, 470]], float)


def tilted_sheet(seed: int = 0, **kwargs) -> Drawn:
    pat = new_pattern("sheet", seed=seed, width_m=1.3, height_m=0.95)
    return draw_layers([Layer(pat, sheet_homography(pat, TILTED_QUAD))], seed=seed, **kwargs)[0]


def identify(drawn: Drawn, centres: np.ndarray) -> np.ndarray:
    """(n,) int: the marker each detection lies on (most of the 3x3 pixels at its centre), -1."""
    h, w = drawn.id_image.shape
    c = np.rint(centres).astype(int)
    offsets = np.stack(np.meshgrid([-1, 0, 1], [-1, 0, 1]), -1).reshape(-1, 2)
    xy = np.clip(c[:, None, :] + offsets[None], 0, [w - 1, h - 1])
    ids = drawn.id_image[xy[..., 1], xy[..., 0]]  # (n, 9)
    centre_id = ids[:, 4]
    votes = (ids[:, :, None] == ids[:, None, :]).sum(axis=2) * (ids >= 0)
    best = np.where(votes.max(axis=1) > 0, ids[np.arange(len(c)), votes.argmax(axis=1)], -1)
    return np.where(centre_id >= 0, centre_id, best)


@dataclass(frozen=True)
class Score:
    recall: float  # visible markers found
    n_false: int  # detections on no marker, or second detections of one marker
    centre_error: np.ndarray  # (found,) px, distance to the true centre
    detection_of: np.ndarray  # (m,) int, detection index of each marker, -1 none
    marker_of: np.ndarray  # (n,) int, marker of each detection, -1 none


def score(drawn: Drawn, markers) -> Score:
    marker_of = identify(drawn, markers.centres)
    detection_of = np.full(len(drawn.centres), -1)
    on_marker = np.flatnonzero(marker_of >= 0)
    first_ids, first = np.unique(marker_of[on_marker], return_index=True)
    detection_of[first_ids] = on_marker[first]
    n_false = int((marker_of < 0).sum() + len(on_marker) - len(first_ids))
    found = drawn.visible & (detection_of >= 0)
    err = np.linalg.norm(markers.centres[detection_of[found]] - drawn.centres[found], axis=1)
    return Score(found.sum() / drawn.visible.sum(), n_false, err, detection_of, marker_of)


def link_truth(drawn: Drawn, score_: Score, links: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(correct (k,) bool per link, lattice links between two found visible markers (e, 2))."""
    true = {tuple(p) for p in drawn.lattice_links.tolist()}
    ends = np.sort(score_.marker_of[links], axis=1)
    correct = np.array([(a >= 0) and (a, b) in true for a, b in ends.tolist()], dtype=bool)
    ll = drawn.lattice_links
    seen = (score_.detection_of[ll] >= 0).all(axis=1) & drawn.visible[ll].all(axis=1)
    return correct, ll[seen]


def draw_shapes(polygons, colours_srgb, size=(96, 64), blur_px=0.7, noise=1.5, seed=0):
    """White cloth with filled polygons (pixels) in 8-bit sRGB colours, blurred and noisy."""
    w, h = size
    ss = SUPERSAMPLE
    canvas = np.full((h * ss, w * ss, 3), WHITE_LINEAR, np.float32)
    for poly, rgb in zip(polygons, colours_srgb, strict=True):
        pts = np.rint(((np.asarray(poly, float) + 0.5) * ss - 0.5) * 16).astype(np.int32)
        colour = srgb_to_linear(np.asarray(rgb, float) / 255).tolist()
        cv2.fillPoly(canvas, [pts], colour, shift=4)
    linear = cv2.resize(canvas, (w, h), interpolation=cv2.INTER_AREA)
    linear = cv2.GaussianBlur(linear, (0, 0), blur_px)
    noisy = linear_to_srgb(linear) * 255 + np.random.default_rng(seed).normal(
        0, noise, linear.shape
    )
    return np.clip(np.rint(noisy), 0, 255).astype(np.uint8)


def triangle(centre, edge, up=True):
    """Equilateral triangle (3, 2), pixels, centred at ``centre``."""
    r = edge / np.sqrt(3)
    angles = np.deg2rad([90, 210, 330]) + (0 if up else np.pi)
    return np.asarray(centre, float) + r * np.stack([np.cos(angles), -np.sin(angles)], 1)


def hand_markers(centres, ellipses, colours=None) -> ImageMarkers:
    centres = np.asarray(centres, float)
    n = len(centres)
    if colours is None:  # well-separated hues
        hue = np.arange(n) * 2.4
        colours = 0.8 * np.stack([np.cos(hue), np.sin(hue)], 1)
    return ImageMarkers(
        centres=centres,
        colours=np.asarray(colours, float),
        ellipses=np.broadcast_to(np.asarray(ellipses, float), (n, 2, 2)).copy(),
        areas=np.full(n, 50),
        links=np.zeros((0, 2), int),
    )


# --------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def sheet() -> Drawn:
    return tilted_sheet()


@pytest.fixture(scope="module")
def sheet_found(sheet):
    markers = detect_frame(sheet.image)
    return markers, score(sheet, markers)


# --------------------------------------------------------------------------- blobs


def test_colour_plane_image_is_the_pattern_colour_plane():
    rng = np.random.default_rng(1)
    image = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    x, y, value = colour_plane(image)
    ref = rgb_to_plane(image)
    np.testing.assert_allclose(x, ref[..., 0], atol=1e-5)
    np.testing.assert_allclose(y, ref[..., 1], atol=1e-5)
    np.testing.assert_allclose(value, image.max(axis=2) / 255, atol=1e-6)


def test_every_visible_marker_is_found_once_at_its_subpixel_centre(sheet, sheet_found):
    markers, s = sheet_found
    assert sheet.visible.sum() > 2500
    assert s.recall >= 0.97
    assert s.n_false == 0
    assert s.centre_error.mean() < 0.3
    assert np.percentile(s.centre_error, 95) < 0.6


def test_marker_colour_ignores_shading(sheet, sheet_found):
    # The shading scales linear RGB by 0.47..0.97: V changes, the colour-plane point does not.
    markers, s = sheet_found
    pattern = new_pattern("sheet", seed=0, width_m=1.3, height_m=0.95)
    found = sheet.visible & (s.detection_of >= 0)
    measured = markers.colours[s.detection_of[found]]
    printed = rgb_to_plane(pattern.printed_rgb)[found]
    error = plane_distance(measured, printed)
    assert np.median(error) < 0.05
    assert np.percentile(error, 90) < 0.1


def test_blob_ellipses_follow_the_perspective_tilt():
    pattern = new_pattern("sheet", seed=4, width_m=0.9, height_m=0.9)
    hom = sheet_homography(pattern, np.array([[40, 110], [600, 80], [630, 390], [10, 370]]))
    drawn = draw_layers([Layer(pattern, hom)], seed=4)[0]
    markers = detect_markers(drawn.image)
    s = score(drawn, markers)
    found = drawn.visible & (s.detection_of >= 0)
    assert found.sum() > 1000
    # True covariance of each printed (shrunk) triangle: sum of corner outer products / 12.
    g = pattern.garment
    centre = g.face_uv.mean(axis=1, keepdims=True)
    printed = _apply_homography(hom, centre + 0.8 * (g.face_uv - centre))[found]
    q = printed - printed.mean(axis=1, keepdims=True)
    true_cov = np.einsum("mia,mib->mab", q, q) / 12

    def axes(cov):
        val, vec = np.linalg.eigh(cov)
        return np.arctan2(vec[:, 1, 1], vec[:, 0, 1]) % np.pi, np.sqrt(val[:, 1] / val[:, 0])

    angle, ratio = axes(markers.ellipses[s.detection_of[found]])
    true_angle, true_ratio = axes(true_cov)
    assert np.median(true_ratio) > 1.8  # the view is strongly tilted ...
    assert np.median(ratio) > 1.6  # ... and the blobs show it
    angle_error = np.abs((angle - true_angle + np.pi / 2) % np.pi - np.pi / 2)
    assert np.rad2deg(np.median(angle_error)) < 5
    assert np.median(np.abs(ratio / true_ratio - 1)) < 0.15


def test_later_looser_thresholds_find_markers_the_first_threshold_missed(sheet, sheet_found):
    _, full = sheet_found
    first = DetectParams(pixel_distances=DetectParams().pixel_distances[:1], small_min_area=None)
    only_first = score(sheet, detect_markers(sheet.image, params=first))
    assert only_first.recall < 0.9 < 0.97 <= full.recall
    assert only_first.n_false == 0 and full.n_false == 0
    # later passes only add markers
    seen_first = only_first.detection_of >= 0
    assert np.all(full.detection_of[seen_first] >= 0)


def test_touching_markers_are_split_into_one_blob_each():
    # A third of the markers printed without their white gap: blurred colour boundaries.
    n = new_pattern("sheet", seed=0, width_m=1.3, height_m=0.95).n_markers
    touching = np.random.default_rng(5).random(n) < 1 / 3
    drawn = tilted_sheet(touching=touching)
    s = score(drawn, detect_markers(drawn.image))
    found = s.detection_of >= 0
    assert s.recall >= 0.97
    assert found[touching & drawn.visible].mean() >= 0.97
    assert s.n_false <= 0.005 * drawn.visible.sum()
    assert s.centre_error.mean() < 0.3


def test_size_threshold_rejects_small_and_large_blobs():
    shapes = [
        triangle((20, 30), 16),  # a marker, ~80 px printed
        [[50, 20], [56.5, 20], [56.5, 26.5], [50, 26.5]],  # specks of ~40 px
        [[60, 38], [66.5, 38], [66.5, 44.5], [60, 44.5]],
        [[90, 4], [150, 4], [150, 60], [90, 60]],  # a 60 x 56 px patch
    ]
    colours = [(230, 30, 40), (40, 60, 230), (40, 200, 40), (200, 40, 200)]
    image = draw_shapes(shapes, colours, size=(160, 64))
    centres = np.array([(20, 30), (53.25, 23.25), (63.25, 41.25), (120, 32)])

    def found(**kw):
        m = detect_markers(image, params=DetectParams(**kw))
        return sorted(int(np.argmin(np.linalg.norm(centres - c, axis=1))) for c in m.centres)

    assert found(min_area=6, max_area=10**5) == [0, 1, 2, 3]
    # (the paper's size threshold alone: no small-marker pass)
    assert found(min_area=50, max_area=10**5, small_min_area=None) == [0, 3]  # specks too small
    assert found(min_area=50, small_min_area=None) == [0]  # the patch too large for max_area


def test_small_marker_pass_finds_markers_under_seven_pixels_across():
    # Triangles of 6 px edge (about 16 px printed, 8-12 px of marker after blur): every pixel
    # touches a blurred edge, so the paper's passes find no seed of 3 pixels and no blob of 20.
    centres = np.array([(12.0 + 16 * k, 16.0 + 16 * (k % 2)) for k in range(6)])
    shapes = [triangle(c, 6, up=k % 2 == 0) for k, c in enumerate(centres)]
    colours = [(230, 30, 40), (40, 60, 230), (40, 200, 40), (200, 40, 200), (230, 200, 30)]
    image = draw_shapes(shapes, colours + [(30, 200, 220)], size=(110, 48))
    assert detect_markers(image, params=DetectParams(small_min_area=None)).n_markers == 0
    found = detect_markers(image)
    assert found.n_markers == 6
    err = np.linalg.norm(found.centres[:, None] - centres[None], axis=2).min(axis=0)
    assert err.max() < 0.6, err


def test_small_marker_pass_keeps_only_blobs_of_printed_saturation():
    # Six small specks: three printed colours and three pale tints (saturation ~0.2, above
    # the marker-pixel floor of 0.12, as a tinted floor's blotches): only the printed count.
    centres = np.array([(12.0 + 16 * k, 16.0 + 16 * (k % 2)) for k in range(6)])
    shapes = [triangle(c, 6, up=k % 2 == 0) for k, c in enumerate(centres)]
    printed = [(230, 30, 40), (40, 60, 230), (40, 200, 40)]
    pale = [(235, 205, 205), (205, 235, 205), (205, 205, 235)]
    colours = [printed[0], pale[0], printed[1], pale[1], printed[2], pale[2]]
    image = draw_shapes(shapes, colours, size=(110, 48))
    sat = np.hypot(*detect_markers(image, params=DetectParams(small_saturation_floor=0)).colours.T)
    assert np.sum(sat < 0.25) == 3  # the pale specks are found as blobs without the floor
    found = detect_markers(image)
    near = np.linalg.norm(found.centres[:, None] - centres[None], axis=2).argmin(axis=1)
    np.testing.assert_array_equal(np.sort(near), [0, 2, 4])


def test_small_pass_blobs_inside_or_beside_a_found_marker_of_its_colour_are_fragments():
    from clothcap.detect.blobs import _drop_fragments

    params = DetectParams()
    red, blue = np.array([0.8, 0.0]), np.array([-0.4, -0.6])
    found = [(np.array([[10.0, 10.0]]), red[None], 4.0 * np.eye(2)[None], np.array([60]))]
    # Small blobs at 0.5, 2 and 6 sd (ellipse sd 2 px) from the found red marker.
    centres = np.array([[11.0, 10.0], [10.0, 14.0], [10.0, 14.0], [22.0, 10.0]])
    colours = np.array([blue, red, blue, red])
    new = (centres, colours, np.tile(np.eye(2), (4, 1, 1)), np.full(4, 8))
    kept = _drop_fragments(new, found, params)
    # inside the marker: a fragment whatever its colour; 2 sd off: a fragment when of the
    # marker's colour (printed neighbours differ), a neighbour otherwise; 6 sd: a marker
    np.testing.assert_array_equal(kept[0], centres[[2, 3]])
    assert all(len(v) == 2 for v in kept)


def test_grey_floor_noise_seeds_no_blobs():
    # A sheet on a floor of saturation 0.1 (the studio's): its noise lifts about half the
    # floor pixels over the marker-pixel floor of 0.12, and the looser passes grow them into
    # blobs; their 3x3 mean colour is the floor's tint, and no longer seeds.
    pattern = new_pattern("sheet", seed=1, width_m=0.6, height_m=0.45)
    quad = np.array([[170, 130], [480, 120], [470, 360], [180, 350]], float)
    drawn = draw_layers(
        [Layer(pattern, sheet_homography(pattern, quad))], seed=1, floor_linear=(0.2, 0.19, 0.18)
    )[0]
    unmasked = score(
        drawn, detect_markers(drawn.image, params=DetectParams(seed_saturation_floor=0))
    )
    masked = score(drawn, detect_markers(drawn.image))
    assert unmasked.n_false > 100
    assert masked.n_false <= 1
    assert masked.recall >= 0.99 and unmasked.recall >= 0.99
    assert np.array_equal(masked.detection_of >= 0, unmasked.detection_of >= 0)
    assert masked.centre_error.mean() < 0.3


def test_detect_rejects_bad_images_and_settings():
    with pytest.raises(ValueError, match="uint8"):
        detect_markers(np.zeros((10, 10, 3), np.float32))
    with pytest.raises(ValueError, match="uint8"):
        detect_markers(np.zeros((10, 10), np.uint8))
    with pytest.raises(ClothcapError, match="increasing"):
        DetectParams(pixel_distances=(0.3, 0.1))
    with pytest.raises(ClothcapError, match="min_area"):
        DetectParams(min_area=50, max_area=20)
    with pytest.raises(ClothcapError, match="ellipse_ratio"):
        DetectParams(ellipse_ratio=0.5)
    blank = detect_frame(np.full((40, 50, 3), 200, np.uint8))
    assert blank.n_markers == 0 and blank.links.shape == (0, 2)


# --------------------------------------------------------------------------- links


def test_links_are_the_lattice_neighbours(sheet, sheet_found):
    markers, s = sheet_found
    correct, reachable = link_truth(sheet, s, markers.links)
    assert len(markers.links) > 4000
    assert correct.mean() >= 0.98
    found = {tuple(p) for p in np.sort(s.marker_of[markers.links[correct]], axis=1).tolist()}
    recall = np.mean([tuple(p) in found for p in reachable.tolist()])
    assert recall >= 0.9
    assert np.all(markers.links[:, 0] < markers.links[:, 1])


ISOTROPIC = np.diag([4.0, 4.0])  # ellipse sigma 2 px


def test_links_voted_from_both_ends_are_kept_and_one_vote_links_dropped():
    # a: (0, 0), b: 6 px right, c: 9 px further. Each votes for its closest: a->b, b->a, c->b.
    one_vote = DetectParams(link_votes=1)
    m = hand_markers([(0, 0), (6, 0), (15, 0)], ISOTROPIC)
    assert image_neighbours(m, params=one_vote).tolist() == [[0, 1]]
    # Three votes each: o votes for its three closest p1..p3, not p4; each p votes for o only
    # (the others are beyond max_link_sigma), so o-p4 has one vote.
    three = DetectParams(max_link_sigma=4.2)
    m = hand_markers([(0, 0), (5, 0), (-6, 0), (0, 7), (0, -8)], ISOTROPIC)
    assert image_neighbours(m, params=three).tolist() == [[0, 1], [0, 2], [0, 3]]


def test_link_distances_are_measured_in_the_ellipse_metric():
    # Ellipses elongated along x: b, 8 px along x, is nearer than c, 4 px along y.
    stretched = np.diag([9.0, 1.0])
    m = hand_markers([(0, 0), (8, 0), (0, 4)], stretched)
    assert image_neighbours(m, params=DetectParams(link_votes=1)).tolist() == [[0, 1]]
    # With round ellipses c is nearer.
    m = hand_markers([(0, 0), (8, 0), (0, 4)], ISOTROPIC)
    assert image_neighbours(m, params=DetectParams(link_votes=1)).tolist() == [[0, 2]]


def test_votes_go_to_markers_with_similar_ellipses():
    # d lies nearest a but its ellipse is 6:1 where a's is round: a votes for b instead.
    ellipses = np.stack([ISOTROPIC, ISOTROPIC, np.diag([25.0, 0.64]), ISOTROPIC])
    centres = [(0, 0), (7, 0), (0, 4), (16, 0)]
    params = DetectParams(link_votes=1)
    assert image_neighbours(hand_markers(centres, ellipses), params=params).tolist() == [[0, 1]]
    ellipses[2] = ISOTROPIC
    assert image_neighbours(hand_markers(centres, ellipses), params=params).tolist() == [[0, 2]]


def test_links_between_markers_alike_in_colour_are_dropped():
    colours = [(0.8, 0.0), (0.78, 0.05)]  # closer than printed neighbours ever are
    m = hand_markers([(0, 0), (6, 0)], ISOTROPIC, colours)
    assert len(image_neighbours(m)) == 0
    assert image_neighbours(m, params=DetectParams(min_link_colour_distance=0)).tolist() == [[0, 1]]


def test_link_across_a_sliver_of_another_colour_is_dropped():
    # Two lattice neighbours (cells of 14 px edge, printed at 0.8 of it) across a white gap.
    red, blue, green = (230, 40, 40), (40, 60, 230), (40, 200, 40)
    r = 14 / np.sqrt(3)
    up, down = np.array([30.0, 32.0]), np.array([30 + 0.866 * r, 32 - 0.5 * r])
    pair = [triangle(up, 0.8 * 14, up=True), triangle(down, 0.8 * 14, up=False)]
    clean = draw_shapes(pair, [red, blue])
    found = detect_frame(clean)
    assert found.n_markers == 2 and found.links.tolist() == [[0, 1]]
    # A 1.5 px sliver of green (too small to be a blob) along the gap between them.
    mid, along = (up + down) / 2, np.array([0.5, 0.866])
    normal = np.array([-along[1], along[0]])
    ends = [mid - 5 * along, mid + 5 * along]
    sliver = [
        ends[0] - 0.75 * normal,
        ends[1] - 0.75 * normal,
        ends[1] + 0.75 * normal,
        ends[0] + 0.75 * normal,
    ]
    occluded = draw_shapes([*pair, sliver], [red, blue, green])
    found = detect_frame(occluded)
    assert found.n_markers == 2 and len(found.links) == 0
    unchecked = DetectParams(link_samples=0)
    assert detect_frame(occluded, unchecked).links.tolist() == [[0, 1]]


def test_links_across_an_internal_silhouette_are_dropped():
    # The same lattice seen twice: in front, cut along a lattice row where the cloth folds away
    # (its markers foreshortened to slivers), and behind it, continuing past the fold. Across
    # the fold, markers sit at lattice spacing with alike ellipses, so voting links them.
    back = new_pattern("sheet", seed=1, width_m=1.3, height_m=0.95)
    front = new_pattern("sheet", seed=2, width_m=1.3, height_m=0.95)
    hom = sheet_homography(back, TILTED_QUAD)
    fold_v = 17 * front.garment.marker_edge_m * np.sqrt(3) / 2  # a row boundary
    clip = _apply_homography(hom, np.array([[-1, -1], [2, -1], [2, fold_v], [-1, fold_v]]))
    fold = _apply_homography(hom, np.array([[-1, fold_v], [2, fold_v]]))
    drawn_back, drawn_front = draw_layers(
        [Layer(back, hom), Layer(front, hom, clip=clip, fold=fold)], seed=3
    )
    markers = detect_markers(drawn_back.image)
    in_front = identify(drawn_front, markers.centres) >= 0
    on_neither = ~in_front & (identify(drawn_back, markers.centres) < 0)
    assert on_neither.sum() <= 0.01 * markers.n_markers

    def split(links):
        across = in_front[links[:, 0]] != in_front[links[:, 1]]
        return {tuple(p) for p in links[across].tolist()}, {tuple(p) for p in links[~across]}

    plane = colour_plane(drawn_back.image)
    voted_across, voted_within = split(
        _links(markers, DetectParams(link_samples=0, min_link_colour_distance=0), plane)
    )
    kept_across, kept_within = split(_links(markers, DetectParams(), plane))
    assert len(voted_across) >= 10
    assert len(kept_across) <= 0.3 * len(voted_across)
    assert len(voted_within - kept_within) <= 0.005 * len(voted_within)


# --------------------------------------------------------------------------- rendered studio

CACHE = Path(__file__).resolve().parents[1] / ".cache" / "detect"


def rendered_bent_sheet() -> Drawn:
    """The synthetic studio's render of the drop scene's sheet bent over a cylinder.

    Cached under .cache/detect/, keyed by the settings and the renderer's source.
    """
    from clothcap.camera.model import look_at
    from clothcap.synth import render
    from clothcap.synth.studio import studio_lights

    settings = {
        "seed": 0,
        "radius_m": 0.2,
        "eye": [0.15, -0.9, 1.1],
        "target": [0, 0, 0.5],
        "distortions": [-0.05, 0.01, 0, 0, 0],
    }
    source = Path(render.__file__).read_bytes()
    key = hashlib.sha1(json.dumps(settings, sort_keys=True).encode() + source).hexdigest()[:16]
    path = CACHE / f"bent_sheet_{key}.npz"
    pattern = new_pattern("sheet", seed=settings["seed"])  # 0.6 x 0.57 m of 3 cm markers
    if not path.exists():
        rest = pattern.garment.rest_vertices - pattern.garment.rest_vertices.mean(axis=0)
        r = settings["radius_m"]
        theta = rest[:, 1] / r
        bent = np.stack([rest[:, 0], r * np.sin(theta), 0.6 + r * np.cos(theta) - r], axis=1)
        cloth = render.printed_cloth(pattern, bent)
        camera = look_at(
            "cam0",
            eye=np.array(settings["eye"]),
            target=np.array(settings["target"], float),
            distortions=np.array(settings["distortions"], float),
        )
        shot = render.render_view(
            camera, render.SceneGeometry(cloth), studio_lights(np.array(settings["target"], float))
        )
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez_compressed(
                f,
                image=shot.image,
                ids=shot.marker_ids,
                centres=camera.project(bent[pattern.garment.faces].mean(axis=1)),
                expected=render.unoccluded_marker_pixels(camera, cloth),
                seen=render.marker_pixel_counts(shot.marker_ids, pattern.n_markers),
            )
    z = np.load(path)
    # Markers to find: fully in view and at least 30 px large.
    visible = (z["expected"] >= 30) & (z["seen"] >= 0.95 * z["expected"])
    links = _lattice_links(pattern.neighbours)
    return Drawn(z["image"], z["centres"], visible, links, None, z["ids"])


@pytest.mark.slow
def test_markers_and_links_of_a_rendered_studio_frame():
    drawn = rendered_bent_sheet()
    markers = detect_frame(drawn.image)
    s = score(drawn, markers)
    assert drawn.visible.sum() > 400
    assert s.recall >= 0.97 and s.n_false == 0
    assert s.centre_error.mean() < 0.3
    correct, reachable = link_truth(drawn, s, markers.links)
    assert correct.mean() >= 0.98
    found = {tuple(p) for p in np.sort(s.marker_of[markers.links[correct]], axis=1).tolist()}
    assert np.mean([tuple(p) in found for p in reachable.tolist()]) >= 0.9


# --------------------------------------------------------------------------- detection files


def test_detection_file_round_trips(tmp_path, sheet_found):
    markers, _ = sheet_found
    path = detections_path(tmp_path, "cam0", 12)
    assert path == tmp_path / "detect" / "cam0" / "000012.npz"
    save_detections(path, markers)
    assert [p.name for p in path.parent.iterdir()] == ["000012.npz"]  # no temporary left
    loaded = load_detections(path)
    for name in ("centres", "colours", "ellipses", "areas", "links"):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(markers, name))
    empty = detect_frame(np.zeros((8, 8, 3), np.uint8))
    save_detections(tmp_path / "empty.npz", empty)
    assert load_detections(tmp_path / "empty.npz").n_markers == 0


def test_bad_detection_files_are_refused_naming_the_file(tmp_path, sheet_found):
    markers, _ = sheet_found
    with pytest.raises(ClothcapError, match="detection file not found"):
        load_detections(tmp_path / "missing.npz")
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip")
    with pytest.raises(ClothcapError, match="garbage.npz"):
        load_detections(garbage)
    other = tmp_path / "other.npz"
    np.savez(other, centres_px=np.zeros((1, 2)))
    with pytest.raises(ClothcapError, match="other.npz: not a clothcap detection file"):
        load_detections(other)
    good = tmp_path / "good.npz"
    save_detections(good, markers)
    arrays = dict(np.load(good))
    for key, value, message in [
        ("centres_px", np.full_like(arrays["centres_px"], np.nan), "NaN"),
        ("ellipses_px2", arrays["ellipses_px2"][:-1], "shape"),
        ("links", np.array([[5, 2]]), "i < j"),
        ("version", np.array(99), "version 99"),
    ]:
        broken = tmp_path / f"broken_{key}.npz"
        np.savez(broken, **{**arrays, key: value})
        with pytest.raises(ClothcapError, match=rf"broken_{key}\.npz.*{message}"):
            load_detections(broken)
    with pytest.raises(ClothcapError, match=r"\.npz"):
        save_detections(tmp_path / "x.json", markers)
