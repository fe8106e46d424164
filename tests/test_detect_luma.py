"""Luma cells and chroma unmixing (clothcap.detect.luma) on small markers in JPEG 4:2:0.

A lattice of 6-7 px triangles (about 16 px each, white gaps of a pixel) in random printed
colours, drawn supersampled, blurred, noisy, then compressed by OpenCV's JPEG at quality 80
with 4:2:0 chroma: the footage of issue 16 in miniature, with every marker's id and colour
known.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from clothcap.detect import DetectParams, detect_frame
from clothcap.detect.blobs import colour_plane
from clothcap.detect.luma import luma_cells, luma_ridges, marker_masks, unmix, unmix_colours
from clothcap.errors import ClothcapError
from clothcap.pattern import rgb_to_plane
from clothcap.pattern.colour import linear_to_srgb, srgb_to_linear

SUPERSAMPLE = 4
WHITE_LINEAR = 0.85


def _jpeg(image_rgb: np.ndarray, quality: int = 80) -> np.ndarray:
    params = [cv2.IMWRITE_JPEG_QUALITY, quality]
    params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image_rgb[..., ::-1]), params)
    assert ok
    return np.ascontiguousarray(cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1])


def small_lattice(edge_px=7.0, shrink=0.85, size=(160, 120), seed=0):
    """(lossless, jpeg) images, (h, w) marker id at each pixel centre (-1 gap), (m, 2)
    reference colour-plane colours."""
    w, h = size
    ss = SUPERSAMPLE
    rng = np.random.default_rng(seed)
    height = edge_px * np.sqrt(3) / 2
    r, c = np.meshgrid(np.arange(int(h / height) + 1), np.arange(int(2 * w / edge_px) + 2))
    r, c = r.ravel(), c.ravel()
    up = (r + c) % 2 == 0
    cx = 4 + c * edge_px / 2
    cy = 4 + r * height + np.where(up, 2 * height / 3, height / 3)
    angle = np.deg2rad([90, 210, 330])[None] + np.where(up, 0, np.pi)[:, None]
    radius = shrink * edge_px / np.sqrt(3)
    tri = np.stack([cx[:, None] + radius * np.cos(angle), cy[:, None] - radius * np.sin(angle)], -1)
    tri = tri[np.all((tri >= 3) & (tri <= np.array([w - 4, h - 4])), axis=(1, 2))]
    n = len(tri)
    hsv = np.stack(
        [rng.uniform(0, 180, n), rng.uniform(0.35, 0.9, n) * 255, rng.uniform(0.6, 0.95, n) * 255],
        axis=1,
    )
    srgb = cv2.cvtColor(hsv.astype(np.uint8).reshape(-1, 1, 3), cv2.COLOR_HSV2RGB).reshape(-1, 3)
    ids = np.full((h * ss, w * ss), -1, np.int32)
    for i, t in enumerate(tri):
        cv2.fillPoly(ids, [np.rint(((t + 0.5) * ss - 0.5) * 16).astype(np.int32)], i, shift=4)
    lut = np.concatenate([srgb_to_linear(srgb / 255), [[WHITE_LINEAR] * 3]]).astype(np.float32)
    linear = cv2.GaussianBlur(
        cv2.resize(lut[ids], (w, h), interpolation=cv2.INTER_AREA), (0, 0), 0.6
    )
    noisy = linear_to_srgb(linear) * 255 + rng.normal(0, 1.0, linear.shape)
    image = np.clip(np.rint(noisy), 0, 255).astype(np.uint8)
    return image, _jpeg(image), ids[ss // 2 :: ss, ss // 2 :: ss], rgb_to_plane(srgb)


def _true_blobs(ids: np.ndarray, m: int):
    """Centres, ellipses (with the unit pixel's 1/12), areas of the true marker masks."""
    ys, xs = np.nonzero(ids >= 0)
    lab = ids[ys, xs]
    area = np.bincount(lab, minlength=m).astype(np.float64)
    mx, my = np.bincount(lab, xs, m) / area, np.bincount(lab, ys, m) / area
    dx, dy = xs - mx[lab], ys - my[lab]
    sxx = np.bincount(lab, dx * dx, m) / area + 1 / 12
    syy = np.bincount(lab, dy * dy, m) / area + 1 / 12
    sxy = np.bincount(lab, dx * dy, m) / area
    ellipses = np.stack([np.stack([sxx, sxy], 1), np.stack([sxy, syy], 1)], 1)
    return np.stack([mx, my], 1), ellipses, area.astype(np.int64)


@pytest.fixture(scope="module")
def lattice():
    return small_lattice()


def _found(det, ids):
    c = np.rint(det.centres).astype(int)
    lab = ids[c[:, 1], c[:, 0]]
    return lab


def test_luma_cells_find_small_markers_that_jpeg_chroma_hides(lattice):
    """The colour-plane detector finds a fifth of the 16 px markers of a JPEG q80 4:2:0 image;
    the cells between the gaps' luma ridges most of them, each once, on a marker."""
    _, jpeg, ids, _ = lattice
    m = int(ids.max()) + 1
    share = {}
    for cells in (False, True):
        lab = _found(detect_frame(jpeg, DetectParams(denoise_px=5, luma_cells=cells)), ids)
        share[cells] = len(np.unique(lab[lab >= 0])) / m
        if cells:
            assert (lab >= 0).mean() > 0.95  # detections on a marker
            assert len(lab[lab >= 0]) - len(np.unique(lab[lab >= 0])) < 0.03 * m  # found twice
    assert share[False] < 0.4
    assert share[True] > 0.7


def test_luma_ridges_are_the_white_gaps():
    """On the lossless lattice the bright-line measure is negative on the gaps, not inside the
    markers' cores."""
    image, _, ids, _ = small_lattice(seed=1)
    ridge = luma_ridges(image, 0.8)
    core = cv2.erode((ids >= 0).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    gap = cv2.erode((ids < 0).astype(np.uint8), np.ones((2, 2), np.uint8)) > 0
    assert np.median(ridge[gap]) < -0.004 < np.median(ridge[core])


def test_unmixing_recovers_the_chroma_jpeg_smeared(lattice):
    """With the markers' masks known (their true ellipses), the joint solve brings the JPEG
    colours much closer to the printed ones than the mean over each marker does."""
    _, jpeg, ids, ref = lattice
    m = len(ref)
    centres, ellipses, areas = _true_blobs(ids, m)
    x, y, _ = colour_plane(jpeg)
    ys, xs = np.nonzero(ids >= 0)
    lab = ids[ys, xs]
    mean = (
        np.stack([np.bincount(lab, x[ys, xs], m), np.bincount(lab, y[ys, xs], m)], 1)
        / areas[:, None]
    )
    unmixed = unmix_colours(jpeg, centres, ellipses, areas, 1.0, white_balance=False)
    err_mean = np.median(np.hypot(*(mean - ref).T))
    err_unmixed = np.median(np.hypot(*(unmixed - ref).T))
    assert err_mean > 0.3
    assert err_unmixed < 0.55 * err_mean, (err_unmixed, err_mean)


def test_unmix_inverts_its_own_mixing_model():
    """Channels made by the model (masks blurred by the kernel, known values, a white rest)
    are solved back to those values."""
    rng = np.random.default_rng(3)
    _, _, ids, _ = small_lattice(seed=2)
    m = int(ids.max()) + 1
    centres, ellipses, areas = _true_blobs(ids, m)
    labels = marker_masks(centres, ellipses, areas, ids.shape)
    values = rng.uniform(-0.3, 0.3, (m, 2))
    sharp = np.where(labels[..., None] >= 0, values[np.maximum(labels, 0)], 0.0)
    blurred = cv2.GaussianBlur(sharp, (0, 0), 1.0, borderType=cv2.BORDER_CONSTANT)
    solved = unmix(labels, blurred, m, 1.0)
    inner = (centres > 6).all(1) & (centres < np.array(ids.shape[::-1]) - 6).all(1)
    assert np.median(np.abs(solved - values)[inner]) < 0.01
    # The blurred values averaged over a mask are far off: the solve is what recovers them.
    lab = labels[labels >= 0]
    mean = np.stack([np.bincount(lab, blurred[..., k][labels >= 0], m) for k in (0, 1)], 1)
    mean /= np.maximum(np.bincount(lab, minlength=m), 1)[:, None]
    assert np.median(np.abs(mean - values)[inner]) > 0.05


def test_marker_masks_cover_each_blob_with_its_own_area():
    centres = np.array([[10.0, 10.0], [30.0, 12.0]])
    ellipses = np.array([[[4.0, 0.0], [0.0, 2.0]], [[3.0, 1.0], [1.0, 3.0]]])
    areas = np.array([25, 40])
    labels = marker_masks(centres, ellipses, areas, (30, 50))
    counts = np.bincount(labels[labels >= 0], minlength=2)
    np.testing.assert_allclose(counts, areas, rtol=0.2)
    assert labels[10, 10] == 0 and labels[12, 30] == 1 and labels[0, 0] == -1


def test_luma_and_unmix_settings_are_checked():
    for bad in (dict(luma_ridge=0), dict(luma_sigma_px=-1), dict(luma_min_area=0)):
        with pytest.raises(ClothcapError):
            DetectParams(**bad)
    with pytest.raises(ClothcapError):
        DetectParams(unmix_sigma_px=-0.5)
    assert DetectParams().luma_cells is None and DetectParams().unmix_sigma_px is None


def test_a_large_marker_split_by_a_faint_luma_ridge_is_one_cell():
    """A bright streak across a large marker (shading, a JPEG block edge) is a luma ridge, but
    the two cells it leaves are of one colour: merged, they are the one marker, at its
    centre; two printed neighbours of different colours stay two."""
    size = (64, 48)
    image = np.full((size[1], size[0], 3), 240, np.uint8)
    cv2.fillPoly(image, [np.array([[8, 40], [32, 4], [56, 40]], np.int32)], (200, 60, 60))
    streak = image.copy()
    streak[:, 31:33] = np.clip(streak[:, 31:33].astype(int) + 20, 0, 255).astype(np.uint8)
    image = cv2.GaussianBlur(np.where(image == 240, image, streak), (0, 0), 0.5)
    plane = colour_plane(image)
    kwargs = dict(ridge=0.004, sigma_px=0.8, min_area=6, max_area=1500)
    kwargs.update(saturation_floor=0.2, value_floor=0.25)
    split, _ = luma_cells(image, plane, **kwargs)
    merged, _ = luma_cells(image, plane, merge_distance=0.12, **kwargs)
    assert len(split[0]) == 2
    assert len(merged[0]) == 1
    np.testing.assert_allclose(merged[0][0], [32, 28], atol=1.0)
    # Printed neighbours: a blue triangle beside the red one stays its own marker.
    pair = np.full((size[1], size[0], 3), 240, np.uint8)
    cv2.fillPoly(pair, [np.array([[2, 40], [18, 8], [34, 40]], np.int32)], (200, 60, 60))
    cv2.fillPoly(pair, [np.array([[36, 8], [52, 40], [62, 8]], np.int32)], (60, 60, 200))
    pair = cv2.GaussianBlur(pair, (0, 0), 0.5)
    both, _ = luma_cells(pair, colour_plane(pair), merge_distance=0.12, **kwargs)
    assert len(both[0]) == 2
