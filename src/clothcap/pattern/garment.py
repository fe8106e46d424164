"""Garment geometry: flat panels tessellated into equilateral triangles, sewn by seams.

Each triangle is one *marker* (paper section 3.2, figure 5). A panel is a strip lattice of
``rows`` triangle strips with ``cols`` edges per vertex row, odd rows shifted by half an edge.
A panel can be sewn to itself (a tube: its two long edges joined) and panels can be sewn to
each other; sewn vertices are merged, so the garment is one triangle mesh whose vertices are
shared across seams.

The *parametric domain* of a marker is its panel's flat layout in metres (``face_uv``); a
rough 3D rest layout (``rest_vertices``) is provided to initialise simulation.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clothcap.errors import ClothcapError

SQRT3_2 = np.sqrt(3.0) / 2.0


@dataclass(frozen=True)
class Garment:
    """A garment's triangle mesh and its panels.

    Attributes
    ----------
    template : str
        The template name (``sheet``, ``tube``, ``pants``).
    marker_edge_m : float, metres
        Triangle edge length.
    panel_names : tuple of str
        One per panel.
    panel_period_m : (P,) float, metres
        The circumference of a panel sewn to itself (0 if not).
    faces : (M, 3) int
        Vertex indices per marker, counter-clockwise in the panel's flat layout.
    face_panel : (M,) int
        Panel index per marker.
    face_uv : (M, 3, 2) float, metres
        Each marker's corners in its panel's flat layout.
    rest_vertices : (V, 3) float, metres
        A 3D rest layout (flat sheet, rolled tube, ...).
    seam_vertices : (V,) bool
        Vertices where panel edges were sewn together.
    """

    template: str
    marker_edge_m: float
    panel_names: tuple[str, ...]
    panel_period_m: np.ndarray
    faces: np.ndarray
    face_panel: np.ndarray
    face_uv: np.ndarray
    rest_vertices: np.ndarray
    seam_vertices: np.ndarray

    @property
    def n_markers(self) -> int:
        return int(self.faces.shape[0])

    @property
    def n_vertices(self) -> int:
        return int(self.rest_vertices.shape[0])


@dataclass(frozen=True)
class _Panel:
    """A lattice panel before sewing: vertex grid, faces and flat coordinates."""

    name: str
    rows: int  # triangle strips
    cols: int  # edges per vertex row
    periodic: bool  # sewn to itself along its two long edges
    edge: float

    def vertex_count(self) -> int:
        per_row = self.cols if self.periodic else self.cols + 1
        return (self.rows + 1) * per_row

    def vid(self, j: np.ndarray, i: np.ndarray) -> np.ndarray:
        """Local vertex index of lattice vertex (row j, column i)."""
        per_row = self.cols if self.periodic else self.cols + 1
        if self.periodic:
            i = np.mod(i, self.cols)
        return j * per_row + i

    def vertex_uv(self) -> np.ndarray:
        per_row = self.cols if self.periodic else self.cols + 1
        j, i = np.divmod(np.arange(self.vertex_count()), per_row)
        x = (i + 0.5 * (j % 2)) * self.edge
        return np.stack([x, j * self.edge * SQRT3_2], axis=1)

    def faces(self) -> tuple[np.ndarray, np.ndarray]:
        """Faces (F, 3) as local vertex ids, and their unwrapped flat corners (F, 3, 2)."""
        n_up = self.cols
        n_down = self.cols if self.periodic else self.cols - 1
        tris, corners = [], []
        h = self.edge * SQRT3_2
        for j in range(self.rows):
            i_up = np.arange(n_up)
            i_dn = np.arange(n_down)
            if j % 2 == 0:
                # row j at offset 0, row j+1 at offset 1/2
                a = [(j, i_up), (j, i_up + 1), (j + 1, i_up)]
                b = [(j, i_dn + 1), (j + 1, i_dn + 1), (j + 1, i_dn)]
                oa, ob = (0.0, 0.0, 0.5), (0.0, 0.5, 0.5)
            else:
                a = [(j, i_up), (j + 1, i_up + 1), (j + 1, i_up)]
                b = [(j, i_up[:n_down]), (j, i_dn + 1), (j + 1, i_dn + 1)]
                oa, ob = (0.5, 0.0, 0.0), (0.5, 0.5, 0.0)
            for corner_list, offs in ((a, oa), (b, ob)):
                tris.append(np.stack([self.vid(jj, ii) for jj, ii in corner_list], axis=1))
                xy = [
                    np.stack([(ii + off) * self.edge, np.full(ii.shape, jj * h)], axis=1)
                    for (jj, ii), off in zip(corner_list, offs, strict=True)
                ]
                corners.append(np.stack(xy, axis=1))
        # Interleave up/down triangles along each strip so marker ids run along the strip.
        faces = np.concatenate(tris)
        uv = np.concatenate(corners)
        order = np.lexsort((uv[:, :, 0].mean(axis=1), uv[:, :, 1].mean(axis=1)))
        return faces[order], uv[order]


def _sew(panels: list[_Panel], seams: list[tuple[int, np.ndarray, int, np.ndarray]]):
    """Merge vertices of ``panels`` along ``seams`` with a union-find over global ids.

    seams : list of (panel_a, local_ids_a, panel_b, local_ids_b); ids pair up one to one.
    Returns (faces, face_panel, face_uv, vertex_map (global -> merged), merged count, on_seam).
    """
    offsets = np.cumsum([0] + [p.vertex_count() for p in panels])
    parent = np.arange(offsets[-1])

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    on_seam = np.zeros(offsets[-1], dtype=bool)
    for pa, ia, pb, ib in seams:
        ga, gb = offsets[pa] + np.asarray(ia), offsets[pb] + np.asarray(ib)
        on_seam[ga] = on_seam[gb] = True
        # A seam has tens of vertices: a plain union-find loop is clearer than a graph library.
        for x, y in zip(ga, gb, strict=True):
            rx, ry = find(int(x)), find(int(y))
            if rx != ry:
                parent[max(rx, ry)] = min(rx, ry)
    roots = np.array([find(int(x)) for x in range(offsets[-1])])
    _, merged = np.unique(roots, return_inverse=True)
    local_faces = [p.faces() for p in panels]
    # Lattice vertices no triangle uses (the end of shifted rows in a flat panel) are dropped.
    used = np.unique(
        np.concatenate([merged[f + offsets[k]].ravel() for k, (f, _) in enumerate(local_faces)])
    )
    compact = np.full(int(merged.max()) + 1, -1)
    compact[used] = np.arange(len(used))
    merged = compact[merged]
    faces, face_panel, face_uv = [], [], []
    for k, (f, uv) in enumerate(local_faces):
        faces.append(merged[f + offsets[k]])
        face_panel.append(np.full(len(f), k))
        face_uv.append(uv)
    n_merged = len(used)
    seam_v = np.zeros(n_merged, dtype=bool)
    seam_v[merged[on_seam & (merged >= 0)]] = True
    # Panels sewn to themselves (tubes) are seams too: their wrap column.
    for k, p in enumerate(panels):
        if p.periodic:
            j = np.arange(p.rows + 1)
            seam_v[merged[offsets[k] + p.vid(j, np.zeros_like(j))]] = True  # all used
    return (
        np.concatenate(faces),
        np.concatenate(face_panel),
        np.concatenate(face_uv),
        merged,
        offsets,
        seam_v,
    )


def _check_size(name: str, value: float, edge: float, minimum: int) -> int:
    n = int(round(value / edge))
    if not np.isfinite(value) or value <= 0 or n < minimum:
        raise ClothcapError(
            f"{name} = {value} m is too small for marker edge {edge} m "
            f"(needs at least {minimum} markers across)"
        )
    return n


def sheet(width_m: float = 0.6, height_m: float = 0.57, marker_edge_m: float = 0.03) -> Garment:
    """A flat rectangular sheet (the paper's cloth drop and table cloth), one panel.

    Parameters
    ----------
    width_m : float, metres
        Width, at least 2 marker edges.
    height_m : float, metres
        Height, at least one row of triangles.
    marker_edge_m : float, metres
        Triangle edge.

    Returns
    -------
    Garment
        The sheet, centred at the origin in the z = 0 plane.

    Raises
    ------
    ClothcapError
        When a size is not a positive length or is too small.
    """
    edge = _check_edge(marker_edge_m)
    cols = _check_size("width", width_m, edge, 2)
    rows = _check_size("height", height_m, edge * SQRT3_2, 1)
    panel = _Panel("sheet", rows, cols, False, edge)
    faces, fp, fuv, merged, _, seam_v = _sew([panel], [])
    uv = panel.vertex_uv()[merged >= 0]
    rest = np.zeros((len(uv), 3))
    rest[:, :2] = uv - uv.mean(axis=0)
    return Garment("sheet", edge, ("sheet",), np.zeros(1), faces, fp, fuv, rest, seam_v)


def _tube_rest(
    panel: _Panel, centre_xy=(0.0, 0.0), z0: float = 0.0, theta0: float = 0.0
) -> np.ndarray:
    """Roll a periodic panel into a vertical cylinder (axis +z) around ``centre_xy``.

    Lattice column u lies at angle ``u / radius - theta0``.
    """
    uv = panel.vertex_uv()
    radius = panel.cols * panel.edge / (2 * np.pi)
    theta = uv[:, 0] / radius - theta0
    return np.stack(
        [
            centre_xy[0] + radius * np.cos(theta),
            centre_xy[1] + radius * np.sin(theta),
            z0 + uv[:, 1],
        ],
        axis=1,
    )


def tube(
    circumference_m: float = 0.36, length_m: float = 0.585, marker_edge_m: float = 0.006
) -> Garment:
    """A sleeve: one panel whose two long edges are sewn together, rolled along +z.

    Parameters
    ----------
    circumference_m : float, metres
        Circumference, at least 6 marker edges.
    length_m : float, metres
        Length, at least one row of triangles.
    marker_edge_m : float, metres
        Triangle edge.

    Returns
    -------
    Garment
        The tube, its panel period the circumference in whole edges.

    Raises
    ------
    ClothcapError
        When a size is not a positive length or is too small.
    """
    edge = _check_edge(marker_edge_m)
    cols = _check_size("circumference", circumference_m, edge, 6)
    rows = _check_size("length", length_m, edge * SQRT3_2, 1)
    panel = _Panel("tube", rows, cols, True, edge)
    faces, fp, fuv, merged, _, seam_v = _sew([panel], [])
    rest = _tube_rest(panel)
    period = np.array([cols * edge])
    return Garment("tube", edge, ("tube",), period, faces, fp, fuv, rest, seam_v)


def pants(
    leg_circumference_m: float = 0.5,
    leg_length_m: float = 0.95,
    waist_height_m: float = 0.2,
    marker_edge_m: float = 0.03,
) -> Garment:
    """Two leg tubes joined at a waist tube.

    The inner quarter of each leg's top ring is sewn to the other leg (the crotch seam); the
    remaining halves of both rings are sewn to the bottom ring of the waist tube, whose
    circumference is therefore 2 (n - k) edges for legs of n edges and a crotch of k.

    Parameters
    ----------
    leg_circumference_m : float, metres
        Circumference of each leg, at least 8 marker edges.
    leg_length_m : float, metres
        Length of each leg.
    waist_height_m : float, metres
        Height of the waist tube.
    marker_edge_m : float, metres
        Triangle edge.

    Returns
    -------
    Garment
        Panels ``leg_left``, ``leg_right`` and ``waist``.

    Raises
    ------
    ClothcapError
        When a size is not a positive length or is too small.
    """
    edge = _check_edge(marker_edge_m)
    n = _check_size("leg circumference", leg_circumference_m, edge, 8)
    leg_rows = _check_size("leg length", leg_length_m, edge * SQRT3_2, 1)
    waist_rows = _check_size("waist height", waist_height_m, edge * SQRT3_2, 1)
    k = max(1, n // 4)
    left = _Panel("leg_left", leg_rows, n, True, edge)
    right = _Panel("leg_right", leg_rows, n, True, edge)
    waist = _Panel("waist", waist_rows, 2 * (n - k), True, edge)
    top = np.full(k + 1, leg_rows)
    i = np.arange(k + 1)
    crotch = (0, left.vid(top, i), 1, right.vid(top, k - i))
    w = np.arange(2 * (n - k))
    leg_of_w = np.where(w < n - k, 0, 1)
    leg_i = np.where(w < n - k, k + w, k + w - (n - k))
    seams = [crotch]
    for leg in (0, 1):
        sel = leg_of_w == leg
        panel = (left, right)[leg]
        seams.append(
            (
                leg,
                panel.vid(np.full(sel.sum(), leg_rows), leg_i[sel]),
                2,
                waist.vid(0 * w[sel], w[sel]),
            )
        )
    panels = [left, right, waist]
    faces, fp, fuv, merged, offsets, seam_v = _sew(panels, seams)
    # Rough rest layout: legs hang side by side (crotch sides facing), the waist above;
    # sewn vertices are averaged. Only a starting shape for simulation.
    r_leg = n * edge / (2 * np.pi)
    leg_len = leg_rows * edge * SQRT3_2
    rest_parts = [
        _tube_rest(left, (-r_leg, 0.0), -leg_len, np.pi * k / n),
        _tube_rest(right, (r_leg, 0.0), -leg_len, np.pi * k / n - np.pi),
        _tube_rest(waist, (0.0, 0.0), 0.0, -np.pi / 2),
    ]
    allv = np.concatenate(rest_parts)[merged >= 0]
    merged = merged[merged >= 0]
    rest = np.zeros((int(merged.max()) + 1, 3))
    np.add.at(rest, merged, allv)
    rest /= np.bincount(merged, minlength=len(rest))[:, None]
    period = np.array([n * edge, n * edge, 2 * (n - k) * edge])
    return Garment(
        "pants", edge, ("leg_left", "leg_right", "waist"), period, faces, fp, fuv, rest, seam_v
    )


def _check_edge(marker_edge_m: float) -> float:
    edge = float(marker_edge_m)
    if not np.isfinite(edge) or edge <= 0:
        raise ClothcapError(f"marker edge must be a positive length in metres, got {marker_edge_m}")
    return edge


TEMPLATES = {"sheet": sheet, "tube": tube, "pants": pants}


def face_neighbours(faces: np.ndarray) -> np.ndarray:
    """Edge neighbours of each triangle.

    Parameters
    ----------
    faces : (M, 3) int
        Vertex indices.

    Returns
    -------
    (M, 3) int
        Entry k is the face across edge (corner k, corner k+1), or -1 on a boundary.

    Raises
    ------
    ClothcapError
        When an edge has more than two faces.
    """
    faces = np.asarray(faces)
    m = len(faces)
    edges = np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)
    key = np.sort(edges, axis=1)
    key = key[:, 0].astype(np.int64) * (int(faces.max()) + 1) + key[:, 1]
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    _, start, count = np.unique(sorted_key, return_index=True, return_counts=True)
    if np.any(count > 2):
        raise ClothcapError("garment mesh is non-manifold: an edge is shared by 3+ markers")
    nbr = np.full(m * 3, -1, dtype=np.int64)
    pairs = start[count == 2]
    a, b = order[pairs], order[pairs + 1]
    nbr[a] = b // 3
    nbr[b] = a // 3
    return nbr.reshape(m, 3)
