"""The HTML capture report: self-contained, the paper's summary table, sections, mesh data."""

from __future__ import annotations

import base64
import json
import re
import xml.etree.ElementTree as ET
from html.parser import HTMLParser
from pathlib import Path

import cv2
import numpy as np
import pytest

from clothcap.analysis import report as report_mod
from clothcap.analysis.overlay import (
    IDENTIFIED_RGB,
    LINK_RGB,
    UNIDENTIFIED_RGB,
    draw_overlay,
    overlay_png,
)
from clothcap.analysis.plots import budget_rows, plot_information_budget
from clothcap.analysis.report import (
    MESH_BYTES_LIMIT,
    TEXTURE_DPI,
    TEXTURE_PIXELS_LIMIT,
    VIEW_DIR,
    VIEW_TILT_DEG,
    build_report,
)
from clothcap.camera.model import CameraGroup, look_at
from clothcap.pattern.design import new_pattern
from clothcap.pattern.texture import pattern_texture
from clothcap.store.capture import open_capture
from clothcap.workflow import run_capture
from tests._tiny_capture import copy_capture, tiny_capture

PANTS = {"total_markers": 3060, "recovered": 2405.0, "colour_bits": 5.1, "strain_bits": 9.4}
FIGURE_6 = [  # the paper's figure 6 columns: 1st, 2nd and 4th iteration
    {"label": "1st", "n_neighbours": 3, "colour_bits": 5.0, "ambiguity_bits": 1.6},
    {
        "label": "2nd",
        "n_neighbours": 2,
        "colour_bits": 5.0,
        "strain_bits": 7.0,
        "ambiguity_bits": 1.6,
    },
    {"label": "4th", "n_neighbours": 0, "colour_bits": 5.0, "strain_bits": 9.0},
]


def _rig(n: int = 8, size=(640, 480)) -> CameraGroup:
    angles = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return CameraGroup(
        tuple(
            look_at(f"cam{i}", [2.5 * np.cos(a), 2.5 * np.sin(a), 1.5], [0, 0, 1.0], size)
            for i, a in enumerate(angles)
        )
    )


def _mesh(t: int, v: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    verts = (rng.random((t, v, 3)) * [0.8, 0.6, 1.2] + [-0.4, -0.3, 0.5]).astype(np.float32)
    faces = rng.integers(0, v, (2 * v, 3))
    flags = rng.integers(1, 4, (t, v)).astype(np.uint8)
    return {"vertices": verts, "faces": faces, "flags": flags, "fps": 30.0}


class _Tables(HTMLParser):
    """Collects table rows as lists of cell texts, by table id."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: dict[str, list[list[str]]] = {}
        self._table = self._row = self._cell = None

    def handle_starttag(self, tag, attrs):
        if tag == "table":
            self._table = self.tables.setdefault(dict(attrs).get("id", ""), [])
        elif tag == "tr" and self._table is not None:
            self._row = []
            self._table.append(self._row)
        elif tag in ("td", "th") and self._row is not None:
            self._cell = []

    def handle_endtag(self, tag):
        if tag in ("td", "th") and self._cell is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "table":
            self._table = None

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def _rows(page: str, table_id: str) -> dict[str, str]:
    parser = _Tables()
    parser.feed(page)
    return {r[0]: r[1] for r in parser.tables[table_id][1:]}


def _viewer_data(page: str) -> dict:
    m = re.search(r'<script id="viewer-data" type="application/json">(.*?)</script>', page, re.S)
    return json.loads(m.group(1).replace("<\\/", "</"))


def _decode(b64: str, dtype) -> np.ndarray:
    return np.frombuffer(base64.b64decode(b64), dtype=dtype)


def _full_report(path: Path) -> Path:
    png = overlay_png(
        np.zeros((40, 60, 3), np.uint8), [[10.0, 10.0], [30.0, 20.0]], [[0, 1]], [3, -1]
    )
    return build_report(
        path,
        title="Pants <dance>",
        summary=dict(PANTS, ground_truth={"median position error (mm)": 1.75}),
        per_frame={"recovered_percentage": np.linspace(70, 90, 12), "hole_fraction": np.ones(12)},
        per_camera={"cam0": np.array([10, 12, 14]), "cam1": 9},
        reprojection_px=np.abs(np.random.default_rng(0).normal(0, 0.5, 300)),
        budget_iterations=FIGURE_6,
        stage_seconds={"detect": 1.5, "correspond": 3.25},
        overlays=[("cam0 frame 3", png)],
        mesh=_mesh(5, 50),
        cameras=_rig(3),
    )


def test_report_is_self_contained_with_no_network_references(tmp_path):
    page = _full_report(tmp_path / "r.html").read_text()
    attrs = re.findall(r"""\b(?:src|href)\s*=\s*["']([^"']*)""", page)
    assert attrs, "expected images and nav links"
    assert all(a.startswith(("data:", "#")) for a in attrs), sorted(set(a[:40] for a in attrs))
    assert not re.search(r"<link\b|<script[^>]*\bsrc=|@import|\burl\(\s*['\"]?https?:", page)
    assert "window.THREE = (function" in page and "OrbitControls" in page
    assert "Pants &lt;dance&gt;" in page  # the title is escaped


def test_summary_derives_section_6_1_pants_figures(tmp_path):
    # 8 cameras at 640x480, 3060 markers of which 2405 recovered: the paper's pants capture
    # has 79%, 11.6 bits needed and 979 markers per megapixel (section 6.1, figure 3).
    page = build_report(
        tmp_path / "r.html", title="pants", summary=PANTS, cameras=_rig(8)
    ).read_text()
    rows = _rows(page, "summary-table")
    assert rows["# cameras"] == "8"
    assert rows["resolution"] == "640x480"
    assert rows["total markers"] == "3060"
    assert rows["recovered"] == "2405.0"
    assert rows["percentage"] == "79%"
    assert rows["bits needed"] == "11.6"
    assert rows["colour bits"] == "5.1"
    assert rows["strain bits"] == "9.4"
    assert rows["markers per megapixel"] == "979"
    assert list(rows)[:9] == [label for _, label, _ in report_mod._SUMMARY_ROWS]


def test_summary_table_holds_the_given_numbers_and_ground_truth_errors(tmp_path):
    summary = {
        "cameras": 18,
        "resolution": "900x600",
        "total_markers": 4793,
        "recovered": 4361,
        "percentage": 91.0,
        "bits_needed": 12.2,
        "colour_bits": 6.4,
        "strain_bits": 11.4,
        "markers_per_megapixel": 448.7,
        "mean_hole_fraction": 0.125,
        "ground_truth": {"median position error (mm)": 1.75, "identity errors": 3},
    }
    page = build_report(tmp_path / "r.html", title="table cloth", summary=summary).read_text()
    rows = _rows(page, "summary-table")
    assert rows == {
        "# cameras": "18",
        "resolution": "900x600",
        "total markers": "4793",
        "recovered": "4361.0",
        "percentage": "91%",
        "bits needed": "12.2",
        "colour bits": "6.4",
        "strain bits": "11.4",
        "markers per megapixel": "449",
        "mean hole fraction": "0.125",
    }
    gt = _rows(page, "ground-truth-table")
    assert gt == {"median position error (mm)": "1.75", "identity errors": "3"}


SECTIONS = {
    "summary": {"summary": PANTS},
    "cameras": {"cameras": _rig(2)},
    "per-frame": {"per_frame": {"hole_fraction": np.linspace(0, 0.2, 8)}},
    "per-camera": {"per_camera": {"cam0": 10, "cam1": np.array([3, 4])}},
    "reprojection": {"reprojection_px": np.array([0.1, 0.5, 0.2])},
    "budget": {"budget_iterations": FIGURE_6},
    "stages": {"stage_seconds": {"detect": 2.0}},
    "overlays": {"overlays": [("c", overlay_png(np.zeros((8, 8, 3), np.uint8), [[4.0, 4.0]]))]},
    "viewer": {"mesh": _mesh(2, 10)},
}


@pytest.mark.parametrize("section", sorted(SECTIONS))
def test_each_section_present_exactly_when_its_data_is_given(tmp_path, section):
    page = build_report(tmp_path / "r.html", title="t", **SECTIONS[section]).read_text()
    present = set(re.findall(r'<section id="section-([a-z-]+)"', page))
    expected = {section} | ({"summary"} if section == "cameras" else set())
    assert present == expected
    if section != "viewer":
        assert "viewer-data" not in page and "window.THREE" not in page


def test_empty_report_has_only_its_title(tmp_path):
    page = build_report(tmp_path / "r.html", title="nothing yet").read_text()
    assert "<section" not in page and "<h1>nothing yet</h1>" in page


def test_plots_are_valid_svg_images(tmp_path):
    page = _full_report(tmp_path / "r.html").read_text()
    svgs = re.findall(r'src="data:image/svg\+xml;base64,([^"]+)"', page)
    assert len(svgs) == 5  # per frame, per camera, reprojection, budget, stages
    for b64 in svgs:
        root = ET.fromstring(base64.b64decode(b64))
        assert root.tag.endswith("svg")


def test_budget_rows_reproduce_figure_6_totals():
    rows = budget_rows(FIGURE_6)
    assert [round(r["information_bits"], 1) for r in rows] == [18.4, 20.4, 14.0]
    given = budget_rows([dict(FIGURE_6[0], information_bits=17.0)])
    assert given[0]["information_bits"] == 17.0
    # Without A, the ambiguity is what the given total leaves out: (3 + 1) 5 + 2 - 20.4.
    stats = {"n_neighbours": 3, "colour_bits": 5.0, "strain_bits": 2.0, "information_bits": 20.4}
    assert budget_rows([dict(stats, matched=40)])[0]["ambiguity_bits"] == pytest.approx(1.6)
    with pytest.raises(ValueError, match="n_neighbours"):
        budget_rows([{"colour_bits": 5.0}])
    assert "bits needed 11.6" in plot_information_budget(FIGURE_6, bits_needed=11.6)


def test_budget_table_lists_figure_6_quantities(tmp_path):
    page = build_report(tmp_path / "r.html", title="t", budget_iterations=FIGURE_6).read_text()
    parser = _Tables()
    parser.feed(page)
    table = {r[0]: r[1:] for r in parser.tables["budget-table"]}
    assert table[""] == ["1st", "2nd", "4th"]
    assert table["Neighbours (N)"] == ["3", "2", "0"]
    assert table["Strain (S)"] == ["0.0", "7.0", "9.0"]
    assert table["Total bits (I)"] == ["18.4", "20.4", "14.0"]


def test_mesh_embeds_float32_exactly_with_flags_and_faces(tmp_path):
    mesh = _mesh(6, 40)
    page = build_report(tmp_path / "r.html", title="t", mesh=mesh).read_text()
    data = _viewer_data(page)
    assert data["vertices"]["dtype"] == "float32" and data["stride"] == 1
    verts = _decode(data["vertices"]["b64"], "<f4").reshape(6, 40, 3)
    np.testing.assert_array_equal(verts, mesh["vertices"])
    np.testing.assert_array_equal(
        _decode(data["flags_b64"], np.uint8).reshape(6, 40), mesh["flags"]
    )
    np.testing.assert_array_equal(_decode(data["faces_b64"], "<u4").reshape(-1, 3), mesh["faces"])
    assert 'id="viewer-play"' in page and 'id="viewer-timeline"' in page and 'max="5"' in page


def test_long_sequence_3000_vertices_500_frames_stays_under_20_mb_at_full_length(tmp_path):
    mesh = _mesh(500, 3000)
    path = build_report(tmp_path / "r.html", title="t", mesh=mesh, cameras=_rig(4))
    assert path.stat().st_size < 20e6
    data = _viewer_data(path.read_text())
    assert data["stride"] == 1 and data["n_frames"] == 500
    assert data["vertices"]["dtype"] == "int16"
    q = _decode(data["vertices"]["b64"], "<i2").reshape(500, 3000, 3).astype(np.float64)
    decoded = np.asarray(data["vertices"]["offset"]) + np.asarray(data["vertices"]["scale"]) * q
    extent = np.ptp(mesh["vertices"].reshape(-1, 3), axis=0)
    err = np.abs(decoded - mesh["vertices"]).max(axis=(0, 1))
    assert np.all(err <= extent / 65535 * 0.5 + 1e-7), err


def test_sequence_beyond_the_limit_is_subsampled_with_a_note(tmp_path):
    # 1000 frames of 3000 int16 vertices and flags are 21 MB: every second frame fits 12 MB.
    mesh = _mesh(1000, 3000)
    path = build_report(tmp_path / "r.html", title="t", mesh=mesh)
    page = path.read_text()
    data = _viewer_data(page)
    assert data["stride"] == 2 and data["n_frames"] == 500 and data["n_frames_total"] == 1000
    assert data["frame_indices"][:3] == [0, 2, 4]
    assert len(base64.b64decode(data["vertices"]["b64"])) <= MESH_BYTES_LIMIT
    assert path.stat().st_size < 20e6
    note = re.search(r'id="viewer-subsampled">(.*?)</p>', page).group(1)
    assert "1000 frames" in note and "one frame in 2" in note


def test_frusta_start_at_camera_centres_and_reach_the_image_corners(tmp_path):
    cams = _rig(3)
    page = build_report(tmp_path / "r.html", title="t", mesh=_mesh(2, 20), cameras=cams).read_text()
    data = _viewer_data(page)
    segs = _decode(data["frusta_b64"], "<f4").reshape(len(cams), 11, 2, 3)
    for cam, s in zip(cams, segs, strict=True):
        np.testing.assert_allclose(s[:4, 0], np.broadcast_to(cam.centre, (4, 3)), atol=1e-5)
        w, h = cam.size
        corners = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        np.testing.assert_allclose(cam.project(s[:4, 1]), corners, atol=0.05)
        assert np.all(cam.depth(s[:4, 1]) > 0)
        # the 'up' triangle sits above the top image edge
        assert np.all(cam.project(s[10])[:, 1] <= 0)
    assert data["cameras"] == cams.names


def _png(uri: str) -> np.ndarray:
    assert uri.startswith("data:image/png;base64,")
    img = cv2.imdecode(np.frombuffer(base64.b64decode(uri.split(",", 1)[1]), np.uint8), 1)
    return img[..., ::-1]


def _sheet_mesh(t: int = 3) -> tuple[dict, object, object]:
    """The sheet pattern's garment over ``t`` frames with its print and UVs; the pattern and
    its texture."""
    pattern = new_pattern("sheet", seed=0)
    g = pattern.garment
    verts = np.repeat(g.rest_vertices[None], t, axis=0).astype(np.float32)
    tex = pattern_texture(pattern, TEXTURE_DPI)
    mesh = {
        "vertices": verts,
        "faces": g.faces,
        "flags": np.ones(verts.shape[:2], np.uint8),
        "fps": 24.0,
        "texture": tex.image,
        "face_uvs": tex.face_uvs,
    }
    return mesh, tex, pattern


def test_texture_and_per_corner_uvs_are_embedded_in_face_order(tmp_path):
    mesh, tex, pattern = _sheet_mesh()
    page = build_report(tmp_path / "r.html", title="t", mesh=mesh).read_text()
    data = _viewer_data(page)
    faces = _decode(data["faces_b64"], "<u4").reshape(-1, 3)
    uvs = _decode(data["uvs_b64"], "<f4").reshape(-1, 2)
    assert len(uvs) == 3 * len(faces) == 3 * len(mesh["faces"])
    np.testing.assert_array_equal(uvs.reshape(-1, 3, 2), tex.face_uvs.astype(np.float32))
    image = _png(data["texture"])
    assert image.shape == tex.image.shape
    np.testing.assert_array_equal(image, tex.image)  # the print, losslessly
    # Face m's UVs enclose marker m's printed colour in the embedded image (v up: row (1 - v) h).
    h, w = image.shape[:2]
    centroid = uvs.reshape(-1, 3, 2).mean(axis=1)
    sampled = image[((1 - centroid[:, 1]) * h).astype(int), (centroid[:, 0] * w).astype(int)]
    printed = np.round(pattern.printed_rgb * 255)
    assert np.abs(sampled.astype(int) - printed).max() <= 2
    assert 'id="viewer-colour"' in page and 'id="viewer-fit"' in page


def test_large_texture_is_scaled_down_and_untextured_meshes_have_no_uvs(tmp_path):
    mesh, tex, _ = _sheet_mesh(2)
    mesh["texture"] = cv2.resize(tex.image, None, fx=3, fy=3, interpolation=cv2.INTER_NEAREST)
    data = _viewer_data(build_report(tmp_path / "r.html", title="t", mesh=mesh).read_text())
    image = _png(data["texture"])
    assert image.shape[0] * image.shape[1] <= TEXTURE_PIXELS_LIMIT
    ratio = mesh["texture"].shape[1] / mesh["texture"].shape[0]
    assert image.shape[1] / image.shape[0] == pytest.approx(ratio, rel=0.01)
    plain = _viewer_data(
        build_report(tmp_path / "p.html", title="t", mesh=_mesh(2, 10)).read_text()
    )
    assert "texture" not in plain and "uvs_b64" not in plain


def test_first_view_faces_the_cloth_from_the_default_side(tmp_path):
    tilt = np.cos(np.deg2rad(VIEW_TILT_DEG))
    mesh, _, _ = _sheet_mesh(2)  # the sheet's rest shape lies in the x-y plane
    flat = _viewer_data(build_report(tmp_path / "f.html", title="t", mesh=mesh).read_text())
    view = np.asarray(flat["bounds"]["view_dir"])
    assert view @ [0, 0, 1] == pytest.approx(tilt) and np.linalg.norm(view) == pytest.approx(1)
    assert view[:2] @ np.asarray(VIEW_DIR[:2]) > 0  # leaning towards VIEW_DIR
    hung = dict(mesh, vertices=mesh["vertices"][..., [0, 2, 1]])  # in the x-z plane
    data = _viewer_data(build_report(tmp_path / "h.html", title="t", mesh=hung).read_text())
    view = np.asarray(data["bounds"]["view_dir"])
    assert view @ [0, -1, 0] == pytest.approx(tilt)  # from VIEW_DIR's side (-y)
    lo, hi = np.asarray(data["bounds"]["lo"]), np.asarray(data["bounds"]["hi"])
    np.testing.assert_allclose(lo, hung["vertices"].reshape(-1, 3).min(0), atol=1e-6)
    np.testing.assert_allclose(hi, hung["vertices"].reshape(-1, 3).max(0), atol=1e-6)


def test_the_picture_leads_the_page_beside_the_summary(tmp_path):
    page = _full_report(tmp_path / "r.html").read_text()
    order = re.findall(r'<section id="section-([a-z-]+)"', page)
    assert order[:3] == ["viewer", "summary", "cameras"]
    lead = re.search(
        r'<div class="lead">\s*<section id="section-(\w+)".*?</section>\s*'
        r'<section id="section-(\w+)"',
        page,
        re.S,
    )
    assert lead.groups() == ("viewer", "summary")
    png = overlay_png(np.zeros((8, 8, 3), np.uint8), [[4.0, 4.0]])
    kw = {"summary": PANTS, "reprojection_px": np.array([0.1, 0.2])}
    page = build_report(tmp_path / "o.html", title="t", overlays=[("c", png)], **kw).read_text()
    order = re.findall(r'<section id="section-([a-z-]+)"', page)
    assert order == ["overlays", "summary", "reprojection"] and '<div class="lead">' in page
    page = build_report(tmp_path / "s.html", title="t", **kw).read_text()
    assert '<div class="lead">' not in page


def test_studio_capture_report_wears_the_print_with_the_pattern_uvs(tmp_path):
    root = copy_capture(tiny_capture(12), tmp_path / "cap")
    for _ in run_capture(open_capture(root), progress=False):
        pass
    cap = open_capture(root)
    page = (root / "report.html").read_text()
    data = _viewer_data(page)
    tex = pattern_texture(cap.pattern, TEXTURE_DPI)
    faces = _decode(data["faces_b64"], "<u4").reshape(-1, 3)
    np.testing.assert_array_equal(faces, cap.pattern.garment.faces)
    uvs = _decode(data["uvs_b64"], "<f4")
    assert uvs.size == 3 * len(faces) * 2
    np.testing.assert_array_equal(uvs.reshape(-1, 3, 2), tex.face_uvs.astype(np.float32))
    assert _png(data["texture"]).shape == tex.image.shape
    assert page.index('id="section-viewer"') < page.index('id="summary-table"')


def test_bad_mesh_and_overlay_inputs_are_rejected(tmp_path):
    bad = _mesh(3, 10)
    bad["flags"] = bad["flags"][:2]
    with pytest.raises(ValueError, match="flags"):
        build_report(tmp_path / "r.html", title="t", mesh=bad)
    bad = _mesh(3, 10)
    bad["faces"] = bad["faces"] + 10
    with pytest.raises(ValueError, match="faces"):
        build_report(tmp_path / "r.html", title="t", mesh=bad)
    bad = _mesh(3, 10)
    bad["vertices"][1, 2, 0] = np.nan
    with pytest.raises(ValueError, match="finite"):
        build_report(tmp_path / "r.html", title="t", mesh=bad)
    with pytest.raises(ValueError, match="PNG"):
        build_report(tmp_path / "r.html", title="t", overlays=[("x", b"GIF89a")])
    good, _, _ = _sheet_mesh(2)
    for change, match in (
        ({"face_uvs": good["face_uvs"][:-1]}, "face_uvs"),
        ({"texture": good["texture"][..., 0]}, "texture"),
        ({"texture": good["texture"].astype(np.float32)}, "texture"),
        ({"face_uvs": np.where(True, np.nan, good["face_uvs"])}, "finite"),
    ):
        with pytest.raises(ValueError, match=match):
            build_report(tmp_path / "r.html", title="t", mesh=dict(good, **change))
    alone = {k: v for k, v in good.items() if k != "face_uvs"}
    with pytest.raises(ValueError, match="both"):
        build_report(tmp_path / "r.html", title="t", mesh=alone)
    assert not (tmp_path / "r.html").exists()


def test_report_write_is_atomic(tmp_path, monkeypatch):
    target = tmp_path / "r.html"
    target.write_text("old report")

    def half_then_fail(self, data):
        with open(self, "wb") as f:
            f.write(data[: len(data) // 2])
        raise OSError("disk full")

    monkeypatch.setattr(Path, "write_bytes", half_then_fail)
    with pytest.raises(OSError, match="disk full"):
        build_report(target, title="new", summary=PANTS)
    monkeypatch.undo()
    assert target.read_text() == "old report"
    assert [p.name for p in tmp_path.iterdir()] == ["r.html"]
    build_report(target, title="new", summary=PANTS)
    assert target.read_text().rstrip().endswith("</html>")
    assert [p.name for p in tmp_path.iterdir()] == ["r.html"]


def test_overlay_draws_identified_unidentified_markers_and_links():
    image = np.full((60, 80, 3), 40, np.uint8)
    px = np.array([[10.0, 10.0], [60.0, 10.0], [35.0, 45.0]])
    out = draw_overlay(image, px, links=[[0, 1]], identities=[7, -1, 12], scale=2, show_ids=False)
    assert out.shape == (120, 160, 3) and out.dtype == np.uint8

    def near(xy, rgb, r=1):
        x, y = np.round((np.asarray(xy) + 0.5) * 2 - 0.5).astype(int)
        patch = out[y - r : y + r + 1, x - r : x + r + 1].reshape(-1, 3).astype(int)
        return (np.abs(patch - rgb).max(axis=1) < 50).any()

    radius = 3.0
    assert near(px[0] + [radius, 0], IDENTIFIED_RGB)  # on marker 0's ring
    assert near(px[2] - [radius, 0], IDENTIFIED_RGB)
    assert near(px[1] + [0, radius], UNIDENTIFIED_RGB)
    assert near((px[0] + px[1]) / 2, LINK_RGB)  # the middle of the 0-1 link
    assert not near((px[0] + px[2]) / 2, LINK_RGB)  # no link drawn between 0 and 2
    assert (out[110:, :10] == 40).all()  # far from every marker the image is untouched

    with_ids = draw_overlay(image, px, identities=[7, -1, 12], scale=2)
    text = (with_ids.astype(int) - out.astype(int) != 0).any(axis=2)
    assert text[:, :60].any() and text[60:, 60:110].any()  # labels near markers 0 and 2

    png = overlay_png(image, px, [[0, 1]], [7, -1, 12], show_ids=False)
    decoded = cv2.cvtColor(
        cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )
    np.testing.assert_array_equal(decoded, out)


def test_overlay_rejects_bad_links_and_identities():
    image = np.zeros((10, 10, 3), np.uint8)
    with pytest.raises(ValueError, match="links"):
        draw_overlay(image, [[1.0, 1.0]], links=[[0, 1]])
    with pytest.raises(ValueError, match="identities"):
        draw_overlay(image, [[1.0, 1.0]], identities=[1, 2])
    with pytest.raises(ValueError, match="uint8"):
        draw_overlay(image.astype(float), [[1.0, 1.0]])
