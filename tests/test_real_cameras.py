"""Acquisition under real cameras: per-camera gain and white balance, JPEG 4:2:0 delivery.

Until the studio renders a real camera (``clothcap synth --camera real``), the tiny capture's
clean renders are degraded here by small pure helpers: a per-channel factor in linear light
(gain times white balance), JPEG at quality 80 with 4:2:0 chroma.
"""

import dataclasses
from pathlib import Path

import cv2
import numpy as np
import pytest

from clothcap.analysis.evaluate import evaluate_acquisition
from clothcap.correspond.reference import measure_reference_colours
from clothcap.detect import COMPRESSED_DENOISE_PX, DetectParams, detect_frame
from clothcap.detect.white import balance_white, gap_white
from clothcap.errors import ClothcapError
from clothcap.io.footage import read_image
from clothcap.pattern.colour import linear_to_srgb, srgb_to_linear
from clothcap.stages.acquire import acquire_capture, footage_detect_params
from clothcap.stages.measure import (
    CHECK_SHARE,
    FLAT_MARGINS,
    NARROW_RATIO,
    NARROW_SHARE,
    UNCONFIRMED_MARGINS,
    _checked_sigma,
    _consistent,
    measure_capture,
)
from clothcap.store.capture import open_capture
from clothcap.store.results import load_results
from tests._tiny_capture import copy_capture, tiny_capture

#: Per-camera gain times white balance (a +-7% gain, +-3% per channel), as real rigs differ.
FACTORS = (
    np.array([1.06, 1.06 * 0.975, 1.06 * 1.03]),
    np.array([0.95 * 1.02, 0.95, 0.95 * 0.97]),
    np.array([1.0 * 0.97, 1.0 * 1.025, 1.0]),
)


def _camera_response(image_rgb: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """The sRGB uint8 image a camera of these per-channel linear-light factors records."""
    linear = srgb_to_linear(image_rgb / 255.0) * factors
    return np.rint(linear_to_srgb(linear) * 255).astype(np.uint8)


def _jpeg420(path: Path, image_rgb: np.ndarray, quality: int = 80) -> None:
    """Write ``image_rgb`` as a JPEG with 4:2:0 chroma (chroma at half resolution)."""
    params = [cv2.IMWRITE_JPEG_QUALITY, quality]
    params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
    assert cv2.imwrite(str(path), cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), params)


def _matched_colours(a, b, radius: float = 1.5):
    """Colours of the blobs of detections a and b whose centres agree within ``radius`` px."""
    d = np.linalg.norm(a.centres[:, None] - b.centres[None], axis=2)
    i, j = np.nonzero(d < radius)
    return a.colours[i], b.colours[j]


def test_gap_white_recovers_a_known_white_balance_and_gain():
    clean = read_image(tiny_capture() / "footage" / "cam0" / "000003.png")
    white = gap_white(clean)
    assert white is not None
    for factors in FACTORS:
        seen = gap_white(_camera_response(clean, factors))
        np.testing.assert_allclose(seen / white, factors, rtol=0.01)  # gain and balance
    assert gap_white(np.full_like(clean, 128)) is None  # no markers, no gaps: no white


def test_white_balance_puts_every_camera_in_one_colour_space():
    clean = read_image(tiny_capture() / "footage" / "cam1" / "000005.png")
    reference = detect_frame(clean)
    errors = {}
    for balance in (True, False):
        params = DetectParams(white_balance=balance)
        d = []
        for factors in FACTORS:
            seen = detect_frame(_camera_response(clean, factors), params)
            seen, ref = _matched_colours(seen, reference)
            assert len(seen) > 0.9 * reference.n_markers
            d.append(np.hypot(*(seen - ref).T))
        errors[balance] = float(np.median(np.concatenate(d)))
    # A +-3% white balance moves colours by about 0.02 in the colour plane; corrected, what
    # is left is 8-bit rounding.
    assert errors[True] < 0.004 < 0.01 < errors[False], errors
    image, white = balance_white(_camera_response(clean, FACTORS[0]))
    np.testing.assert_allclose(white / white.mean(), FACTORS[0] / FACTORS[0].mean(), rtol=0.01)
    assert image.dtype == np.uint8 and image.shape == clean.shape


@pytest.fixture(scope="module")
def jpeg_capture(tmp_path_factory) -> Path:
    """The tiny capture as three real cameras deliver it: gain and white balance per camera,
    frames and flat shots as JPEG q80 4:2:0."""
    root = copy_capture(tiny_capture(), tmp_path_factory.mktemp("jpeg") / "tiny")
    for cam, factors in zip(("cam0", "cam1", "cam2"), FACTORS, strict=True):
        for path in [*sorted((root / "footage" / cam).iterdir()), root / "flat" / f"{cam}.png"]:
            _jpeg420(path.with_suffix(".jpg"), _camera_response(read_image(path), factors))
            path.unlink()
    return root


def test_jpeg_delivery_with_camera_differences_is_measured_and_acquired(jpeg_capture):
    measured = measure_capture(open_capture(jpeg_capture))
    assert measured.sigma < 0.06
    capture = open_capture(jpeg_capture)
    acquire_capture(capture, frames=range(0, 12, 3), progress=False)
    scores = evaluate_acquisition(capture, load_results(capture))
    assert scores["recovered_fraction_of_visible"] >= 0.9, scores
    assert scores["mislabeled_fraction"] <= 0.01, scores


def _jpeg420_image(image_rgb: np.ndarray, quality: int = 80) -> np.ndarray:
    """``image_rgb`` after a round trip through JPEG with 4:2:0 chroma."""
    params = [cv2.IMWRITE_JPEG_QUALITY, quality]
    params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR), params)
    assert ok
    return cv2.cvtColor(cv2.imdecode(buf, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def _half(camera, image_rgb, ids):
    """A camera, its image and its marker-id image at half the resolution (smaller markers)."""
    w, h = camera.size[0] // 2, camera.size[1] // 2
    k = np.array(camera.matrix, dtype=float)
    k[:2] *= 0.5
    k[:2, 2] -= 0.25  # pixel centres: (x + 0.5) / 2 - 0.5
    small = cv2.resize(image_rgb, (w, h), interpolation=cv2.INTER_AREA)
    ids = cv2.resize(ids.astype(np.float32), (w, h), interpolation=cv2.INTER_NEAREST)
    return dataclasses.replace(camera, matrix=k, size=(w, h)), small, ids.astype(np.int64)


@pytest.mark.parametrize(("half", "rate", "colour"), [(False, 0.98, 0.04), (True, 0.6, 0.1)])
def test_detection_on_jpeg_420_images_of_known_markers(half, rate, colour):
    """Flat shots (every marker's id known) as JPEG q80 4:2:0, at full and half resolution
    (median marker 90 and 22 px), detected as the stages detect JPEG footage: the share of
    markers of 8+ px found, and the colour error against the lossless image's. Without
    denoising: 0.98 and 0.44 found."""
    root = tiny_capture()
    capture = open_capture(root)
    truth = np.load(root / "truth" / "flat.npz")["ids"]
    rates, errors = [], []
    for cam, ids in zip(capture.cameras, truth, strict=True):
        image = capture.read_flat(cam.name)[0]
        if half:
            cam, image, ids = _half(cam, image, ids)
        params = DetectParams(denoise_px=COMPRESSED_DENOISE_PX)
        lossless, jpeg = detect_frame(image, params), detect_frame(_jpeg420_image(image), params)
        found = ids[tuple(np.rint(jpeg.centres[:, ::-1]).astype(int).T)]
        count = np.bincount(ids[ids >= 0], minlength=capture.pattern.n_markers)
        visible = np.flatnonzero(count >= 8)
        rates.append(len(np.intersect1d(found, visible)) / len(visible))
        at = ids[tuple(np.rint(lossless.centres[:, ::-1]).astype(int).T)]
        truth_of = dict(zip(at, lossless.colours, strict=True))
        errors += [
            np.hypot(*(c - truth_of[m]))
            for m, c in zip(found, jpeg.colours, strict=True)
            if m in truth_of and m >= 0
        ]
    assert np.mean(rates) >= rate, rates
    assert np.median(errors) <= colour, np.median(errors)


def test_reference_colours_from_compressed_flat_shots_of_small_markers():
    """Flat shots as JPEG q80 4:2:0 at half resolution (markers of about 22 px) measure; at a
    third (about 10 px) the measurement says what it found."""
    root = tiny_capture()
    capture = open_capture(root)
    truth = np.load(root / "truth" / "flat.npz")["ids"]
    cams, images = [], []
    for cam, ids in zip(capture.cameras, truth, strict=True):
        cam, image, _ = _half(cam, capture.read_flat(cam.name)[0], ids)
        cams.append(cam)
        images.append(_jpeg420_image(image))
    params = DetectParams(denoise_px=COMPRESSED_DENOISE_PX)  # as the stages choose for JPEG
    ref = measure_reference_colours(capture.pattern, cams, images, params=params)
    assert ref.identified.sum() >= 0.5 * 3 * capture.pattern.n_markers
    assert ref.sigma < 0.08
    tiny = [cv2.resize(im, None, fx=0.66, fy=0.66, interpolation=cv2.INTER_AREA) for im in images]
    with pytest.raises(ClothcapError) as err:
        tiny = [_jpeg420_image(im) for im in tiny]
        measure_reference_colours(capture.pattern, cams, tiny, params=params)
    message = str(err.value)
    assert "in 3 flat image(s)" in message and "blobs," in message and "median blob" in message


def test_sigma_ignores_bootstrap_frames_whose_correspondence_failed():
    # The real-camera drop as JPEG q80: frame 0 labelled 94% of its detections, frames 11 and 23
    # 4% and 11%, at sigmas that recovered 0.35% of visible markers instead of 0.99.
    assert _consistent([0.046, 0.090, 0.091], [0.94, 0.04, 0.11]) == [0.046]
    # Frames that all worked are all kept, whatever their share of spurious blobs.
    assert _consistent([0.006, 0.007, 0.0065], [0.55, 0.48, 0.6]) == [0.006, 0.007, 0.0065]


def _measured_with_bootstrap_frames(root):
    """The capture measured, its measurement and the detections of frames 0 and 6."""
    measured = measure_capture(open_capture(root))
    capture = open_capture(root)
    params = footage_detect_params(capture, DetectParams())
    frames = [
        (f, [detect_frame(capture.read_frame(c.name, f), params) for c in capture.cameras])
        for f in (0, 6)
    ]
    return capture, measured, frames


def test_a_sigma_estimate_that_identifies_little_gives_way_to_the_flat_sigma_with_a_margin(
    jpeg_capture,
):
    """The bootstrap frames' sigma is checked on them against the flat sigma with margins: a
    working estimate stays, a failed one (0.25, as JPEG flat shots once gave: nothing was
    recovered) is replaced by the margin that identifies the most."""
    capture, measured, frames = _measured_with_bootstrap_frames(jpeg_capture)
    flat = measured.sigma_flat
    kept, _ = _checked_sigma(capture.pattern, capture, frames, measured.sigma, flat)
    assert kept == measured.sigma
    chosen, checked = _checked_sigma(capture.pattern, capture, frames, 0.25, flat)
    counts = dict(checked)
    assert chosen in {m * flat for m in FLAT_MARGINS}
    assert counts[chosen] > 3 * counts[0.25], checked


def test_a_sigma_twice_what_identifies_as_many_gives_way_to_the_narrower_one(jpeg_capture):
    """Frames whose colour errors spread wide (heavy tails) give an estimate that identifies
    as many bootstrap markers as one of half its width or less: the narrower is used."""
    capture, measured, frames = _measured_with_bootstrap_frames(jpeg_capture)
    flat = measured.sigma_flat
    wide = 6 * max(measured.sigma, flat)
    chosen, checked = _checked_sigma(capture.pattern, capture, frames, wide, flat)
    counts = dict(checked)
    best = max(counts.values())
    assert chosen <= NARROW_RATIO * wide and counts[chosen] >= NARROW_SHARE * best, checked
    assert chosen == min(s for s, n in checked if n >= NARROW_SHARE * best), checked


def test_an_unconfirmed_flat_sigma_gives_way_to_a_narrower_one(jpeg_capture):
    """When no bootstrap frame's correspondence worked, the flat sigma is all there is, and
    compressed flat shots inflate it: narrower multiples are checked on the bootstrap frames
    then (``UNCONFIRMED_MARGINS``), and one identifying as many is used. Where some frame
    confirmed a sigma, the flat sigma stays the floor."""
    capture, measured, frames = _measured_with_bootstrap_frames(jpeg_capture)
    inflated = 3 * max(measured.sigma, measured.sigma_flat)
    kept, _ = _checked_sigma(capture.pattern, capture, frames, inflated, inflated)
    assert kept >= inflated
    chosen, checked = _checked_sigma(
        capture.pattern, capture, frames, inflated, inflated, confirmed=False
    )
    counts = dict(checked)
    assert {m * inflated for m in UNCONFIRMED_MARGINS} <= set(counts), checked
    assert chosen < inflated, checked
    assert counts[chosen] >= CHECK_SHARE * max(counts.values()), checked
