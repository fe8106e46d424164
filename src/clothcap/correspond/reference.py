"""Reference colours measured from the cameras' images of the flat, unworn cloth.

The paper photographs the printed cloth with its own video cameras, so that colours are
compared in the cameras' colour space (section 3.2), and estimates the colour model's one
free parameter, the variance, for the recording set-up (section 4). Here each camera sees
the flat cloth once (``flat/CAM.png``):

1. detect the markers and their image links (appendix A);
2. give every blob its most likely marker under the N = 2 neighbourhood affinity against
   the *printed* colours (a loose sigma: printer and camera shift colours);
3. per panel, fit a homography from the panel's flat layout to the undistorted image by
   RANSAC on those guesses; every marker's predicted centre then claims the nearest blob;
4. a marker's reference colour is the mean of its observations over the cameras, and sigma
   is the pooled spread of the observations about those means.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.spatial import cKDTree

from clothcap.camera.model import Camera
from clothcap.correspond.affinity import affinities, neighbour_factors
from clothcap.correspond.colour_model import colour_candidates
from clothcap.detect import DetectParams, detect_frame
from clothcap.detect.blobs import DEFAULT_PARAMS
from clothcap.errors import ClothcapError
from clothcap.pattern.design import Pattern


@dataclass(frozen=True)
class ReferenceMeasurement:
    """What ``measure_reference_colours`` found.

    Attributes
    ----------
    reference_plane : (M, 2) float
        Measured colour-plane reference per marker (the printed colour's point where a marker
        was never observed).
    sigma : float, colour-plane units
        Pooled colour noise sigma.
    observations : (M,) int
        How many images observed each marker.
    identified : (C,) int
        Markers identified per image.
    """

    reference_plane: np.ndarray
    sigma: float
    observations: np.ndarray
    identified: np.ndarray


def identify_flat_markers(
    pattern: Pattern,
    camera: Camera,
    image_rgb: np.ndarray,
    *,
    printed_sigma: float = 0.08,
    params: DetectParams = DEFAULT_PARAMS,
    max_offset_edges: float = 0.3,
    min_inlier_fraction: float = 0.3,
) -> tuple[np.ndarray, np.ndarray]:
    """Identify the markers in one camera's image of the flat cloth.

    Parameters
    ----------
    pattern : Pattern
        The pattern, M markers.
    camera : Camera
        The image's calibrated camera (lens distortion is removed first).
    image_rgb : (h, w, 3) uint8
        The image.
    printed_sigma : float, colour-plane units
        Sigma between printed and observed colour for the first, neighbourhood-based
        identification.
    params : DetectParams
        Detection settings (as acquisition prepares this footage).
    max_offset_edges : float, marker edges
        A blob is claimed by a marker whose predicted centre lies within this many marker edges.
    min_inlier_fraction : float
        A panel's homography needs at least this share of the blobs guessed to be its markers
        as RANSAC inliers.

    Returns
    -------
    ids : (k,) int
        Marker ids.
    colours : (k, 2) float
        Their observed colours, colour-plane points.
    """
    det = detect_frame(image_rgb, params)
    n = len(det.centres)
    if n < 8:
        return np.zeros(0, np.int64), np.zeros((0, 2))
    cand = colour_candidates(det.colours, pattern.printed_plane, printed_sigma)
    factors = neighbour_factors(cand, det.links, pattern.neighbours)
    # The best guess, not the threshold rule's unique match: at a loose sigma a 3000-marker
    # pattern leaves almost no blob a single affinity above 1e-20 (16 of 2365 on the studio
    # pants), while the best N = 2 guess is right for 99.7%; RANSAC below drops the rest.
    labels = _best_candidates(cand.rows, cand.cols, affinities(cand.affinity, factors, 2), n)
    g = pattern.garment
    uv = g.face_uv.mean(axis=1)  # unwrapped flat layout, as the cloth lies
    xy = camera.undistort(det.centres)
    tree = cKDTree(xy)
    ids, cols = [], []
    for panel in range(len(g.panel_names)):
        sel = np.flatnonzero((labels >= 0) & (g.face_panel[np.maximum(labels, 0)] == panel))
        if len(sel) < 8:
            continue
        # RANSAC threshold: a fifth of a marker edge, in normalised image units.
        scale = np.median(np.linalg.norm(xy[sel] - xy[sel].mean(0), axis=1)) / np.median(
            np.linalg.norm(uv[labels[sel]] - uv[labels[sel]].mean(0), axis=1)
        )
        edge_img = scale * g.marker_edge_m
        H, inliers = cv2.findHomography(uv[labels[sel]], xy[sel], cv2.RANSAC, 0.2 * edge_img)
        # Right guesses agree on one homography; chance agreement of a few wrong ones (a
        # pattern of another seed: up to 130 blobs of a panel's 1000) must not pass.
        if H is None or inliers.sum() < max(8, min_inlier_fraction * len(sel)):
            continue
        members = np.flatnonzero(g.face_panel == panel)
        pred = cv2.perspectiveTransform(uv[members][:, None, :], H)[:, 0]
        dist, blob = tree.query(pred, distance_upper_bound=max_offset_edges * edge_img)
        ok = np.isfinite(dist)
        # A blob claimed twice belongs to neither claimant.
        claimed = np.bincount(blob[ok], minlength=n + 1)
        ok[ok] &= claimed[blob[ok]] == 1
        ids.append(members[ok])
        cols.append(det.colours[blob[ok]])
    if not ids:
        return np.zeros(0, np.int64), np.zeros((0, 2))
    return np.concatenate(ids), np.concatenate(cols)


def measure_reference_colours(
    pattern: Pattern,
    cameras: list[Camera],
    images: list[np.ndarray],
    *,
    printed_sigma: float = 0.08,
    params: DetectParams = DEFAULT_PARAMS,
) -> ReferenceMeasurement:
    """Reference colours and colour-model sigma from images of the flat cloth.

    Parameters
    ----------
    pattern : Pattern
        The pattern, M markers.
    cameras : list of Camera
        C cameras, one per image.
    images : list of (h, w, 3) uint8
        C images of the flat cloth.
    printed_sigma : float, colour-plane units
        As in ``identify_flat_markers``.
    params : DetectParams
        Detection settings (as acquisition prepares the footage).

    Returns
    -------
    ReferenceMeasurement
        Per-marker mean observed colours (the printed colour for markers never seen), the
        pooled sigma, the observation counts and the markers identified per image.

    Raises
    ------
    ClothcapError
        When fewer than M / 2 marker observations are identified (flat cloth not in view, or
        another pattern; the message says what the images showed), or no marker is seen by
        two images (sigma needs two views).
    """
    if len(cameras) != len(images) or not images:
        raise ValueError("need one camera per flat image, and at least one image")
    m = pattern.n_markers
    all_ids, all_cols, identified = [], [], []
    for cam, img in zip(cameras, images, strict=True):
        ids, cols = identify_flat_markers(
            pattern, cam, img, printed_sigma=printed_sigma, params=params
        )
        all_ids.append(ids)
        all_cols.append(cols)
        identified.append(len(ids))
    ids = np.concatenate(all_ids)
    cols = np.concatenate(all_cols)
    count = np.bincount(ids, minlength=m)
    if count.sum() < 0.5 * m:
        raise ClothcapError(
            f"identified only {count.sum()} marker observations in {len(images)} flat image(s) "
            f"of a {m}-marker pattern ({_what_was_found(images, identified, params)}): is the flat "
            "cloth in view, and is it this pattern?"
        )
    mean = np.zeros((m, 2))
    np.add.at(mean, ids, cols)
    seen = count > 0
    mean[seen] /= count[seen, None]
    reference = np.where(seen[:, None], mean, pattern.printed_plane)
    # Pooled 2D variance about each marker's mean: sum |r|^2 / (2 (n_obs - n_markers)).
    resid = cols - mean[ids]
    dof = 2 * (len(ids) - int(seen.sum()))
    if dof <= 0:
        raise ClothcapError(
            "every marker was seen by one flat image only: sigma needs two or more views"
        )
    sigma = float(np.sqrt((resid**2).sum() / dof))
    return ReferenceMeasurement(reference, sigma, count, np.asarray(identified))


def _what_was_found(images: list[np.ndarray], identified: list[int], params) -> str:
    """What the flat images showed, for the message of a measurement that failed: blobs
    detected and identified per image, and their median size."""
    dets = [detect_frame(img, params) for img in images]
    blobs = [len(d.centres) for d in dets]
    areas = np.concatenate([d.areas for d in dets]) if any(blobs) else np.zeros(0)
    shown = ", ".join(f"{b} blobs, {i} identified" for b, i in zip(blobs, identified, strict=True))
    if not len(areas):
        return f"no colour blobs detected in any image: {shown}"
    size = f"median blob {np.median(areas):.0f} px"
    return f"per image {shown}; {size}" + (
        " (markers under about 10 px are too small to identify)" if np.median(areas) < 10 else ""
    )


def _best_candidates(
    rows: np.ndarray, cols: np.ndarray, affinity: np.ndarray, n_image: int
) -> np.ndarray:
    """(n_image,) int: each image marker's candidate of highest positive affinity, or -1."""
    labels = np.full(n_image, -1, dtype=np.int64)
    keep = affinity > 0
    order = np.lexsort((-affinity[keep], rows[keep]))
    r, c = rows[keep][order], cols[keep][order]
    first = np.r_[True, r[1:] != r[:-1]] if len(r) else np.zeros(0, bool)
    labels[r[first]] = c[first]
    return labels
