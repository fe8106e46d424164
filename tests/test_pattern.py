"""Garment patterns: lattice geometry, seams, neighbour colours, the pattern file."""

import json

import numpy as np
import pytest

from clothcap import ClothcapError
from clothcap.pattern import (
    face_neighbours,
    load_pattern,
    new_pattern,
    plane_distance,
    save_pattern,
)
from clothcap.pattern.colour import linear_to_srgb, plane_to_rgb, rgb_to_plane, srgb_to_linear
from clothcap.pattern.design import CAMERA_MIN_SATURATION, CAMERA_VALUE, MIN_SATURATION
from tests._cli_checks import _cli, _one_line_error


@pytest.fixture(scope="module", params=["sheet", "tube", "pants"])
def pattern(request):
    sizes = {"tube": {"marker_edge_m": 0.02}}.get(request.param, {})
    return new_pattern(request.param, seed=3, **sizes)


def _edges(pattern):
    a = np.repeat(np.arange(pattern.n_markers), 3)
    b = pattern.neighbours.ravel()
    keep = b >= 0
    return a[keep], b[keep]


def test_markers_are_equilateral_triangles_of_the_marker_edge(pattern):
    g = pattern.garment
    corners = g.face_uv
    lengths = np.linalg.norm(corners - np.roll(corners, -1, axis=1), axis=2)
    np.testing.assert_allclose(lengths, g.marker_edge_m, rtol=1e-9)
    # counter-clockwise in the flat layout
    e1, e2 = corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]
    assert np.all(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] > 0)


def test_every_edge_neighbour_is_dissimilar_in_the_colour_plane(pattern):
    a, b = _edges(pattern)
    d = plane_distance(pattern.reference_plane[a], pattern.reference_plane[b])
    assert d.min() >= pattern.min_neighbour_distance
    # the printed 8-bit colours are what the reference was measured from
    np.testing.assert_allclose(rgb_to_plane(pattern.printed_rgb), pattern.reference_plane)


def test_colours_span_the_hue_saturation_gamut(pattern):
    plane = pattern.reference_plane
    hue = np.arctan2(plane[:, 1], plane[:, 0])
    counts, _ = np.histogram(hue, bins=12, range=(-np.pi, np.pi))
    assert counts.min() > 0.5 * counts.mean()
    sat = np.hypot(plane[:, 0], plane[:, 1])
    assert sat.max() > 0.95 and sat.min() < 0.45


def test_neighbour_relation_is_symmetric(pattern):
    a, b = _edges(pattern)
    pairs = set(zip(a.tolist(), b.tolist(), strict=True))
    assert all((j, i) in pairs for i, j in pairs)
    # neighbours share exactly the edge they are listed across
    f = pattern.garment.faces
    for k in range(3):
        i = np.flatnonzero(pattern.neighbours[:, k] >= 0)
        j = pattern.neighbours[i, k]
        edge = np.sort(np.stack([f[i, k], f[i, (k + 1) % 3]], 1), 1)
        shared = [np.isin(edge[:, c], f[j]).all() for c in range(1)]
        assert all(shared)
        assert np.all((f[j] == edge[:, :1]).any(1) & (f[j] == edge[:, 1:]).any(1))


def test_seams_join_panels_into_one_manifold_mesh(pattern):
    g = pattern.garment
    n_boundary = int((pattern.neighbours < 0).sum())
    if g.template == "sheet":
        assert not g.seam_vertices.any()
        rows = int(round(pattern.params["height_m"] / (g.marker_edge_m * np.sqrt(3) / 2)))
        cols = int(round(pattern.params["width_m"] / g.marker_edge_m))
        assert pattern.n_markers == rows * (2 * cols - 1)
    elif g.template == "tube":
        # a tube has only its two end rings as boundary: 2 x circumference edges
        cols = int(round(pattern.params["circumference_m"] / g.marker_edge_m))
        assert n_boundary == 2 * cols
    else:
        # pants: two ankle rings and the waist's top ring
        assert set(g.panel_names) == {"leg_left", "leg_right", "waist"}
        period = g.panel_period_m
        assert n_boundary == round((period[0] + period[1] + period[2]) / g.marker_edge_m)
    if g.template != "sheet":
        # the sewn vertices are shared: every seam vertex belongs to faces on both sides
        assert g.seam_vertices.any()
        crossing = pattern.neighbours >= 0
        i, k = np.nonzero(crossing)
        j = pattern.neighbours[i, k]
        du = np.abs(g.face_uv[i].mean(1)[:, 0] - g.face_uv[j].mean(1)[:, 0])
        assert (du > 2 * g.marker_edge_m).any()  # some neighbours lie across a seam
    # Euler characteristic: sheet is a disk (1), tube an annulus (0), pants a pair of pants (-1)
    f = g.faces
    edges = np.unique(
        np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1), axis=0
    )
    chi = g.n_vertices - len(edges) + len(f)
    assert chi == {"sheet": 1, "tube": 0, "pants": -1}[g.template]


def test_face_neighbours_rejects_non_manifold_mesh():
    faces = np.array([[0, 1, 2], [1, 0, 3], [0, 1, 4]])
    with pytest.raises(ClothcapError, match="non-manifold"):
        face_neighbours(faces)


def test_same_seed_gives_identical_file_and_different_seed_a_different_one(tmp_path):
    p1 = save_pattern(new_pattern("sheet", seed=7), tmp_path / "a.json")
    p2 = save_pattern(new_pattern("sheet", seed=7), tmp_path / "b.json")
    p3 = save_pattern(new_pattern("sheet", seed=8), tmp_path / "c.json")
    assert p1.read_bytes() == p2.read_bytes()
    assert (
        json.loads(p1.read_text())["markers"]["printed_srgb8"]
        != json.loads(p3.read_text())["markers"]["printed_srgb8"]
    )


def test_pattern_file_round_trips_exactly(tmp_path, pattern):
    path = save_pattern(pattern, tmp_path / "p.json")
    back = load_pattern(path)
    np.testing.assert_array_equal(back.garment.faces, pattern.garment.faces)
    np.testing.assert_array_equal(back.garment.face_uv, pattern.garment.face_uv)
    np.testing.assert_array_equal(back.garment.rest_vertices, pattern.garment.rest_vertices)
    np.testing.assert_array_equal(back.neighbours, pattern.neighbours)
    np.testing.assert_array_equal(back.printed_rgb, pattern.printed_rgb)
    np.testing.assert_array_equal(back.reference_plane, pattern.reference_plane)
    np.testing.assert_array_equal(back.parametric_position, pattern.parametric_position)


def test_parametric_position_wraps_into_the_tube_period():
    p = new_pattern("tube", marker_edge_m=0.02)
    period = p.garment.panel_period_m[0]
    pos = p.parametric_position
    assert pos[:, 0].min() >= 0 and pos[:, 0].max() < period


@pytest.mark.parametrize(
    "content, message",
    [
        ("{not json", "not a readable pattern file"),
        ('{"format": "other"}', "malformed pattern file"),
        ("", "not a readable pattern file"),
    ],
)
def test_malformed_pattern_file_is_refused_with_its_name(tmp_path, content, message):
    path = tmp_path / "broken.json"
    path.write_text(content)
    with pytest.raises(ClothcapError, match=message) as info:
        load_pattern(path)
    assert "broken.json" in str(info.value)


def test_tampered_neighbours_are_detected(tmp_path):
    path = save_pattern(new_pattern("sheet"), tmp_path / "p.json")
    data = json.loads(path.read_text())
    data["markers"]["neighbours"][0] = [5, 6, 7]
    path.write_text(json.dumps(data))
    with pytest.raises(ClothcapError, match="neighbours do not match"):
        load_pattern(path)


def test_bad_template_arguments_are_user_errors():
    with pytest.raises(ClothcapError, match="unknown garment template"):
        new_pattern("skirt")
    with pytest.raises(ClothcapError, match="too small"):
        new_pattern("sheet", width_m=0.01)
    with pytest.raises(ClothcapError, match="marker edge"):
        new_pattern("sheet", marker_edge_m=-1)
    with pytest.raises(ClothcapError, match="bad size parameter"):
        new_pattern("sheet", circumference_m=1.0)


def test_colour_plane_ignores_shading_of_linear_light():
    rgb = plane_to_rgb(np.array([[0.5, 0.2], [-0.3, 0.6]]))
    linear = srgb_to_linear(rgb)
    for scale in (0.2, 0.5, 1.0):
        shaded = linear_to_srgb(linear * scale)
        np.testing.assert_allclose(rgb_to_plane(shaded), rgb_to_plane(rgb), atol=1e-5)
    # Scaling the encoded sRGB values instead is not shading, and does move the plane point.
    assert np.abs(rgb_to_plane(rgb * 0.3) - rgb_to_plane(rgb)).max() > 0.01


def _printed_linear_sv(pattern):
    linear = srgb_to_linear(pattern.printed_rgb)
    value = linear.max(axis=1)
    return 1 - linear.min(axis=1) / value, value


def _nearest_colour_distance(plane):
    d = plane_distance(plane[:, None], plane[None])
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def test_camera_palette_is_saturated_and_spread():
    camera = new_pattern("sheet", seed=3, palette="camera")
    uniform = new_pattern("sheet", seed=3)
    sat, value = _printed_linear_sv(camera)
    assert sat.min() >= CAMERA_MIN_SATURATION - 0.01
    np.testing.assert_allclose(value, CAMERA_VALUE, atol=0.01)
    # No printed triangle near white: its palest sRGB channel at most 0.75 of its brightest
    # (today's palette prints pastels whose every channel is within 15% of white).
    rgb, rgb_u = camera.printed_rgb, uniform.printed_rgb
    assert (rgb.min(axis=1) / rgb.max(axis=1)).max() < 0.75
    assert (rgb_u.min(axis=1) / rgb_u.max(axis=1)).max() > 0.85
    assert _printed_linear_sv(uniform)[0].min() < MIN_SATURATION + 0.01
    a, b = _edges(camera)
    assert plane_distance(camera.reference_plane[a], camera.reference_plane[b]).min() >= 0.4
    np.testing.assert_allclose(rgb_to_plane(camera.printed_rgb), camera.reference_plane)
    # Spread: no two colours closer than half the hexagonal packing distance of M points on
    # the annulus (farthest-point sampling); uniform draws put some nearly on top of others.
    area = np.pi * (1 - CAMERA_MIN_SATURATION**2)
    packing = np.sqrt(2 * area / (np.sqrt(3) * camera.n_markers))
    assert _nearest_colour_distance(camera.reference_plane).min() > 0.5 * packing
    assert _nearest_colour_distance(uniform.reference_plane).min() < 0.2 * packing
    hue = np.arctan2(camera.reference_plane[:, 1], camera.reference_plane[:, 0])
    counts, _ = np.histogram(hue, bins=12, range=(-np.pi, np.pi))
    assert counts.min() > 0.8 * counts.mean()


def test_camera_palette_is_seeded_and_reproducible():
    one = new_pattern("sheet", seed=5, palette="camera", width_m=0.3, height_m=0.3)
    again = new_pattern("sheet", seed=5, palette="camera", width_m=0.3, height_m=0.3)
    other = new_pattern("sheet", seed=6, palette="camera", width_m=0.3, height_m=0.3)
    np.testing.assert_array_equal(one.printed_rgb, again.printed_rgb)
    assert not np.array_equal(one.printed_rgb, other.printed_rgb)
    with pytest.raises(ClothcapError, match="unknown palette 'pastel'"):
        new_pattern("sheet", palette="pastel")


def test_pattern_new_and_synth_take_the_camera_palette(tmp_path):
    out = tmp_path / "p.json"
    result = _cli("pattern", "new", "sheet", "-o", out, "--seed", 2, "--palette", "camera")
    assert result.exit_code == 0, result.output
    expected = new_pattern("sheet", seed=2, palette="camera").printed_rgb
    np.testing.assert_allclose(load_pattern(out).printed_rgb, expected, atol=1e-12)
    result = _cli("synth", "pants", "-o", tmp_path / "pants", "--palette", "camera")
    _one_line_error(result, "palette 'camera'")
    assert not (tmp_path / "pants" / "capture.toml").exists()
