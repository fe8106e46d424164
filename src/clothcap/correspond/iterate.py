"""The iterative correspondence of one frame (paper section 4, figures 6 and 7).

For N = 3, 2, 1, 0: match image markers to pattern markers with the affinity of section 4.1
(colour, N neighbours, strain against the points known so far) and the threshold
``10^(-5 (N + 1))``; triangulate every identity seen in two or more views; drop views that
reproject further than 2 pixels; discard points whose distances to their cloth neighbours
imply more than 20% strain. Later iterations need fewer neighbours because strain, computed
from the points reconstructed so far, supplies the missing bits.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from clothcap.camera.model import CameraGroup
from clothcap.correspond.affinity import (
    affinities_by_n,
    match_threshold,
    neighbour_factors,
    unique_matches,
)
from clothcap.correspond.budget import bits_needed, information_budget, structural_ambiguity_bits
from clothcap.correspond.colour_model import colour_bits, colour_candidates, estimate_sigma
from clothcap.correspond.guided import GuidedParams, blend_affinity, guided_markers
from clothcap.correspond.results import FrameBudget, FrameResult, IterationStats
from clothcap.correspond.strain import (
    RestDistances,
    back_facing,
    exclude_candidates,
    marker_normals,
    occluded,
    predicted_centres,
    prediction_spread,
    ray_distance,
    rest_distances,
    strain_prune,
    surviving_fraction,
)
from clothcap.pattern.design import Pattern
from clothcap.reconstruct.triangulate import Reconstruction, reconstruct

__all__ = [
    "TRIANGLE_ROTATIONS",
    "CorrespondParams",
    "correspond_frame",
]

#: Rotations of a triangle marker's neighbourhood: the structural ambiguity A = log2 3 bits
#: whenever neighbours are used (appendix B).
TRIANGLE_ROTATIONS = 3


@dataclass(frozen=True)
class CorrespondParams:
    """Parameters of the correspondence loop (defaults are the paper's where it gives one).

    Attributes
    ----------
    schedule : tuple of int
        Neighbours N per iteration (paper: 3, 2, 1, 0).
    threshold_base : float
        The threshold is ``threshold_base ** (N + 1)`` (paper: 1e-5).
    colour_gate : float
        Colour affinities below this are eliminated up front (paper section 4, "Color
        Processing"); equal to the N = 0 threshold.
    max_strain : float
        Largest strain of cloth (paper: 0.2, after Provot 1995).
    strain_tolerance_edges : float
        Slack added to strain distance tests for measurement noise, in marker edges (lets a
        marker already known in 3D be found again in another view).
    strain_radius_edges : float
        Rest distances are tabulated up to this many marker edges.
    strain_neighbours : int
        The ray-distance test of a candidate uses its this many nearest known markers on the
        cloth (within ``strain_radius_edges``).
    prune_radius_edges : float
        Cloth neighbours within this many marker edges take part in 3D strain pruning.
    max_reprojection_px : float
        Views reprojecting further are dropped (paper: 2 pixels).
    min_views : int
        Views needed to reconstruct a marker (paper: 2).
    backface_min_cos : float or None
        The cloth is printed on one side: a candidate or a view whose eye ray meets the marker's
        back (normal from its known neighbours) at a cosine above this is excluded; None for
        cloth printed on both sides (not in the paper).
    occlusion_margin_edges : float or None
        A view of a reconstructed marker is dropped when a known marker that is not its cloth
        neighbour covers its image centre and lies this many marker edges nearer the camera;
        None disables (not in the paper).
    strain_bits_samples : int
        Unidentified image markers sampled per iteration to measure the strain bits S against
        all M identities.
    colour_bits_samples : int
        Monte Carlo samples for the colour bits C.
    seed : int
        Seed of those two samples.
    proximity_radius_edges : float or None
        After the schedule, a proximity pass (not in the paper; None skips it): an unlabelled
        image marker is a candidate for an unrecovered identity j when its eye ray passes within
        this many marker edges of where j's recovered cloth neighbours put it
        (``predicted_centres``), and for a recovered one when it passes as near its point (such
        candidates only compete: they are never labelled); then strain, facing and the threshold
        rule (N = 0) decide as in the schedule.
    proximity_fit_edges : float
        The prediction is fitted to the ``strain_neighbours`` nearest known markers within this
        many marker edges on the cloth (nearer: less curvature bias).
    proximity_sigma_scale : float
        The proximity pass's colour affinities use sigma times this: geometry has narrowed the
        identities to a few, so colour need only tell those apart (shaded and small markers
        stray several sigma from their reference colour).
    guided : GuidedParams or None
        None skips guided detection (not in the paper; needs the images): in the proximity
        pass, each unrecovered identity with a prediction is looked for in every camera that has
        no colour-matching image marker near it, facing it and not hidden behind a known marker,
        within ``proximity_radius_edges`` of the predicted centre
        (``clothcap.correspond.guided``); the regions found are image markers whose colour
        affinity is measured to the blends of the reference colour with the white gap
        (``blend_affinity``), and compete like the detected ones; a point made with them needs
        ``guided.min_detected_views`` detected views and must lie within
        ``guided.max_shift_edges`` of its prediction.
    two_view_shift_edges : float or None
        A point made from two views is kept only within this many marker edges (plus
        ``two_view_spread_scale`` times the fit's residual) of where the other points of the
        pass put it (``predicted_centres`` fitted to its ``strain_neighbours`` nearest within
        ``proximity_fit_edges``; kept when they do not determine it). Two views test a wrong
        view only along the epipolar line, so on small blurred markers a wrong view displaces
        the point by a third to half an edge, which strain pruning (20% of up to
        ``prune_radius_edges``) lets through. Not in the paper; None skips the test.
    two_view_spread_scale : float
        The limit grows by this many times the root-mean-square residual of that fit
        (``prediction_spread``), so that curved or noisy cloth, where the prediction itself is
        uncertain, keeps its two-view points.
    two_view_min_sigma : float
        The test runs only when the colour model's sigma is at least this (colour-plane
        units): where colour is sharp (the clean studio, 0.006-0.012) it rejects wrong views
        itself and the test only drops right ones (the clean 100-frame pants: 0.9505 ->
        0.9474 recovered of visible for 7 fewer mislabels of 282); where compression, a real
        sensor or small markers widen it (0.023-0.05 measured) the test halves the mislabels
        (docs/reliability.md, "Two-view points checked against their neighbours").
    """

    schedule: tuple[int, ...] = (3, 2, 1, 0)
    threshold_base: float = 1e-5
    colour_gate: float = 1e-5
    max_strain: float = 0.2
    strain_tolerance_edges: float = 0.2
    strain_radius_edges: float = 4.0
    strain_neighbours: int = 8
    prune_radius_edges: float = 2.5
    max_reprojection_px: float = 2.0
    min_views: int = 2
    backface_min_cos: float | None = 0.2
    occlusion_margin_edges: float | None = 1.0
    strain_bits_samples: int = 32
    colour_bits_samples: int = 2048
    seed: int = 0
    proximity_radius_edges: float | None = 0.3
    proximity_fit_edges: float = 2.0
    proximity_sigma_scale: float = 3.0
    guided: GuidedParams | None = GuidedParams()
    two_view_shift_edges: float | None = 0.3
    two_view_spread_scale: float = 1.0
    two_view_min_sigma: float = 0.02

    def __post_init__(self) -> None:
        if self.proximity_radius_edges is not None and not self.proximity_radius_edges > 0:
            raise ValueError("proximity_radius_edges must be positive (or None)")
        if not 0 < self.proximity_fit_edges <= self.strain_radius_edges:
            raise ValueError("proximity_fit_edges must be in (0, strain_radius_edges]")
        if not self.proximity_sigma_scale >= 1:
            raise ValueError("proximity_sigma_scale must be >= 1")
        if self.two_view_shift_edges is not None and not self.two_view_shift_edges > 0:
            raise ValueError("two_view_shift_edges must be positive (or None)")
        if not self.two_view_spread_scale >= 0:
            raise ValueError("two_view_spread_scale must be non-negative")
        if not self.two_view_min_sigma >= 0:
            raise ValueError("two_view_min_sigma must be non-negative")
        if self.guided is not None and not isinstance(self.guided, GuidedParams):
            raise ValueError("guided must be GuidedParams or None")
        object.__setattr__(self, "schedule", tuple(int(n) for n in self.schedule))
        if not self.schedule or any(not 0 <= n <= 3 for n in self.schedule):
            raise ValueError(f"schedule must be neighbour counts in 0..3, got {self.schedule}")
        if not 0 < self.threshold_base < 1 or not 0 < self.colour_gate < 1:
            raise ValueError("threshold_base and colour_gate must be in (0, 1)")
        if self.prune_radius_edges > self.strain_radius_edges:
            raise ValueError("prune_radius_edges must not exceed strain_radius_edges")
        if self.strain_neighbours < 1 or self.min_views < 2 or self.max_reprojection_px <= 0:
            raise ValueError("need strain_neighbours >= 1, min_views >= 2, max_reprojection_px > 0")
        if self.max_strain < 0 or self.strain_tolerance_edges < 0:
            raise ValueError("max_strain and strain_tolerance_edges must be non-negative")


@dataclass(frozen=True)
class _View:
    """Per-camera data that stays fixed through the iterations."""

    centres: np.ndarray
    colours: np.ndarray
    origins: np.ndarray
    directions: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    affinity: np.ndarray  # (p, 4): a_ij without strain for N = 0, 1, 2, 3


def _check_markers(markers, c: int, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        centres = np.asarray(markers.centres, dtype=np.float64)
        colours = np.asarray(markers.colours, dtype=np.float64)
        links = np.asarray(markers.links, dtype=np.int64).reshape(-1, 2)
    except AttributeError as exc:
        raise ValueError(f"markers[{c}] ({name}) is not ImageMarkers: {exc}") from None
    n = len(centres)
    if centres.shape != (n, 2) or colours.shape != (n, 2):
        raise ValueError(f"markers[{c}] ({name}): centres and colours must both be (n, 2)")
    if not (np.all(np.isfinite(centres)) and np.all(np.isfinite(colours))):
        raise ValueError(f"markers[{c}] ({name}): centres and colours must be finite")
    if links.size and (links.min() < 0 or links.max() >= n):
        raise ValueError(f"markers[{c}] ({name}): links must index its {n} markers")
    return centres, colours, links


@dataclass
class _Frame:
    """What the passes over one frame share: the inputs, and the state they update.

    views, labels : per camera, the image markers and their identities (-1 none); guided
        detection appends to both
    n_detected : per camera, the image markers detection found (the rest are guided)
    points, known : (M, 3) and (M,): the points kept by the last pass
    previous : the last pass's kept (ids, obs, points, errors), reused where unchanged
    """

    pattern: Pattern
    cameras: CameraGroup
    markers: list
    images: list | None
    sigma: float
    params: CorrespondParams
    rest: RestDistances
    use_guided: bool
    views: list[_View | None]
    labels: list[np.ndarray]
    n_detected: list[int]
    points: np.ndarray
    known: np.ndarray
    previous: tuple | None = None

    @property
    def edge(self) -> float:
        return self.pattern.garment.marker_edge_m

    @property
    def tol(self) -> float:
        return self.params.strain_tolerance_edges * self.edge


@dataclass(frozen=True)
class _Pass:
    """One pass of the loop: N, its threshold and what the known points give it.

    table : the known markers' rest distances to their nearest neighbours (None if none)
    normals : (M, 3) marker normals from the known points (None without a table or facing
        test)
    predicted : (M, 3) where the proximity pass expects each marker (None otherwise)
    """

    n_neighbours: int
    proximity: bool
    threshold: float
    table: RestDistances | None
    normals: np.ndarray | None
    predicted: np.ndarray | None
    strain_bits: float


def correspond_frame(
    pattern: Pattern,
    cameras: CameraGroup,
    markers: list,
    *,
    sigma: float,
    params: CorrespondParams = CorrespondParams(),
    rest: RestDistances | None = None,
    frame: int = -1,
    images: list | None = None,
    tracked: list | None = None,
) -> FrameResult:
    """Identify and reconstruct the markers of one frame.

    Parameters
    ----------
    pattern : Pattern
        M markers with reference colours and parametric neighbours.
    cameras : CameraGroup
        C calibrated cameras.
    markers : list
        C ImageMarkers (centres (n, 2) distorted pixels, colours (n, 2) colour-plane points,
        links (k, 2) image-neighbour links), None for a missing view.
    sigma : float
        The colour model's noise sigma, colour-plane units.
    params : CorrespondParams
    rest : RestDistances or None
        Rest distances of ``pattern`` (computed if None; pass it to reuse across frames).
    frame : int
        Frame number recorded in the result.
    images : list or None
        C (h, w, 3) uint8 sRGB images (None for a missing one) for guided detection; None
        skips it.
    tracked : list or None
        C (n_c,) int arrays, identities carried from the previous frames
        (``clothcap.correspond.tracking.track_labels``; -1 none): a first pass triangulates
        and prunes them as every pass does (reprojection, strain, visibility) before the
        schedule labels the rest; None (the paper) starts from no identity.

    Returns
    -------
    FrameResult
    """
    f = _start_frame(pattern, cameras, markers, images, sigma, params, rest)
    rng = np.random.default_rng(params.seed)
    stats: list[dict] = []
    if tracked is not None:
        stats.append(_tracked_pass(f, tracked))
    passes = [(n, False) for n in params.schedule]
    if params.proximity_radius_edges is not None:
        passes.append((0, True))
    for n_nb, proximity in passes:
        p = _start_pass(f, n_nb, proximity, rng)
        if p is None:
            break
        counts = np.zeros(5, dtype=np.int64)  # candidates, excluded, facing, new, guided
        for c, v in enumerate(f.views):
            if v is not None:
                counts += _match_view(f, p, c)
        n_cand, n_excl, n_face, n_new, n_guided = (int(k) for k in counts)
        pruned = _reconstruct_pass(f, p, n_guided)
        stats.append(
            dict(
                n_neighbours=n_nb,
                threshold=p.threshold,
                candidates=n_cand,
                strain_excluded=n_excl,
                facing_excluded=n_face,
                matched=n_new,
                **pruned,
                labelled=int(sum((lab >= 0).sum() for lab in f.labels)),
                strain_bits=p.strain_bits,
                proximity=proximity,
                guided=n_guided,
            )
        )
    return _frame_result(f, stats, frame)


def _tracked_pass(f: _Frame, tracked: list) -> dict:
    """Seed the labels with the tracked identities and triangulate and prune them; the
    pass's statistics (``IterationStats`` fields, ``tracked=True``)."""
    if len(tracked) != len(f.cameras):
        raise ValueError(f"tracked has {len(tracked)} entries for {len(f.cameras)} cameras")
    m = f.pattern.n_markers
    n_new = 0
    for c, lab in enumerate(f.labels):
        seed = np.asarray(tracked[c], dtype=np.int64).reshape(-1)
        if len(lab) == 0:
            continue
        if seed.shape != lab.shape or seed.max(initial=-1) >= m:
            raise ValueError(f"tracked[{c}] must hold {len(lab)} identities below {m} (or -1)")
        seed = np.where(seed >= 0, seed, -1)
        # One image marker per identity in a view, as in the schedule.
        hit = seed >= 0
        dup = np.bincount(seed[hit], minlength=m) > 1
        seed[hit & dup[np.maximum(seed, 0)]] = -1
        lab[:] = seed
        n_new += int((seed >= 0).sum())
    p = _Pass(0, False, match_threshold(0, f.params.threshold_base), None, None, None, 0.0)
    pruned = _reconstruct_pass(f, p, 0)
    return dict(
        n_neighbours=0,
        threshold=p.threshold,
        candidates=n_new,
        strain_excluded=0,
        facing_excluded=0,
        matched=n_new,
        **pruned,
        labelled=int(sum((lab >= 0).sum() for lab in f.labels)),
        strain_bits=0.0,
        proximity=False,
        guided=0,
        tracked=True,
    )


def _start_frame(pattern, cameras, markers, images, sigma, params, rest) -> _Frame:
    """Check the inputs and set up the per-camera views (colour candidates, affinities)."""
    if len(markers) != len(cameras):
        raise ValueError(f"markers has {len(markers)} entries for {len(cameras)} cameras")
    if images is not None and len(images) != len(cameras):
        raise ValueError(f"images has {len(images)} entries for {len(cameras)} cameras")
    sigma = float(sigma)
    if not np.isfinite(sigma) or sigma <= 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    m = pattern.n_markers
    edge = pattern.garment.marker_edge_m
    if rest is None:
        rest = rest_distances(pattern, params.strain_radius_edges * edge)
    elif rest.n_markers != m or rest.limit_m < params.prune_radius_edges * edge:
        raise ValueError("rest does not belong to this pattern or its limit is too small")
    tree = cKDTree(pattern.reference_plane)
    views: list[_View | None] = []
    for c, (cam, mk) in enumerate(zip(cameras, markers, strict=True)):
        if mk is None:
            views.append(None)
            continue
        centres, colours, links = _check_markers(mk, c, cam.name)
        if len(centres) == 0:
            views.append(None)
            continue
        origins, directions = cam.rays(centres)
        cand = colour_candidates(colours, tree, sigma, params.colour_gate)
        factors = neighbour_factors(cand, links, pattern.neighbours)
        a_n = affinities_by_n(cand.affinity, factors)
        views.append(_View(centres, colours, origins, directions, cand.rows, cand.cols, a_n))
    labels = [np.full(0 if v is None else len(v.centres), -1, dtype=np.int64) for v in views]
    return _Frame(
        pattern=pattern,
        cameras=cameras,
        markers=markers,
        images=images,
        sigma=sigma,
        params=params,
        rest=rest,
        use_guided=images is not None and params.guided is not None,
        views=views,
        labels=labels,
        n_detected=[len(lab) for lab in labels],
        points=np.full((m, 3), np.nan),
        known=np.zeros(m, dtype=bool),
    )


def _start_pass(f: _Frame, n_nb: int, proximity: bool, rng) -> _Pass | None:
    """The context of one pass; None for the proximity pass when no point is known."""
    params, rest, known = f.params, f.rest, f.known
    threshold = match_threshold(n_nb, params.threshold_base)
    table = rest.restrict(known).nearest(params.strain_neighbours) if known.any() else None
    if proximity and table is None:
        return None
    s_bits = _strain_bits(table, f.points, f.views, f.labels, params, f.tol, rng)
    normals = None
    if table is not None and params.backface_min_cos is not None:
        normals = marker_normals(f.pattern, table, f.points)
    predicted = None
    if proximity:
        # Known markers stand where they were reconstructed. They are candidates too, so
        # that the view of a known marker in front is not given to a hidden one behind it,
        # but they are not labelled: with the widened colour gate a stray blob near a known
        # point's ray would pass as its view.
        fit = rest.restrict(known, params.proximity_fit_edges * f.edge)
        fit = fit.nearest(params.strain_neighbours)
        predicted = np.where(known[:, None], f.points, predicted_centres(f.pattern, fit, f.points))
    return _Pass(n_nb, proximity, threshold, table, normals, predicted, s_bits)


def _match_view(f: _Frame, p: _Pass, c: int) -> tuple[int, int, int, int, int]:
    """Label camera ``c``'s image markers in one pass.

    Returns the candidates above the threshold, those strain excluded, those facing
    excluded, the markers newly labelled and the markers guided detection added.
    """
    lab = f.labels[c]
    taken = np.zeros(f.pattern.n_markers, dtype=bool)
    taken[lab[lab >= 0]] = True
    n_guided = 0
    if p.proximity and f.use_guided and f.images[c] is not None:
        n_guided = _guide_view(f, p, c, taken)
        lab = f.labels[c]  # with the guided markers appended
    rows, cols, a = _view_candidates(f, p, c, taken)
    n_cand = len(rows)
    n_excl = n_face = 0
    if p.table is not None and len(rows):
        a, n_excl, n_face = _exclude_candidates(f, p, f.views[c], rows, cols, a)
    new = unique_matches(rows, cols, a, p.threshold, len(lab))
    # Two image markers of one view cannot be the same marker: drop both.
    hit = new >= 0
    dup = np.bincount(new[hit], minlength=f.pattern.n_markers) > 1
    new[hit & dup[np.maximum(new, 0)]] = -1
    if p.proximity:  # known markers only compete (see _start_pass); they gain no views
        new[f.known[np.maximum(new, 0)]] = -1
    lab[new >= 0] = new[new >= 0]
    return n_cand, n_excl, n_face, int((new >= 0).sum()), n_guided


def _guide_view(f: _Frame, p: _Pass, c: int, taken: np.ndarray) -> int:
    """Append to camera ``c``'s view (unlabelled) the markers guided detection finds for the
    unknown identities not yet taken in it; how many."""
    params, camera, view = f.params, f.cameras[c], f.views[c]
    ids = np.flatnonzero(~f.known & ~taken & np.isfinite(p.predicted[:, 0]))
    targets = _guided_targets(f, p, c, ids)
    if targets is None:
        return 0
    ids, depth, px = targets
    radius_m = params.proximity_radius_edges * f.edge
    detections = f.markers[c]
    guided = params.guided
    wide = guided.max_offset_sigmas * f.sigma  # noisy colours: a wider ray (GuidedParams)
    if wide > guided.max_offset:
        guided = replace(guided, max_offset=wide)
    found = guided_markers(
        f.images[c],
        px,
        radius_m * float(camera.matrix[0, 0]) / depth,
        f.pattern.reference_plane[ids],
        detections.centres,
        detections.colours,
        detections.ellipses,
        guided,
    )
    if len(found.centres) == 0:
        return 0
    origins, directions = camera.rays(found.centres)
    f.views[c] = _View(
        np.concatenate([view.centres, found.centres]),
        np.concatenate([view.colours, found.colours]),
        np.concatenate([view.origins, origins]),
        np.concatenate([view.directions, directions]),
        view.rows,
        view.cols,
        view.affinity,
    )
    f.labels[c] = np.concatenate([f.labels[c], np.full(len(found.centres), -1, dtype=np.int64)])
    return len(found.centres)


def _guided_targets(
    f: _Frame, p: _Pass, c: int, ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The identities of ``ids`` guided detection looks for in camera ``c``, their depths and
    predicted pixels: those no free detected marker matches, in front of the camera, facing
    it, inside the image and not hidden by a known marker. None if there are none."""
    params, camera, view, lab = f.params, f.cameras[c], f.views[c], f.labels[c]
    predicted, edge = p.predicted, f.edge
    radius_m = params.proximity_radius_edges * edge
    h, w = camera.size[1], camera.size[0]
    if len(ids):
        # Identities some free detected marker already matches (colour and proximity) are
        # left to the proximity pass.
        rows, cols, a = _proximity_candidates(
            camera,
            view,
            np.flatnonzero(lab < 0),
            ids,
            predicted,
            f.pattern.reference_plane,
            radius_m,
            f.sigma * params.proximity_sigma_scale,
        )
        ids = np.setdiff1d(ids, cols[a > p.threshold])
    if len(ids):
        depth = camera.depth(predicted[ids])
        ids, depth = ids[depth > 0], depth[depth > 0]
    if len(ids) and p.normals is not None:
        d = predicted[ids] - camera.centre
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        front = ~back_facing(p.normals[ids], d, params.guided.max_facing_cos)
        ids, depth = ids[front], depth[front]
    if len(ids) == 0:
        return None
    px = camera.project(predicted[ids])
    inside = (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
    ids, depth, px = ids[inside], depth[inside], px[inside]
    if len(ids) and params.occlusion_margin_edges is not None:
        hidden = occluded(
            camera,
            f.rest,
            ids,
            predicted[ids],
            px,
            np.flatnonzero(f.known),
            predicted[f.known],
            edge,
            params.occlusion_margin_edges * edge,
        )
        ids, depth, px = ids[~hidden], depth[~hidden], px[~hidden]
    if len(ids) == 0:
        return None
    return ids, depth, px


def _view_candidates(
    f: _Frame, p: _Pass, c: int, taken: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Candidate pairs (image marker, identity) of camera ``c`` above the pass's threshold,
    with their affinities: from the colour and neighbour affinities in the schedule, from
    the predicted positions in the proximity pass."""
    params, v, lab = f.params, f.views[c], f.labels[c]
    if p.proximity:
        rows, cols, a = _proximity_candidates(
            f.cameras[c],
            v,
            np.flatnonzero(lab < 0),
            np.flatnonzero(~taken & np.isfinite(p.predicted[:, 0])),
            p.predicted,
            f.pattern.reference_plane,
            params.proximity_radius_edges * f.edge,
            f.sigma * params.proximity_sigma_scale,
        )
        mine = rows >= f.n_detected[c]  # guided markers: blends with the gap
        if mine.any():
            a[mine] = blend_affinity(
                v.colours[rows[mine]],
                f.pattern.reference_plane[cols[mine]],
                f.sigma * params.guided.sigma_scale,
                params.guided,
            )
        idx = np.flatnonzero(a > p.threshold)
    else:
        a = v.affinity[:, p.n_neighbours]
        idx = np.flatnonzero((lab[v.rows] < 0) & ~taken[v.cols] & (a > p.threshold))
        rows, cols = v.rows, v.cols
    return rows[idx], cols[idx], a[idx]


def _exclude_candidates(
    f: _Frame, p: _Pass, v: _View, rows: np.ndarray, cols: np.ndarray, a: np.ndarray
) -> tuple[np.ndarray, int, int]:
    """Zero the affinities of candidates strain excludes (ray too far from the known cloth
    neighbours) and of those whose eye ray would see the marker's unprinted back; the new
    affinities and the two counts."""
    params = f.params
    excluded = exclude_candidates(
        p.table,
        f.points,
        v.origins[rows],
        v.directions[rows],
        cols,
        params.max_strain,
        f.tol,
    )
    n_excl = int(excluded.sum())
    a = np.where(excluded, 0.0, a)
    n_face = 0
    if p.normals is not None:
        live = np.flatnonzero(a > 0)
        back = back_facing(p.normals[cols[live]], v.directions[rows[live]], params.backface_min_cos)
        n_face = int(back.sum())
        a[live[back]] = 0.0
    return a, n_excl, n_face


def _reconstruct_pass(f: _Frame, p: _Pass, n_guided: int) -> dict:
    """Triangulate the labelled identities and prune them (reprojection, guided shift,
    strain, visibility); keep the survivors as the known points. Returns the pass's
    pruning counts (``IterationStats`` fields)."""
    params, labels = f.params, f.labels
    ids, obs = _observation_table(labels, f.pattern.n_markers)
    if n_guided:
        # A point needs views of detected blobs besides guided ones (blends picked by
        # colour where the point was expected); checked again after the visibility test.
        few = _detected_views(obs, f.n_detected) < params.guided.min_detected_views
        _unlabel(labels, obs, few[:, None] & (obs >= 0))
        obs = np.where(few[:, None], -1, obs)
    multi = (obs >= 0).sum(axis=1) >= params.min_views
    ids, obs = ids[multi], obs[multi]
    rec = _reconstruct_changed(f.cameras, f.views, ids, obs, f.previous, params)
    dropped = (obs >= 0) & ~rec.used
    _unlabel(labels, obs, dropped)
    valid = rec.valid
    if n_guided:
        # Guided views were looked for near the prediction: a point they put further
        # from it than the search allowed was made from a wrong view.
        guided_view = rec.used & (obs >= np.asarray(f.n_detected)[None])
        shift = np.linalg.norm(rec.points - p.predicted[ids], axis=1)
        far = valid & guided_view.any(axis=1)
        far &= ~(shift <= params.guided.max_shift_edges * f.edge)
        _unlabel(labels, obs, rec.used & far[:, None])
        valid = valid & ~far
    keep = np.zeros(len(ids), dtype=bool)
    if valid.any():
        keep[valid] = strain_prune(
            f.rest,
            ids[valid],
            rec.points[valid],
            params.prune_radius_edges * f.edge,
            params.max_strain,
            f.tol,
        )
    if params.two_view_shift_edges is not None and f.sigma >= params.two_view_min_sigma:
        # Two-view points where the other points do not put them (strain's check is looser).
        off = keep & (rec.used.sum(axis=1) == 2)
        if off.any():
            shift, spread = _prediction_shift(f, ids[keep], rec.points[keep], ids)
            limit = params.two_view_shift_edges * f.edge + params.two_view_spread_scale * spread
            off &= shift > limit
            keep &= ~off
    pruned = valid & ~keep
    _unlabel(labels, obs, rec.used & pruned[:, None])
    n_back = 0
    if keep.any():
        rec, keep, obs, n_back = _drop_invisible_views(f, ids, obs, rec, keep)
    if n_guided:
        used = np.where(rec.used, obs, -1)
        few = keep & (_detected_views(used, f.n_detected) < params.guided.min_detected_views)
        _unlabel(labels, used, few[:, None] & (used >= 0))
        keep &= ~few
    f.previous = (
        ids[keep],
        np.where(rec.used[keep], obs[keep], -1),
        rec.points[keep],
        rec.reprojection_px[keep],
    )
    f.known[:] = False
    f.points[:] = np.nan
    f.known[ids[keep]] = True
    f.points[ids[keep]] = rec.points[keep]
    return dict(
        pruned_reprojection=int(dropped.sum()),
        pruned_strain=int(pruned.sum()),
        pruned_visibility=n_back,
        reconstructed=int(keep.sum()),
    )


def _prediction_shift(
    f: _Frame, kept_ids: np.ndarray, kept_points: np.ndarray, ids: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The distances, metres, of the points of ``ids`` from their predictions by the other kept
    points (``predicted_centres``; ``ids`` not kept: NaN) and the residuals of those fits
    (``prediction_spread``): two (r,) arrays, NaN where the others determine no prediction."""
    params, m = f.params, f.pattern.n_markers
    known = np.zeros(m, dtype=bool)
    known[kept_ids] = True
    points = np.full((m, 3), np.nan)
    points[kept_ids] = kept_points
    fit = f.rest.restrict(known, params.proximity_fit_edges * f.edge).without_self()
    fit = fit.nearest(params.strain_neighbours)
    predicted = predicted_centres(f.pattern, fit, points)
    spread = prediction_spread(f.pattern, fit, points)
    return np.linalg.norm(points[ids] - predicted[ids], axis=1), spread[ids]


def _drop_invisible_views(
    f: _Frame, ids: np.ndarray, obs: np.ndarray, rec: Reconstruction, keep: np.ndarray
) -> tuple[Reconstruction, np.ndarray, np.ndarray, int]:
    """Unlabel the views of kept points that would see their back or that a known marker
    hides, and reconstruct those points from their other views; the new (rec, keep, obs)
    and the number of views dropped."""
    params, labels = f.params, f.labels
    back = _invisible_views(f.pattern, f.cameras, f.views, f.rest, ids, obs, rec, keep, params)
    n_back = int(back.sum())
    if n_back:
        _unlabel(labels, obs, back)
        redo = back.any(axis=1)
        obs_r = np.where(rec.used[redo] & ~back[redo], obs[redo], -1)
        sub = reconstruct(
            f.cameras, _pixels(f.views, obs_r), params.max_reprojection_px, params.min_views
        )
        _unlabel(labels, obs_r, (obs_r >= 0) & ~sub.used)
        rec = _replace_rows(rec, redo, sub)
        keep[redo] &= sub.valid
        obs = np.where(back, -1, obs)
    return rec, keep, obs, n_back


def _frame_result(f: _Frame, stats: list[dict], frame: int) -> FrameResult:
    """The last pass's surviving points with the views they were made from, the labels
    they give, and the frame's information budget."""
    final_ids, final_obs, final_points, final_err = f.previous
    final_labels = tuple(np.full(len(lab), -1, dtype=np.int64) for lab in f.labels)
    for c in range(len(f.cameras)):
        sel = final_obs[:, c] >= 0
        final_labels[c][final_obs[sel, c]] = final_ids[sel]
    iterations, budget = _frame_budget(f, stats, final_labels, len(final_ids))
    return FrameResult(
        frame=int(frame),
        camera_names=tuple(f.cameras.names),
        marker_ids=final_ids,
        points=final_points,
        reprojection_px=Reconstruction(
            final_points, final_err, final_obs >= 0
        ).mean_reprojection_px,
        observations=final_obs,
        labels=final_labels,
        iterations=iterations,
        budget=budget,
        guided=tuple(
            np.zeros((0, 2)) if v is None else v.centres[f.n_detected[c] :]
            for c, v in enumerate(f.views)
        )
        if f.use_guided
        else (),
    )


def _frame_budget(
    f: _Frame, stats: list[dict], final_labels: tuple[np.ndarray, ...], recovered: int
) -> tuple[tuple[IterationStats, ...], FrameBudget]:
    """Each pass's statistics with its information bits, and the frame's budget (colour
    bits from the sigma its final matches measure)."""
    pattern, views, n_detected, sigma, params = f.pattern, f.views, f.n_detected, f.sigma, f.params
    m = pattern.n_markers
    # The colour model is measured on detected markers only (guided ones are blends).
    detected = [lab[: n_detected[c]] for c, lab in enumerate(final_labels)]
    observed = np.concatenate(
        [
            views[c].colours[: n_detected[c]][lab >= 0]
            for c, lab in enumerate(detected)
            if views[c] is not None
        ]
        or [np.zeros((0, 2))]
    )
    reference = np.concatenate(
        [pattern.reference_plane[lab[lab >= 0]] for c, lab in enumerate(detected)]
        or [np.zeros((0, 2))]
    )
    sigma_measured = estimate_sigma(observed, reference) if len(observed) >= 30 else float("nan")
    c_bits = colour_bits(
        pattern.reference_plane,
        sigma_measured if np.isfinite(sigma_measured) and sigma_measured > 0 else sigma,
        params.colour_bits_samples,
        params.seed,
    )
    iterations = tuple(
        IterationStats(
            **s,
            information_bits=information_budget(
                s["n_neighbours"],
                c_bits,
                s["strain_bits"],
                structural_ambiguity_bits(TRIANGLE_ROTATIONS) if s["n_neighbours"] > 0 else 0.0,
            ),
        )
        for s in stats
    )
    budget = FrameBudget(
        n_markers=m,
        bits_needed=bits_needed(m),
        sigma=sigma,
        sigma_measured=sigma_measured,
        colour_bits=c_bits,
        strain_bits=iterations[-1].strain_bits,
        recovered=recovered,
        recovered_fraction=recovered / m,
    )
    return iterations, budget


def _proximity_candidates(
    camera, view, free, ids, predicted, reference, radius_m, sigma
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs (image marker in ``free``, identity in ``ids``) whose eye ray passes within
    ``radius_m`` of the identity's predicted centre, and their colour affinity at ``sigma``."""
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if len(free) == 0 or len(ids) == 0:
        return none
    depth = camera.depth(predicted[ids])
    ids = ids[depth > 0]
    if len(ids) == 0:
        return none
    depth = depth[depth > 0]
    # A pixel-radius bound of every pair, then the exact ray distance in metres.
    bound = 1.5 * radius_m * float(camera.matrix[0, 0]) / float(depth.min())
    pairs = cKDTree(view.centres[free]).sparse_distance_matrix(
        cKDTree(camera.project(predicted[ids])), bound, output_type="ndarray"
    )
    rows, cols = free[pairs["i"]], ids[pairs["j"]]
    near = ray_distance(predicted[cols], view.origins[rows], view.directions[rows]) < radius_m
    rows, cols = rows[near], cols[near]
    order = np.lexsort((cols, rows))
    rows, cols = rows[order], cols[order]
    d2 = ((view.colours[rows] - reference[cols]) ** 2).sum(axis=1)
    return rows, cols, np.exp(-d2 / (2.0 * sigma**2))


def _invisible_views(pattern, cameras, views, rest, ids, obs, rec, keep, params) -> np.ndarray:
    """(r, C) bool: used views that would see a kept point's unprinted back, or that a known
    marker in front of it hides."""
    m = pattern.n_markers
    edge = pattern.garment.marker_edge_m
    kept = np.zeros(m, dtype=bool)
    kept[ids[keep]] = True
    pts = np.full((m, 3), np.nan)
    pts[ids[keep]] = rec.points[keep]
    normals = None
    if params.backface_min_cos is not None:
        normals = marker_normals(
            pattern, rest.restrict(kept).nearest(params.strain_neighbours), pts
        )
    out = np.zeros(rec.used.shape, dtype=bool)
    for c, cam in enumerate(cameras):
        sel = np.flatnonzero(keep & rec.used[:, c])
        if len(sel) == 0:
            continue
        if normals is not None:
            d = rec.points[sel] - cam.centre
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            out[sel, c] = back_facing(normals[ids[sel]], d, params.backface_min_cos)
        if params.occlusion_margin_edges is not None:
            out[sel, c] |= occluded(
                cam,
                rest,
                ids[sel],
                rec.points[sel],
                views[c].centres[obs[sel, c]],
                ids[keep],
                rec.points[keep],
                edge,
                params.occlusion_margin_edges * edge,
            )
    return out


def _replace_rows(rec: Reconstruction, rows: np.ndarray, sub: Reconstruction) -> Reconstruction:
    points, err, used = rec.points.copy(), rec.reprojection_px.copy(), rec.used.copy()
    points[rows], err[rows], used[rows] = sub.points, sub.reprojection_px, sub.used
    return Reconstruction(points, err, used)


def _reconstruct_changed(cameras, views, ids, obs, previous, params) -> Reconstruction:
    """Reconstruct identities whose views changed since the last iteration; reuse the rest."""
    r = len(ids)
    rec = Reconstruction(
        np.full((r, 3), np.nan), np.full(obs.shape, np.nan), np.zeros(obs.shape, dtype=bool)
    )
    same = np.zeros(r, dtype=bool)
    if previous is not None and r:
        p_ids, p_obs, p_pts, p_err = previous
        pos = np.minimum(np.searchsorted(p_ids, ids), max(len(p_ids) - 1, 0))
        if len(p_ids):
            same = (p_ids[pos] == ids) & np.all(p_obs[pos] == obs, axis=1)
        rec.points[same], rec.reprojection_px[same] = p_pts[pos[same]], p_err[pos[same]]
        rec.used[same] = obs[same] >= 0
    todo = ~same
    if todo.any():
        sub = reconstruct(
            cameras, _pixels(views, obs[todo]), params.max_reprojection_px, params.min_views
        )
        rec = _replace_rows(rec, todo, sub)
    return rec


def _detected_views(obs: np.ndarray, n_detected: list[int]) -> np.ndarray:
    """(r,) int: views of each row of ``obs`` (r, C) that are detected image markers (index
    below the camera's detection count), not guided ones."""
    return ((obs >= 0) & (obs < np.asarray(n_detected)[None])).sum(axis=1)


def _observation_table(labels: list[np.ndarray], m: int) -> tuple[np.ndarray, np.ndarray]:
    """Identities with any label, and their (r, C) image-marker table (-1 where none)."""
    table = np.full((m, len(labels)), -1, dtype=np.int64)
    for c, lab in enumerate(labels):
        i = np.flatnonzero(lab >= 0)
        table[lab[i], c] = i
    ids = np.flatnonzero((table >= 0).any(axis=1))
    return ids, table[ids]


def _pixels(views: list[_View | None], obs: np.ndarray) -> np.ndarray:
    pixels = np.full(obs.shape + (2,), np.nan)
    for c, v in enumerate(views):
        sel = obs[:, c] >= 0
        if v is not None and sel.any():
            pixels[sel, c] = v.centres[obs[sel, c]]
    return pixels


def _unlabel(labels: list[np.ndarray], obs: np.ndarray, mask: np.ndarray) -> None:
    for c, lab in enumerate(labels):
        lab[obs[mask[:, c], c]] = -1


def _strain_bits(table, points, views, labels, params, tol, rng) -> float:
    """S = -log2 of the mean fraction of identities strain leaves for unidentified markers."""
    if table is None or params.strain_bits_samples <= 0:
        return 0.0
    origins, directions = [], []
    for c, v in enumerate(views):
        if v is not None:
            free = labels[c] < 0
            origins.append(v.origins[free])
            directions.append(v.directions[free])
    origins = np.concatenate(origins) if origins else np.zeros((0, 3))
    directions = np.concatenate(directions) if directions else np.zeros((0, 3))
    if len(origins) == 0:
        return 0.0
    pick = rng.choice(
        len(origins), size=min(params.strain_bits_samples, len(origins)), replace=False
    )
    frac = surviving_fraction(
        table, points, origins[pick], directions[pick], params.max_strain, tol
    ).mean()
    return float(-np.log2(max(frac, 1.0 / table.n_markers)))
