"""Print files of a pattern at true physical size: a PNG at a DPI and a PDF (paper section 3.2).

The *print layout* puts every panel flat (``garment.face_uv``, metres) side by side with a
margin, each marker triangle in its printed sRGB colour and shrunk toward its incentre so a
thin white gap separates neighbouring markers. Seam edges carry a dashed line outside the
edge and numbered notches (``A1`` on one side sews to ``A1`` on the other); a legend band
holds a 10 cm scale bar and a seam list. Layout coordinates are metres, x right, y up, origin
at the layout's bottom-left corner.

Renderers: :func:`render_png` (matplotlib's Agg, antialiased, drawn in bands of rows)
and :func:`save_pdf` (reportlab vectors, 1 m = 1 m on paper; one page of the layout's size or
tiles of a paper size with overlap, registration crosses, a scale bar and a page label).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image, PngImagePlugin

from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.pattern.design import Pattern
from clothcap.progress import Progress, advance, start_phase

INCH_M = 0.0254
POINT_M = INCH_M / 72.0

#: White gap between printed triangles; small markers get a tenth of their edge instead.
DEFAULT_GAP_M = 1.5e-3

#: Paper sizes, portrait (width, height) in metres.
PAGE_SIZES_M = {"a4": (0.210, 0.297), "a3": (0.297, 0.420), "letter": (8.5 * INCH_M, 11 * INCH_M)}

_SEAM_OFFSET_M = 2e-3  # dashed seam line, outside the seam edge
_NOTCH_M = 3e-3  # notch length beyond the dashed line
_NOTCH_PT = 6.0  # notch label size
_LABEL_PT = 12.0  # panel names
_LEGEND_PT = 8.0
_SCALE_BAR_M = 0.1
_REACH_M = 0.011  # how far seam marks reach outside a panel's triangles
_LABEL_H_M = 0.008
_LEGEND_H_M = 0.018
_DASH_M = (1.5e-3, 1.0e-3)  # on, off
_LINE_PT = 0.5
_RULE_PT = 0.3
_FOOTER_M = 0.022  # PDF tile pages: band under the tile for the label and scale bar
_MAX_PX = 65_535  # PNG readers (and Agg) refuse larger sides
_MAX_PDF_M = 200 * INCH_M  # PDF viewers' largest page side (14400 pt)
_BAND_ROWS = 1024


@dataclass(frozen=True)
class LayoutText:
    """A text label of a print layout.

    Attributes
    ----------
    x_m, y_m : float, metres
        The baseline's start (``align`` left) or centre (``align`` centre).
    text : str
        The label.
    size_pt : float, points
        Font size.
    align : {"left", "centre"}
        Which point of the baseline ``x_m, y_m`` is.
    """

    x_m: float
    y_m: float
    text: str
    size_pt: float
    align: str = "left"


@dataclass(frozen=True)
class PrintLayout:
    """A pattern laid out flat for printing; all coordinates metres, x right, y up.

    Attributes
    ----------
    size_m : (width, height) float, metres
        The layout's size.
    panel_names : tuple of str
        One per panel.
    panel_boxes_m : (P, 4) float, metres
        Each panel's triangles' box (x0, y0, x1, y1).
    marker_corners_m : (M, 3, 2) float, metres
        Printed triangles (shrunk by the gap).
    marker_edges_m : (M, 3, 2) float, metres
        The triangles before shrinking (the markers' edges).
    marker_rgb : (M, 3) float in [0, 1]
        Printed sRGB colours.
    gap_m : float, metres
        White gap between neighbouring printed triangles.
    seam_pairs : (Q, 2, 2) int
        Per seam edge pair, per side: (marker, corner k) of the edge (corner k, corner k+1); the
        two sides are one edge of the sewn garment.
    seam_group : (Q,) int
        Index into ``seam_names`` (the seam letter).
    seam_names : tuple of str
        ``"A: leg_left - waist"``, ...
    notch_pair : (N,) int
        The seam pair each notch sits on.
    notch_labels : tuple of str
        ``"A1"``, ...: equal labels on both sides sew together.
    dashed_lines_m : (D, 2, 2) float, metres
        Seam lines.
    solid_lines_m : (S, 2, 2) float, metres
        Notches and the scale bar.
    texts : tuple of LayoutText
        Panel names, notch labels, legend.
    """

    size_m: tuple[float, float]
    panel_names: tuple[str, ...]
    panel_boxes_m: np.ndarray
    marker_corners_m: np.ndarray
    marker_edges_m: np.ndarray
    marker_rgb: np.ndarray
    gap_m: float
    seam_pairs: np.ndarray
    seam_group: np.ndarray
    seam_names: tuple[str, ...]
    notch_pair: np.ndarray
    notch_labels: tuple[str, ...]
    dashed_lines_m: np.ndarray
    solid_lines_m: np.ndarray
    texts: tuple[LayoutText, ...]


@dataclass(frozen=True)
class PdfTile:
    """One PDF page's part of the layout.

    Attributes
    ----------
    row, col : int
        The tile's place; rows count from the layout's top.
    n_rows, n_cols : int
        Tiles of the whole layout.
    x0_m, y0_m, x1_m, y1_m : float, metres
        The part of the layout the tile shows (x right, y up).
    """

    row: int
    col: int
    n_rows: int
    n_cols: int
    x0_m: float
    y0_m: float
    x1_m: float
    y1_m: float


def shrink_triangles(corners: np.ndarray, offset_m: float) -> np.ndarray:
    """Move every edge of each triangle inward by ``offset_m``.

    The offset triangle is the triangle scaled about its incentre by ``1 - offset / r``
    (r its inradius).

    Parameters
    ----------
    corners : (M, 3, 2) float, metres
        The triangles.
    offset_m : float, metres
        0 <= offset < smallest inradius.

    Returns
    -------
    (M, 3, 2) float, metres
        The shrunk triangles.

    Raises
    ------
    ClothcapError
        When the offset is not below the smallest inradius (the message gives the white gap,
        twice the offset).
    """
    corners = np.asarray(corners, dtype=np.float64)
    if corners.ndim != 3 or corners.shape[1:] != (3, 2):
        raise ValueError(f"corners must be (M, 3, 2), got {corners.shape}")
    # Side k is opposite corner k; the incentre weights corners by their opposite sides.
    side = np.linalg.norm(np.roll(corners, -1, axis=1) - np.roll(corners, 1, axis=1), axis=2)
    perimeter = side.sum(axis=1)
    incentre = (side[:, :, None] * corners).sum(axis=1) / perimeter[:, None]
    d1, d2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    inradius = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / perimeter
    if not (np.isfinite(offset_m) and 0 <= offset_m < inradius.min()):
        raise ClothcapError(
            f"white gap {2 * offset_m * 1e3:g} mm leaves nothing of the markers: it must be "
            f"below {2 * inradius.min() * 1e3:.2f} mm (twice the smallest inradius)"
        )
    scale = 1.0 - offset_m / inradius
    return incentre[:, None] + (corners - incentre[:, None]) * scale[:, None, None]


def layout_pattern(
    pattern: Pattern,
    gap_m: float | None = None,
    margin_m: float = 0.02,
    notch_spacing_m: float = 0.05,
) -> PrintLayout:
    """Lay a pattern's panels out flat, side by side, at true size.

    Parameters
    ----------
    pattern : Pattern
        The pattern.
    gap_m : float, metres, optional
        White gap between neighbouring printed triangles; default ``DEFAULT_GAP_M`` or a tenth
        of the marker edge if that is smaller.
    margin_m : float, metres
        Clear space around the layout and between panels' marks.
    notch_spacing_m : float, metres
        About how far apart numbered seam notches are.

    Returns
    -------
    PrintLayout
        The layout, coordinates in metres.

    Raises
    ------
    ClothcapError
        When a length is negative or not finite, or the gap leaves nothing of the markers.
    """
    if not isinstance(pattern, Pattern):
        raise TypeError("pattern must be a Pattern")
    if gap_m is None:
        gap_m = min(DEFAULT_GAP_M, pattern.garment.marker_edge_m / 10)
    for name, value in (("gap", gap_m), ("margin", margin_m), ("notch spacing", notch_spacing_m)):
        if not np.isfinite(value) or value < 0:
            raise ClothcapError(f"{name} must be a non-negative length in metres, got {value}")
    g = pattern.garment
    n_panels = len(g.panel_names)
    uv = g.face_uv
    lo = np.array([uv[g.face_panel == p].reshape(-1, 2).min(axis=0) for p in range(n_panels)])
    hi = np.array([uv[g.face_panel == p].reshape(-1, 2).max(axis=0) for p in range(n_panels)])
    extent = hi - lo
    panel_y0 = margin_m + _LEGEND_H_M + margin_m + _LABEL_H_M + _REACH_M
    step = extent[:, 0] + 2 * _REACH_M + margin_m
    panel_x0 = margin_m + _REACH_M + np.concatenate([[0.0], np.cumsum(step)[:-1]])
    shift = np.stack([panel_x0, np.full(n_panels, panel_y0)], axis=1) - lo
    edges = uv + shift[g.face_panel][:, None, :]
    corners = shrink_triangles(edges, gap_m / 2)
    boxes = np.concatenate([lo + shift, hi + shift], axis=1)

    pairs, group, seam_keys = _seam_edge_pairs(pattern, edges)
    legend_lines, seam_names = _legend_lines(pattern, gap_m, seam_keys)
    legend_w = max(_SCALE_BAR_M + 0.01, max(_text_width_m(s, _LEGEND_PT) for s in legend_lines))
    width = max(margin_m + step.sum(), 2 * margin_m + legend_w)
    height = panel_y0 + extent[:, 1].max() + _REACH_M + margin_m
    notch_pair, notch_labels, notch_lines, notch_texts = _notches(
        edges, pairs, group, g.marker_edge_m, notch_spacing_m
    )
    dashed = _offset_edges(edges, pairs.reshape(-1, 2), _SEAM_OFFSET_M)
    texts = list(notch_texts)
    for p, name in enumerate(g.panel_names):
        x = float(boxes[p, 0] + boxes[p, 2]) / 2
        y = float(boxes[p, 1]) - _REACH_M - _LABEL_H_M + 0.001
        texts.append(LayoutText(x, y, name, _LABEL_PT, "centre"))
    rules, rule_texts = _scale_bar(margin_m, margin_m + 0.003)
    texts += rule_texts
    for i, line in enumerate(legend_lines):
        y = margin_m + _LEGEND_H_M - 0.003 - i * 0.0045
        texts.append(LayoutText(margin_m, y, line, _LEGEND_PT))
    return PrintLayout(
        size_m=(float(width), float(height)),
        panel_names=tuple(g.panel_names),
        panel_boxes_m=boxes,
        marker_corners_m=corners,
        marker_edges_m=edges,
        marker_rgb=np.asarray(pattern.printed_rgb, dtype=np.float64),
        gap_m=float(gap_m),
        seam_pairs=pairs,
        seam_group=group,
        seam_names=seam_names,
        notch_pair=notch_pair,
        notch_labels=notch_labels,
        dashed_lines_m=dashed.reshape(-1, 2, 2),
        solid_lines_m=np.concatenate([notch_lines.reshape(-1, 2, 2), rules]),
        texts=tuple(texts),
    )


def _text_width_m(text: str, size_pt: float) -> float:
    # Helvetica and DejaVu Sans average about 0.55 em per character.
    return 0.55 * size_pt * POINT_M * len(text)


def _seam_edge_pairs(pattern: Pattern, edges: np.ndarray):
    """Edges shared by two markers that are not side by side in the layout (``edges``).

    Returns pairs (Q, 2, 2) int of (marker, corner) per side, the seam group (Q,) int and
    each group's (panel a, panel b) (G, 2) int. Side 0 is the lower panel index, or for a
    panel sewn to itself the side further left.
    """
    nb = pattern.neighbours
    panel = pattern.garment.face_panel
    f, k = np.nonzero(nb >= 0)
    n = nb[f, k]
    keep = f < n  # each shared edge once
    f, k, n = f[keep], k[keep], n[keep]
    kn = np.argmax(nb[n] == f[:, None], axis=1)
    a0, a1 = edges[f, k], edges[f, (k + 1) % 3]
    b0, b1 = edges[n, kn], edges[n, (kn + 1) % 3]
    tol = 1e-6 * pattern.garment.marker_edge_m
    apart = (np.linalg.norm(a0 - b1, axis=1) > tol) | (np.linalg.norm(a1 - b0, axis=1) > tol)
    f, k, n, kn = f[apart], k[apart], n[apart], kn[apart]
    mid_f = edges[f].mean(axis=1)[:, 0]
    mid_n = edges[n].mean(axis=1)[:, 0]
    swap = (panel[f] > panel[n]) | ((panel[f] == panel[n]) & (mid_f > mid_n))
    side_a = np.where(swap[:, None], np.stack([n, kn], 1), np.stack([f, k], 1))
    side_b = np.where(swap[:, None], np.stack([f, k], 1), np.stack([n, kn], 1))
    pairs = np.stack([side_a, side_b], axis=1)
    keys, group = np.unique(panel[pairs[:, :, 0]].reshape(-1, 2), axis=0, return_inverse=True)
    group = group.reshape(-1)
    # Order the pairs of each seam along it: by position on side a's principal axis.
    mids = edges[pairs[:, 0, 0]].mean(axis=1)
    along = np.zeros(len(pairs))
    for s in np.unique(group):  # a garment has a handful of seams
        sel = group == s
        centred = mids[sel] - mids[sel].mean(axis=0)
        axis = np.linalg.svd(centred, full_matrices=False)[2][0] if sel.sum() > 1 else np.ones(2)
        axis *= np.sign(axis[np.argmax(np.abs(axis))])
        along[sel] = centred @ axis
    order = np.lexsort((along, group))
    return pairs[order], group[order], keys


def _legend_lines(pattern: Pattern, gap_m: float, seam_keys: np.ndarray):
    g = pattern.garment
    names = []
    for i, (a, b) in enumerate(seam_keys.tolist()):
        letter = _seam_letter(i)
        if a == b:
            names.append(f"{letter}: {g.panel_names[a]} sewn to itself")
        else:
            names.append(f"{letter}: {g.panel_names[a]} - {g.panel_names[b]}")
    title = (
        f"clothcap {g.template} pattern, seed {pattern.seed}: {pattern.n_markers} markers, "
        f"edge {g.marker_edge_m * 1e3:.1f} mm, white gap {gap_m * 1e3:.1f} mm. "
        "Print at 100 %: the bar below is 10 cm."
    )
    if names:
        seams = "Seams (dashed; sew equal notch labels together): " + ", ".join(names)
    else:
        seams = "No seams."
    return [title, seams], tuple(names)


def _seam_letter(i: int) -> str:
    letters = ""
    i += 1
    while i:
        i, r = divmod(i - 1, 26)
        letters = chr(ord("A") + r) + letters
    return letters


def _outward(edges: np.ndarray, sides: np.ndarray):
    """Edge end points (n, 2, 2) and outward unit normals (n, 2) of (marker, corner) rows."""
    f, k = sides[:, 0], sides[:, 1]
    p0, p1 = edges[f, k], edges[f, (k + 1) % 3]
    d = p1 - p0
    normal = np.stack([d[:, 1], -d[:, 0]], axis=1) / np.linalg.norm(d, axis=1)[:, None]
    inward = edges[f].mean(axis=1) - p0
    normal *= np.where((normal * inward).sum(axis=1) > 0, -1.0, 1.0)[:, None]
    return np.stack([p0, p1], axis=1), normal


def _offset_edges(edges: np.ndarray, sides: np.ndarray, offset_m: float) -> np.ndarray:
    ends, normal = _outward(edges, sides)
    return ends + offset_m * normal[:, None, :]


def _notches(edges, pairs, group, edge_m, spacing_m):
    """Numbered notches every ~spacing along each seam, on both sides."""
    step = max(1, int(round(spacing_m / edge_m)))
    picked, labels = [], []
    for s in np.unique(group):  # a handful of seams
        idx = np.flatnonzero(group == s)
        chosen = idx[step // 2 :: step] if len(idx) > step // 2 else idx[len(idx) // 2 :][:1]
        picked.append(chosen)
        labels += [f"{_seam_letter(int(s))}{i + 1}" for i in range(len(chosen))]
    notch_pair = np.concatenate(picked) if picked else np.zeros(0, dtype=np.int64)
    sides = pairs[notch_pair].reshape(-1, 2)
    ends, normal = _outward(edges, sides)
    mid = ends.mean(axis=1)
    start = mid + _SEAM_OFFSET_M * normal
    stop = mid + (_SEAM_OFFSET_M + _NOTCH_M) * normal
    lines = np.stack([start, stop], axis=1).reshape(-1, 2, 2, 2)
    centre = mid + (_SEAM_OFFSET_M + _NOTCH_M + 0.0028) * normal
    texts = [
        LayoutText(
            float(x), float(y) - 0.35 * _NOTCH_PT * POINT_M, labels[i // 2], _NOTCH_PT, "centre"
        )
        for i, (x, y) in enumerate(centre)
    ]
    return notch_pair, tuple(labels), lines, texts


def _scale_bar(x0: float, y0: float):
    """A 10 cm bar with mm ticks (longer every 5 and 10 mm) and cm labels; baseline at y0."""
    mm = np.arange(101)
    tick = np.where(mm % 10 == 0, 4e-3, np.where(mm % 5 == 0, 2.5e-3, 1.5e-3))
    x = x0 + mm * 1e-3
    ticks = np.stack([np.stack([x, np.full_like(x, y0)], 1), np.stack([x, y0 + tick], 1)], 1)
    base = np.array([[[x0, y0], [x0 + _SCALE_BAR_M, y0]]])
    texts = [
        LayoutText(x0 + c * 0.01, y0 - 0.0025, f"{c} cm" if c == 10 else str(c), 6.0, "centre")
        for c in range(11)
    ]
    return np.concatenate([base, ticks]), texts


# --------------------------------------------------------------------------- PNG
def _check_dpi(dpi: float) -> float:
    try:
        dpi = float(dpi)
    except (TypeError, ValueError):
        raise ClothcapError(f"DPI must be a number, got {dpi!r}") from None
    if not np.isfinite(dpi) or dpi <= 0:
        raise ClothcapError(f"DPI must be a positive number of pixels per inch, got {dpi}")
    return dpi


def image_size_px(layout: PrintLayout, dpi: float) -> tuple[int, int]:
    """(width, height) in pixels of the layout's PNG at ``dpi``: the layout's size, rounded up.

    Parameters
    ----------
    layout : PrintLayout
        The layout.
    dpi : float, pixels per inch
        The resolution.

    Returns
    -------
    (width, height) int, pixels
        The image size.

    Raises
    ------
    ClothcapError
        When ``dpi`` is not a positive number, or a side exceeds what PNG readers take.
    """
    dpi = _check_dpi(dpi)
    w, h = (math.ceil(s / INCH_M * dpi - 1e-6) for s in layout.size_m)
    if max(w, h) > _MAX_PX:
        raise ClothcapError(
            f"a {layout.size_m[0] * 1e3:.0f} x {layout.size_m[1] * 1e3:.0f} mm layout at {dpi:g} "
            f"DPI is {w} x {h} pixels; PNG readers take at most {_MAX_PX} a side: lower --dpi"
        )
    return w, h


def render_png(
    layout: PrintLayout, dpi: float = 150.0, progress: Progress | None = None
) -> np.ndarray:
    """Rasterise a layout at ``dpi``, antialiased.

    Pixel (row, col) covers layout x in [col, col + 1] * p and y in [h - row - 1, h - row] * p,
    p = 0.0254 / dpi metres, h the image height in pixels.

    Parameters
    ----------
    layout : PrintLayout
        The layout.
    dpi : float, pixels per inch
        The resolution.
    progress : Progress, optional
        Told of each band rendered (phase ``rendering``; ``clothcap.progress``).

    Returns
    -------
    (h, w, 3) uint8
        The image, sRGB.

    Raises
    ------
    ClothcapError
        When ``dpi`` is not a positive number or makes the image too large.
    """
    dpi = _check_dpi(dpi)
    w, h = image_size_px(layout, dpi)
    image = np.empty((h, w, 3), dtype=np.uint8)
    for r0, band in _bands(layout, dpi, progress):
        image[r0 : r0 + len(band)] = band
    return image


def _bands(layout: PrintLayout, dpi: float, progress: Progress | None):
    """Yield (first row, (rows, w, 3) uint8) bands of the image, top to bottom.

    One matplotlib figure, band tall, holds every artist; each band moves its y limits and
    lets Agg draw (antialiased, one call per artist kind).
    """
    # heavy (about 0.3 s): loaded only to print, not with the pattern's other readers
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.collections import LineCollection, PolyCollection
    from matplotlib.figure import Figure

    w, h = image_size_px(layout, dpi)
    p = INCH_M / dpi
    rows = min(_BAND_ROWS, h)
    starts = range(0, h, rows)
    start_phase(progress, len(starts), "rendering")
    rc = {"lines.scale_dashes": False, "font.family": "DejaVu Sans", "text.antialiased": True}
    with matplotlib.rc_context(rc):
        # Half a pixel extra: Agg truncates the canvas size, so it stays exactly w x rows.
        fig = Figure(figsize=((w + 0.5) / dpi, (rows + 0.5) / dpi), dpi=dpi, facecolor="white")
        canvas = FigureCanvasAgg(fig)
        ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
        ax.set_axis_off()
        ax.set_xlim(0.0, (w + 0.5) * p)
        polys = PolyCollection(
            layout.marker_corners_m,
            facecolors=layout.marker_rgb,
            edgecolors="none",
            linewidths=0,
            antialiaseds=True,
            snap=False,
        )
        ax.add_collection(polys)
        dash = (0, tuple(d / POINT_M for d in _DASH_M))
        dashed = LineCollection(
            layout.dashed_lines_m, colors="black", linewidths=_LINE_PT, linestyles=[dash]
        )
        ax.add_collection(dashed)
        ax.add_collection(LineCollection(layout.solid_lines_m, colors="black", linewidths=_RULE_PT))
        for t in layout.texts:
            ha = "center" if t.align == "centre" else "left"
            ax.text(t.x_m, t.y_m, t.text, fontsize=t.size_pt, va="baseline", ha=ha)
        for r0 in starts:
            # The band's top edge is the image's row r0; the last band may run past the bottom.
            y_top = (h - r0) * p
            ax.set_ylim(y_top - rows * p, y_top + 0.5 * p)
            canvas.draw()
            rgba = np.asarray(canvas.buffer_rgba())
            if rgba.shape[:2] != (rows, w):
                raise RuntimeError(f"Agg canvas is {rgba.shape[:2]}, expected {(rows, w)}")
            yield r0, rgba[: min(rows, h - r0), :, :3].copy()
            advance(progress)


def save_png(
    layout: PrintLayout,
    path: str | os.PathLike,
    dpi: float = 150.0,
    progress: Progress | None = None,
) -> Path:
    """Write the layout as an RGB PNG at ``dpi`` with its DPI recorded (pHYs), atomically.

    Parameters
    ----------
    layout : PrintLayout
        The layout.
    path : str or os.PathLike
        The PNG file to write.
    dpi : float, pixels per inch
        The resolution.
    progress : Progress, optional
        Told of each band rendered (phase ``rendering``; ``clothcap.progress``).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ClothcapError
        When ``dpi`` is not a positive number or makes the image too large.
    """
    dpi = _check_dpi(dpi)
    # Bands pasted into Pillow's image directly: a 2 m layout at 150 DPI is ~220 MB of pixels.
    image = Image.new("RGB", image_size_px(layout, dpi), "white")
    for r0, band in _bands(layout, dpi, progress):
        image.paste(Image.fromarray(band, "RGB"), (0, r0))
    info = PngImagePlugin.PngInfo()
    info.add_text(
        "Description",
        f"clothcap pattern print, {layout.size_m[0] * 1e3:.1f} x {layout.size_m[1] * 1e3:.1f} mm "
        f"at {float(dpi):g} DPI; print at 100 %",
    )
    with atomic_path(path) as tmp:
        image.save(tmp, format="PNG", dpi=(dpi, dpi), pnginfo=info)
    return Path(path)


# --------------------------------------------------------------------------- PDF
def pdf_tiles(
    layout: PrintLayout,
    page: str = "a4",
    margin_m: float = 0.01,
    overlap_m: float = 0.01,
    landscape: bool = False,
) -> list[PdfTile]:
    """The tiles of the layout on pages of ``page`` size, row by row from the layout's top.

    Each tile is the page less ``margin_m`` on every side and a footer band; neighbouring
    tiles share ``overlap_m`` metres of the layout. Tiles holding nothing printed are left out.

    Parameters
    ----------
    layout : PrintLayout
        The layout.
    page : str
        Paper size, a key of ``PAGE_SIZES_M`` (``a4``, ``a3``, ``letter``).
    margin_m : float, metres
        Page margin on every side.
    overlap_m : float, metres
        Layout shared by neighbouring tiles.
    landscape : bool
        Turn the page.

    Returns
    -------
    list of PdfTile
        The tiles, in layout metres.

    Raises
    ------
    ClothcapError
        For an unknown page size, a margin that leaves no room, or an overlap outside
        [0, tile size).
    """
    cw, ch = _tile_size_m(page, margin_m, landscape)
    if not np.isfinite(overlap_m) or not 0 <= overlap_m < min(cw, ch):
        raise ClothcapError(
            f"overlap must be at least 0 and below the tile size {min(cw, ch) * 1e3:.0f} mm, "
            f"got {overlap_m * 1e3:g} mm"
        )
    width, height = layout.size_m

    def count(length: float, tile: float) -> int:
        return max(1, math.ceil((length - overlap_m) / (tile - overlap_m) - 1e-9))

    n_cols, n_rows = count(width, cw), count(height, ch)
    ink = _ink_boxes(layout)
    tiles = []
    for r in range(n_rows):
        for c in range(n_cols):
            x0 = c * (cw - overlap_m)
            y1 = height - r * (ch - overlap_m)
            tile = PdfTile(r, c, n_rows, n_cols, x0, y1 - ch, x0 + cw, y1)
            if _overlaps(ink, tile).any():
                tiles.append(tile)
    return tiles


def _ink_boxes(layout: PrintLayout) -> np.ndarray:
    """(n, 4) float, metres: boxes (x0, y0, x1, y1) of everything printed (text estimated)."""
    shapes = [layout.marker_corners_m, layout.dashed_lines_m, layout.solid_lines_m]
    boxes = [np.concatenate([s.min(axis=1), s.max(axis=1)], axis=1) for s in shapes]
    for t in layout.texts:
        w, em = _text_width_m(t.text, t.size_pt), t.size_pt * POINT_M
        x0 = t.x_m - w / 2 if t.align == "centre" else t.x_m
        boxes.append(np.array([[x0, t.y_m - 0.25 * em, x0 + w, t.y_m + em]]))
    return np.concatenate(boxes)


def _overlaps(boxes: np.ndarray, tile: PdfTile) -> np.ndarray:
    return (
        (boxes[:, 2] >= tile.x0_m)
        & (boxes[:, 0] <= tile.x1_m)
        & (boxes[:, 3] >= tile.y0_m)
        & (boxes[:, 1] <= tile.y1_m)
    )


def _tile_size_m(page: str, margin_m: float, landscape: bool) -> tuple[float, float]:
    pw, ph = _page_size_m(page, landscape)
    if not np.isfinite(margin_m) or margin_m < 0:
        raise ClothcapError(f"page margin must be a non-negative length, got {margin_m}")
    cw, ch = pw - 2 * margin_m, ph - 2 * margin_m - _FOOTER_M
    if cw < 0.12 or ch < 0.05:
        raise ClothcapError(f"page margin {margin_m * 1e3:g} mm leaves no room on {page} paper")
    return cw, ch


def _page_size_m(page: str, landscape: bool) -> tuple[float, float]:
    key = str(page).lower()
    if key not in PAGE_SIZES_M:
        raise ClothcapError(f"unknown page size {page!r}; choose from {sorted(PAGE_SIZES_M)}")
    pw, ph = PAGE_SIZES_M[key]
    return (ph, pw) if landscape else (pw, ph)


def save_pdf(
    layout: PrintLayout,
    path: str | os.PathLike,
    page: str = "a4",
    margin_m: float = 0.01,
    overlap_m: float = 0.01,
    single_page: bool = False,
    landscape: bool = False,
    progress: Progress | None = None,
) -> Path:
    """Write the layout as a vector PDF at true scale, atomically.

    Parameters
    ----------
    layout : PrintLayout
        The layout.
    path : str or os.PathLike
        The PDF file to write.
    page : str
        Paper size of the tiles (``a4``, ``a3``, ``letter``).
    margin_m : float, metres
        Page margin of the tiles.
    overlap_m : float, metres
        Layout shared by neighbouring tiles.
    single_page : bool
        One page exactly the layout's size (for a fabric printing service); else tiles of
        ``page`` paper with ``margin_m`` margins, each with registration crosses, the
        neighbours' edges (grey dashes inside the overlap), a 10 cm scale bar and a label
        naming its row, column, panels and extent.
    landscape : bool
        Turn the tiles' pages.
    progress : Progress, optional
        Told of each page written (phase ``pages``; ``clothcap.progress``).

    Returns
    -------
    Path
        The file written.

    Raises
    ------
    ClothcapError
        When a single page would exceed a PDF page's largest size, or the tiling settings are
        invalid (``pdf_tiles``).
    """
    from reportlab.pdfgen.canvas import Canvas  # heavy: loaded only to write a PDF

    width, height = layout.size_m
    if single_page:
        if max(width, height) > _MAX_PDF_M:
            raise ClothcapError(
                f"the layout is {width * 1e3:.0f} x {height * 1e3:.0f} mm; a PDF page is at most "
                f"{_MAX_PDF_M * 1e3:.0f} mm a side: print it tiled or as PNG"
            )
        tiles = [PdfTile(0, 0, 1, 1, 0.0, 0.0, width, height)]
        page_m, origin_m = (width, height), (0.0, 0.0)
    else:
        tiles = pdf_tiles(layout, page, margin_m, overlap_m, landscape)
        page_m = _page_size_m(page, landscape)
        origin_m = (margin_m, margin_m + _FOOTER_M)
    k = 1.0 / POINT_M
    start_phase(progress, len(tiles), "pages")
    with atomic_path(path) as tmp:
        pdf = Canvas(str(tmp), pagesize=(page_m[0] * k, page_m[1] * k), pageCompression=1)
        pdf.setTitle("clothcap pattern print")
        pdf.setAuthor("clothcap")
        pdf.setSubject(f"{width * 1e3:.1f} x {height * 1e3:.1f} mm at 1:1")
        for i, tile in enumerate(tiles):
            _draw_tile(pdf, layout, tile, origin_m, clip=not single_page)
            if not single_page:
                _draw_furniture(pdf, layout, tile, tiles, i, origin_m, margin_m, overlap_m)
            pdf.showPage()
            advance(progress)
        pdf.save()
    return Path(path)


def _draw_tile(pdf, layout: PrintLayout, tile: PdfTile, origin_m, clip: bool) -> None:
    k = 1.0 / POINT_M

    def to_page(xy: np.ndarray) -> np.ndarray:
        return (xy - np.array([tile.x0_m, tile.y0_m]) + np.asarray(origin_m)) * k

    pdf.saveState()
    if clip:
        box = pdf.beginPath()
        x0, y0 = np.asarray(origin_m) * k
        box.rect(x0, y0, (tile.x1_m - tile.x0_m) * k, (tile.y1_m - tile.y0_m) * k)
        pdf.clipPath(box, stroke=0, fill=0)
    tri = layout.marker_corners_m
    inside = _overlaps(np.concatenate([tri.min(axis=1), tri.max(axis=1)], axis=1), tile)
    # reportlab has no batched path call: one fill per marker (printing is not a hot path).
    for idx in np.flatnonzero(inside):
        (ax, ay), (bx, by), (cx, cy) = to_page(tri[idx])
        pdf.setFillColorRGB(*layout.marker_rgb[idx])
        path = pdf.beginPath()
        path.moveTo(ax, ay)
        path.lineTo(bx, by)
        path.lineTo(cx, cy)
        path.close()
        pdf.drawPath(path, stroke=0, fill=1)
    pdf.setStrokeColorRGB(0, 0, 0)
    pdf.setLineWidth(_LINE_PT)
    pdf.setDash(_DASH_M[0] * k, _DASH_M[1] * k)
    pdf.lines(to_page(layout.dashed_lines_m).reshape(-1, 4).tolist())
    pdf.setDash()
    pdf.setLineWidth(_RULE_PT)
    pdf.lines(to_page(layout.solid_lines_m).reshape(-1, 4).tolist())
    pdf.setFillColorRGB(0, 0, 0)
    _draw_texts(pdf, layout.texts, to_page)
    pdf.restoreState()


def _draw_texts(pdf, texts, to_page) -> None:
    for t in texts:
        x, y = to_page(np.array([t.x_m, t.y_m]))
        pdf.setFont("Helvetica", t.size_pt)
        if t.align == "centre":
            pdf.drawCentredString(x, y, t.text)
        else:
            pdf.drawString(x, y, t.text)


def _draw_furniture(pdf, layout, tile: PdfTile, tiles, index: int, origin_m, margin_m, overlap_m):
    """Registration crosses, the neighbours' edges, the label and a scale bar of a tile page."""
    k = 1.0 / POINT_M
    origin = np.asarray(origin_m)

    def to_page(xy: np.ndarray) -> np.ndarray:
        return (xy - np.array([tile.x0_m, tile.y0_m]) + origin) * k

    xs = np.unique([v for t in tiles for v in (t.x0_m, t.x1_m)])
    ys = np.unique([v for t in tiles for v in (t.y0_m, t.y1_m)])
    eps = 1e-9
    xs = xs[(xs >= tile.x0_m - eps) & (xs <= tile.x1_m + eps)]
    ys = ys[(ys >= tile.y0_m - eps) & (ys <= tile.y1_m + eps)]
    # Neighbours' edges inside this tile, grey dashes: where the next page's edge lies.
    pdf.setStrokeColorRGB(0.55, 0.55, 0.55)
    pdf.setLineWidth(_RULE_PT)
    pdf.setDash(2, 2)
    inner_x = xs[(xs > tile.x0_m + eps) & (xs < tile.x1_m - eps)]
    inner_y = ys[(ys > tile.y0_m + eps) & (ys < tile.y1_m - eps)]
    lines = [(x, tile.y0_m, x, tile.y1_m) for x in inner_x]
    lines += [(tile.x0_m, y, tile.x1_m, y) for y in inner_y]
    if lines:
        pdf.lines(to_page(np.array(lines, dtype=float).reshape(-1, 2)).reshape(-1, 4).tolist())
    pdf.setDash()
    # Registration crosses at every tile corner on this page: overlay them to join pages.
    pdf.setStrokeColorRGB(0, 0, 0)
    arm = 3e-3 * k
    for x, y in to_page(np.array([(x, y) for x in xs for y in ys], dtype=float)):
        pdf.lines([(x - arm, y, x + arm, y), (x, y - arm, x, y + arm)])
        pdf.circle(x, y, arm * 0.5, stroke=1, fill=0)
    # Label and scale bar in the footer band.
    shown = _overlaps(layout.panel_boxes_m, tile)
    panels = ", ".join(n for n, s in zip(layout.panel_names, shown, strict=True) if s) or "none"
    w, h = layout.size_m
    lines_text = [
        f"page {index + 1} of {len(tiles)} | row {tile.row + 1} of {tile.n_rows}, "
        f"column {tile.col + 1} of {tile.n_cols} | panels: {panels}",
        f"tile x {tile.x0_m * 1e3:.1f} to {tile.x1_m * 1e3:.1f} mm, y {tile.y0_m * 1e3:.1f} to "
        f"{tile.y1_m * 1e3:.1f} mm of a {w * 1e3:.1f} x {h * 1e3:.1f} mm layout | overlap "
        f"{overlap_m * 1e3:.1f} mm: overlay the crosses of neighbouring pages",
    ]
    pdf.setFillColorRGB(0, 0, 0)
    top = (margin_m + _FOOTER_M - 0.0065) * k  # below the registration crosses' arms
    for i, text in enumerate(lines_text):
        pdf.setFont("Helvetica", 6.5)
        pdf.drawString(margin_m * k, top - i * 0.0035 * k, text)
    rules, rule_texts = _scale_bar(margin_m, margin_m + 0.0035)
    pdf.setLineWidth(_RULE_PT)
    pdf.lines((rules * k).reshape(-1, 4).tolist())
    _draw_texts(pdf, rule_texts, lambda xy: xy * k)


# --------------------------------------------------------------------------- dispatch
def print_format(path: str | os.PathLike) -> str:
    """``"png"`` or ``"pdf"`` from a print file's extension.

    Parameters
    ----------
    path : str or os.PathLike
        The print file.

    Returns
    -------
    str
        ``"png"`` or ``"pdf"``.

    Raises
    ------
    ClothcapError
        For any other extension.

    Examples
    --------
    >>> print_format("sleeve.PDF")
    'pdf'
    """
    suffix = Path(path).suffix.lower()
    if suffix not in (".png", ".pdf"):
        raise ClothcapError(
            f"{path}: unknown print format {suffix or '(no extension)'!r}; use .png or .pdf"
        )
    return suffix[1:]
