"""Small markers in chroma-subsampled footage: cells from luma, colours unmixed (not in the paper).

JPEG keeps luma at full resolution but stores chroma at half resolution (4:2:0) and quantises
it coarsely, so at about 7 px a triangle's chroma is smeared into its neighbours and the white
gaps: the paper's detector, which grows blobs in the (chroma-only) colour plane, finds a third
of such markers, at colour errors three times those of lossless footage (docs/reliability.md,
"Small markers in compressed footage"). Two steps use what the codec keeps:

- ``luma_cells``: the printed white gaps are brighter than the ink on both sides of them, so in
  full-resolution luma they are ridges. A pixel is a ridge pixel where the smaller eigenvalue
  of the Hessian of the smoothed luma is below ``-DetectParams.luma_ridge`` (luma curving down
  across a bright line); the 4-connected regions of the other pixels are the cells the gaps
  enclose, one per marker, whatever the markers' chroma. Light markers (yellow, cyan) between
  darker ones are ridges themselves and are left to the colour-plane passes.
- ``unmix_colours``: with every marker's pixels known, the decoded chroma is modelled as a
  low-pass mix of the markers' own chroma and the gaps': observed ``Cr, Cb`` at a pixel is the
  sum over markers of (Gaussian-blurred mask of the marker) x (its chroma), plus the blurred
  rest times one unknown per image tile (gap, background). The markers' chroma (and luma, with
  a narrower kernel: the optics' blur) are solved for at once by sparse least squares, instead
  of averaging smeared pixels. A mean inside a 7 px triangle cannot undo the mix, since every
  pixel of it is within the reach of the codec's blur of a neighbour; the joint solve divides
  the mix out where the masks overlap.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.sparse.linalg import spsolve

from clothcap.detect.blobs import (
    _SQUARE,
    DetectParams,
    ImageMarkers,
    _blob_stats,
    _detect,
    _drop_fragments,
    empty_links,
)
from clothcap.detect.white import gap_white, white_gains
from clothcap.pattern.colour import linear_to_srgb, rgb_to_plane, srgb_to_linear

#: Pixels examined around a marker's centre when drawing its mask (half the window's side).
MASK_REACH_PX = 8
#: Side of the image tiles whose non-marker pixels share one unknown colour (gap, background).
REST_TILE_PX = 48
#: Tikhonov weight pulling each unknown towards neutral (keeps markers that barely reach an
#: observed pixel, and tiles that no marker's blur reaches, determined).
UNMIX_RIDGE = 1e-3
#: Gaussian blur of luma in the model, pixels (the optics' and sensor's; JPEG keeps luma whole).
LUMA_BLUR_PX = 0.6


def luma_ridges(image_rgb: np.ndarray, sigma_px: float) -> np.ndarray:
    """(h, w) float32: the smaller Hessian eigenvalue of the image's smoothed luma.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB.
    sigma_px : float
        Gaussian smoothing before the second derivatives, pixels.

    Returns
    -------
    (h, w) float32
        Negative on bright lines (luma in [0, 1] per pixel squared): the printed gaps.
    """
    luma = cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2GRAY)
    smooth = cv2.GaussianBlur(luma.astype(np.float32) * np.float32(1 / 255), (0, 0), sigma_px)
    # 3x3 Sobel second derivatives are 4 x the central differences of a smoothed image.
    ixx = cv2.Sobel(smooth, cv2.CV_32F, 2, 0, ksize=3) * np.float32(0.25)
    iyy = cv2.Sobel(smooth, cv2.CV_32F, 0, 2, ksize=3) * np.float32(0.25)
    ixy = cv2.Sobel(smooth, cv2.CV_32F, 1, 1, ksize=3) * np.float32(0.25)
    return (ixx + iyy) * np.float32(0.5) - cv2.magnitude((ixx - iyy) * np.float32(0.5), ixy)


def luma_cells(
    image_rgb: np.ndarray,
    plane: tuple[np.ndarray, np.ndarray, np.ndarray],
    *,
    ridge: float,
    sigma_px: float,
    min_area: int,
    max_area: int,
    saturation_floor: float,
    value_floor: float,
    merge_distance: float = 0.0,
):
    """The markers enclosed by luma ridges (the white gaps), and the pixels they cover.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB as read (luma is taken from it).
    plane : (x, y, value)
        The colour plane of the image as detection sees it (``colour_plane``).
    ridge : float
        Pixels whose smaller luma Hessian eigenvalue is below ``-ridge`` are gap pixels.
    sigma_px : float
        Luma smoothing, pixels.
    min_area, max_area : int
        Cell size limits, pixels.
    saturation_floor : float
        A cell's mean colour must be at least this saturated (grey floor and white cloth
        regions are cells too).
    value_floor : float
        Darker pixels are in no cell.
    merge_distance : float
        Cells that touch across a ridge pixel and whose mean colours are closer than this in
        the colour plane are one marker (0: none merged): a large marker's luma has weak
        ridges inside it (shading, JPEG blocks), printed neighbours differ in colour.

    Returns
    -------
    stats : tuple of (centres, colours, ellipses, areas) arrays
        As ``clothcap.detect.blobs._blob_stats``: one row per kept cell.
    covered : (h, w) bool
        The kept cells' pixels.
    """
    x, y, value = plane
    inside = (luma_ridges(image_rgb, sigma_px) > -ridge) & (value >= value_floor)
    n, lab = cv2.connectedComponents(inside.view(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    h, w = lab.shape
    xf, yf = x.reshape(-1), y.reshape(-1)
    if merge_distance > 0:
        n, lab = _merge_alike(lab, n, xf, yf, merge_distance)
    flat = lab.reshape(-1)
    area = np.bincount(flat, minlength=n)
    mx = np.bincount(flat, xf, n) / np.maximum(area, 1)
    my = np.bincount(flat, yf, n) / np.maximum(area, 1)
    border = np.zeros(n, dtype=bool)
    border[np.concatenate([lab[0], lab[-1], lab[:, 0], lab[:, -1]])] = True
    keep = (area >= min_area) & (area <= max_area) & ~border
    keep &= mx * mx + my * my >= saturation_floor**2
    keep[0] = False  # the ridges themselves
    index = np.cumsum(keep) - 1
    pixels = np.flatnonzero(keep[flat])
    stats = _blob_stats(pixels, index[flat[pixels]], int(keep.sum()), xf, yf, w)
    return stats, keep[lab]


def _merge_alike(lab: np.ndarray, n: int, xf: np.ndarray, yf: np.ndarray, distance: float):
    """(n, labels) with the cells of ``lab`` (0: ridge) that meet across a ridge pixel and are
    of alike mean colour relabelled as one (graph components)."""
    flat = lab.reshape(-1)
    area = np.maximum(np.bincount(flat, minlength=n), 1)
    mx, my = np.bincount(flat, xf, n) / area, np.bincount(flat, yf, n) / area
    # The smallest and largest cell label around each ridge pixel: two cells meeting there.
    as_float = lab.astype(np.float32)
    big = np.float32(n + 1)
    high = cv2.dilate(as_float, _SQUARE)
    low = cv2.erode(np.where(lab > 0, as_float, big), _SQUARE)
    meet = (lab == 0) & (low < high) & (low < big)
    a, b = low[meet].astype(np.intp), high[meet].astype(np.intp)
    alike = np.hypot(mx[a] - mx[b], my[a] - my[b]) < distance
    a, b = a[alike], b[alike]
    if len(a) == 0:
        return n, lab
    graph = sparse.coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    _, group = connected_components(graph, directed=False)
    # Ridge pixels stay 0; every cell takes its group's number (groups renumbered from 1).
    group = np.where(np.arange(n) == 0, -1, group)
    _, renumbered = np.unique(group, return_inverse=True)
    return int(renumbered.max()) + 1, renumbered[lab]


def detect_with_cells(
    image_rgb: np.ndarray, plane: tuple[np.ndarray, np.ndarray, np.ndarray], params: DetectParams
) -> ImageMarkers:
    """The luma cells (``luma_cells``), then the colour-plane passes on the pixels left.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB as read (luma from it).
    plane : (x, y, value)
        ``colour_plane`` of the image as detection sees it.
    params : DetectParams
        ``luma_*`` for the cells, the rest for the colour-plane passes.

    Returns
    -------
    ImageMarkers
        The cells first, then the colour-plane blobs that are not fragments of a cell; no
        links.
    """
    x, y, value = plane
    cells, covered = luma_cells(
        image_rgb,
        plane,
        ridge=params.luma_ridge,
        sigma_px=params.luma_sigma_px,
        min_area=params.luma_min_area,
        max_area=params.max_area,
        saturation_floor=params.luma_saturation_floor,
        value_floor=params.value_floor,
        merge_distance=params.luma_merge_distance,
    )
    # The cells and a pixel around them (their blurred rims) are explained: no marker pixels
    # for the colour-plane passes.
    taken = cv2.dilate(covered.view(np.uint8), _SQUARE).view(bool)
    zero = np.float32(0)
    rest = _detect((np.where(taken, zero, x), np.where(taken, zero, y), value), params)
    blobs = (rest.centres, rest.colours, rest.ellipses, rest.areas)
    if len(cells[0]) and len(blobs[0]):
        blobs = _drop_fragments(blobs, [cells], params)
    centres, colours, ellipses, areas = (np.concatenate(v) for v in zip(cells, blobs, strict=True))
    return ImageMarkers(centres, colours, ellipses, areas.astype(np.int64), empty_links())


def marker_masks(
    centres: np.ndarray, ellipses: np.ndarray, areas: np.ndarray, shape: tuple[int, int]
) -> np.ndarray:
    """(h, w) int label image: each marker's ellipse of its own area, -1 elsewhere.

    A pixel is marker ``b``'s when it lies inside ``b``'s fitted ellipse scaled to the blob's
    area; where ellipses overlap, the one in whose metric the pixel is closer (relative to its
    size) wins.

    Parameters
    ----------
    centres : (n, 2) float, pixels
    ellipses : (n, 2, 2) float, pixels^2
    areas : (n,) int, pixels
    shape : (h, w)

    Returns
    -------
    (h, w) int64
        Marker index per pixel, -1 where none.
    """
    h, w = shape
    n = len(centres)
    if n == 0:
        return np.full(shape, -1, dtype=np.int64)
    oy, ox = np.mgrid[-MASK_REACH_PX : MASK_REACH_PX + 1, -MASK_REACH_PX : MASK_REACH_PX + 1]
    cx, cy = np.rint(centres[:, 0]).astype(np.intp), np.rint(centres[:, 1]).astype(np.intp)
    px, py = cx[:, None] + ox.reshape(1, -1), cy[:, None] + oy.reshape(1, -1)
    dx, dy = px - centres[:, :1], py - centres[:, 1:]
    inv = np.linalg.inv(ellipses)
    maha = inv[:, 0, 0, None] * dx * dx + 2 * inv[:, 0, 1, None] * dx * dy
    maha += inv[:, 1, 1, None] * dy * dy
    # An ellipse {d^T S^-1 d < r^2} covers pi r^2 sqrt(det S): r^2 for the blob's own area.
    r2 = np.asarray(areas, dtype=np.float64) / (np.pi * np.sqrt(np.linalg.det(ellipses)))
    rel = maha / r2[:, None]
    inside = (rel < 1) & (px >= 0) & (px < w) & (py >= 0) & (py < h)
    owner = np.broadcast_to(np.arange(n)[:, None], px.shape)[inside]
    where, rel = (py * w + px)[inside], rel[inside]
    order = np.lexsort((rel, where))
    where, owner = where[order], owner[order]
    first = np.ones(len(where), dtype=bool)
    first[1:] = where[1:] != where[:-1]
    labels = np.full(h * w, -1, dtype=np.int64)
    labels[where[first]] = owner[first]
    return labels.reshape(h, w)


def _gaussian(sigma_px: float) -> tuple[np.ndarray, np.ndarray]:
    reach = max(1, int(np.ceil(2.5 * sigma_px)))
    offsets = np.arange(-reach, reach + 1)
    g = np.exp(-(offsets**2) / (2 * sigma_px**2))
    return offsets, g / g.sum()


def unmix(labels: np.ndarray, channels: np.ndarray, n: int, sigma_px: float) -> np.ndarray:
    """Each marker's value of ``channels`` under a Gaussian mixing model (least squares).

    The observation at pixel p is ``sum_b K(p - q) v_b`` over the pixels q of the markers b
    (``labels``), plus ``K`` times the other pixels, whose value is one unknown per
    ``REST_TILE_PX`` tile; K is a normalised Gaussian of ``sigma_px``. Observed are the pixels
    within the kernel's reach of a marker. Solved through the normal equations (a sparse
    system of n + tiles unknowns) with a small ridge (``UNMIX_RIDGE``) towards zero.

    Parameters
    ----------
    labels : (h, w) int
        Marker index per pixel, -1 for none (``marker_masks``).
    channels : (h, w, c) float
        The observed image channels.
    n : int
        Number of markers (labels 0 .. n-1).
    sigma_px : float
        The mixing blur, pixels.

    Returns
    -------
    (n, c) float
        Each marker's unmixed value per channel.
    """
    h, w = labels.shape
    offsets, g = _gaussian(sigma_px)
    k = len(offsets)
    tiles_x = -(-w // REST_TILE_PX)
    n_tiles = tiles_x * -(-h // REST_TILE_PX)
    marked = (labels >= 0).view(np.uint8)
    near = cv2.dilate(marked, np.ones((2 * k + 1, 2 * k + 1), np.uint8)).view(bool)
    ys, xs = np.nonzero(near)
    lab = labels[ys, xs]
    rest = lab < 0
    lab[rest] = n + (ys[rest] // REST_TILE_PX) * tiles_x + xs[rest] // REST_TILE_PX
    # Every source pixel spreads into its k x k neighbours (observed where `near`).
    dy, dx = np.meshgrid(offsets, offsets, indexing="ij")
    ty, tx = ys[:, None] + dy.reshape(1, -1), xs[:, None] + dx.reshape(1, -1)
    weight = np.broadcast_to(np.outer(g, g).reshape(1, -1), ty.shape)
    ok = (ty >= 0) & (ty < h) & (tx >= 0) & (tx < w)
    target = (ty * w + tx)[ok]
    cols, vals = np.broadcast_to(lab[:, None], ty.shape)[ok], weight[ok]
    seen = near.reshape(-1)[target]
    target, cols, vals = target[seen], cols[seen], vals[seen]
    rows_px, rows = np.unique(target, return_inverse=True)
    a = sparse.csr_matrix((vals, (rows, cols)), shape=(len(rows_px), n + n_tiles))
    normal = (a.T @ a + UNMIX_RIDGE * sparse.identity(n + n_tiles)).tocsc()
    observed = channels.reshape(h * w, -1)[rows_px]
    solved = spsolve(normal, np.asarray(a.T @ observed))
    return np.asarray(solved).reshape(n + n_tiles, -1)[:n]


def unmix_colours(
    image_rgb: np.ndarray,
    centres: np.ndarray,
    ellipses: np.ndarray,
    areas: np.ndarray,
    sigma_px: float,
    *,
    white_balance: bool = True,
) -> np.ndarray:
    """The markers' colour-plane colours, unmixed from the chroma blur (module docstring).

    The image's YCrCb (the codec's own space, linear in encoded RGB) is unmixed: Cr and Cb
    with the blur ``sigma_px``, Y with ``LUMA_BLUR_PX``; each marker's YCrCb goes back to sRGB,
    is white-balanced with the gaps' white as ``balance_white`` would, and mapped to the
    colour plane.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        sRGB as decoded (not denoised).
    centres, ellipses, areas
        The detected markers (``ImageMarkers`` fields): their masks are their ellipses.
    sigma_px : float
        The chroma mixing blur, pixels.
    white_balance : bool
        Divide out the gaps' white (``DetectParams.white_balance``).

    Returns
    -------
    (n, 2) float
        Colour-plane colours.
    """
    n = len(centres)
    if n == 0:
        return np.zeros((0, 2))
    image_rgb = np.ascontiguousarray(image_rgb)
    ycc = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2YCrCb).astype(np.float64) / 255
    labels = marker_masks(centres, ellipses, areas, image_rgb.shape[:2])
    luma = unmix(labels, ycc[..., :1], n, LUMA_BLUR_PX)
    chroma = unmix(labels, ycc[..., 1:] - 0.5, n, sigma_px) + 0.5
    solved = np.clip(np.concatenate([luma, chroma], axis=1), 0, 1).astype(np.float32)
    rgb = cv2.cvtColor(solved.reshape(-1, 1, 3), cv2.COLOR_YCrCb2RGB).reshape(-1, 3)
    rgb = np.clip(rgb.astype(np.float64), 0, 1)
    if white_balance:
        white = gap_white(image_rgb)
        if white is not None:
            rgb = linear_to_srgb(np.clip(srgb_to_linear(rgb) * white_gains(white), 0, 1))
    return rgb_to_plane(rgb)


__all__ = [
    "detect_with_cells",
    "luma_cells",
    "luma_ridges",
    "marker_masks",
    "unmix",
    "unmix_colours",
]
