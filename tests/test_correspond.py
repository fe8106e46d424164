"""Correspondence (paper sections 3.1, 4, 4.1; figures 6 and 7) on hand-built geometry and on
synthetic frames with known truth.

Synthetic frames: a pattern's cloth in a known 3D shape (an isometrically folded sheet, the
pants' hanging legs), cameras around it, each marker kept in a view when it faces the camera
and an ID buffer (painter's algorithm over the marker triangles) shows at least 80% of it;
centres get pixel noise, colours Gaussian colour-plane noise of known sigma, links join true
neighbours seen together plus a few false links, and outlier blobs are added.

Run ``.venv/bin/python tests/test_correspond.py`` for the speed benchmark.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass

import cv2
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial import cKDTree

from clothcap.camera import CameraGroup, look_at
from clothcap.correspond import (
    ColourCandidates,
    CorrespondParams,
    affinities,
    back_facing,
    colour_bits,
    correspond_frame,
    estimate_sigma,
    exclude_candidates,
    load_frame_result,
    marker_normals,
    match_threshold,
    neighbour_factors,
    occluded,
    predicted_centres,
    ray_distance,
    rest_distances,
    save_frame_result,
    strain_prune,
    unique_matches,
)
from clothcap.correspond.affinity import affinities_by_n
from clothcap.correspond.colour_model import colour_candidates
from clothcap.correspond.strain import RestDistances
from clothcap.errors import ClothcapError
from clothcap.pattern import new_pattern

try:
    from clothcap.detect import ImageMarkers
except ImportError:
    from clothcap.detect.blobs import ImageMarkers


# --------------------------------------------------------------------------- synthetic frames
@dataclass(frozen=True)
class SyntheticFrame:
    pattern: object
    cameras: CameraGroup
    markers: list
    truth_ids: list  # per camera (n_c,) int, -1 for outlier blobs
    points: np.ndarray  # (M, 3) true marker centres, metres
    visible: np.ndarray  # (M, C) bool


def _folded_sheet_corners(pattern, amplitude_rad=1.0, wavelength_m=0.25) -> np.ndarray:
    """Bend the flat sheet isometrically: along u the tangent turns by theta(u)."""
    uv = pattern.garment.face_uv
    u = np.linspace(uv[..., 0].min() - 0.01, uv[..., 0].max() + 0.01, 4001)
    theta = amplitude_rad * np.sin(2 * np.pi * u / wavelength_m)
    du = np.diff(u, prepend=u[0])
    x = np.cumsum(np.cos(theta) * du)
    z = np.cumsum(np.sin(theta) * du)
    xu = np.interp(uv[..., 0], u, x)
    zu = np.interp(uv[..., 0], u, z)
    corners = np.stack([xu - x.mean(), uv[..., 1] - uv[..., 1].mean(), zu], axis=-1)
    return corners


def _ring(n, radius, height, target, distortions=(-0.08, 0.02, 0.0, 0.0, 0.0), elev=0.0):
    cams = []
    for k in range(n):
        a = 2 * np.pi * k / n + 0.3
        eye = np.array([radius * np.cos(a), radius * np.sin(a), height + elev * (k % 2)])
        cams.append(look_at(f"cam{k}", eye, target, (640, 480), 50.0, distortions=distortions))
    return CameraGroup(tuple(cams))


def synthetic_frame(
    pattern,
    corners: np.ndarray,
    cameras: CameraGroup,
    colour_sigma: float,
    pixel_noise: float = 0.15,
    outlier_fraction: float = 0.02,
    false_link_fraction: float = 0.05,
    seed: int = 0,
) -> SyntheticFrame:
    rng = np.random.default_rng(seed)
    m = pattern.n_markers
    centres3 = corners.mean(axis=1)
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    nb = pattern.neighbours
    markers, truth, vis = [], [], np.zeros((m, len(cameras)), dtype=bool)
    for c, cam in enumerate(cameras):
        w, h = cam.size
        depth = cam.depth(centres3)
        px = cam.project(corners.reshape(-1, 3)).reshape(m, 3, 2)
        ctr = cam.project(centres3)
        # ID buffer, painter's algorithm far to near (test scaffolding: one fill per marker).
        ids = np.full((h, w), -1, dtype=np.int32)
        corner_depth = cam.depth(corners.reshape(-1, 3)).reshape(m, 3)
        for f in np.argsort(-depth):
            if corner_depth[f].min() > 0:
                cv2.fillConvexPoly(ids, np.round(px[f] * 16).astype(np.int32), int(f), shift=4)
        counts = np.bincount(ids[ids >= 0], minlength=m)
        e1, e2 = px[:, 1] - px[:, 0], px[:, 2] - px[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        facing = np.einsum("ij,ij->i", normals, cam.centre - centres3) > 0
        inside = (ctr[:, 0] > 2) & (ctr[:, 0] < w - 3) & (ctr[:, 1] > 2) & (ctr[:, 1] < h - 3)
        ci = np.clip(np.round(ctr).astype(int), 0, [w - 1, h - 1])
        own = ids[ci[:, 1], ci[:, 0]] == np.arange(m)
        seen = facing & inside & own & (depth > 0) & (counts >= 0.8 * area) & (area >= 6)
        vis[:, c] = seen
        sid = np.flatnonzero(seen)
        cen = ctr[sid] + rng.normal(0, pixel_noise, (len(sid), 2))
        col = pattern.reference_plane[sid] + rng.normal(0, colour_sigma, (len(sid), 2))
        slot = np.full(m, -1)
        slot[sid] = np.arange(len(sid))
        a = np.repeat(sid, 3)
        b = nb[sid].reshape(-1)
        ok = (b >= 0) & (slot[np.maximum(b, 0)] >= 0)
        a, b = slot[a[ok]], slot[b[ok]]
        spacing = np.median(np.linalg.norm(cen[a] - cen[b], axis=1)) if len(a) else 1.0
        near = np.linalg.norm(cen[a] - cen[b], axis=1) < 3 * spacing
        links = [np.stack([a[near], b[near]], axis=1)]
        # False links: to one of the four nearest image markers that is not a neighbour.
        n_false = int(false_link_fraction * len(sid))
        if len(sid) > 5 and n_false:
            _, knn = cKDTree(cen).query(cen, 5)
            src = rng.choice(len(sid), n_false, replace=False)
            dst = knn[src, rng.integers(1, 5, n_false)]
            links.append(np.stack([src, dst], axis=1))
        # Outlier blobs inside the cloth's bounding box, random colours, linked to 2 nearest.
        n_out = int(outlier_fraction * len(sid))
        if len(sid) > 3 and n_out:
            lo, hi = cen.min(axis=0), cen.max(axis=0)
            out = rng.uniform(lo, hi, (n_out, 2))
            r = np.sqrt(rng.uniform(0.09, 1, n_out))
            t = rng.uniform(0, 2 * np.pi, n_out)
            _, knn = cKDTree(cen).query(out, 2)
            o = len(sid) + np.arange(n_out)
            links += [np.stack([o, knn[:, 0]], 1), np.stack([o, knn[:, 1]], 1)]
            cen = np.vstack([cen, out])
            col = np.vstack([col, np.stack([r * np.cos(t), r * np.sin(t)], 1)])
            sid = np.concatenate([sid, -np.ones(n_out, dtype=int)])
        perm = rng.permutation(len(sid))
        inv = np.argsort(perm)
        lk = inv[np.concatenate(links)] if links else np.zeros((0, 2), int)
        lk = np.unique(np.sort(lk, axis=1), axis=0)
        lk = lk[lk[:, 0] != lk[:, 1]]
        n = len(sid)
        markers.append(
            ImageMarkers(
                centres=cen[perm],
                colours=col[perm],
                ellipses=np.tile(np.eye(2) * 4.0, (n, 1, 1)),
                areas=np.full(n, 30),
                links=lk.astype(np.int64).reshape(-1, 2),
            )
        )
        truth.append(sid[perm])
    return SyntheticFrame(pattern, cameras, markers, truth, centres3, vis)


def evaluate(frame: SyntheticFrame, result) -> dict:
    """Recovered fraction of markers visible in 2+ views, mislabels, reprojection, rmse."""
    visible2 = frame.visible.sum(axis=1) >= 2
    obs = result.observations
    wrong = np.zeros(len(result.marker_ids), dtype=bool)
    for c, t in enumerate(frame.truth_ids):
        sel = obs[:, c] >= 0
        wrong[sel] |= t[obs[sel, c]] != result.marker_ids[sel]
    good = result.marker_ids[~wrong]
    err = np.linalg.norm(result.points[~wrong] - frame.points[good], axis=1)
    return dict(
        visible2=int(visible2.sum()),
        recovered=len(result.marker_ids),
        recovered_fraction_of_visible=float(np.isin(np.flatnonzero(visible2), good).mean()),
        mislabeled_fraction=float(wrong.mean()) if len(wrong) else 0.0,
        reprojection_px_mean=float(np.mean(result.reprojection_px)),
        rmse_mm=float(np.sqrt(np.mean(err**2)) * 1000),
    )


def sheet_frame(seed=0, colour_sigma=0.05):
    """The cloth drop's sheet (858 markers) in overhanging folds, six cameras."""
    pattern = new_pattern("sheet", seed=seed)
    corners = _folded_sheet_corners(pattern, amplitude_rad=1.4, wavelength_m=0.2)
    cams = _ring(6, 1.2, 0.7, np.array([0.0, 0.0, 0.0]))
    return synthetic_frame(pattern, corners, cams, colour_sigma, seed=seed)


def pants_frame(seed=0, colour_sigma=0.05):
    """The pants (2932 markers) in their rest layout, legs hiding each other, eight cameras."""
    pattern = new_pattern("pants", seed=seed)
    corners = pattern.garment.rest_vertices[pattern.garment.faces]
    cams = _ring(8, 2.0, -0.3, np.array([0.0, 0.0, -0.35]), elev=0.6)
    return synthetic_frame(pattern, corners, cams, colour_sigma, seed=seed)


# --------------------------------------------------------------------------- the paper's rules
def _candidates(rows, cols, c, n, m):
    rows, cols, c = (np.asarray(x) for x in (rows, cols, c))
    o = np.lexsort((cols, rows))
    return ColourCandidates(rows[o], cols[o], np.asarray(c, float)[o], n, m)


def test_threshold_is_ten_to_minus_five_n_plus_one():
    assert [match_threshold(n) for n in (3, 2, 1, 0)] == [1e-20, 1e-15, 1e-10, 1e-5]


def test_exactly_one_affinity_above_threshold_declares_a_match():
    t = match_threshold(0)
    rows = np.array([0, 0, 1, 1, 1, 2, 2])
    cols = np.array([4, 7, 1, 2, 3, 5, 6])
    a = np.array([0.5, 1e-7, 0.3, 0.2, 1e-9, 1e-6, 1e-8])
    labels = unique_matches(rows, cols, a, t, 4)
    # 0: one above (4); 1: two above -> no match; 2: none above; 3: no candidates.
    assert labels.tolist() == [4, -1, -1, -1]


def test_neighbourhood_product_takes_best_image_neighbour_per_parametric_neighbour():
    # Pattern: marker 0 with parametric neighbours 1, 2, 3; markers 1..3 have only 0.
    nb = np.array([[1, 2, 3], [0, -1, -1], [0, -1, -1], [0, -1, -1]])
    # Image: marker 0 linked to image markers 1 and 2 (not to 3).
    links = np.array([[0, 1], [0, 2], [2, 3]])
    c = {(0, 0): 0.9, (1, 1): 0.5, (1, 2): 0.2, (2, 2): 0.7, (2, 1): 0.1, (3, 3): 0.8}
    cand = _candidates(*zip(*[(i, j, v) for (i, j), v in c.items()], strict=True), 4, 4)
    f = neighbour_factors(cand, links, nb)
    k = np.flatnonzero((cand.rows == 0) & (cand.cols == 0))[0]
    # l = 1: max(c_11, c_21) = 0.5; l = 2: max(c_12, c_22) = 0.7; l = 3: nobody -> 0.
    assert f[k] == pytest.approx([0.7, 0.5, 0.0], rel=1e-6)
    a = affinities(cand.affinity, f, 2)
    assert a[k] == pytest.approx(0.9 * 0.7 * 0.5)
    assert affinities(cand.affinity, f, 3)[k] == 0.0
    assert affinities(cand.affinity, f, 0)[k] == pytest.approx(0.9)
    # Strain zeroes an affinity.
    assert affinities(cand.affinity, f, 0, allowed=cand.rows != 0)[k] == 0.0
    # All four N at once are the same products.
    by_n = affinities_by_n(cand.affinity, f)
    for n in range(4):
        assert np.array_equal(by_n[:, n], affinities(cand.affinity, f, n))


def test_strain_excludes_candidates_beyond_ray_distance():
    # Figure 7: known point A, image point B whose eye ray passes 0.12 m from A.
    cam = look_at("c", [0.0, 0.0, -2.0], [0.0, 0.0, 0.0], (640, 480), 50.0)
    a_point = np.array([0.12, 0.0, 0.0])
    b_pixel = cam.project(np.zeros((1, 3)))  # the ray through the origin
    origins, dirs = cam.rays(b_pixel)
    assert ray_distance(a_point[None], origins, dirs)[0] == pytest.approx(0.12)
    # Known marker 0 at A; candidates 1..4 at rest distances 0.05, 0.09, 0.11, 0.3 from it.
    rest_to_a = np.array([0.0, 0.05, 0.09, 0.11, 0.3])
    m = 5
    rows = np.concatenate([np.zeros(m, int), np.arange(1, m)])
    cols = np.concatenate([np.arange(m), np.zeros(m - 1, int)])
    d = np.concatenate([rest_to_a, rest_to_a[1:]])
    o = np.lexsort((cols, rows))
    rest = RestDistances(m, 1.0, np.r_[0, np.cumsum(np.bincount(rows, minlength=m))], cols[o], d[o])
    points = np.full((m, 3), np.nan)
    points[0] = a_point
    known = rest.restrict(np.arange(m) == 0)
    cands = np.arange(m)
    excl = exclude_candidates(known, points, np.repeat(origins, m, 0), np.repeat(dirs, m, 0), cands)
    # Excluded when 0.12 > 1.2 * rest: rest < 0.1 (markers 0, 1, 2), kept otherwise.
    assert excl.tolist() == [True, True, True, False, False]
    # The same test through a point behind the camera measures to the half-line's origin.
    behind = np.array([[0.0, 0.0, -3.0]])
    assert ray_distance(behind, origins, dirs)[0] == pytest.approx(1.0)


def test_strain_never_excludes_the_true_identity_on_a_folded_sheet():
    frame = sheet_frame(seed=3)
    rest = rest_distances(frame.pattern, 4 * frame.pattern.garment.marker_edge_m)
    known_mask = np.zeros(frame.pattern.n_markers, bool)
    known_mask[::3] = True
    table = rest.restrict(known_mask)
    cam, t = frame.cameras[0], frame.truth_ids[0]
    i = np.flatnonzero(t >= 0)
    o, d = cam.rays(frame.markers[0].centres[i])
    excl = exclude_candidates(table, frame.points, o, d, t[i], 0.2, 0.2 * 0.03)
    assert not excl.any()
    # ... while it excludes most wrong identities (strain bits).
    wrong = np.roll(t[i], 7)
    assert exclude_candidates(table, frame.points, o, d, wrong, 0.2, 0.006).mean() > 0.9


def test_rest_distance_wraps_around_a_tube():
    pattern = new_pattern("tube", circumference_m=0.12, length_m=0.06, marker_edge_m=0.01)
    pos = pattern.parametric_position
    rest = rest_distances(pattern, 0.05)
    period = pattern.garment.panel_period_m[0]
    a = np.flatnonzero(pos[:, 0] < 0.01)
    b = np.flatnonzero(pos[:, 0] > period - 0.01)
    d = rest.lookup(np.repeat(a, len(b)), np.tile(b, len(a)))
    dx = np.abs(pos[np.repeat(a, len(b)), 0] - pos[np.tile(b, len(a)), 0])
    dy = pos[np.repeat(a, len(b)), 1] - pos[np.tile(b, len(a)), 1]
    wrapped = np.hypot(period - dx, dy)
    finite = wrapped < 0.05
    assert np.allclose(d[finite], wrapped[finite])
    assert np.isinf(d[~finite]).all()


def test_rest_distance_across_pants_seams_never_underestimates_the_surface_distance():
    pattern = new_pattern("pants")
    g = pattern.garment
    edge = g.marker_edge_m
    rest = rest_distances(pattern, 4 * edge)
    # Left leg (panel 0, n columns) meets the waist (panel 2) along a straight seam: leg top
    # row vertex k + w is sewn to waist bottom vertex w (k = n // 4). Unfolding the two panels
    # across it gives the exact surface distance of markers in the middle of the seam.
    n = int(round(g.panel_period_m[0] / edge))
    k = n // 4
    h = edge * np.sqrt(3) / 2
    leg_top = int(round(g.face_uv[g.face_panel == 0][..., 1].max() / h)) * h
    pos = pattern.parametric_position
    leg = np.flatnonzero(
        (g.face_panel == 0)
        & (pos[:, 0] > (k + 3) * edge)
        & (pos[:, 0] < (n - 3) * edge)
        & (pos[:, 1] > leg_top - 4 * edge)
    )
    waist = np.flatnonzero(
        (g.face_panel == 2)
        & (pos[:, 0] > 3 * edge)
        & (pos[:, 0] < (n - k - 3) * edge)
        & (pos[:, 1] < 4 * edge)
    )
    a, b = np.repeat(leg, len(waist)), np.tile(waist, len(leg))
    # Leg top row has an odd index, so its vertex column i sits at (i + 1/2) edge.
    unfolded = np.hypot(pos[a, 0] - (k + 0.5) * edge - pos[b, 0], pos[a, 1] - leg_top - pos[b, 1])
    d = rest.lookup(a, b)
    found = np.isfinite(d)
    assert found.sum() > 500
    # Missing only where the path over marker centres exceeds the 4-edge limit.
    assert np.all(unfolded[~found] > 4 * edge / 1.5)
    ratio = d[found] / unfolded[found]
    assert ratio.min() >= 1 - 1e-9  # safe: never shorter than the surface distance
    assert np.median(ratio) < 1.1 and ratio.max() <= 1.5 + 1e-9  # and only slightly longer
    # Adjacent markers across a seam are one centre spacing apart (edge / sqrt 3).
    nb = pattern.neighbours
    aa = np.repeat(np.arange(pattern.n_markers), 3)
    bb = nb.reshape(-1)
    seam = (bb >= 0) & (g.face_panel[aa] != g.face_panel[np.maximum(bb, 0)])
    assert seam.sum() > 50
    assert np.allclose(rest.lookup(aa[seam], bb[seam]), edge / np.sqrt(3))
    # The table is symmetric.
    assert np.allclose(rest.lookup(rest.indices, rest.rows), rest.distances_m)


def test_strain_pruning_removes_a_mislabeled_point():
    pattern = new_pattern("sheet", seed=1)
    corners = _folded_sheet_corners(pattern)
    points = corners.mean(axis=1)
    rest = rest_distances(pattern, 3 * 0.03)
    ids = np.arange(pattern.n_markers)
    noisy = points + np.random.default_rng(0).normal(0, 0.001, points.shape)
    assert strain_prune(rest, ids, noisy, 2.5 * 0.03, 0.2, 0.006).all()
    # Marker 400 labelled as marker 100: its point sits where 400 is, far from 100's neighbours.
    wrong = noisy.copy()
    wrong[100] = points[400]
    keep = strain_prune(rest, ids, wrong, 2.5 * 0.03, 0.2, 0.006)
    assert np.flatnonzero(~keep).tolist() == [100]


def test_printed_side_normals_come_from_known_neighbours():
    # A rolled tube: its printed side faces outwards, across the wrapped seam too.
    pattern = new_pattern("tube", circumference_m=0.3, length_m=0.2, marker_edge_m=0.02)
    corners = pattern.garment.rest_vertices[pattern.garment.faces]
    points = corners.mean(axis=1)
    true = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
    true /= np.linalg.norm(true, axis=1, keepdims=True)
    outward = points[:, :2] / np.linalg.norm(points[:, :2], axis=1, keepdims=True)
    assert np.all(np.einsum("ij,ij->i", true[:, :2], outward) > 0.9)
    rest = rest_distances(pattern, 4 * 0.02)
    known = np.ones(pattern.n_markers, bool)
    known[::4] = False  # a quarter unknown: their normals come from neighbours alone
    normals = marker_normals(
        pattern, rest.restrict(known).nearest(8), np.where(known[:, None], points, np.nan)
    )
    cos = np.einsum("ij,ij->i", normals, true)
    assert np.all(cos > np.cos(np.deg2rad(15)))
    # A camera outside the tube sees the near side's print and the far side's back.
    cam = look_at("c", [1.0, 0.0, 0.1], [0.0, 0.0, 0.1])
    d = points - cam.centre
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    back = back_facing(normals, d)
    assert np.all(back[points[:, 0] < -0.03]) and not np.any(back[points[:, 0] > 0.03])
    # Unknown normals never exclude.
    assert not back_facing(np.full((1, 3), np.nan), d[:1]).any()


def test_known_marker_in_front_hides_an_observation():
    pattern = new_pattern("sheet", seed=0)
    corners = pattern.garment.rest_vertices[pattern.garment.faces]
    points = corners.mean(axis=1)
    edge = pattern.garment.marker_edge_m
    rest = rest_distances(pattern, 4 * edge)
    cam = look_at("c", [0.0, 0.0, 1.5], [0.0, 0.0, 0.0], up=(0.0, 1.0, 0.0))
    # The sheet seen from above; another layer of the same cloth (far on the cloth: markers
    # shifted by half the sheet) floats 5 cm above the centre region.
    front_ids = np.flatnonzero(np.abs(points[:, 0]) < 0.06)
    behind = np.flatnonzero((np.abs(points[:, 0]) < 0.03) & (np.abs(points[:, 1]) < 0.03))
    pos = points.copy()
    shift = (front_ids + pattern.n_markers // 2) % pattern.n_markers
    layer = points[front_ids] + [0.0, 0.0, 0.05]
    pix = cam.project(pos[behind])
    hidden = occluded(cam, rest, behind, pos[behind], pix, shift, layer, edge, edge)
    assert hidden.all()
    # The same layer made of the markers' own cloth neighbours hides nothing (a fold of the
    # surface itself), nor does a far layer closer than the depth margin.
    own = occluded(cam, rest, behind, pos[behind], pix, front_ids, layer, edge, edge)
    assert not own.any()
    thin = occluded(cam, rest, behind, pos[behind], pix, shift, layer - [0, 0, 0.04], edge, edge)
    assert not thin.any()


def test_sigma_estimation_recovers_a_known_sigma():
    rng = np.random.default_rng(5)
    ref = rng.uniform(-0.7, 0.7, (4000, 2))
    obs = ref + rng.normal(0, 0.043, ref.shape)
    # 3% mislabelled pairs: their reference is another marker's.
    bad = rng.choice(4000, 120, replace=False)
    ref_l = ref.copy()
    ref_l[bad] = ref[rng.permutation(bad)]
    assert estimate_sigma(obs, ref_l) == pytest.approx(0.043, rel=0.04)
    assert estimate_sigma(obs, ref) == pytest.approx(0.043, rel=0.03)


def test_colour_bits_is_the_mutual_information_of_the_gaussian_model():
    sigma, dist = 0.05, 0.08
    ref = np.array([[0.0, 0.0], [dist, 0.0]])

    # Two colours: I = 1 - E[H_b(posterior)], the posterior depending on x along the axis only.
    def integrand(x):
        p1 = 1.0 / (1.0 + np.exp((x**2 - (x - dist) ** 2) / (2 * sigma**2)))
        p = np.clip([p1, 1 - p1], 1e-300, 1)
        h = -(p * np.log2(p)).sum()
        return h * np.exp(-(x**2) / (2 * sigma**2)) / np.sqrt(2 * np.pi) / sigma

    exact = 1.0 - quad(integrand, -12 * sigma, 12 * sigma)[0]
    assert colour_bits(ref, sigma, n_samples=40000, seed=1) == pytest.approx(exact, abs=0.01)
    # Distinct colours at tiny noise give log2 M bits; huge noise gives almost none.
    pattern = new_pattern("sheet")
    distinct = np.unique(pattern.reference_plane, axis=0)
    assert colour_bits(distinct, 1e-5) == pytest.approx(np.log2(len(distinct)), abs=1e-6)
    # Two markers printed in the same 8-bit colour share their bit: one pair loses 2/M bits.
    m = pattern.n_markers
    pairs = m - len(distinct)
    expected = np.log2(m) - 2 * pairs / m
    assert colour_bits(pattern.reference_plane, 1e-5) == pytest.approx(expected, abs=1e-3)
    assert colour_bits(pattern.reference_plane, 5.0) < 0.05
    # More noise, fewer bits.
    assert colour_bits(pattern.reference_plane, 0.03) > colour_bits(pattern.reference_plane, 0.06)


def test_colour_candidates_are_the_gated_colour_affinities():
    rng = np.random.default_rng(2)
    ref = rng.uniform(-0.7, 0.7, (300, 2))
    obs = rng.uniform(-0.7, 0.7, (50, 2))
    cand = colour_candidates(obs, ref, 0.05, gate=1e-5)
    dense = np.exp(-((obs[:, None] - ref[None]) ** 2).sum(-1) / (2 * 0.05**2))
    r, c = np.nonzero(dense > 1e-5)
    assert sorted(zip(r, c, strict=True)) == list(zip(cand.rows, cand.cols, strict=True))
    assert np.allclose(cand.affinity, dense[cand.rows, cand.cols])


# --------------------------------------------------------------------------- whole frames
def test_correspondence_recovers_folded_sheet_markers():
    frame = sheet_frame(seed=0)
    res = correspond_frame(frame.pattern, frame.cameras, frame.markers, sigma=0.05)
    ev = evaluate(frame, res)
    assert ev["recovered_fraction_of_visible"] >= 0.95, ev
    assert ev["mislabeled_fraction"] <= 0.002, ev
    assert ev["reprojection_px_mean"] <= 0.3, ev
    assert ev["rmse_mm"] <= 2.0, ev
    # The loop starts from neighbourhoods and ends on colour and strain alone (figure 6).
    its = res.iterations
    assert [s.n_neighbours for s in its] == [3, 2, 1, 0, 0]
    assert [s.proximity for s in its] == [False] * 4 + [True]
    assert its[0].strain_bits == 0 and its[-1].strain_bits > 6
    assert all(s.information_bits > res.budget.bits_needed for s in its[1:])
    assert res.budget.sigma_measured == pytest.approx(0.05, rel=0.1)


def test_correspondence_recovers_pants_with_occluding_legs():
    frame = pants_frame(seed=0)
    res = correspond_frame(frame.pattern, frame.cameras, frame.markers, sigma=0.05)
    ev = evaluate(frame, res)
    assert ev["recovered_fraction_of_visible"] >= 0.95, ev
    assert ev["mislabeled_fraction"] <= 0.002, ev
    assert ev["reprojection_px_mean"] <= 0.3, ev
    assert ev["rmse_mm"] <= 2.0, ev


def test_frame_result_file_round_trips_and_rejects_damage(tmp_path):
    frame = sheet_frame(seed=1)
    res = correspond_frame(frame.pattern, frame.cameras, frame.markers, sigma=0.05, frame=7)
    path = save_frame_result(res, tmp_path / "correspond" / "000007.npz")
    back = load_frame_result(path)
    assert back.frame == 7 and back.camera_names == res.camera_names
    for name in ("marker_ids", "points", "reprojection_px", "observations"):
        assert np.array_equal(getattr(back, name), getattr(res, name))
    assert all(np.array_equal(a, b) for a, b in zip(back.labels, res.labels, strict=True))
    assert back.iterations == res.iterations and back.budget == res.budget
    assert not list(path.parent.glob(".*tmp*"))
    bad = tmp_path / "bad.npz"
    np.savez(bad, marker_ids=np.zeros(3, int), meta=np.array(json.dumps({"format": "x"})))
    with pytest.raises(ClothcapError, match="bad.npz"):
        load_frame_result(bad)
    with pytest.raises(ClothcapError, match="missing.npz"):
        load_frame_result(tmp_path / "missing.npz")


def test_correspond_frame_validates_its_input():
    frame = sheet_frame(seed=0)
    with pytest.raises(ValueError):
        correspond_frame(frame.pattern, frame.cameras, frame.markers[:-1], sigma=0.05)
    with pytest.raises(ValueError):
        correspond_frame(frame.pattern, frame.cameras, frame.markers, sigma=0.0)
    with pytest.raises(ValueError):
        CorrespondParams(schedule=(4, 0))


def _bench(repeats: int = 5) -> None:
    """Time correspond_frame on the pants frame (run with OPENBLAS_NUM_THREADS=1: one core)."""
    frame = pants_frame(seed=0)
    rest = rest_distances(frame.pattern, 4 * frame.pattern.garment.marker_edge_m)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = correspond_frame(frame.pattern, frame.cameras, frame.markers, sigma=0.05, rest=rest)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    ev = evaluate(frame, res)
    n_img = sum(len(mk.centres) for mk in frame.markers)
    print(
        f"pants: {frame.pattern.n_markers} markers, {len(frame.cameras)} cameras, "
        f"{n_img} image markers; correspond_frame median wall {np.median(wall):.3f} s, "
        f"median CPU {np.median(cpu):.3f} s (min {min(cpu):.3f}) over {repeats} runs"
    )
    print({k: round(v, 4) for k, v in ev.items()})
    for s in res.iterations:
        print(s)
    print(res.budget)


if __name__ == "__main__":
    _bench(int(sys.argv[1]) if len(sys.argv) > 1 else 5)


# --------------------------------------------------------------------------- proximity pass


def test_predicted_centres_come_from_known_neighbours_on_a_tube():
    # The studio sleeve's tube (0.36 m round, 2 cm markers), a third of its markers unknown,
    # across the wrapped seam too; fitted as the proximity pass fits (2 edges, 8 nearest).
    pattern = new_pattern("tube", circumference_m=0.36, length_m=0.2, marker_edge_m=0.02)
    points = pattern.garment.rest_vertices[pattern.garment.faces].mean(axis=1)
    known = np.ones(pattern.n_markers, bool)
    known[::3] = False
    rest = rest_distances(pattern, 4 * 0.02)
    fit = rest.restrict(known, 2 * 0.02).nearest(8)
    pred = predicted_centres(pattern, fit, np.where(known[:, None], points, np.nan))
    err = np.linalg.norm(pred[~known] - points[~known], axis=1)
    # The curvature over a few markers biases the fit inwards, but it stays within the pass's
    # 0.3 edges (6 mm), well under the 11.5 mm spacing of marker centres.
    assert np.all(np.isfinite(err)) and err.max() < 0.3 * 0.02, err.max()
    assert np.median(err) < 0.003
    # Where nothing near is known there is no prediction.
    alone = predicted_centres(
        pattern, rest.restrict(np.zeros(pattern.n_markers, bool)).nearest(8), points
    )
    assert np.all(np.isnan(alone))


def test_proximity_pass_labels_markers_whose_colour_alone_is_an_outlier():
    sigma = 0.02
    frame = sheet_frame(seed=1, colour_sigma=sigma)
    # A tenth of the markers are seen 7 sigma off their reference colour in every view (the
    # shaded markers of the studio): outside the colour gate, so colour cannot match them.
    rng = np.random.default_rng(3)
    shifted = rng.random(frame.pattern.n_markers) < 0.1
    markers = []
    for mk, ids in zip(frame.markers, frame.truth_ids, strict=True):
        hit = (ids >= 0) & shifted[np.maximum(ids, 0)]
        angle = rng.uniform(0, 2 * np.pi, hit.sum())
        colours = mk.colours.copy()
        colours[hit] += 7 * sigma * np.stack([np.cos(angle), np.sin(angle)], 1)
        markers.append(dataclasses.replace(mk, colours=colours))
    frame = dataclasses.replace(frame, markers=markers)
    target = shifted & (frame.visible.sum(axis=1) >= 2)
    assert target.sum() > 50

    def run(params):
        res = correspond_frame(
            frame.pattern, frame.cameras, frame.markers, sigma=sigma, params=params
        )
        ev = evaluate(frame, res)
        return ev, np.isin(np.flatnonzero(target), res.marker_ids).mean()

    paper, paper_shifted = run(CorrespondParams(proximity_radius_edges=None))
    ours, ours_shifted = run(CorrespondParams())
    assert paper_shifted < 0.05
    assert ours_shifted > 0.8, ours_shifted
    assert ours["mislabeled_fraction"] <= 0.002, ours
    assert ours["recovered_fraction_of_visible"] > paper["recovered_fraction_of_visible"] + 0.07
    assert ours["reprojection_px_mean"] <= 0.3 and ours["rmse_mm"] <= 2.0, ours


def test_two_view_points_off_their_neighbours_prediction_are_dropped():
    # Markers seen in two views, one view off along the other's eye ray (a wrong view two
    # views cannot refute, as on small compressed markers): the point lands 0.4 edges from
    # the cloth, in depth, where strain pruning still lets it through. Gentle folds (where the
    # cloth curves within two edges the limit grows with the fit's residual); the markers'
    # other views are taken out of the images.
    pattern = new_pattern("sheet", seed=2)
    corners = _folded_sheet_corners(pattern, amplitude_rad=0.6, wavelength_m=0.25)
    cams = _ring(6, 1.2, 0.7, np.array([0.0, 0.0, 0.0]))
    frame = synthetic_frame(pattern, corners, cams, 0.05, seed=2)
    edge = pattern.garment.marker_edge_m
    chosen = np.flatnonzero(frame.visible.sum(axis=1) >= 3)[::9]
    assert len(chosen) > 40
    views = [np.flatnonzero(frame.visible[j]) for j in chosen]
    markers = []
    for c, (mk, ids) in enumerate(zip(frame.markers, frame.truth_ids, strict=True)):
        centres = mk.centres.copy()
        for j, seen in zip(chosen, views, strict=True):
            if c == seen[1]:
                ray = frame.points[j] - frame.cameras[seen[0]].centre
                moved = frame.points[j] + 0.4 * edge * ray / np.linalg.norm(ray)
                centres[ids == j] = frame.cameras[c].project(moved[None])[0]
            elif c in seen[2:]:
                centres[ids == j] = -1000.0  # far outside the image: no view
        markers.append(dataclasses.replace(mk, centres=centres))
    frame = dataclasses.replace(frame, markers=markers)

    def run(params):
        res = correspond_frame(pattern, frame.cameras, frame.markers, sigma=0.05, params=params)
        err = np.linalg.norm(res.points - frame.points[res.marker_ids], axis=1)
        return res, err

    old, old_err = run(CorrespondParams(two_view_shift_edges=None))
    new, new_err = run(CorrespondParams())
    # Strain keeps most of them (57 of 96); the test drops all but a few (7), at the cloth's
    # border or in a fold.
    n_old, n_new = (old_err > 0.3 * edge).sum(), (new_err > 0.3 * edge).sum()
    assert n_old > 0.5 * len(chosen), n_old
    assert n_new <= 0.15 * n_old, (n_old, n_new)
    # The rest of the cloth keeps its points.
    others = ~np.isin(old.marker_ids, chosen)
    assert np.isin(old.marker_ids[others], new.marker_ids).mean() > 0.995
    # Where colour is sharper than two_view_min_sigma the test does not run.
    sharp, _ = run(CorrespondParams(two_view_min_sigma=0.06))
    assert np.array_equal(sharp.marker_ids, old.marker_ids)
    assert np.array_equal(sharp.points, old.points)
