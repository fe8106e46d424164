"""Identities carried through time (issue 17; not in the paper, which identifies every frame
on its own).

From the markers recovered in the previous frames, ``predict_centres`` puts every marker
where constant velocity takes it (its last two recovered positions; its last one when only
that is known). ``track_labels`` projects the predictions into every camera and gives an
image marker the identity of the prediction its eye ray passes near, when its colour fits
that identity under the colour model, the two are each other's best match with no close
second on either side (mutual best with a margin: one image marker per identity, one
identity per image marker), no marker near it on the cloth that has no prediction (hidden in
the last frame) fits its colour clearly better, and its image links do not contradict it.

The labels are seeds of ``correspond_frame`` (``tracked=``), which triangulates and prunes
them with the reprojection, strain and visibility tests of every pass before the paper's
N = 3..0 search labels the rest: a carried identity that fails any of those tests in a
frame is dropped there and predicts nothing in the next, so a wrong one dies out instead of
spreading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from clothcap.camera.model import CameraGroup
from clothcap.correspond.strain import ray_distance

__all__ = [
    "PREDICTIONS",
    "TrackParams",
    "backward_gain",
    "forward_labels",
    "marker_speeds",
    "merge_labels",
    "predict_centres",
    "search_schedule",
    "track_labels",
    "tracking_failed",
]

#: How ``predict_centres`` extrapolates: ``velocity`` (constant velocity from the last two
#: recovered positions), ``position`` (the last recovered position), ``none`` (no
#: prediction: tracking off in effect; a broken tracker for the tests to catch).
PREDICTIONS = ("velocity", "position", "none")


@dataclass(frozen=True)
class TrackParams:
    """Parameters of tracking.

    Attributes
    ----------
    radius_edges : float
        An image marker is a candidate for an identity when its eye ray passes within this
        many marker edges of the identity's predicted centre (constant velocity misses by up
        to 1.9 edges where the drop falls and lands, at 24 fps).
    radius_per_speed : float
        The radius grows with the identity's speed: at least ``radius_edges``, and this
        times its motion between the last two frames plus ``radius_edges / 2`` (constant
        velocity misses more the faster a marker moves: on the pants at 24 fps the 90th
        percentile miss is about 0.4 + 0.5 x the motion per frame, in edges, and at 12 fps
        60% of the predictions miss by over an edge); 0 keeps the radius fixed. On 4 pants
        frames at 12 fps, 1.0 gives the tracking pass 1463 points instead of 1049 and a
        third as many labels on the wrong image marker.
    sigma_scale : float
        The colour test uses the colour model's sigma times this (the prediction narrows the
        identities to a few, as in the proximity pass).
    colour_gate : float
        Candidates whose colour affinity (at the scaled sigma) is below this are dropped.
    ambiguity_margin : float
        A pair is kept only when it is the cheapest of its image marker and of its identity
        and every other candidate of either costs at least this much more (cost: squared ray
        distance over the squared radius plus squared colour distance over twice the scaled
        sigma squared).
    prediction : str
        One of ``PREDICTIONS``.
    chunk_frames : int
        The acquire stage starts a full per-frame solve every this many frames it is asked
        for (each chunk is tracked in order by one worker).
    schedule : tuple of int
        The neighbour counts N of the search after the tracking pass when tracking carried
        most identities (``search_schedule``): with nearly every point known, strain leaves
        a new marker few identities and colour alone (N = 0) tells them apart.
    full_search_below : float
        The full schedule (``CorrespondParams.schedule``) runs instead when tracking labels
        in two views fewer than this fraction of the markers the last frame recovered.
    min_kept : float
        Tracking is in doubt (``tracking_failed``) when the tracking pass keeps fewer than
        this fraction of the identities it labelled in two views (fast motion the prediction
        missed): the acquire stage then also solves the frame on its own, as without
        tracking, and keeps the result that recovers more markers.
    backward : bool
        After the forward pass over a chunk, a backward pass from its last frame to its
        first tracks each frame from the (final) results of the frames after it and solves
        it again from the forward and backward labels (``merge_labels``) where that gains
        identities (``backward_gain``), so a frame before a hard one is helped by the frame
        after it.
    backward_min_gain : int
        The backward pass solves a frame again only when its backward labels give at least
        this many identities (labelled in two or more views) the forward result lacks.
    overlap_frames : int
        Each chunk is tracked over a window reaching this many frames into the chunks before
        and after it (at the same step): the first lets its own first frame be tracked from
        warm history, the second lets the backward pass reach its last frame. Only the
        chunk's own frames are written.
    """

    radius_edges: float = 1.0
    radius_per_speed: float = 1.0
    sigma_scale: float = 3.0
    colour_gate: float = 1e-5
    ambiguity_margin: float = 1.0
    prediction: str = "velocity"
    chunk_frames: int = 24
    schedule: tuple[int, ...] = (0,)
    full_search_below: float = 0.9
    min_kept: float = 0.9
    backward: bool = True
    backward_min_gain: int = 3
    overlap_frames: int = 2

    def __post_init__(self) -> None:
        object.__setattr__(self, "schedule", tuple(int(n) for n in self.schedule))
        if not self.schedule or any(not 0 <= n <= 3 for n in self.schedule):
            raise ValueError(f"schedule must be neighbour counts in 0..3, got {self.schedule}")
        if not 0 <= self.full_search_below <= 1:
            raise ValueError("full_search_below must be in [0, 1]")
        if not self.radius_edges > 0 or not self.sigma_scale >= 1 or self.radius_per_speed < 0:
            raise ValueError(
                "radius_edges must be positive, radius_per_speed >= 0 and sigma_scale >= 1"
            )
        if not 0 < self.colour_gate < 1 or self.ambiguity_margin < 0:
            raise ValueError("colour_gate must be in (0, 1) and ambiguity_margin >= 0")
        if self.prediction not in PREDICTIONS:
            raise ValueError(f"prediction must be one of {PREDICTIONS}, got {self.prediction!r}")
        if self.chunk_frames < 1:
            raise ValueError("chunk_frames must be at least 1")
        if self.overlap_frames < 0 or self.backward_min_gain < 1:
            raise ValueError("overlap_frames must be >= 0 and backward_min_gain >= 1")


def predict_centres(
    n_markers: int,
    previous: list[tuple[np.ndarray, np.ndarray]],
    prediction: str = "velocity",
) -> np.ndarray:
    """Where each marker is expected in the next frame.

    Parameters
    ----------
    n_markers : int
        M, the pattern's markers.
    previous : list of (ids, points)
        The recovered markers of the previous frames, the latest first: ``ids`` (r,) int,
        ``points`` (r, 3) metres. Only the first two are used.
    prediction : str
        One of ``PREDICTIONS``.

    Returns
    -------
    np.ndarray
        (M, 3) metres, NaN for markers the last frame did not recover (and for all with
        ``prediction="none"``).

    Raises
    ------
    ValueError
        When ``prediction`` is not one of ``PREDICTIONS``.
    """
    if prediction not in PREDICTIONS:
        raise ValueError(f"prediction must be one of {PREDICTIONS}, got {prediction!r}")
    out = np.full((n_markers, 3), np.nan)
    if not previous or prediction == "none":
        return out
    ids, points = (np.asarray(a) for a in previous[0])
    out[ids] = points
    if prediction == "velocity" and len(previous) > 1:
        before = np.full((n_markers, 3), np.nan)
        ids2, points2 = (np.asarray(a) for a in previous[1])
        before[ids2] = points2
        both = np.isfinite(out[:, 0]) & np.isfinite(before[:, 0])
        out[both] = 2.0 * out[both] - before[both]
    return out


def marker_speeds(n_markers: int, previous: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
    """Each marker's motion between the last two frames.

    Parameters
    ----------
    n_markers : int
        M.
    previous : list of (ids, points)
        As ``predict_centres``'s, the latest first.

    Returns
    -------
    np.ndarray
        (M,) metres per frame, NaN where either frame did not recover the marker.
    """
    out = np.full(n_markers, np.nan)
    if len(previous) < 2:
        return out
    a, b = np.full((n_markers, 3), np.nan), np.full((n_markers, 3), np.nan)
    a[np.asarray(previous[0][0])] = previous[0][1]
    b[np.asarray(previous[1][0])] = previous[1][1]
    return np.linalg.norm(a - b, axis=1)


def track_labels(
    cameras: CameraGroup,
    markers: list,
    predicted: np.ndarray,
    reference: np.ndarray,
    neighbours: np.ndarray,
    *,
    sigma: float,
    marker_edge_m: float,
    params: TrackParams = TrackParams(),
    speeds: np.ndarray | None = None,
) -> list[np.ndarray]:
    """The identities tracking gives each camera's image markers.

    Parameters
    ----------
    cameras : CameraGroup
        C calibrated cameras.
    markers : list
        C ImageMarkers (``centres``, ``colours``, ``links``) or None.
    predicted : np.ndarray
        (M, 3) metres, ``predict_centres`` (NaN: no prediction).
    reference : np.ndarray
        (M, 2) the pattern's reference colours (colour plane).
    neighbours : np.ndarray
        (M, 3) int, the pattern's parametric neighbours (-1 none).
    sigma : float
        The colour model's sigma.
    marker_edge_m : float
        The marker triangle's edge, metres.
    params : TrackParams
    speeds : np.ndarray or None
        (M,) metres per frame, each marker's motion between the last two frames
        (``marker_speeds``; NaN unknown), for ``params.radius_per_speed``; None: unknown.

    Returns
    -------
    list of np.ndarray
        Per camera, (n_c,) int identities (-1 none); empty arrays for missing views.
    """
    predicted = np.asarray(predicted, dtype=np.float64)
    radius = np.full(len(predicted), params.radius_edges * marker_edge_m)
    if params.radius_per_speed > 0 and speeds is not None:
        grown = params.radius_per_speed * np.asarray(speeds, np.float64)
        grown += 0.5 * params.radius_edges * marker_edge_m
        radius = np.fmax(radius, grown)  # NaN speed: the fixed radius
    s2 = 2.0 * (sigma * params.sigma_scale) ** 2
    live = np.flatnonzero(np.isfinite(predicted[:, 0]))
    unpredicted = ~np.isfinite(predicted[:, 0])
    ring = _two_ring(neighbours)
    out = []
    for cam, mk in zip(cameras, markers, strict=True):
        if mk is None or len(mk.centres) == 0:
            out.append(np.zeros(0, dtype=np.int64))
            continue
        centres = np.asarray(mk.centres, dtype=np.float64)
        colours = np.asarray(mk.colours, dtype=np.float64)
        labels = np.full(len(centres), -1, dtype=np.int64)
        # The colour gate first on the pixel pairs (slightly loose: the exact test follows).
        max_d2 = -s2 * np.log(params.colour_gate) * (1 + 1e-6)
        rows, cols, cost = _candidates(
            cam, centres, colours, predicted, live, reference, radius, max_d2
        )
        d2 = ((colours[rows] - reference[cols]) ** 2).sum(axis=1) if len(rows) else np.zeros(0)
        colour_ok = np.exp(-d2 / s2) > params.colour_gate
        rows, cols = rows[colour_ok], cols[colour_ok]
        cost = cost[colour_ok] + d2[colour_ok] / s2
        if len(rows):
            labels = _assign(rows, cols, cost, len(centres), params.ambiguity_margin)
            labels = _unpredicted_rivals(labels, colours, reference, ring, unpredicted, s2)
            labels = _link_check(labels, np.asarray(mk.links, np.int64).reshape(-1, 2), neighbours)
        out.append(labels)
    return out


def _carried(labels: list[np.ndarray]) -> int:
    """Identities labelled in two or more views."""
    seen = np.concatenate([lab[lab >= 0] for lab in labels] or [np.zeros(0, np.int64)])
    return int((np.bincount(seen) >= 2).sum()) if len(seen) else 0


def tracking_failed(result, labels: list[np.ndarray], params: TrackParams = TrackParams()) -> bool:
    """Whether a frame corresponded with tracked labels should be solved on its own instead.

    Parameters
    ----------
    result : FrameResult
        ``correspond_frame``'s with ``tracked=labels``.
    labels : list of np.ndarray
        ``track_labels``'s, per camera.
    params : TrackParams

    Returns
    -------
    bool
        True when its tracking pass kept fewer than ``params.min_kept`` of the identities
        ``labels`` gave two or more views.
    """
    first = result.iterations[0] if result.iterations else None
    if first is None or not first.tracked:
        return False
    carried = _carried(labels)
    return carried > 0 and first.reconstructed < params.min_kept * carried


def search_schedule(
    labels: list[np.ndarray],
    n_previous: int,
    full: tuple[int, ...],
    params: TrackParams = TrackParams(),
) -> tuple[int, ...]:
    """The schedule of the search after the tracking pass.

    Parameters
    ----------
    labels : list of np.ndarray
        ``track_labels``'s, per camera.
    n_previous : int
        Markers the last frame recovered.
    full : tuple of int
        The full schedule (``CorrespondParams.schedule``).
    params : TrackParams

    Returns
    -------
    tuple of int
        ``params.schedule`` when tracking labelled in two or more views at least
        ``params.full_search_below`` of ``n_previous`` identities, else ``full``.
    """
    carried = _carried(labels)
    if n_previous > 0 and carried >= params.full_search_below * n_previous:
        return params.schedule
    return tuple(full)


def merge_labels(forward: list[np.ndarray], backward: list[np.ndarray]) -> list[np.ndarray]:
    """The labels of a frame from its forward result and from tracking it backward.

    The rule for disagreement: the forward labels, which the frame's reprojection, strain
    and visibility tests have accepted, are kept; a backward label is added only on an image
    marker the forward result left unlabelled and only for an identity the forward result
    does not have, and not when it lands on two image markers of a camera.

    Parameters
    ----------
    forward : list of np.ndarray
        Per camera, (n_c,) int identities of the forward result's image markers (-1 none).
    backward : list of np.ndarray
        Per camera, (n_c,) int, ``track_labels``'s from the frames after (-1 none).

    Returns
    -------
    list of np.ndarray
        Per camera, (n_c,) int identities (-1 none), one image marker per identity.
    """
    forward = [np.asarray(fw, np.int64) for fw in forward]
    known = np.unique(np.concatenate([fw[fw >= 0] for fw in forward] or [np.zeros(0, np.int64)]))
    out = []
    for fw, bw in zip(forward, backward, strict=True):
        bw = np.asarray(bw, np.int64).copy()
        bw[(fw >= 0) | np.isin(bw, known)] = -1
        ids, counts = np.unique(bw[bw >= 0], return_counts=True)
        bw[np.isin(bw, ids[counts > 1])] = -1
        out.append(np.where(fw >= 0, fw, bw))
    return out


def backward_gain(result, labels: list[np.ndarray]) -> tuple[int, int]:
    """What tracking a frame backward adds to its forward result.

    Parameters
    ----------
    result : FrameResult
        The frame's forward result.
    labels : list of np.ndarray
        ``track_labels``'s from the frames after it, per camera.

    Returns
    -------
    new : int
        Identities ``labels`` give two or more views that ``result`` did not recover.
    conflicts : int
        Image markers to which ``labels`` and ``result`` give different identities.
    """
    seen = np.concatenate([lab[lab >= 0] for lab in labels] or [np.zeros(0, np.int64)])
    twice = np.flatnonzero(np.bincount(seen) >= 2) if len(seen) else np.zeros(0, np.int64)
    new = int(np.setdiff1d(twice, result.marker_ids).size)
    conflicts = 0
    for fw, bw in zip(forward_labels(result, labels), labels, strict=True):
        conflicts += int(((fw >= 0) & (bw >= 0) & (fw != bw)).sum())
    return new, conflicts


def forward_labels(result, labels: list[np.ndarray]) -> list[np.ndarray]:
    """A result's identities of the detected image markers (its guided ones left out).

    Parameters
    ----------
    result : FrameResult
    labels : list of np.ndarray
        Per camera, an array as long as that camera's detections.

    Returns
    -------
    list of np.ndarray
        Per camera, (n_c,) int identities (-1 none).
    """
    out = []
    for lab, like in zip(result.labels, labels, strict=True):
        n = len(like)
        lab = np.asarray(lab, np.int64)[:n]
        out.append(np.concatenate([lab, np.full(n - len(lab), -1, np.int64)]))
    return out


def _pixel_pairs(tree: cKDTree, points: np.ndarray, bound: np.ndarray):
    """(image marker, point) pairs within each point's own pixel ``bound``: the points
    grouped by bound (a factor 1.5 apart), each group's pairs within its largest bound, then
    each pair against its point's."""
    levels = np.ceil(np.log(bound / bound.min()) / np.log(1.5)).astype(np.int64)
    rows, cols = [], []
    for level in np.unique(levels):
        sel = np.flatnonzero(levels == level)
        pairs = tree.sparse_distance_matrix(
            cKDTree(points[sel]), float(bound[sel].max()), output_type="ndarray"
        )
        keep = pairs["v"] < bound[sel][pairs["j"]]
        rows.append(pairs["i"][keep].astype(np.int64))
        cols.append(sel[pairs["j"][keep]])
    return np.concatenate(rows), np.concatenate(cols)


def _candidates(camera, centres, colours, predicted, ids, reference, radius_m, max_d2):
    """Pairs (image marker, identity) whose eye ray passes within ``radius_m`` (M,) of the
    identity's predicted centre and whose squared colour distance is under ``max_d2``, with
    the geometric cost (ray distance / radius)^2."""
    none = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if len(ids) == 0:
        return none
    depth = camera.depth(predicted[ids])
    ids, depth = ids[depth > 0], depth[depth > 0]
    if len(ids) == 0:
        return none
    # A pixel bound of each identity's pairs (its radius at its depth), then the exact ray
    # distance in metres.
    bound = 1.5 * radius_m[ids] * float(camera.matrix[0, 0]) / depth
    rows, cols = _pixel_pairs(cKDTree(centres), camera.project(predicted[ids]), bound)
    cols = ids[cols]
    fits = ((colours[rows] - reference[cols]) ** 2).sum(axis=1) < max_d2
    rows, cols = rows[fits], cols[fits]
    if len(rows) == 0:
        return none
    near_any = np.unique(rows)  # each image marker's eye ray once
    origins, directions = np.zeros((len(centres), 3)), np.zeros((len(centres), 3))
    origins[near_any], directions[near_any] = camera.rays(centres[near_any])
    r = ray_distance(predicted[cols], origins[rows], directions[rows])
    near = r < radius_m[cols]
    return rows[near], cols[near], (r[near] / radius_m[cols[near]]) ** 2


def _assign(rows, cols, cost, n_image: int, margin: float) -> np.ndarray:
    """Mutual best matches with a margin: pair (i, j) is kept when j is image marker i's
    cheapest identity and i is j's cheapest image marker, and every other candidate of
    either costs at least ``margin`` more (so the kept pairs are one to one)."""
    best_r, second_r = _best_two(rows, cost, n_image)
    best_c, second_c = _best_two(cols, cost, int(cols.max()) + 1)
    mine = (cost == best_r[rows]) & (cost == best_c[cols])
    clear = (second_r[rows] >= cost + margin) & (second_c[cols] >= cost + margin)
    keep = mine & clear
    labels = np.full(n_image, -1, dtype=np.int64)
    labels[rows[keep]] = cols[keep]
    return labels


def _best_two(keys: np.ndarray, cost: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(n,) the least and the second least cost of the pairs with each key (inf if none)."""
    order = np.lexsort((cost, keys))
    k, c = keys[order], cost[order]
    first = np.ones(len(k), dtype=bool)
    first[1:] = k[1:] != k[:-1]
    best = np.full(n, np.inf)
    second = np.full(n, np.inf)
    best[k[first]] = c[first]
    nxt = np.flatnonzero(~first)
    is_second = np.zeros(len(k), dtype=bool)
    is_second[nxt] = first[nxt - 1]
    second[k[is_second]] = c[is_second]
    return best, second


def _two_ring(neighbours: np.ndarray) -> np.ndarray:
    """(M, 12) int: each marker's neighbours and their neighbours (itself excluded; -1
    pads)."""
    m = len(neighbours)
    nb = np.where(neighbours >= 0, neighbours, m)  # m: a padding row
    padded = np.vstack([nb, np.full((1, nb.shape[1]), m)])
    ring = np.concatenate([nb, padded[nb].reshape(m, -1)], axis=1)
    ring = np.where(ring == np.arange(m)[:, None], m, ring)
    ring = np.sort(ring, axis=1)
    dup = np.zeros_like(ring, dtype=bool)
    dup[:, 1:] = ring[:, 1:] == ring[:, :-1]
    ring[dup] = m
    return np.where(ring < m, ring, -1)


def _unpredicted_rivals(labels, colours, reference, ring, unpredicted, s2) -> np.ndarray:
    """Drop labels whose image marker's colour fits a marker near on the cloth (two rings of
    neighbours) that has no prediction clearly better (by 1 in the colour cost) than the
    label's: that marker, hidden in the last frame, may be the one seen now."""
    i = np.flatnonzero(labels >= 0)
    if len(i) == 0:
        return labels
    j = labels[i]
    own = ((colours[i] - reference[j]) ** 2).sum(axis=1) / s2
    rivals = ring[j]  # (n, 12)
    live = (rivals >= 0) & unpredicted[np.maximum(rivals, 0)]
    d = ((colours[i][:, None] - reference[np.maximum(rivals, 0)]) ** 2).sum(axis=2) / s2
    beaten = (live & (d < own[:, None] - 1.0)).any(axis=1)
    out = labels.copy()
    out[i[beaten]] = -1
    return out


def _link_check(labels: np.ndarray, links: np.ndarray, neighbours: np.ndarray) -> np.ndarray:
    """Drop labels whose image links contradict them: a labelled marker with two or more
    labelled image neighbours none of which is its neighbour on the cloth."""
    if len(links) == 0:
        return labels
    a = np.concatenate([links[:, 0], links[:, 1]])
    b = np.concatenate([links[:, 1], links[:, 0]])
    both = (labels[a] >= 0) & (labels[b] >= 0)
    a, b = a[both], b[both]
    agree = (neighbours[labels[a]] == labels[b][:, None]).any(axis=1)
    n = len(labels)
    tested = np.bincount(a, minlength=n)
    agreed = np.bincount(a[agree], minlength=n)
    out = labels.copy()
    out[(tested >= 2) & (agreed == 0)] = -1
    return out
