"""Strain constraints (paper section 4, figure 7).

Cloth strain stays under 20% [Provot 1995], so two markers a and b whose rest distance on the
cloth is r can be no further apart in 3D than ``(1 + max_strain) r``. Two uses follow:

* the *ray-distance exclusion*: if a known 3D marker A lies further than ``(1 + max_strain) r``
  from the eye ray through an unidentified image marker B, then B cannot be any marker j whose
  rest distance to A's marker is r (figure 7);
* *3D strain pruning*: reconstructed points that sit too far from their cloth neighbours are
  mislabelled and discarded.

Known 3D markers also constrain what a camera can see (not in the paper, but true of cloth
printed on one side): a marker is not seen from its back (normal from its known neighbours),
nor through a known marker in front of it.

Rest distances are geodesic in the parametric domain: exact flat distances within a panel (a
tube's period wraps), and shortest paths over a graph of marker centres across seams, which
overestimate the surface distance slightly and so never exclude a true identity.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

from clothcap.camera.model import Camera
from clothcap.pattern.design import Pattern


@dataclass(frozen=True)
class RestDistances:
    """Rest distances on the cloth between marker centres closer than ``limit_m``.

    A CSR table: the pairs of marker ``a`` are ``indices[indptr[a]:indptr[a + 1]]`` at
    ``distances_m[...]``, nearest first; every marker is paired with itself at distance 0.

    Attributes
    ----------
    n_markers : int
        M.
    limit_m : float, metres
        Pairs further apart on the cloth are not stored.
    indptr : (M + 1,) int
        Start of each marker's pairs in ``indices``.
    indices : (p,) int
        The other marker of each pair.
    distances_m : (p,) float, metres
        The rest distance of each pair.
    """

    n_markers: int
    limit_m: float
    indptr: np.ndarray
    indices: np.ndarray
    distances_m: np.ndarray

    @functools.cached_property
    def rows(self) -> np.ndarray:
        """(p,) int, the first marker of each pair."""
        return np.repeat(np.arange(self.n_markers), np.diff(self.indptr))

    def lookup(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Rest distances of marker pairs (a, b), metres; inf where beyond ``limit_m``.

        a, b : (n,) int marker ids
        returns : (n,) float
        """
        a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
        key, dist = self._sorted_pairs
        query = a * self.n_markers + b
        pos = np.minimum(np.searchsorted(key, query), len(key) - 1)
        return np.where(key[pos] == query, dist[pos], np.inf)

    @functools.cached_property
    def _sorted_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        key = self.rows.astype(np.int64) * self.n_markers + self.indices
        order = np.argsort(key)
        return key[order], self.distances_m[order]

    def _pairs_within(self, max_distance_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each unordered pair (a < b) no further apart than ``max_distance_m``, once: (a, b,
        distance), remembered per distance (strain pruning asks for the same one every
        iteration of every frame)."""
        memo = self.__dict__.setdefault("_pairs_memo", {})
        key = float(max_distance_m)
        if key not in memo:
            rows, cols, d = self.rows, self.indices, self.distances_m
            use = np.flatnonzero((rows < cols) & (d <= key))
            memo[key] = (rows[use], cols[use], d[use])
        return memo[key]

    def _subset(self, mask: np.ndarray, limit_m: float) -> RestDistances:
        # Integer gathers: boolean indexing of these long arrays costs several times more.
        entries = np.flatnonzero(mask)
        return RestDistances(
            self.n_markers,
            limit_m,
            np.searchsorted(entries, self.indptr),
            self.indices[entries],
            self.distances_m[entries],
        )

    def restrict(self, keep: np.ndarray, max_distance_m: float | None = None) -> RestDistances:
        """The pairs whose second marker has ``keep`` set (and rest distance <= max_distance_m).

        keep : (M,) bool
        """
        mask = np.asarray(keep, dtype=bool)[self.indices]
        limit = self.limit_m
        if max_distance_m is not None:
            mask &= self.distances_m <= max_distance_m
            limit = min(limit, max_distance_m)
        return self._subset(mask, limit)

    def without_self(self) -> RestDistances:
        """The pairs of distinct markers (each marker's pair with itself removed)."""
        return self._subset(self.rows != self.indices, self.limit_m)

    def nearest(self, k: int) -> RestDistances:
        """The ``k`` nearest pairs of every marker."""
        rank = np.arange(len(self.indices)) - np.repeat(self.indptr[:-1], np.diff(self.indptr))
        return self._subset(rank < k, self.limit_m)


def rest_distances(pattern: Pattern, limit_m: float) -> RestDistances:
    """Rest distances between all marker pairs closer than ``limit_m`` on the cloth.

    Parameters
    ----------
    pattern : Pattern
        The pattern.
    limit_m : float, metres
        The largest distance kept (a few marker edges is enough for the strain tests).

    Returns
    -------
    RestDistances
        Within a panel the exact flat distance (periodic for a tube), across seams the shortest
        path over marker centres (an upper bound of the geodesic).
    """
    if not np.isfinite(limit_m) or limit_m <= 0:
        raise ValueError(f"limit_m must be a positive length in metres, got {limit_m}")
    g = pattern.garment
    m = pattern.n_markers
    pos = pattern.parametric_position
    rows, cols, dist = [], [], []
    for p, period in enumerate(g.panel_period_m):
        ids = np.flatnonzero(g.face_panel == p)
        # boxsize 0 along an axis means that axis does not wrap.
        tree = cKDTree(pos[ids], boxsize=[float(period), 0.0] if period > 0 else None)
        pairs = tree.sparse_distance_matrix(tree, limit_m, output_type="ndarray")
        rows.append(ids[pairs["i"]])
        cols.append(ids[pairs["j"]])
        dist.append(pairs["v"])
    rows, cols, dist = (np.concatenate(x) for x in (rows, cols, dist))
    if len(g.panel_names) > 1:
        rows, cols, dist = _merge_cross_panel(pattern, rows, cols, dist, limit_m)
    order = np.lexsort((dist, rows))
    rows, cols, dist = rows[order], cols[order], dist[order]
    counts = np.bincount(rows, minlength=m)
    indptr = np.concatenate([[0], np.cumsum(counts)])
    return RestDistances(m, float(limit_m), indptr, cols.astype(np.int64), dist.astype(np.float64))


def _merge_cross_panel(pattern, rows, cols, dist, limit_m):
    """Add shortest paths across seams (Dijkstra over marker centres, bounded by ``limit_m``)."""
    g = pattern.garment
    m = pattern.n_markers
    edge = g.marker_edge_m
    # Local edges: same-panel pairs within two marker edges (exact flat distances).
    local = (dist <= 2.0 * edge) & (rows != cols)
    # Seam edges: markers adjacent across a panel boundary, unfolded across their shared edge.
    a = np.repeat(np.arange(m), 3)
    k = np.tile(np.arange(3), m)
    b = pattern.neighbours.reshape(-1)
    cross = (b >= 0) & (g.face_panel[a] != g.face_panel[np.maximum(b, 0)])
    a, k, b = a[cross], k[cross], b[cross]
    centre = g.face_uv.mean(axis=1)
    mid_a = 0.5 * (g.face_uv[a, k] + g.face_uv[a, (k + 1) % 3])
    # The same edge seen from b: b's edge whose neighbour is a.
    kb = np.argmax(pattern.neighbours[b] == a[:, None], axis=1)
    mid_b = 0.5 * (g.face_uv[b, kb] + g.face_uv[b, (kb + 1) % 3])
    w = np.linalg.norm(centre[a] - mid_a, axis=1) + np.linalg.norm(centre[b] - mid_b, axis=1)
    graph = sp.coo_matrix(
        (
            np.concatenate([dist[local], w]),
            (np.concatenate([rows[local], a]), np.concatenate([cols[local], b])),
        ),
        shape=(m, m),
    ).tocsr()
    out_r, out_c, out_d = [rows], [cols], [dist]
    chunk = max(1, 2**22 // m)
    for start in range(0, m, chunk):
        src = np.arange(start, min(m, start + chunk))
        d = dijkstra(graph, directed=False, indices=src, limit=limit_m)
        r, c = np.nonzero(np.isfinite(d))
        cross_pair = g.face_panel[src[r]] != g.face_panel[c]
        out_r.append(src[r[cross_pair]])
        out_c.append(c[cross_pair])
        out_d.append(d[r[cross_pair], c[cross_pair]])
    rows, cols, dist = (np.concatenate(x) for x in (out_r, out_c, out_d))
    return rows, cols, dist


def ray_distance(points: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Shortest distance from points to eye rays (half-lines from the camera centre).

    Parameters
    ----------
    points, origins : (..., 3) float, metres
        Broadcastable.
    directions : (..., 3) float
        Unit vectors.

    Returns
    -------
    (...) float, metres
        The distances.
    """
    v = np.asarray(points, dtype=np.float64) - origins
    t = np.maximum(np.einsum("...i,...i->...", v, directions), 0.0)
    w = v - t[..., None] * directions
    return np.sqrt(np.einsum("...i,...i->...", w, w))


def exclude_candidates(
    known: RestDistances,
    points: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    candidates: np.ndarray,
    max_strain: float = 0.2,
    tolerance_m: float = 0.0,
) -> np.ndarray:
    """The ray-distance test of figure 7 for candidate identities of image markers.

    Candidate j of image marker B is excluded when some known marker a within ``known``'s
    rest-distance limit of j lies further from B's eye ray than
    ``(1 + max_strain) * rest(a, j) + tolerance_m``.

    Parameters
    ----------
    known : RestDistances
        Restricted to known markers (``RestDistances.restrict``).
    points : (M, 3) float, metres
        The known markers' 3D positions (others unused).
    origins, directions : (p, 3) float
        The eye ray of each candidate pair's image marker (metres; unit vectors).
    candidates : (p,) int
        The candidate identity j of each pair.
    max_strain : float
        Largest strain allowed, >= 0.
    tolerance_m : float, metres
        Added to the allowed distance, >= 0.

    Returns
    -------
    (p,) bool
        True where the strain constraint is violated (s_ij = 0).
    """
    candidates = np.asarray(candidates, dtype=np.int64)
    if max_strain < 0 or tolerance_m < 0:
        raise ValueError("max_strain and tolerance_m must be non-negative")
    start = known.indptr[candidates]
    count = known.indptr[candidates + 1] - start
    pair = np.repeat(np.arange(len(candidates)), count)
    # Entry index of each expanded (pair, known marker) row: start + running offset.
    offset = np.arange(len(pair)) - np.repeat(np.cumsum(count) - count, count)
    entry = np.repeat(start, count) + offset
    a = known.indices[entry]
    d_ray = ray_distance(points[a], origins[pair], directions[pair])
    violated = d_ray > (1.0 + max_strain) * known.distances_m[entry] + tolerance_m
    return np.bincount(pair[violated], minlength=len(candidates)) > 0


def surviving_fraction(
    known: RestDistances,
    points: np.ndarray,
    origins: np.ndarray,
    directions: np.ndarray,
    max_strain: float = 0.2,
    tolerance_m: float = 0.0,
) -> np.ndarray:
    """Fraction of all M identities the ray-distance test leaves for each of s eye rays.

    The strain cue's information is ``-log2`` of this fraction (paper section 4).

    Parameters
    ----------
    known : RestDistances
        Restricted to known markers (a few nearest per marker suffice).
    points : (M, 3) float, metres
        The known markers' 3D positions (others unused).
    origins, directions : (s, 3) float
        Eye rays of unidentified image markers (metres; unit vectors).
    max_strain : float
        Largest strain allowed.
    tolerance_m : float, metres
        Added to the allowed distance.

    Returns
    -------
    (s,) float in [0, 1]
        The fractions.
    """
    origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
    directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    limit = (1.0 + max_strain) * known.distances_m + tolerance_m
    # (s, k) squared ray distances of the k distinct known markers by matrix products,
    # |v|^2 - max(v.d, 0)^2 with v = A - o, then gathered to the (s, p) pairs.
    ids, slot = np.unique(known.indices, return_inverse=True)
    a = points[ids]
    v2 = (a * a).sum(axis=1)[None] - 2.0 * origins @ a.T + (origins * origins).sum(axis=1)[:, None]
    t = directions @ a.T - (origins * directions).sum(axis=1)[:, None]
    d2 = v2 - np.maximum(t, 0.0) ** 2
    violated = d2[:, slot] > limit[None] ** 2
    # An identity is excluded when any of its pairs (one CSR row) is violated.
    starts = known.indptr[:-1][np.diff(known.indptr) > 0]
    if len(starts) == 0:
        return np.ones(len(origins))
    excluded = np.logical_or.reduceat(violated, starts, axis=1).sum(axis=1)
    return 1.0 - excluded / known.n_markers


def strain_prune(
    rest: RestDistances,
    marker_ids: np.ndarray,
    points: np.ndarray,
    radius_m: float,
    max_strain: float = 0.2,
    tolerance_m: float = 0.0,
    max_rounds: int = 20,
) -> np.ndarray:
    """Discard reconstructed points whose distances to cloth neighbours imply strain.

    A pair of reconstructed markers within ``radius_m`` of each other on the cloth violates
    the constraint when their 3D distance exceeds ``(1 + max_strain) * rest + tolerance_m``.
    Each round removes, for every violating pair, the end whose fraction of violated pairs is
    larger (both on a tie), until no violation is left.

    Parameters
    ----------
    rest : RestDistances
        With ``limit_m >= radius_m``.
    marker_ids : (r,) int
        Identities of the reconstructed points (unique).
    points : (r, 3) float, metres
        The reconstructed points.
    radius_m : float, metres
        Pairs closer than this on the cloth are tested.
    max_strain : float
        Largest strain allowed.
    tolerance_m : float, metres
        Added to the allowed distance.
    max_rounds : int
        At most this many rounds of removal.

    Returns
    -------
    (r,) bool
        True for points kept.
    """
    marker_ids = np.asarray(marker_ids, dtype=np.int64)
    points = np.asarray(points, dtype=np.float64)
    if points.shape != (len(marker_ids), 3):
        raise ValueError("points must be (r, 3) with one row per marker id")
    if radius_m > rest.limit_m:
        raise ValueError(f"radius_m {radius_m} exceeds the rest table's limit {rest.limit_m}")
    slot = np.full(rest.n_markers, -1)
    slot[marker_ids] = np.arange(len(marker_ids))
    pair_a, pair_b, d = rest._pairs_within(radius_m)
    i, j = slot[pair_a], slot[pair_b]
    use = np.flatnonzero((i >= 0) & (j >= 0))
    i, j, d = i[use], j[use], d[use]
    bad = np.linalg.norm(points[i] - points[j], axis=1) > (1.0 + max_strain) * d + tolerance_m
    keep = np.ones(len(marker_ids), dtype=bool)
    for _ in range(max_rounds):
        live = keep[i] & keep[j]
        viol = live & bad
        if not viol.any():
            break
        tested = np.bincount(i[live], minlength=len(keep)) + np.bincount(
            j[live], minlength=len(keep)
        )
        nviol = np.bincount(i[viol], minlength=len(keep)) + np.bincount(
            j[viol], minlength=len(keep)
        )
        frac = nviol / np.maximum(tested, 1)
        fi, fj = frac[i[viol]], frac[j[viol]]
        keep[i[viol][fi >= fj]] = False
        keep[j[viol][fj >= fi]] = False
    return keep


def _local_affine(pattern: Pattern, known: RestDistances, points: np.ndarray, residual=False):
    """Least-squares affine maps ``X_a = X_0 + J (u_a - u_j)`` from each marker's known
    same-panel neighbours: (X_0 (M, 3), J^T (M, 2, 3), ok (M,) bool)."""
    g = pattern.garment
    m = pattern.n_markers
    rows, a = known.rows, known.indices
    same = np.flatnonzero(g.face_panel[rows] == g.face_panel[a])
    rows, a = rows[same], a[same]
    pos = pattern.parametric_position
    du = pos[a] - pos[rows]
    period = g.panel_period_m[g.face_panel[rows]]
    wrap = np.flatnonzero(period > 0)
    du[wrap, 0] -= period[wrap] * np.round(du[wrap, 0] / period[wrap])
    x = points[a]

    def total(w):
        return np.bincount(rows, weights=w, minlength=m)

    n = total(np.ones(len(rows)))
    mu = np.stack([total(du[:, k]) for k in range(2)], 1) / np.maximum(n, 1)[:, None]
    mx = np.stack([total(x[:, k]) for k in range(3)], 1) / np.maximum(n, 1)[:, None]
    dc = du - mu[rows]
    xc = x - mx[rows]
    suu = np.stack(
        [total(dc[:, 0] * dc[:, 0]), total(dc[:, 0] * dc[:, 1]), total(dc[:, 1] * dc[:, 1])], 1
    )
    sux = np.stack(
        [np.stack([total(dc[:, k] * xc[:, q]) for q in range(3)], 1) for k in range(2)], 1
    )  # (M, 2, 3)
    det = suu[:, 0] * suu[:, 2] - suu[:, 1] ** 2
    edge2 = g.marker_edge_m**2
    ok = (n >= 3) & (det > (0.05 * edge2 * np.maximum(n, 1)) ** 2)
    inv = np.stack([suu[:, 2], -suu[:, 1], -suu[:, 1], suu[:, 0]], 1).reshape(-1, 2, 2)
    jt = inv @ sux / np.where(ok, det, 1.0)[:, None, None]  # rows: dX/du, dX/dv
    # mean X_a = X_0 + J mean(u_a - u_j)
    x0 = mx - np.einsum("mk,mkq->mq", mu, jt)
    if residual:
        r2 = ((x - x0[rows] - np.einsum("pk,pkq->pq", du, jt[rows])) ** 2).sum(axis=1)
        return x0, jt, ok, np.sqrt(total(r2) / np.maximum(n - 3, 1))
    return x0, jt, ok


def marker_normals(pattern: Pattern, known: RestDistances, points: np.ndarray) -> np.ndarray:
    """Printed-side normals of markers, estimated from the known markers near them.

    For each marker j, the known markers a of ``known``'s row j on j's own panel give a
    least-squares affine map from the parametric domain to 3D, ``X_a = X_0 + J (u_a - u_j)``;
    the normal is ``J_u x J_v``, which points to the printed side (markers are counter-clockwise
    in their panel). A tube's period wraps.

    Parameters
    ----------
    pattern : Pattern
        The pattern.
    known : RestDistances
        Restricted to known markers (``RestDistances.restrict``).
    points : (M, 3) float, metres
        Positions of the known markers.

    Returns
    -------
    (M, 3) float
        Unit normals; NaN where fewer than three non-collinear known markers are near.
    """
    _, jt, ok = _local_affine(pattern, known, points)
    normal = np.cross(jt[:, 0], jt[:, 1])
    length = np.linalg.norm(normal, axis=1)
    ok &= length > 0
    out = np.full((pattern.n_markers, 3), np.nan)
    out[ok] = normal[ok] / length[ok, None]
    return out


def predicted_centres(pattern: Pattern, known: RestDistances, points: np.ndarray) -> np.ndarray:
    """Where each marker should be in 3D, from the known markers near it on the cloth.

    The offset ``X_0`` of the same local affine map as ``marker_normals`` (parametric domain
    to 3D, fitted to the known markers of ``known``'s row j on j's panel).

    Parameters
    ----------
    pattern : Pattern
        The pattern.
    known : RestDistances
        Restricted to known markers (a few nearest per marker).
    points : (M, 3) float, metres
        Positions of the known markers.

    Returns
    -------
    (M, 3) float, metres
        The predicted centres; NaN where fewer than three non-collinear known markers are near.
    """
    x0, _, ok = _local_affine(pattern, known, points)
    return np.where(ok[:, None], x0, np.nan)


def prediction_spread(pattern: Pattern, known: RestDistances, points: np.ndarray) -> np.ndarray:
    """How well the local affine map of ``predicted_centres`` fits the known markers it is
    fitted to: the root-mean-square residual of their positions, metres.

    Parameters
    ----------
    pattern : Pattern
        The pattern.
    known : RestDistances
        Restricted to known markers (a few nearest per marker).
    points : (M, 3) float, metres
        Positions of the known markers.

    Returns
    -------
    (M,) float, metres
        The residual (divided by the fit's n - 3 degrees of freedom); NaN where
        ``predicted_centres`` is.
    """
    _, _, ok, spread = _local_affine(pattern, known, points, residual=True)
    return np.where(ok, spread, np.nan)


def back_facing(normals: np.ndarray, directions: np.ndarray, min_cos: float = 0.2) -> np.ndarray:
    """Eye rays that would see a marker's unprinted back.

    Parameters
    ----------
    normals : (p, 3) float
        Printed-side unit normals (NaN: unknown, never back-facing).
    directions : (p, 3) float
        Unit eye-ray directions (camera towards the marker).
    min_cos : float
        The ray must meet the back at more than ``arcsin(min_cos)`` past grazing, so that noisy
        normals do not exclude markers seen edge-on.

    Returns
    -------
    (p,) bool
        True where the ray sees the back.
    """
    cos = np.einsum("ij,ij->i", np.asarray(normals, dtype=np.float64), directions)
    return np.nan_to_num(cos, nan=-1.0) > min_cos


def occluded(
    camera: Camera,
    rest: RestDistances,
    marker_ids: np.ndarray,
    points: np.ndarray,
    pixels: np.ndarray,
    front_ids: np.ndarray,
    front_points: np.ndarray,
    marker_edge_m: float,
    depth_margin_m: float,
) -> np.ndarray:
    """Observations of reconstructed markers that a known marker in front hides.

    Observation q (marker ``marker_ids[q]`` at ``points[q]``, seen at ``pixels[q]``) is hidden
    when a known marker that is not its cloth neighbour (beyond ``rest.limit_m``) projects
    within its own triangle's inradius (edge / (2 sqrt 3)) of the pixel and lies more than
    ``depth_margin_m`` nearer the camera: the camera sees that marker there instead.

    Parameters
    ----------
    camera : Camera
        The camera of the observations.
    rest : RestDistances
        Rest distances; pairs in it are cloth neighbours.
    marker_ids : (q,) int
        Identities of the observed markers.
    points : (q, 3) float, metres
        Their reconstructed positions.
    pixels : (q, 2) float, pixels
        Where they are seen.
    front_ids : (k,) int
        The known markers.
    front_points : (k, 3) float, metres
        Their positions.
    marker_edge_m : float, metres
        The pattern's triangle edge.
    depth_margin_m : float, metres
        How much nearer the camera a hiding marker must be.

    Returns
    -------
    (q,) bool
        True for hidden observations.
    """
    marker_ids = np.asarray(marker_ids, dtype=np.int64)
    out = np.zeros(len(marker_ids), dtype=bool)
    if len(marker_ids) == 0 or len(front_ids) == 0:
        return out
    depth = camera.depth(points)
    f_depth = camera.depth(front_points)
    ahead = f_depth > 0
    front_ids, front_points, f_depth = front_ids[ahead], front_points[ahead], f_depth[ahead]
    proj = camera.project(front_points)
    radius = marker_edge_m / (2.0 * np.sqrt(3.0)) * camera.matrix[0, 0] / f_depth
    pairs = cKDTree(np.asarray(pixels, dtype=np.float64)).sparse_distance_matrix(
        cKDTree(proj), float(radius.max()), output_type="ndarray"
    )
    q, k, d = pairs["i"], pairs["j"], pairs["v"]
    hit = (d < radius[k]) & (f_depth[k] < depth[q] - depth_margin_m)
    q, k = q[hit], k[hit]
    far = np.isinf(rest.lookup(marker_ids[q], front_ids[k]))
    out[q[far]] = True
    return out
