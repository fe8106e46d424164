"""Image neighbours: links between detected markers that are neighbours on the cloth (appendix A).

Each marker's fitted ellipse (its pixel covariance) is its *covariate neighbourhood*. A marker
votes for links to the ``link_votes`` (three) markers closest to it in its own ellipse metric
(Mahalanobis distance), among those whose ellipses are similar to its own: this measures
distances correctly where the cloth recedes from view and discourages links between markers
of very different tilt. Links voted for from both ends are kept, the rest dropped. Links that
bridge conflicting colour information are dropped too (typically across internal
silhouettes): the two markers are as alike in colour as printed neighbours never are, or the
pixels between them show a colour that is neither the white gap nor a blend of the gap with
one of the two markers.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from clothcap.detect.blobs import (
    DEFAULT_PARAMS,
    DetectParams,
    ImageMarkers,
    colour_plane,
    empty_links,
)


def image_neighbours(
    markers: ImageMarkers,
    *,
    params: DetectParams = DEFAULT_PARAMS,
    image_rgb: np.ndarray | None = None,
) -> np.ndarray:
    """Image-neighbour links of detected markers.

    Parameters
    ----------
    markers : ImageMarkers
        The blobs of one image (its ``links`` are ignored).
    params : DetectParams
        The ``link_*``, ``ellipse_ratio`` and ``max_link_sigma`` settings.
    image_rgb : (h, w, 3) uint8 or None
        The sRGB image the markers were found in; when given, links whose pixels show a colour
        neither end can blend to are dropped.

    Returns
    -------
    (k, 2) int
        Links ``i < j``, sorted.
    """
    plane = None if image_rgb is None else colour_plane(image_rgb)
    return _links(markers, params, plane)


def _links(markers: ImageMarkers, params: DetectParams, plane) -> np.ndarray:
    n = markers.n_markers
    if n < 2:
        return empty_links()
    centres = np.asarray(markers.centres, dtype=np.float64)
    cov = np.asarray(markers.ellipses, dtype=np.float64)
    votes = _votes(centres, cov, params)
    if len(votes) == 0:
        return empty_links()
    # A link is kept when voted for from both ends: (i, j) and (j, i) both among the votes.
    pairs = np.sort(votes, axis=1)
    key = pairs[:, 0] * n + pairs[:, 1]
    uniq, count = np.unique(key, return_counts=True)
    links = np.stack(np.divmod(uniq[count == 2], n), axis=1)
    colours = np.asarray(markers.colours, dtype=np.float64)
    if params.min_link_colour_distance > 0:
        d = np.linalg.norm(colours[links[:, 0]] - colours[links[:, 1]], axis=1)
        links = links[d >= params.min_link_colour_distance]
    if plane is not None and params.link_samples > 0 and len(links):
        links = links[~_bridges_foreign_colour(links, centres, colours, plane, params)]
    return links.astype(np.int64)


def _votes(centres: np.ndarray, cov: np.ndarray, params: DetectParams) -> np.ndarray:
    """(v, 2) int: (voter, voted-for) pairs."""
    n = len(centres)
    k = min(params.link_candidates + 1, n)
    _, cand = cKDTree(centres).query(centres, k=k)
    cand = cand[:, 1:]  # the first is the marker itself
    a, b, c = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
    det = a * c - b * b
    # inv_i = [[c, -b], [-b, a]] / det_i, written out: 2x2 algebra on (n, k) arrays.
    ia, ib, ic = (c / det)[:, None], (-b / det)[:, None], (a / det)[:, None]
    dx = centres[cand, 0] - centres[:, None, 0]
    dy = centres[cand, 1] - centres[:, None, 1]
    mahal2 = ia * dx * dx + 2 * ib * dx * dy + ic * dy * dy
    # Ellipse similarity: the eigenvalues of inv_i cov_j (squared axis-length ratios along the
    # generalised axes) all within [1 / r^2, r^2].
    tr = ia * a[cand] + 2 * ib * b[cand] + ic * c[cand]
    dt = det[cand] / det[:, None]
    disc = np.sqrt(np.maximum(tr * tr / 4 - dt, 0))
    lam_hi, lam_lo = tr / 2 + disc, tr / 2 - disc
    r2 = params.ellipse_ratio**2
    similar = (lam_hi <= r2) & (lam_lo >= 1 / r2)
    ok = similar & (mahal2 <= params.max_link_sigma**2)
    mahal2 = np.where(ok, mahal2, np.inf)
    order = np.argsort(mahal2, axis=1)[:, : params.link_votes]
    chosen = np.take_along_axis(cand, order, 1)
    valid = np.isfinite(np.take_along_axis(mahal2, order, 1))
    voter = np.broadcast_to(np.arange(n)[:, None], chosen.shape)
    return np.stack([voter[valid], chosen[valid]], axis=1)


def _bridges_foreign_colour(
    links: np.ndarray, centres: np.ndarray, colours: np.ndarray, plane, params: DetectParams
) -> np.ndarray:
    """(k,) bool: links whose pixels show a colour other than the two markers' and the gap's.

    Pixels are sampled on the segment between the two centres. Printed neighbours are
    separated by the white gap, so each sample must be a gap pixel (unsaturated or dark) or
    within ``link_colour_tolerance`` of a blend of one of the two marker colours with white.
    Across an internal silhouette the link crosses other colours (the cloth turning away
    shows its markers foreshortened to slivers too small to be blobs).
    """
    x, y, value = plane
    h, w = x.shape
    t = (np.arange(params.link_samples) + 1.0) / (params.link_samples + 1.0)
    a, b = centres[links[:, 0]], centres[links[:, 1]]
    px = np.rint(a[:, :1] + t * (b[:, :1] - a[:, :1])).astype(np.intp)
    py = np.rint(a[:, 1:] + t * (b[:, 1:] - a[:, 1:])).astype(np.intp)
    flat = np.clip(py, 0, h - 1) * w + np.clip(px, 0, w - 1)
    sx, sy = x.reshape(-1)[flat], y.reshape(-1)[flat]
    gap = (sx * sx + sy * sy < params.saturation_floor**2) | (
        value.reshape(-1)[flat] < params.value_floor
    )
    ci, cj = colours[links[:, 0]].astype(np.float32), colours[links[:, 1]].astype(np.float32)
    dist2 = np.minimum(_distance2_to_blend(sx, sy, ci), _distance2_to_blend(sx, sy, cj))
    foreign = ~gap & (dist2 > params.link_colour_tolerance**2)
    return foreign.any(axis=1)


def _distance2_to_blend(sx: np.ndarray, sy: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Squared colour-plane distance from samples (k, s) to the blends of colours c (k, 2).

    A marker blurred into the white gap desaturates along the ray from the origin (white)
    through its colour, and its core may be more saturated than its blob's mean: the blends
    of a colour c are the ray ``{t c : t >= 0}``.
    """
    cx, cy = c[:, :1], c[:, 1:]
    t = np.maximum((sx * cx + sy * cy) / np.maximum(cx * cx + cy * cy, 1e-12), 0)
    return (sx - t * cx) ** 2 + (sy - t * cy) ** 2
