"""White balance from the white gaps between markers (not in the paper).

Real cameras differ in gain and white balance (a few per cent per channel), and the light on
the cloth differs between the flat shot and the scene; both scale linear RGB per channel,
which moves hue and saturation, so the same marker lands at different colour-plane points in
different cameras. The paper compares colours in the cameras' own space and absorbs this in
its sigma. Here every image is corrected into one space first: the printed gaps between the
markers are white, so their colour in an image *is* that camera's (and that light's) white,
seen in every frame and every flat shot. ``gap_white`` measures it; ``balance_white`` divides
it out, per channel in linear light, before detection (``DetectParams.white_balance``).
"""

from __future__ import annotations

import cv2
import numpy as np

from clothcap.pattern.colour import linear_to_srgb, srgb_to_linear

#: sRGB decoding of every 8-bit value, as a float32 lookup table.
_SRGB_TO_LINEAR = srgb_to_linear(np.arange(256) / 255.0).astype(np.float32)
#: A gap pixel is within this many pixels of a marker pixel ...
GAP_REACH_PX = 2
#: ... less saturated than this (linear-light HSV saturation; printed colours are >= 0.3) ...
GAP_SATURATION = 0.12
#: ... and at least this bright (HSV value of the sRGB pixel; shadowed folds are noisy).
GAP_VALUE = 0.35
#: Fewer gap pixels than this: no white is measured (a blank or marker-less image).
MIN_GAP_PIXELS = 200


def gap_white(image_rgb: np.ndarray) -> np.ndarray | None:
    """The linear-light RGB of the white gaps between the markers of an image.

    Gap pixels are the bright, unsaturated pixels next to saturated (marker) ones; of them
    the brighter half is kept (away from shadows), and the white is their per-channel mean
    over the pixels whose chromaticity is within 0.02 of the median chromaticity, so blends
    with the markers' colours at the rims do not pull it (a mean: 8-bit levels are 1% apart).

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB image of the printed cloth.

    Returns
    -------
    (3,) float or None
        Linear RGB in [0, 1] of the gaps; None when fewer than ``MIN_GAP_PIXELS`` gap
        pixels are seen. The ratio of two images' whites is the per-channel transform (gain
        times white balance) between their cameras and lights.
    """
    image_rgb = np.ascontiguousarray(image_rgb)
    # Linear-light HSV saturation is 1 - min / max of the linear channels (uint8 channel
    # extremes and two lookups: a tenth of the time of a float HSV conversion).
    r, g, b = cv2.split(image_rgb)
    top, bottom = cv2.max(cv2.max(r, g), b), cv2.min(cv2.min(r, g), b)
    lin_top, lin_bottom = cv2.LUT(top, _SRGB_TO_LINEAR), cv2.LUT(bottom, _SRGB_TO_LINEAR)
    marker = (lin_bottom <= 0.7 * lin_top) & (top >= 64)  # saturation >= 0.3, not dark
    size = 2 * GAP_REACH_PX + 1
    near = cv2.dilate(marker.view(np.uint8), np.ones((size, size), np.uint8)).view(bool)
    gap = near & (lin_bottom > (1 - GAP_SATURATION) * lin_top) & (top >= GAP_VALUE * 255)
    if np.count_nonzero(gap) < MIN_GAP_PIXELS:
        return None
    lum = top[gap]
    px = _SRGB_TO_LINEAR[image_rgb[gap][lum >= np.median(lum)]].astype(np.float64)
    chroma = px / np.maximum(px.sum(axis=1, keepdims=True), 1e-6)
    centre = np.median(chroma, axis=0)
    close = np.abs(chroma - centre).max(axis=1) < 0.02
    if np.count_nonzero(close) >= MIN_GAP_PIXELS // 2:
        px = px[close]
    return px.mean(axis=0)


def white_gains(white: np.ndarray) -> np.ndarray:
    """Per-channel gains that make ``white`` neutral without raising any channel.

    Parameters
    ----------
    white : (3,) float
        Linear RGB of a white (``gap_white``).

    Returns
    -------
    (3,) float
        ``min(white) / white``: at most 1, so no corrected value clips.
    """
    white = np.asarray(white, dtype=np.float64)
    return float(white.min()) / np.maximum(white, 1e-9)


def balance_white(image_rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """The image with its gaps' white made neutral (per channel, in linear light).

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB.

    Returns
    -------
    image : (h, w, 3) uint8
        sRGB, corrected; the input itself when no white was measured.
    white : (3,) float or None
        The measured ``gap_white`` (None: none).
    """
    white = gap_white(image_rgb)
    if white is None:
        return image_rgb, None
    gains = white_gains(white)
    levels = srgb_to_linear(np.arange(256) / 255.0)[:, None] * gains[None, :]
    lut = np.rint(linear_to_srgb(levels) * 255).astype(np.uint8).reshape(256, 1, 3)
    return cv2.LUT(np.ascontiguousarray(image_rgb), lut), white


__all__ = ["balance_white", "gap_white", "white_gains"]
