"""Guided detection: look for a marker where its cloth neighbours say it is (not in the paper).

Markers seen at grazing angles cover a few pixels along the cloth's silhouette, blended with
the white gap and the background; the blob detector (appendix A) misses most of them. Once
the correspondence loop has recovered a marker's neighbours, its 3D position is predicted
(``predicted_centres``) and projected into each camera. In a small window around that pixel,
pixels whose colour lies on the ray from white through the marker's reference colour (a blend
of that colour with the unsaturated gap or background) and that no detected blob explains
(near it and of its colour) form connected regions; the region nearest the prediction becomes
a new image marker. The correspondence rules (strain, threshold, reprojection and strain
pruning) then decide, with two more (``correspond_frame``): a point needs a detected view
besides its guided ones, and must lie near its prediction.

All windows of an image are cut, converted to the colour plane and labelled in one batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from clothcap.detect.blobs import colour_plane


@dataclass(frozen=True)
class GuidedParams:
    """Settings of guided detection.

    Attributes
    ----------
    min_coverage, max_coverage : float
        A pixel's colour, projected on the ray from white through the reference colour, lies
        between these fractions of the reference (blends with the gap or background lie below 1;
        noise reaches above).
    max_offset : float, colour-plane units
        Largest colour-plane distance of a pixel from that ray (and of a detected blob's pixel
        from its colour's ray, ``owned_sigma``).
    max_offset_sigmas : float
        ``correspond_frame`` widens ``max_offset`` to this many colour-model sigmas where that
        is larger: a real camera's noise and demosaicing scatter a small marker's pixels
        across the ray (``clothcap synth sleeve --camera real``, sigma 0.033: recovered of
        visible 0.9248 -> 0.9298 on frames 0, 3, 12 at 0.15); the clean studio's sigmas
        (0.006-0.012) leave 0.1 as it was.
    value_floor : float in [0, 1]
        Darker pixels (HSV value) are not marker pixels.
    owned_sigma : float
        A pixel within this Mahalanobis distance of a detected blob (its ellipse metric; a
        triangle's corners lie at 2.8) and of its colour by the two tests above belongs to that
        blob.
    min_pixels : int, pixels
        Smallest region kept.
    slack_px : float, pixels
        Added to the search radius (pixel quantisation of the prediction).
    max_radius_px : float, pixels
        Largest search radius.
    min_saturation : float
        References less saturated than this have no usable colour ray.
    min_detected_views : int
        A point is reconstructed only with this many views from detected blobs besides its
        guided ones.
    max_shift_edges : float
        A point reconstructed with guided views is discarded when it lies further than this many
        marker edges from its predicted centre.
    sigma_scale : float
        The colour affinities of guided markers (``blend_affinity``) use the colour model's
        sigma times this.
    max_facing_cos : float
        A marker is looked for only in cameras whose eye ray meets its printed side (normal from
        its known neighbours) at a cosine below this (0: facing the camera; the correspondence's
        own test allows more, for noisy normals).
    """

    min_coverage: float = 0.35
    max_coverage: float = 1.5
    max_offset: float = 0.1
    max_offset_sigmas: float = 4.5
    value_floor: float = 0.25
    owned_sigma: float = 3.0
    min_pixels: int = 3
    slack_px: float = 1.0
    max_radius_px: float = 12.0
    min_saturation: float = 0.05
    min_detected_views: int = 1
    max_shift_edges: float = 0.3
    sigma_scale: float = 3.0
    max_facing_cos: float = 0.0

    def __post_init__(self) -> None:
        if not 0 < self.min_coverage < self.max_coverage:
            raise ValueError("need 0 < min_coverage < max_coverage")
        if not self.max_offset > 0 or not self.owned_sigma > 0 or not self.max_radius_px >= 1:
            raise ValueError("max_offset and owned_sigma must be positive, max_radius_px >= 1")
        if self.max_offset_sigmas < 0:
            raise ValueError("max_offset_sigmas must be non-negative")
        if not 0 <= self.value_floor <= 1 or self.slack_px < 0:
            raise ValueError("value_floor must be in [0, 1], slack_px >= 0")
        if self.min_saturation < 0:
            raise ValueError("min_saturation must be non-negative")
        if not self.sigma_scale > 0 or not self.max_shift_edges > 0:
            raise ValueError("sigma_scale and max_shift_edges must be positive")
        if self.min_pixels < 1 or self.min_detected_views < 0:
            raise ValueError("min_pixels must be at least 1, min_detected_views at least 0")


@dataclass(frozen=True)
class GuidedMarkers:
    """Image markers found by guided detection in one image.

    Attributes
    ----------
    request : (g,) int
        The search (row of ``predicted_px``) each marker answers.
    centres : (g, 2) float, pixels
        Coverage-weighted centroid of the region (distorted image, pixel (0, 0) the centre of
        the top-left pixel).
    colours : (g, 2) float
        Coverage-weighted mean colour of the region, colour-plane point.
    ellipses : (g, 2, 2) float, pixels^2
        Weighted covariance of the region.
    areas : (g,) int, pixels
        The region's size.
    """

    request: np.ndarray
    centres: np.ndarray
    colours: np.ndarray
    ellipses: np.ndarray
    areas: np.ndarray


def _empty() -> GuidedMarkers:
    return GuidedMarkers(
        np.zeros(0, np.int64),
        np.zeros((0, 2)),
        np.zeros((0, 2)),
        np.zeros((0, 2, 2)),
        np.zeros(0, np.int64),
    )


def blend_affinity(
    observed: np.ndarray,
    reference: np.ndarray,
    sigma: float,
    params: GuidedParams = GuidedParams(),
) -> np.ndarray:
    """Colour affinity of blended observations.

    Gaussian in the colour-plane distance to the blends of the reference with white, the
    segment from ``min_coverage`` of the reference colour to the reference itself (a blend is
    never more saturated than its colour).

    Parameters
    ----------
    observed, reference : (p, 2) float
        Colour-plane points.
    sigma : float, colour-plane units
        Noise sigma of the colour model.
    params : GuidedParams
        ``min_coverage`` and ``min_saturation`` are used.

    Returns
    -------
    (p,) float in [0, 1]
        The affinities; 0 for references under ``min_saturation``.
    """
    observed = np.asarray(observed, dtype=np.float64).reshape(-1, 2)
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 2)
    if observed.shape != reference.shape:
        raise ValueError("observed and reference must both be (p, 2)")
    if not sigma > 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    along, _ = _ray_coordinates(observed[:, 0], observed[:, 1], reference)
    nearest = np.clip(along, params.min_coverage, 1.0)[:, None] * reference
    d2 = ((observed - nearest) ** 2).sum(axis=1)
    ok = np.hypot(*reference.T) >= params.min_saturation
    return np.where(ok, np.exp(-d2 / (2.0 * sigma**2)), 0.0)


def _ray_coordinates(x, y, reference):
    """Position along (fraction of the reference) and distance across the ray from white
    through each reference colour; x, y broadcast against reference's rows."""
    ref = np.asarray(reference, dtype=np.float64)
    norm = np.maximum(np.hypot(ref[:, 0], ref[:, 1]), 1e-12)
    ux, uy = ref[:, 0] / norm, ref[:, 1] / norm
    shape = (-1,) + (1,) * (np.ndim(x) - 1)
    ux, uy, norm = ux.reshape(shape), uy.reshape(shape), norm.reshape(shape)
    return (x * ux + y * uy) / norm, np.abs(y * ux - x * uy)


def guided_markers(
    image_rgb: np.ndarray,
    predicted_px: np.ndarray,
    radius_px: np.ndarray,
    reference: np.ndarray,
    blob_centres: np.ndarray,
    blob_colours: np.ndarray,
    blob_ellipses: np.ndarray,
    params: GuidedParams = GuidedParams(),
) -> GuidedMarkers:
    """Search k windows of one image for markers of known colour at predicted pixels.

    Parameters
    ----------
    image_rgb : (h, w, 3) uint8
        The image, sRGB.
    predicted_px : (k, 2) float, pixels
        Where each sought marker's centre should project.
    radius_px : (k,) float, pixels
        Search radius of each (``params.slack_px`` is added, ``params.max_radius_px`` caps it).
    reference : (k, 2) float
        The sought markers' reference colours, colour-plane points.
    blob_centres : (n, 2) float, pixels
        Detected blobs, which own the pixels of their colour (or blends of it with white)
        within ``params.owned_sigma`` in their ellipse metric.
    blob_colours : (n, 2) float
        Their mean colours, colour-plane points.
    blob_ellipses : (n, 2, 2) float, pixels^2
        Their covariances.
    params : GuidedParams
        The search's settings.

    Returns
    -------
    GuidedMarkers
        At most one per window: the region nearest the prediction.
    """
    image_rgb = np.asarray(image_rgb)
    if image_rgb.ndim != 3 or image_rgb.shape[2] != 3 or image_rgb.dtype != np.uint8:
        raise ValueError(f"image must be (h, w, 3) uint8 RGB, got {image_rgb.shape}")
    predicted_px = np.asarray(predicted_px, dtype=np.float64).reshape(-1, 2)
    k = len(predicted_px)
    radius_px = np.broadcast_to(np.asarray(radius_px, dtype=np.float64), (k,))
    reference = np.asarray(reference, dtype=np.float64).reshape(-1, 2)
    blob_centres = np.asarray(blob_centres, dtype=np.float64).reshape(-1, 2)
    blob_colours = np.asarray(blob_colours, dtype=np.float64).reshape(-1, 2)
    blob_ellipses = np.asarray(blob_ellipses, dtype=np.float64).reshape(-1, 2, 2)
    if reference.shape != (k, 2) or not len(blob_ellipses) == len(blob_colours) == len(
        blob_centres
    ):
        raise ValueError("need one reference per prediction, one colour and ellipse per blob")
    if not (np.all(np.isfinite(predicted_px)) and np.all(np.isfinite(radius_px))):
        raise ValueError("predicted_px and radius_px must be finite")
    if k == 0:
        return _empty()
    h, w = image_rgb.shape[:2]
    radius = np.minimum(radius_px + params.slack_px, params.max_radius_px)
    half = int(np.ceil(radius.max()))
    size = 2 * half + 1
    # Windows cut from a zero-padded image (black: below the value floor, never a marker).
    centre = np.rint(predicted_px).astype(np.int64)
    centre[:, 0] = centre[:, 0].clip(0, w - 1)
    centre[:, 1] = centre[:, 1].clip(0, h - 1)
    padded = cv2.copyMakeBorder(image_rgb, half, half, half, half, cv2.BORDER_CONSTANT, value=0)
    off = np.arange(size)
    rows = centre[:, 1, None] + off  # padded rows: image row - half + off + half
    cols = centre[:, 0, None] + off
    patches = padded[rows[:, :, None], cols[:, None, :]]  # (k, size, size, 3)
    x, y, value = (a.reshape(k, size, size) for a in colour_plane(patches.reshape(-1, size, 3)))
    px = (centre[:, 0] - half)[:, None, None] + off[None, None, :]  # (k, 1, size)
    py = (centre[:, 1] - half)[:, None, None] + off[None, :, None]  # (k, size, 1)
    dist = np.hypot(px - predicted_px[:, 0, None, None], py - predicted_px[:, 1, None, None])
    along, across = _ray_coordinates(x, y, reference)
    mask = (value >= params.value_floor) & (along >= params.min_coverage)
    mask &= (along <= params.max_coverage) & (across <= params.max_offset)
    mask &= dist <= radius[:, None, None]
    mask &= (np.hypot(*reference.T) >= params.min_saturation)[:, None, None]
    wi, ri, ci = np.nonzero(mask)
    blobs = (blob_centres, blob_colours, blob_ellipses)
    owned = _owned(
        wi, px[wi, 0, ci], py[wi, ri, 0], x[wi, ri, ci], y[wi, ri, ci], centre, half, blobs, params
    )
    mask[wi[owned], ri[owned], ci[owned]] = False
    if not mask.any():
        return _empty()
    # One labelling call for all windows: stacked with a blank row between them, so regions
    # never join across windows (8-connected: slivers run diagonally along silhouettes).
    stacked = np.zeros((k, size + 1, size), np.uint8)
    stacked[:, :size] = mask
    n_lab, labels = cv2.connectedComponents(stacked.reshape(-1, size), connectivity=8)
    labels = labels.reshape(k, size + 1, size)[:, :size]
    sel = labels > 0
    lab = labels[sel]
    win = np.broadcast_to(np.arange(k)[:, None, None], mask.shape)[sel]
    wt = np.clip(along[sel], 0.0, 1.0)
    xs = np.broadcast_to(px, mask.shape)[sel].astype(np.float64)
    ys = np.broadcast_to(py, mask.shape)[sel].astype(np.float64)

    def total(v):
        return np.bincount(lab, weights=v, minlength=n_lab)

    area = np.bincount(lab, minlength=n_lab)
    nearest = np.full(n_lab, np.inf)
    np.minimum.at(nearest, lab, dist[sel])
    comp_win = np.zeros(n_lab, np.int64)
    comp_win[lab] = win
    ok = np.flatnonzero(area >= params.min_pixels)
    if len(ok) == 0:
        return _empty()
    # Per window the region nearest the prediction (the larger on a tie).
    order = ok[np.lexsort((-area[ok], nearest[ok], comp_win[ok]))]
    _, first = np.unique(comp_win[order], return_index=True)
    best = order[first]
    sw = total(wt)[best]
    mx, my = total(wt * xs)[best] / sw, total(wt * ys)[best] / sw
    sxx = total(wt * xs * xs)[best] / sw - mx * mx
    sxy = total(wt * xs * ys)[best] / sw - mx * my
    syy = total(wt * ys * ys)[best] / sw - my * my
    cov = np.stack([np.stack([sxx, sxy], -1), np.stack([sxy, syy], -1)], -2)
    colours = np.stack([total(wt * x[sel])[best], total(wt * y[sel])[best]], 1) / sw[:, None]
    return GuidedMarkers(
        comp_win[best], np.stack([mx, my], 1), colours, cov, area[best].astype(np.int64)
    )


def _owned(win, xs, ys, cx, cy, centre, half, blobs, params) -> np.ndarray:
    """(P,) bool: the candidate pixels (window ``win``, image position ``xs, ys``, colour
    ``cx, cy``) a detected blob explains: inside its extent (its ellipse metric) and of its
    colour or a blend of it with white. Only candidate pixels are tested (few per window)."""
    blob_centres, blob_colours, blob_ellipses = blobs
    owned = np.zeros(len(win), dtype=bool)
    if len(blob_centres) == 0 or len(win) == 0:
        return owned
    det = blob_ellipses[:, 0, 0] * blob_ellipses[:, 1, 1] - blob_ellipses[:, 0, 1] ** 2
    # Each blob's reach: owned_sigma standard deviations along its longest axis.
    extent = params.owned_sigma * np.sqrt(np.trace(blob_ellipses, axis1=1, axis2=2))
    used, first, count = np.unique(win, return_index=True, return_counts=True)
    pairs = cKDTree(centre[used].astype(np.float64)).sparse_distance_matrix(
        cKDTree(blob_centres), half * np.sqrt(2.0) + extent.max(), output_type="ndarray"
    )
    wi, bi = pairs["i"], pairs["j"]
    keep = (det[bi] > 0) & (pairs["v"] <= half * np.sqrt(2.0) + extent[bi])
    wi, bi = wi[keep], bi[keep]
    if len(wi) == 0:
        return owned
    # Every (pair, candidate pixel of the pair's window): CSR expansion (win is sorted).
    n = count[wi]
    pair = np.repeat(np.arange(len(wi)), n)
    pix = np.repeat(first[wi], n) + np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)
    b = bi[pair]
    e = blob_ellipses[b]
    dx, dy = xs[pix] - blob_centres[b, 0], ys[pix] - blob_centres[b, 1]
    m2 = (e[:, 1, 1] * dx * dx - 2 * e[:, 0, 1] * dx * dy + e[:, 0, 0] * dy * dy) / det[b]
    along, across = _ray_coordinates(cx[pix], cy[pix], blob_colours[b])
    inside = (m2 <= params.owned_sigma**2) & (along >= params.min_coverage)
    inside &= (along <= params.max_coverage) & (across <= params.max_offset)
    owned[pix[inside]] = True
    return owned
