"""Hole filling (paper section 5.2, figures 9 and 10).

For each hole in each frame the missing region plus a ring of two triangles around it is cut
out; the ring's known points are the constraints. Every hole is first filled linearly (the
ring is triangulated across the gap in the garment's flat layout and missing points placed by
barycentric coordinates); then MeshIK replaces the linear fill, with examples of the same
region taken from the frames that observed most of the missing section, plus the garment's
rest pose (or from an explicit basis of example poses, the paper's 27 extreme poses).
Further MeshIK passes over the whole sequence replace the linearly filled parts of the
examples, as the paper iterates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError

from clothcap.errors import ClothcapError
from clothcap.mesh.facegraph import face_tree
from clothcap.mesh.meshik import MeshIK, polar_decomposition
from clothcap.mesh.meshing import vertex_adjacency
from clothcap.pattern.garment import Garment
from clothcap.progress import Progress, advance, start_phase

__all__ = [
    "FILL_LINEAR",
    "FILL_MESHIK",
    "FILL_NONE",
    "HoleRegion",
    "fill_sequence",
    "find_holes",
    "flat_layout",
    "kabsch",
    "linear_fill",
    "meshik_fill",
]

#: ``filled_by`` codes: observed (or skipped), filled linearly, filled by MeshIK.
FILL_NONE, FILL_LINEAR, FILL_MESHIK = 0, 1, 2


@dataclass(frozen=True)
class HoleRegion:
    """One hole of one frame, cut out with its ring.

    Attributes
    ----------
    vertices : (r,) int
        The region's vertex ids (hole and ring), sorted.
    hole : (h,) int
        The missing vertex ids.
    ring : (c,) int
        The known vertex ids around the hole (the MeshIK constraints).
    faces : (f,) int
        Ids of the garment triangles with all corners in the region.
    """

    vertices: np.ndarray
    hole: np.ndarray
    ring: np.ndarray
    faces: np.ndarray


def find_holes(faces: np.ndarray, observed: np.ndarray, *, ring: int = 2) -> list[HoleRegion]:
    """The holes of one frame, each grown by ``ring`` rings of vertices.

    Parameters
    ----------
    faces : (m, 3) int
        The garment's triangles.
    observed : (n,) bool
        Vertices the frame observed.
    ring : int
        Rings of known vertices kept around a hole as constraints (the paper: 2), >= 1.

    Returns
    -------
    list of HoleRegion
        Holes whose grown regions do not touch (touching ones are merged); empty when every
        vertex is observed.
    """
    faces = np.asarray(faces)
    observed = np.asarray(observed, dtype=bool)
    n = len(observed)
    if ring < 1:
        raise ValueError("ring must be >= 1")
    missing = ~observed
    if not missing.any():
        return []
    adj = vertex_adjacency(faces, n)
    grown = missing.copy()
    for _ in range(ring):
        grown |= (adj @ grown.astype(np.float64)) > 0
    idx = np.flatnonzero(grown)
    _, label = connected_components(adj[idx][:, idx], directed=False)
    in_region = np.full(n, -1)
    in_region[idx] = label
    corner_label = in_region[faces]
    face_label = np.where((corner_label == corner_label[:, :1]).all(axis=1), corner_label[:, 0], -1)
    regions = []
    for lab in range(int(label.max()) + 1):
        verts = idx[label == lab]
        regions.append(
            HoleRegion(
                vertices=verts,
                hole=verts[missing[verts]],
                ring=verts[observed[verts]],
                faces=np.flatnonzero(face_label == lab),
            )
        )
    return regions


def flat_layout(garment: Garment, face_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unfold a patch of the garment into the plane.

    Triangles are laid out breadth-first from the patch's first triangle, each placed rigidly
    on the edge it shares with its parent in the garment's flat panel layout (``face_uv``), so
    the patch unfolds across a tube's wrap and across seams. A patch that wraps all the way
    round a tube is cut where the unfolding meets itself.

    Parameters
    ----------
    garment : Garment
        The garment (``faces``, ``face_uv``).
    face_ids : (f,) int
        The patch's triangles (connected).

    Returns
    -------
    vertex_ids : (r,) int
        The patch's vertices, sorted.
    positions : (r, 2) float, metres
        Their flat positions.
    """
    face_ids = np.asarray(face_ids)
    faces = garment.faces[face_ids]
    uv = garment.face_uv[face_ids]
    _, depth, parent = face_tree(faces)
    placed = uv.copy()
    for level in range(1, int(depth.max()) + 1):
        at = np.flatnonzero(depth == level)
        par = parent[at]
        # Corners of each child shared with its parent, and where the parent placed them.
        same = faces[at][:, :, None] == faces[par][:, None, :]  # (a, 3 child, 3 parent)
        shared = same.any(axis=2)
        order = np.argsort(~shared, axis=1, kind="stable")[:, :2]  # two shared child corners
        pidx = np.argmax(same, axis=2)
        rows_a = np.arange(len(at))[:, None]
        src = uv[at][rows_a, order]  # (a, 2, 2), child's own layout
        dst = placed[par][rows_a, pidx[rows_a, order]]  # (a, 2, 2), parent's placement
        ds, dd = src[:, 1] - src[:, 0], dst[:, 1] - dst[:, 0]
        ang = np.arctan2(dd[:, 1], dd[:, 0]) - np.arctan2(ds[:, 1], ds[:, 0])
        c, s = np.cos(ang), np.sin(ang)
        rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (a, 2, 2)
        local = uv[at] - src[:, :1]
        placed[at] = dst[:, :1] + np.einsum("aij,akj->aki", rot, local)
    # Each vertex takes its position from the first-placed triangle that has it.
    corner_vid = faces.ravel()
    corner_depth = np.repeat(depth, 3)
    order = np.lexsort((corner_depth, corner_vid))
    vids, first = np.unique(corner_vid[order], return_index=True)
    return vids, placed.reshape(-1, 2)[order[first]]


def linear_fill(garment: Garment, vertices: np.ndarray, region: HoleRegion) -> np.ndarray:
    """The paper's naive fill: triangulate the ring across the gap, place hole points by
    barycentric coordinates.

    The ring is triangulated (Delaunay) in the region's flat layout; a hole point outside the
    ring's hull (a hole on the garment's edge) extrapolates from the triangle it is least
    outside of.

    Parameters
    ----------
    garment : Garment
        The garment.
    vertices : (n, 3) float, metres
        One frame (hole vertices may be NaN).
    region : HoleRegion
        With at least 3 ring vertices (fewer, or a ring on a line, fill with the ring's mean).

    Returns
    -------
    (h, 3) float, metres
        Positions for ``region.hole``.
    """
    vids, uv = flat_layout(garment, region.faces)
    local = np.full(garment.n_vertices, -1)
    local[vids] = np.arange(len(vids))
    ring_uv, hole_uv = uv[local[region.ring]], uv[local[region.hole]]
    ring_xyz = vertices[region.ring]
    try:
        tri = Delaunay(ring_uv)
    except (QhullError, ValueError):
        # Fewer than three ring points, or all on a line: nothing to triangulate.
        return np.repeat(ring_xyz.mean(axis=0, keepdims=True), len(region.hole), axis=0)
    # Barycentric coordinates of every hole point in every ring triangle, by hand: SciPy's
    # find_simplex spends 0.1-2 s per triangulation of these lattice points (its lazily built
    # per-simplex transforms), this takes well under a millisecond.
    corners = ring_uv[tri.simplices]  # (s, 3, 2)
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    flat = np.abs(det) <= 1e-9 * np.max(np.abs(det), initial=0.0)
    det = np.where(flat, 1.0, det)
    d = hole_uv[:, None, :] - corners[None, :, 0, :]  # (h, s, 2)
    b1 = (d[..., 0] * e2[:, 1] - d[..., 1] * e2[:, 0]) / det
    b2 = (e1[:, 0] * d[..., 1] - e1[:, 1] * d[..., 0]) / det
    b = np.stack([1 - b1 - b2, b1, b2], axis=-1)  # (h, s, 3)
    # The triangle holding the point (least negative coordinate); outside the ring's hull,
    # the nearest one, extrapolating linearly.
    inside = np.where(flat[None], -np.inf, b.min(axis=-1))
    simplex = np.argmax(inside, axis=1)
    bary = b[np.arange(len(hole_uv)), simplex]
    return np.einsum("hk,hkd->hd", bary, ring_xyz[tri.simplices[simplex]])


def kabsch(source: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rigid transforms best aligning point sets (least squares), batched.

    Parameters
    ----------
    source, target : (..., p, 3) float
        Corresponding points.

    Returns
    -------
    rotations : (..., 3, 3) float
        Proper rotations R.
    translations : (..., 3) float
        Translations t, in the points' units, with ``target ~ source @ R.T + t``.
    """
    src_c = source.mean(axis=-2, keepdims=True)
    tgt_c = target.mean(axis=-2, keepdims=True)
    cov = np.swapaxes(source - src_c, -1, -2) @ (target - tgt_c)  # (..., 3, 3)
    u, _, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)))
    vt[..., 2, :] *= d[..., None]
    rot = np.swapaxes(vt, -1, -2) @ np.swapaxes(u, -1, -2)
    trans = tgt_c[..., 0, :] - np.einsum("...ij,...j->...i", rot, src_c[..., 0, :])
    return rot, trans


def meshik_fill(
    garment: Garment,
    vertices: np.ndarray,
    region: HoleRegion,
    examples: np.ndarray,
    example_polar: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Fill a hole with MeshIK over example poses of its region.

    Each example is first rigidly aligned (Kabsch) to this frame's ring: examples from other
    frames differ by the cloth's rigid motion, which MeshIK's log-space blend could only
    reach by over- or under-weighting rotations.

    Parameters
    ----------
    garment : Garment
        The garment (connectivity and rest layout).
    vertices : (n, 3) float, metres
        One frame (ring vertices known).
    region : HoleRegion
        With at least one ring vertex.
    examples : (k, r, 3) float, metres
        Complete poses of ``region.vertices``.
    example_polar : (rotations, stretches), each (k, f, 3, 3) float, optional
        The examples' deformation gradients on ``region.faces`` relative to the garment's rest
        layout, polar-decomposed, to reuse.

    Returns
    -------
    positions : (h, 3) float, metres
        Positions for ``region.hole``.
    weights : (k,) float
        The examples' weights.
    """
    local = np.full(len(garment.rest_vertices), -1)
    local[region.vertices] = np.arange(len(region.vertices))
    ring_l = local[region.ring]
    target = vertices[region.ring]
    if len(region.ring) >= 3:
        rot, trans = kabsch(
            examples[:, ring_l], np.broadcast_to(target, (len(examples),) + target.shape)
        )
        examples = examples @ np.swapaxes(rot, -1, -2) + trans[:, None, :]
        if example_polar is not None:
            # A rigid motion turns the rotation factors and leaves the stretches alone.
            example_polar = (rot[:, None] @ example_polar[0], example_polar[1])
    else:
        examples = examples - examples[:, ring_l].mean(axis=1, keepdims=True) + target.mean(axis=0)
    ik = MeshIK(
        garment.rest_vertices[region.vertices],
        local[garment.faces[region.faces]],
        examples,
        example_polar=example_polar,
    )
    solved, weights = ik.solve(ring_l, target)
    return solved[local[region.hole]], weights


def _pick_examples(
    observed: np.ndarray,
    complete: np.ndarray,
    region: HoleRegion,
    frame: int,
    n_examples: int,
    times: np.ndarray,
) -> np.ndarray:
    """Frames (not ``frame``) with the highest fraction of the missing section (``region.hole``)
    observed, nearest in time first among ties; only frames whose region is complete (filled)
    qualify.

    Frames that observed none of the hole are left out (they only hold fills of it, the paper's
    "downweight the linear data"), unless no frame observed any of it: then the frames with
    the most of the whole region observed.
    """
    complete = complete[:, region.vertices].all(axis=1)
    complete[frame] = False
    fraction = observed[:, region.hole].mean(axis=1)
    if not (complete & (fraction > 0)).any():
        fraction = observed[:, region.vertices].mean(axis=1)
    cand = np.flatnonzero(complete & (fraction > 0))
    order = np.lexsort((np.abs(times[cand] - times[frame]), -fraction[cand]))
    return cand[order[:n_examples]]


def _fill_empty_frame(
    garment: Garment,
    state: np.ndarray,
    valid: np.ndarray,
    frame: int,
    basis: np.ndarray | None,
    times: np.ndarray,
) -> np.ndarray | None:
    """A frame with nothing observed, filled entirely from examples.

    With observed frames around it, MeshIK blends the nearest earlier and later frames with
    weights by time (non-linear in rotations), placed at the centroid of their linear
    interpolation; with an explicit basis only, the basis's mean pose. None when there
    is neither.
    """
    t = times[frame]
    before = np.flatnonzero(valid & (times < t))
    after = np.flatnonzero(valid & (times > t))
    sides = [before[np.argmax(times[before])]] if len(before) else []
    sides += [after[np.argmin(times[after])]] if len(after) else []
    faces = garment.faces
    if sides:
        examples = state[sides]
        if len(sides) == 2:
            alpha = (t - times[sides[0]]) / (times[sides[1]] - times[sides[0]])
            weights = np.array([1 - alpha, alpha])
        else:
            weights = np.ones(1)
        target = np.tensordot(weights, examples, axes=1)
    elif basis is not None:
        examples, weights = basis, np.full(len(basis), 1.0 / len(basis))
        target = basis.mean(axis=0)
    else:
        return None
    ik = MeshIK(garment.rest_vertices, faces, examples)
    anchor = np.array([0])
    solved, _ = ik.solve(anchor, target[anchor], weights0=weights, optimise_weights=False)
    # The blended gradients fix the orientation; only the position is free.
    return solved + (target.mean(axis=0) - solved.mean(axis=0))


def _fill_never_observed(
    garment: Garment, state: np.ndarray, filled_by: np.ndarray, observed: np.ndarray, ring: int
) -> None:
    """Fill again, in place, the vertices that no frame observed, with the rest pose as the
    only example: the sequence's frames hold nothing but fills of them.

    The constraints are the ring around them in each frame (observed, or filled from frames
    that saw it). Each frame's ring is turned onto the rest pose (Kabsch), solved there with
    one factored system per region, and turned back: the same as aligning the example to it.
    """
    valid = observed.any(axis=1)
    never = ~observed[valid].any(axis=0)
    if not valid.any() or not never.any():
        return
    rest = garment.rest_vertices
    local = np.full(len(rest), -1)
    for region in find_holes(garment.faces, ~never, ring=ring):
        if len(region.ring) == 0:
            continue
        local[region.vertices] = np.arange(len(region.vertices))
        ik = MeshIK(
            rest[region.vertices], local[garment.faces[region.faces]], rest[None, region.vertices]
        )
        system = ik.constrain(local[region.ring])
        frames = np.flatnonzero(valid)
        target = state[frames][:, region.ring]  # (t, c, 3)
        source = np.broadcast_to(rest[region.ring], target.shape)
        if len(region.ring) >= 3:
            rot, trans = kabsch(target, source)  # each frame's ring onto the rest pose
        else:
            rot = np.broadcast_to(np.eye(3), (len(frames), 3, 3))
            trans = source.mean(axis=1) - target.mean(axis=1)
        for i, t in enumerate(frames):
            solved, _ = system.solve(target[i] @ rot[i].T + trans[i])
            hole = (solved[local[region.hole]] - trans[i]) @ rot[i]
            if np.isfinite(hole).all():
                state[t, region.hole] = hole
                filled_by[t, region.hole] = FILL_MESHIK


def fill_sequence(
    garment: Garment,
    vertices: np.ndarray,
    observed: np.ndarray,
    *,
    basis: np.ndarray | None = None,
    ring: int = 2,
    n_examples: int = 8,
    meshik_passes: int = 2,
    progress: Progress | None = None,
    frame_times: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fill every hole of a mesh sequence: linearly, then by MeshIK passes.

    Parameters
    ----------
    garment : Garment
        Connectivity and rest layout.
    vertices : (T, n, 3) float, metres
        NaN where not observed.
    observed : (T, n) bool
        Vertices each frame observed.
    basis : (k, n, 3) float, metres, optional
        Complete example poses; without it the examples are the sequence's own frames with the
        most of each hole observed, and the rest pose.
    ring : int
        Rings of known vertices around a hole used as constraints.
    n_examples : int
        Examples per hole taken from the sequence (the rest pose is one more).
    meshik_passes : int
        Passes over the sequence (each uses the previous pass's fills).
    progress : Progress, optional
        Told of each frame of each phase (``mesh: linear fill``, ``mesh: MeshIK pass 1``,
        ...; ``clothcap.progress``).
    frame_times : (T,) float, optional
        Distinct times of the frames (default 0 .. T-1); examples are ranked nearest in time,
        an empty frame blends the valid frames nearest before and after it in time (lets a
        window of a sequence carry extra example frames).

    Returns
    -------
    filled : (T, n, 3) float, metres
        NaN in skipped frames.
    filled_by : (T, n) uint8
        FILL_NONE / FILL_LINEAR / FILL_MESHIK codes.
    skipped : (s,) int
        Indices of the frames that could not be filled.

    Raises
    ------
    ClothcapError
        When ``basis`` is not (k, n, 3) complete poses.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    observed = np.asarray(observed, dtype=bool)
    t_count, n = observed.shape if observed.ndim == 2 else (0, 0)
    if observed.ndim != 2 or vertices.shape != (t_count, n, 3) or n != garment.n_vertices:
        raise ValueError(
            f"vertices must be (T, {garment.n_vertices}, 3) and observed (T, {garment.n_vertices})"
        )
    if basis is not None:
        basis = np.asarray(basis, dtype=np.float64)
        if basis.ndim != 3 or basis.shape[1:] != (n, 3) or len(basis) == 0:
            raise ClothcapError(f"example basis must be (k, {n}, 3) poses, got {basis.shape}")
        if not np.isfinite(basis).all():
            raise ClothcapError("example basis poses must be complete (no NaN)")
    times = np.arange(t_count, dtype=np.float64) if frame_times is None else frame_times
    times = np.asarray(times, dtype=np.float64)
    if times.shape != (t_count,) or len(np.unique(times)) != t_count:
        raise ValueError(f"frame_times must be ({t_count},) distinct times")
    state = np.where(observed[..., None], vertices, np.nan)
    filled_by = np.zeros((t_count, n), dtype=np.uint8)
    valid = observed.any(axis=1)
    regions = [
        find_holes(garment.faces, observed[t], ring=ring) if valid[t] else []
        for t in range(t_count)
    ]

    start_phase(progress, t_count, "mesh: linear fill")
    for t in range(t_count):
        for region in regions[t]:
            if len(region.ring):
                state[t, region.hole] = linear_fill(garment, state[t], region)
                filled_by[t, region.hole] = FILL_LINEAR
        advance(progress)

    # A complete basis needs no refinement: one pass.
    passes = min(meshik_passes, 1) if basis is not None else meshik_passes
    used: dict[tuple[int, int], np.ndarray] = {}
    rest_ik = MeshIK(garment.rest_vertices, garment.faces, garment.rest_vertices[None])
    rest_polar = polar_decomposition(rest_ik.deformation_gradients(garment.rest_vertices))
    for p in range(passes):
        source = state.copy()
        complete = np.isfinite(source).all(axis=2)
        polar: dict[int, tuple[np.ndarray, np.ndarray]] = {}

        def frame_polar(frames, faces, source=source, polar=polar):
            """Whole frames' deformation gradients, split once per pass and frame, and the
            rest pose's last."""
            for f in frames:
                if int(f) not in polar:
                    polar[int(f)] = polar_decomposition(rest_ik.deformation_gradients(source[f]))
            return tuple(
                np.stack([polar[int(f)][i][faces] for f in frames] + [rest_polar[i][faces]])
                for i in (0, 1)
            )

        start_phase(progress, t_count, f"mesh: MeshIK pass {p + 1}")
        for t in range(t_count):
            for r, region in enumerate(regions[t]):
                if len(region.ring) == 0:
                    continue
                if basis is not None:
                    examples, split = basis[:, region.vertices], None
                else:
                    frames = _pick_examples(observed, complete, region, t, n_examples, times)
                    # The rest pose joins the sequence's frames: the one complete example
                    # with no fill in it, for the parts of the region no frame observed
                    # (and the only one when no frame qualifies).
                    examples = np.concatenate(
                        [
                            source[frames][:, region.vertices],
                            garment.rest_vertices[None, region.vertices],
                        ]
                    )
                    # Examples unchanged since the last pass: the same fill again, skip it.
                    last = used.get((t, r))
                    if (
                        last is not None
                        and last.shape == examples.shape
                        and np.array_equal(last, examples)
                    ):
                        continue
                    used[(t, r)] = examples
                    split = frame_polar(frames, region.faces)
                hole, _ = meshik_fill(garment, source[t], region, examples, split)
                if np.isfinite(hole).all():
                    state[t, region.hole] = hole
                    filled_by[t, region.hole] = FILL_MESHIK
            advance(progress)

    if basis is None and passes > 0:
        _fill_never_observed(garment, state, filled_by, observed, ring)
    skipped = []
    for t in np.flatnonzero(~valid):
        filled = _fill_empty_frame(garment, state, valid, int(t), basis, times)
        if filled is None:
            skipped.append(int(t))
        else:
            state[t] = filled
            filled_by[t] = FILL_MESHIK
    return state, filled_by, np.asarray(skipped, dtype=np.int64)
