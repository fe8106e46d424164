"""Motion blur of one image, measured from the image alone.

A camera whose shutter stays open while the cloth moves smears every marker along the image
motion: the image is the sharp one convolved with a line of length L (pixels) along the
motion's direction. Its derivative along that direction is then the difference of two copies
of the sharp image L apart, divided by L, so the derivative's autocorrelation along the
direction has a sharp minimum at the lag L (Yitzhaky and Kopeika, "Identification of blur
parameters from motion blurred images", 1997), and across the direction it is that of the
sharp image.

``estimate_motion_blur`` measures it on tiles of the image where the printed cloth is (the
colour plane's saturation; the floor and props do not move with it): per tile, the
autocorrelation ``C(v)`` of the luma gradient (Gx, Gy) by FFT, read along 12 directions u as
``u^T C(t u) u`` for lags t of 1 to ``max_px``; the tile's direction is the one reading the
longest blur summed over the tile and its 8 neighbours (cloth moves differently across the
image; one tile alone would now and then pick the print's lattice). Blur convolves the derivative's
autocorrelation along the blur with the line's own autocorrelation (a triangle of half-width
L) and leaves it across the blur as it was; the print's edges run every way, so the curve
across stands for the sharp one, and L is the length whose triangle turns the curve across
into the curve along best (``_fit_length``; the white gaps give the sharp curve a minimum of
its own, at their width, so the minimum alone would not do). A sharp tile reads 0 (the curves
agree). The tiles' median and 90th percentile are the image's blur.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
import scipy.fft
from scipy.fft import next_fast_len

__all__ = [
    "BLURRED_PX",
    "BLUR_MAX_PX",
    "MotionBlur",
    "TARGET_BLUR_PX",
    "blur_warnings",
    "estimate_motion_blur",
    "frame_ranges",
    "tile_blur",
]

#: Longest blur measured (pixels): the tiles are 3 x this, padded to 6 x for the FFT.
BLUR_MAX_PX = 32
_N_DIRECTIONS = 12
_TILE_OVER_MAX = 3
#: Cloth tiles the checkerboard must keep to be used instead of every tile.
_MIN_BOARD_TILES = 24


@dataclass(frozen=True)
class MotionBlur:
    """The motion blur of one image.

    Attributes
    ----------
    length_px : float, pixels
        Median blur length over the image's cloth tiles (0: sharp).
    length_p90_px : float, pixels
        The 90th percentile over the tiles (the fastest-moving part of the cloth).
    direction_deg : float, degrees in [0, 180)
        Mean blur direction of the tiles at the median and above (image x axis = 0, y
        down), NaN when sharp.
    n_tiles : int
        Cloth tiles measured (0: nothing measured; the lengths are then 0).
    """

    length_px: float
    length_p90_px: float
    direction_deg: float
    n_tiles: int


def estimate_motion_blur(
    image_rgb: np.ndarray,
    *,
    max_px: int = BLUR_MAX_PX,
) -> MotionBlur:
    """The motion blur of one image, from the image alone.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB.
    max_px : int, pixels
        Longest blur to look for (tiles are ``3 * max_px`` square).

    Returns
    -------
    MotionBlur
        Median and 90th percentile over the tiles showing printed cloth, and the direction.
    """
    lengths, angles = tile_blur(image_rgb, max_px=max_px)
    if len(lengths) == 0:
        return MotionBlur(0.0, 0.0, float("nan"), 0)
    median = float(np.median(lengths))
    p90 = float(np.percentile(lengths, 90))
    top = lengths >= max(median, 1e-9)
    direction = float("nan")
    if median > 0 and top.any():
        # Mean of axial angles: average the doubled angle.
        a = np.deg2rad(2 * angles[top])
        direction = float(np.rad2deg(np.arctan2(np.sin(a).mean(), np.cos(a).mean()) / 2) % 180)
    return MotionBlur(round(median, 2), round(p90, 2), direction, int(len(lengths)))


def tile_blur(image_rgb: np.ndarray, *, max_px: int = BLUR_MAX_PX) -> tuple[np.ndarray, np.ndarray]:
    """The blur of every tile of ``image_rgb`` that shows printed cloth.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB.
    max_px : int, pixels
        Longest blur to look for.

    Returns
    -------
    lengths : (n,) float, pixels
        Per cloth tile (0 where sharp).
    angles : (n,) float, degrees in [0, 180)
        Each tile's weak axis.
    """
    rgb = np.asarray(image_rgb)
    luma = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    gx = cv2.Sobel(luma, cv2.CV_32F, 1, 0, ksize=3) / 8
    gy = cv2.Sobel(luma, cv2.CV_32F, 0, 1, ksize=3) / 8
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    printed = (hsv[..., 1] > 60) & (hsv[..., 2] > 40)
    tile = _TILE_OVER_MAX * int(max_px)
    h, w = luma.shape
    ys = list(range(0, h - tile + 1, tile // 2))
    xs = list(range(0, w - tile + 1, tile // 2))
    cloth = [
        (i, j)
        for i, y in enumerate(ys)
        for j, x in enumerate(xs)
        if printed[y : y + tile, x : x + tile].mean() > 0.3
    ]
    # Tiles overlap by half; every other one in a checkerboard still covers the cloth, and
    # each keeps its 4 diagonal neighbours for its direction, at half the cost; only where
    # that leaves enough tiles for a steady median (a small cloth in view keeps them all).
    board = [(i, j) for i, j in cloth if (i + j) % 2 == 0]
    if len(board) >= _MIN_BOARD_TILES:
        cloth = board
    corners = [(ys[i], xs[j]) for i, j in cloth]
    if not corners:
        return np.zeros(0), np.zeros(0)
    window = _window(tile)
    gxs = np.stack([gx[y : y + tile, x : x + tile] for y, x in corners]) * window
    gys = np.stack([gy[y : y + tile, x : x + tile] for y, x in corners]) * window
    n_lags = 2 * int(max_px) + 1  # the fit's lags plus the longest triangle's half-width
    # Zero padding: the correlations are linear up to n_lags (a size the FFT is fast at).
    # Single precision: the curves are read to a few parts in a thousand, and it halves the
    # FFTs' cost (most of this function's).
    size = _fft_size(tile, int(max_px))
    f = scipy.fft.rfft2(np.stack([gxs, gys]).astype(np.float32), s=(size, size))
    fx, fy = f[0], f[1]
    cxx, cyy, cxy = scipy.fft.irfft2(
        np.stack([fx * fx.conj(), fy * fy.conj(), fx * fy.conj()]), s=(size, size)
    )
    theta = np.arange(_N_DIRECTIONS) * np.pi / _N_DIRECTIONS
    lags = np.arange(0, n_lags, dtype=np.float64)
    ux, uy = np.cos(theta), np.sin(theta)
    # Lag vectors (direction, lag) -> bilinear reads of the (circular) autocorrelations.
    px = (ux[:, None] * lags[None, :]) % size
    py = (uy[:, None] * lags[None, :]) % size
    # The cross-correlation's symmetric part: its reads at v and -v averaged.
    sym = (_bilinear(cxy, px, py) + _bilinear(cxy, -px % size, -py % size)) / 2
    curves = (
        ux[:, None] ** 2 * _bilinear(cxx, px, py)
        + uy[:, None] ** 2 * _bilinear(cyy, px, py)
        + 2 * (ux * uy)[:, None] * sym
    ).astype(np.float64)  # (tiles, directions, lags)
    # The window's own autocorrelation damps every curve with the lag: divided out.
    cw = _window_autocorrelation(tile, size)[None]
    curves /= np.maximum(_bilinear(cw, px, py), 1e-3 * cw.max())
    energy = curves[:, :, 0]
    curves = curves / np.maximum(energy[:, :, None], 1e-12)
    n = len(corners)
    across = (np.arange(_N_DIRECTIONS) + _N_DIRECTIONS // 2) % _N_DIRECTIONS
    fits = _fit_length(
        curves.reshape(n * _N_DIRECTIONS, -1),
        curves[:, across].reshape(n * _N_DIRECTIONS, -1),
        int(max_px),
    ).reshape(n, _N_DIRECTIONS)
    # One direction for the image, the one whose tiles read the longest blur (median): the
    # longest reading of each tile on its own would pick the print's lattice here and there.
    # Each tile's direction: the one reading the longest blur summed over it and its
    # neighbours (3 x 3 tiles), so the direction may turn across the image.
    grid = np.full((len(ys), len(xs), _N_DIRECTIONS), 0.0)
    rows = np.array([ys.index(y) for y, _ in corners])
    cols = np.array([xs.index(x) for _, x in corners])
    grid[rows, cols] = fits
    padded = np.pad(grid, ((1, 1), (1, 1), (0, 0)))
    local = sum(
        padded[1 + dy : 1 + dy + len(ys), 1 + dx : 1 + dx + len(xs)]
        for dy in (-1, 0, 1)
        for dx in (-1, 0, 1)
    )[rows, cols]
    best = np.argmax(local, axis=1)
    return fits[np.arange(n), best], np.rad2deg(theta[best])


def _fit_length(along: np.ndarray, across: np.ndarray, max_px: int) -> np.ndarray:
    """(n,) the blur length L that turns each ``across`` curve into its ``along`` curve.

    Blur by a line of length L along u convolves the derivative's autocorrelation along u
    with the line's own autocorrelation, a triangle of half-width L; the sharp curve is taken
    from across the blur (the print's edges run every way). Candidates 0, 0.5, ... ``max_px``;
    the best refined by a parabola through its neighbours' misfits.
    """
    n_lags = along.shape[1]
    candidates = np.arange(0, 2 * max_px + 1) / 2
    n_fit = max_px + 1
    # Single precision: the misfits are compared to a few parts in a thousand (the matrix
    # product is most of this function's cost).
    m = _triangle_operator(max_px, n_lags)
    predicted = (across.astype(np.float32) @ m).reshape(len(across), len(candidates), -1)
    predicted /= np.maximum(predicted[:, :, :1], 1e-12)
    predicted -= along[:, None, :n_fit].astype(np.float32)
    misfit = np.einsum("ijk,ijk->ij", predicted, predicted).astype(np.float64)
    best = np.argmin(misfit, axis=1)
    rows = np.arange(len(along))
    inner = (best > 0) & (best < len(candidates) - 1)
    lo = misfit[rows, np.maximum(best - 1, 0)]
    mid = misfit[rows, best]
    hi = misfit[rows, np.minimum(best + 1, len(candidates) - 1)]
    denom = lo - 2 * mid + hi
    shift = np.where(inner & (denom > 1e-12), 0.5 * (lo - hi) / np.where(denom > 0, denom, 1), 0)
    return (candidates[best] + 0.5 * np.clip(shift, -1, 1)).clip(0, None)


def _fft_size(tile: int, max_px: int) -> int:
    """The FFT size of the tiles' autocorrelations: circular, but exact (no wrap-around) up
    to the fit's lags (``max_px``); the longer lags the triangles reach take in a little of
    the lags past the tile's ``tile - max_px`` (the window has all but faded there)."""
    return next_fast_len(tile + max_px + 1, real=True)


@functools.lru_cache(maxsize=4)
def _window(tile: int) -> np.ndarray:
    """(tile, tile) float32: the tiles' 2D Hanning window."""
    return np.outer(np.hanning(tile), np.hanning(tile)).astype(np.float32)


@functools.lru_cache(maxsize=4)
def _window_autocorrelation(tile: int, size: int) -> np.ndarray:
    """(size, size) float64: the window's circular autocorrelation, zero-padded to ``size``."""
    fw = scipy.fft.rfft2(_window(tile).astype(np.float64), s=(size, size))
    return scipy.fft.irfft2(fw * fw.conj(), s=(size, size))


@functools.lru_cache(maxsize=4)
def _triangle_operator(max_px: int, n_lags: int) -> np.ndarray:
    """(n_lags, candidates * (max_px + 1)) float32: ``M[t, (k, tau)]``, the weight of
    across(t) in the prediction of along(tau) for candidate length k / 2 (read-only; the same
    every image)."""
    candidates = np.arange(0, 2 * max_px + 1) / 2
    fit = np.arange(max_px + 1)
    m = np.zeros((len(candidates), len(fit), n_lags))
    for k, length in enumerate(candidates):
        s = np.arange(-int(np.ceil(length)), int(np.ceil(length)) + 1)
        w = np.maximum(length - np.abs(s), 0.0) if length >= 1 else (s == 0).astype(float)
        w /= w.sum()
        t = np.abs(fit[:, None] - s[None, :])
        ok = t < n_lags
        rows = np.broadcast_to(fit[:, None], t.shape)
        np.add.at(m[k], (rows[ok], t[ok]), np.broadcast_to(w, t.shape)[ok])
    m = np.ascontiguousarray(m.reshape(-1, n_lags).T, dtype=np.float32)
    m.setflags(write=False)
    return m


def _bilinear(c: np.ndarray, px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """(tiles, *px.shape): the images ``c`` (tiles, size, size) at (x, y), circularly."""
    size = c.shape[-1]
    x0, y0 = np.floor(px).astype(int), np.floor(py).astype(int)
    ax, ay = px - x0, py - y0
    x0, y0 = x0 % size, y0 % size
    x1, y1 = (x0 + 1) % size, (y0 + 1) % size
    return (
        c[:, y0, x0] * (1 - ax) * (1 - ay)
        + c[:, y0, x1] * ax * (1 - ay)
        + c[:, y1, x0] * (1 - ax) * ay
        + c[:, y1, x1] * ax * ay
    )


#: An image is reported as blurred when its median blur is at least this (pixels). Sharp
#: footage of small markers reads up to about 4 px (the print's lattice and foreshortening at
#: 20-40 px markers: the wide real-camera drop at 1/250 s, truth under 0.8 px, read up to
#: 4.2 px; the real-camera sleeve up to 3.6 px), and readings under about 8 px run short, so
#: below 5 px a reading does not tell blur from the print.
BLURRED_PX = 5.0
#: The blur the suggested shutter keeps under (pixels).
TARGET_BLUR_PX = 2.0
#: Shutter times a camera offers, seconds (the suggestion is the longest one short enough).
_SHUTTERS = tuple(1 / d for d in (30, 60, 125, 250, 500, 1000, 2000, 4000, 8000))


def blur_warnings(
    blur: dict[str, dict[int, tuple[float, float]]],
    speed: dict[str, dict[int, float]] | None = None,
    fps: float | None = None,
    *,
    blurred_px: float = BLURRED_PX,
    target_px: float = TARGET_BLUR_PX,
) -> list[str]:
    """One line per group of cameras blurred over the same frames, with a shorter shutter.

    Parameters
    ----------
    blur : dict camera -> frame -> (median px, 90th percentile px)
        Each image's ``MotionBlur`` lengths.
    speed : dict camera -> frame -> px per frame, optional
        The markers' median image motion between frames (from the recovered markers); with
        ``fps`` it turns the suggestion into a shutter time, else it is a fraction of the
        shutter used.
    fps : float, optional
        Frames per second.
    blurred_px : float, pixels
        An image is blurred when its median blur is at least this.
    target_px : float, pixels
        The blur the suggested shutter keeps under.

    Returns
    -------
    list of str
        E.g. ``"cam2, cam5: frames 8-19 blurred by 9 px (median), up to 14 px; a shutter of
        1/500 s or shorter would keep it under 2 px"``; empty when no image is blurred.
    """
    groups: dict[tuple, list[str]] = {}
    for cam in sorted(blur):
        frames = sorted(f for f, (med, _) in blur[cam].items() if med >= blurred_px)
        if frames:
            groups.setdefault(frame_ranges(frames), []).append(cam)
    out = []
    for ranges, cams in sorted(groups.items(), key=lambda g: g[0][0][0]):
        cells = [(c, f) for c in cams for a, b in ranges for f in range(a, b + 1)]
        cells = [(c, f) for c, f in cells if f in blur[c]]
        medians = np.array([blur[c][f][0] for c, f in cells])
        p90 = np.array([blur[c][f][1] for c, f in cells])
        frames = ", ".join(f"{a}-{b}" if b > a else f"{a}" for a, b in ranges)
        noun = "frames" if len(ranges) > 1 or ranges[0][1] > ranges[0][0] else "frame"
        line = (
            f"{', '.join(cams)}: {noun} {frames} blurred by {np.median(medians):.0f} px "
            f"(median), up to {p90.max():.0f} px; "
        )
        cut = p90.max() / target_px  # how many times shorter the shutter must be
        fractions = [
            blur[c][f][0] / speed[c][f]
            for c, f in cells
            if speed and fps and speed.get(c, {}).get(f, 0) > 0
        ]
        if fractions:
            # Blur over image motion per frame: the fraction of the frame the shutter is open.
            now = min(float(np.median(fractions)), 1.0) / fps
            shutter = max((t for t in _SHUTTERS if t <= now / cut), default=_SHUTTERS[-1])
            line += (
                f"a shutter of 1/{1 / shutter:.0f} s or shorter would keep it under "
                f"{target_px:g} px (it looks open about 1/{1 / now:.0f} s)"
            )
        else:
            line += f"a shutter {cut:.0f} times shorter would keep it under {target_px:g} px"
        out.append(line)
    return out


def frame_ranges(frames: list[int], gap: int = 1) -> tuple[tuple[int, int], ...]:
    """Sorted frames as (first, last) ranges, bridging gaps of up to ``gap`` missing frames.

    Parameters
    ----------
    frames : list of int
        Sorted frame numbers.
    gap : int
        Missing frames a range may bridge.

    Returns
    -------
    tuple of (int, int)
    """
    ranges: list[list[int]] = []
    for f in frames:
        if ranges and f - ranges[-1][1] <= gap + 1:
            ranges[-1][1] = f
        else:
            ranges.append([f, f])
    return tuple((a, b) for a, b in ranges)
