"""Print files at true physical size: `clothcap pattern print` (paper section 3.2)."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image
from pypdf import PdfReader
from pypdf.generic import ContentStream

from clothcap.cli import main
from clothcap.errors import ClothcapError
from clothcap.pattern import new_pattern, save_pattern
from clothcap.pattern.printing import (
    PAGE_SIZES_M,
    layout_pattern,
    print_format,
    save_pdf,
    save_png,
    shrink_triangles,
)

INCH_M = 0.0254
POINT_M = INCH_M / 72
DPI = 100.0
GAP_M = 1.5e-3


@pytest.fixture(scope="module")
def pants():
    return new_pattern(
        "pants", seed=5, leg_circumference_m=0.3, leg_length_m=0.3, waist_height_m=0.1
    )


@pytest.fixture(scope="module")
def pants_png(pants, tmp_path_factory):
    layout = layout_pattern(pants, gap_m=GAP_M)
    path = tmp_path_factory.mktemp("print") / "pants.png"
    save_png(layout, path, dpi=DPI)
    with Image.open(path) as im:
        return layout, np.asarray(im.convert("RGB")), im.info


def _pixels(points_m: np.ndarray, height_px: int, dpi: float) -> tuple[np.ndarray, np.ndarray]:
    """Row, column of the pixels holding layout points (x right, y up, metres)."""
    u = np.asarray(points_m) / INCH_M * dpi
    return height_px - 1 - np.floor(u[..., 1]).astype(int), np.floor(u[..., 0]).astype(int)


def test_layout_is_each_panels_flat_face_uv_at_true_size(pants):
    layout = layout_pattern(pants)
    g = pants.garment
    shift = layout.marker_edges_m - g.face_uv
    for p in range(len(g.panel_names)):
        s = shift[g.face_panel == p].reshape(-1, 2)
        np.testing.assert_allclose(s, np.broadcast_to(s[0], s.shape), atol=1e-12)
    boxes = layout.panel_boxes_m
    for a in range(len(boxes)):
        for b in range(a + 1, len(boxes)):
            apart = (boxes[a, 2] < boxes[b, 0]) or (boxes[b, 2] < boxes[a, 0])
            assert apart or (boxes[a, 3] < boxes[b, 1]) or (boxes[b, 3] < boxes[a, 1])
    assert np.all(layout.marker_edges_m > 0)
    assert np.all(layout.marker_edges_m < np.array(layout.size_m))
    assert layout.gap_m == 1.5e-3
    small = new_pattern("sheet", width_m=0.1, height_m=0.1, marker_edge_m=0.006)
    assert layout_pattern(small).gap_m == pytest.approx(0.6e-3)  # a tenth of a small marker


def test_shrink_moves_every_edge_inward_by_the_offset():
    rng = np.random.default_rng(0)
    tri = rng.uniform(0, 0.05, (200, 3, 2))
    side = np.linalg.norm(np.roll(tri, -1, 1) - np.roll(tri, 1, 1), axis=2)
    d1, d2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    inradius = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / side.sum(1)
    tri = tri[inradius > 2e-3]
    small = shrink_triangles(tri, 1e-3)
    for k in range(3):
        a, b = tri[:, k], tri[:, (k + 1) % 3]
        d = (b - a) / np.linalg.norm(b - a, axis=1)[:, None]
        normal = np.stack([-d[:, 1], d[:, 0]], 1)
        opposite = tri[:, (k + 2) % 3]
        normal *= np.sign(((opposite - a) * normal).sum(1))[:, None]  # inward
        for corner in (small[:, k], small[:, (k + 1) % 3]):
            np.testing.assert_allclose(((corner - a) * normal).sum(1), 1e-3, atol=1e-12)
    with pytest.raises(ClothcapError, match="gap"):
        shrink_triangles(tri, 1.0)


def test_png_pixel_size_is_layout_size_times_dpi_and_records_dpi(pants_png):
    layout, image, info = pants_png
    expected = np.array(layout.size_m) / INCH_M * DPI
    assert np.all(np.abs(np.array(image.shape[1::-1]) - expected) <= 1)
    assert info["dpi"] == pytest.approx((DPI, DPI), abs=0.01)


def test_png_shows_each_marker_in_its_printed_colour_at_its_centroid(pants, pants_png):
    layout, image, _ = pants_png
    rows, cols = _pixels(layout.marker_edges_m.mean(axis=1), image.shape[0], DPI)
    expected = np.round(pants.printed_rgb * 255).astype(np.uint8)
    np.testing.assert_array_equal(image[rows, cols], expected)


def test_png_edges_shared_by_neighbouring_markers_are_white_gap(pants, pants_png):
    layout, image, _ = pants_png
    nb = pants.neighbours
    f, k = np.nonzero(nb >= 0)
    n = nb[f, k]
    same_panel = pants.garment.face_panel[f] == pants.garment.face_panel[n]
    f, k = f[same_panel], k[same_panel]
    a, b = layout.marker_edges_m[f, k], layout.marker_edges_m[f, (k + 1) % 3]
    for t in (0.2, 0.5, 0.8):
        rows, cols = _pixels(a + t * (b - a), image.shape[0], DPI)
        assert np.all(image[rows, cols] == 255)
    # The printed triangle's edge lies gap / 2 inside the marker's edge: 1.5 pixels either side
    # of it (pixels then clear of antialiasing) are white and the marker's colour.
    mid = a + 0.5 * (b - a)
    inward = layout.marker_edges_m[f].mean(axis=1) - mid
    inward /= np.linalg.norm(inward, axis=1)[:, None]
    px = INCH_M / DPI
    rows, cols = _pixels(mid + inward * (GAP_M / 2 - 1.5 * px), image.shape[0], DPI)
    assert np.all(image[rows, cols] == 255)
    rows, cols = _pixels(mid + inward * (GAP_M / 2 + 1.5 * px), image.shape[0], DPI)
    np.testing.assert_array_equal(
        image[rows, cols], np.round(pants.printed_rgb[f] * 255).astype(np.uint8)
    )


def test_seam_notches_label_edges_that_are_one_edge_of_the_sewn_garment(pants):
    layout = layout_pattern(pants)
    g = pants.garment
    # Independent count from the pants template: crotch k edges, waist ring 2 (n - k) edges,
    # and the wrap seam of each tube, one edge per triangle strip.
    edge = g.marker_edge_m
    n = round(0.3 / edge)
    k = max(1, n // 4)
    leg_rows, waist_rows = round(0.3 / (edge * math.sqrt(3) / 2)), round(0.1 / (edge * 0.866))
    assert len(layout.seam_pairs) == k + 2 * (n - k) + 2 * leg_rows + waist_rows
    marker, corner = layout.seam_pairs[..., 0], layout.seam_pairs[..., 1]
    v0, v1 = g.faces[marker, corner], g.faces[marker, (corner + 1) % 3]
    ends = np.sort(np.stack([v0, v1], axis=-1), axis=-1)
    np.testing.assert_array_equal(ends[:, 0], ends[:, 1])  # both sides: the same mesh edge
    assert len(set(layout.notch_labels)) == len(layout.notch_labels) > 0
    texts = [t.text for t in layout.texts]
    assert all(texts.count(label) == 2 for label in layout.notch_labels)
    assert len(layout.seam_names) == 6  # two leg wraps, waist wrap, crotch, two leg-waist
    # Seam lines are drawn outside their marker, beyond the edge.
    dashed = layout.dashed_lines_m.reshape(len(marker), 2, 2, 2)
    centroid = layout.marker_edges_m[marker].mean(axis=2)
    edge_mid = (
        layout.marker_edges_m[marker, corner] + layout.marker_edges_m[marker, (corner + 1) % 3]
    ) / 2
    line_mid = dashed.mean(axis=2)
    assert np.all(
        np.linalg.norm(line_mid - centroid, axis=-1) > np.linalg.norm(edge_mid - centroid, axis=-1)
    )
    assert len(layout_pattern(new_pattern("sheet", width_m=0.2, height_m=0.2)).seam_pairs) == 0


def _page_tiles(reader: PdfReader) -> list[dict]:
    pattern = re.compile(
        r"row (\d+) of (\d+), column (\d+) of (\d+).*?tile x ([-\d.]+) to ([-\d.]+) mm, "
        r"y ([-\d.]+) to ([-\d.]+) mm of a ([\d.]+) x ([\d.]+) mm layout",
        re.S,
    )
    tiles = []
    for page in reader.pages:
        m = pattern.search(page.extract_text())
        assert m, "page label missing"
        r, nr, c, nc = (int(v) for v in m.groups()[:4])
        x0, x1, y0, y1, w, h = (float(v) * 1e-3 for v in m.groups()[4:])
        tiles.append(dict(r=r, c=c, nr=nr, nc=nc, x0=x0, x1=x1, y0=y0, y1=y1, w=w, h=h))
    return tiles


def _fill_colours(reader: PdfReader) -> set[tuple[int, int, int]]:
    colours = set()
    for page in reader.pages:
        for operands, op in ContentStream(page.get_contents(), reader).operations:
            if op == b"rg":
                colours.add(tuple(int(round(float(v) * 255)) for v in operands))
    return colours


def test_pdf_tiles_pages_of_the_requested_size_covering_the_layout(pants, tmp_path):
    layout = layout_pattern(pants)
    overlap = 0.01
    path = save_pdf(layout, tmp_path / "pants.pdf", page="a4", overlap_m=overlap)
    reader = PdfReader(path)
    pw, ph = (s / POINT_M for s in PAGE_SIZES_M["a4"])
    assert len(reader.pages) > 1
    for page in reader.pages:
        assert float(page.mediabox.width) == pytest.approx(pw, abs=0.01)
        assert float(page.mediabox.height) == pytest.approx(ph, abs=0.01)
    tiles = _page_tiles(reader)
    tw, th = tiles[0]["x1"] - tiles[0]["x0"], tiles[0]["y1"] - tiles[0]["y0"]
    assert tw <= PAGE_SIZES_M["a4"][0] - 0.02 + 1e-4 and th <= PAGE_SIZES_M["a4"][1] - 0.02
    # The fewest columns and rows of such tiles that reach across the layout.
    w, h = layout.size_m
    assert tiles[0]["nc"] == math.ceil((w - overlap) / (tw - overlap))
    assert tiles[0]["nr"] == math.ceil((h - overlap) / (th - overlap))
    by_cell = {(t["r"], t["c"]): t for t in tiles}
    for (r, c), t in by_cell.items():
        if (r, c + 1) in by_cell:
            assert t["x1"] - by_cell[(r, c + 1)]["x0"] == pytest.approx(overlap, abs=2e-4)
        if (r + 1, c) in by_cell:
            assert by_cell[(r + 1, c)]["y1"] - t["y0"] == pytest.approx(overlap, abs=2e-4)
    # Every marker lies within the tiles printed, and every marker colour is drawn.
    corners = layout.marker_corners_m.reshape(-1, 2)
    covered = np.zeros(len(corners), dtype=bool)
    for t in tiles:
        covered |= (
            (corners[:, 0] >= t["x0"] - 1e-4)
            & (corners[:, 0] <= t["x1"] + 1e-4)
            & (corners[:, 1] >= t["y0"] - 1e-4)
            & (corners[:, 1] <= t["y1"] + 1e-4)
        )
    assert covered.all()
    expected = {tuple(c) for c in np.round(pants.printed_rgb * 255).astype(int).tolist()}
    assert expected <= _fill_colours(reader)


def test_single_page_pdf_draws_every_marker_at_true_scale(pants, tmp_path):
    layout = layout_pattern(pants)
    reader = PdfReader(save_pdf(layout, tmp_path / "one.pdf", single_page=True))
    assert len(reader.pages) == 1
    page = reader.pages[0]
    assert float(page.mediabox.width) * POINT_M == pytest.approx(layout.size_m[0], abs=1e-5)
    assert float(page.mediabox.height) * POINT_M == pytest.approx(layout.size_m[1], abs=1e-5)
    tris, colours, fill, pts = [], [], None, []
    for operands, op in ContentStream(page.get_contents(), reader).operations:
        if op == b"rg":
            fill = [float(v) for v in operands]
        elif op in (b"m", b"l"):
            pts.append([float(v) for v in operands])
        elif op in (b"f", b"f*"):
            if len(pts) == 3:
                tris.append(pts)
                colours.append(fill)
            pts = []
        elif op in (b"S", b"n"):
            pts = []
    tris = np.array(tris) * POINT_M
    assert len(tris) == pants.n_markers
    order_pdf = np.lexsort(tris.mean(axis=1).round(6).T)
    order_layout = np.lexsort(layout.marker_corners_m.mean(axis=1).round(6).T)
    np.testing.assert_allclose(tris[order_pdf], layout.marker_corners_m[order_layout], atol=1e-6)
    np.testing.assert_array_equal(
        np.round(np.array(colours)[order_pdf] * 255),
        np.round(pants.printed_rgb[order_layout] * 255),
    )


def test_bad_extension_dpi_gap_or_page_is_a_clothcap_error(pants, tmp_path):
    layout = layout_pattern(pants)
    with pytest.raises(ClothcapError, match="unknown print format"):
        print_format(tmp_path / "pattern.jpg")
    for dpi in (0, -10, float("nan"), "lots"):
        with pytest.raises(ClothcapError, match="DPI"):
            save_png(layout, tmp_path / "x.png", dpi=dpi)
    with pytest.raises(ClothcapError, match="gap"):
        layout_pattern(pants, gap_m=0.05)
    with pytest.raises(ClothcapError, match="page size"):
        save_pdf(layout, tmp_path / "x.pdf", page="a0")
    assert not any(tmp_path.iterdir())  # nothing half-written


def test_cli_prints_png_and_pdf_and_rejects_unknown_format(tmp_path):
    runner = CliRunner()
    pat = new_pattern("sheet", seed=2, width_m=0.25, height_m=0.2)
    save_pattern(pat, tmp_path / "p.json")
    res = runner.invoke(
        main,
        [
            "pattern",
            "print",
            str(tmp_path / "p.json"),
            "--out",
            str(tmp_path / "p.png"),
            "--dpi",
            "60",
            "--gap",
            "2",
        ],
    )
    assert res.exit_code == 0, res.output
    with Image.open(tmp_path / "p.png") as im:
        assert im.info["dpi"] == pytest.approx((60, 60), abs=0.01)
    res = runner.invoke(
        main,
        [
            "pattern",
            "print",
            str(tmp_path / "p.json"),
            "-o",
            str(tmp_path / "p.pdf"),
            "--page",
            "letter",
        ],
    )
    assert res.exit_code == 0, res.output
    w, h = (float(v) for v in PdfReader(tmp_path / "p.pdf").pages[0].mediabox[2:])
    assert (w, h) == pytest.approx((612, 792), abs=0.01)
    res = runner.invoke(
        main, ["pattern", "print", str(tmp_path / "p.json"), "-o", str(tmp_path / "p.tif")]
    )
    assert res.exit_code == 2 and "unknown print format" in res.output
    res = runner.invoke(
        main,
        [
            "pattern",
            "print",
            str(tmp_path / "p.json"),
            "-o",
            str(tmp_path / "q.png"),
            "--dpi",
            "-1",
        ],
    )
    assert res.exit_code == 2 and "DPI" in res.output
