"""MeshIK (Sumner et al. 2005) as the paper uses it for hole filling (section 5.2)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from clothcap.bench.shapes import bend_tube
from clothcap.mesh.meshik import MeshIK, polar_decomposition, rotation_logs
from clothcap.pattern import new_pattern


@pytest.fixture(scope="module")
def tube():
    g = new_pattern("tube", circumference_m=0.3, length_m=0.5, marker_edge_m=0.02).garment
    z = g.rest_vertices[:, 2]
    ends = np.flatnonzero((z < 0.03) | (z > z.max() - 0.03))
    return g, ends


def _bend_angle(vertices: np.ndarray, rest: np.ndarray) -> float:
    """Angle (degrees) between the tube's axis at its two ends."""
    z = rest[:, 2]
    lo, hi = z < 0.06, z > z.max() - 0.06

    def axis(sel, sign):
        centre = vertices[sel].mean(axis=0)
        # The axis is the cross-section ring's normal.
        normal = np.linalg.svd(vertices[sel] - centre)[2][2]
        return normal * np.sign(normal @ sign)

    a = axis(lo, vertices[hi].mean(0) - vertices[lo].mean(0))
    b = axis(hi, vertices[hi].mean(0) - vertices[lo].mean(0))
    return float(np.degrees(np.arccos(np.clip(a @ b, -1, 1))))


def _rmse_mm(a: np.ndarray, b: np.ndarray) -> float:
    return 1000 * float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1))))


def test_constrained_to_an_example_meshik_reproduces_that_example(tube):
    g, ends = tube
    rest = g.rest_vertices
    examples = np.stack(
        [bend_tube(rest, np.radians(a), direction_rad=d) for a, d in ((20, 0), (70, 1), (110, 2.5))]
    )
    ik = MeshIK(rest, g.faces, examples)
    for i in range(3):
        vertices, weights = ik.solve(ends, examples[i][ends], weights0=np.full(3, 1 / 3))
        assert _rmse_mm(vertices, examples[i]) < 1e-3
        np.testing.assert_allclose(weights, np.eye(3)[i], atol=1e-4)


def test_meshik_between_two_bends_of_a_tube_lands_between_them(tube):
    g, ends = tube
    rest = g.rest_vertices
    examples = np.stack([bend_tube(rest, np.radians(a)) for a in (30, 90)])
    truth = bend_tube(rest, np.radians(60))
    ik = MeshIK(rest, g.faces, examples)
    vertices, weights = ik.solve(ends, truth[ends])
    assert (
        abs(_bend_angle(examples[0], rest) - 30) < 0.5
        and abs(_bend_angle(examples[1], rest) - 90) < 0.5
    )
    assert abs(_bend_angle(vertices, rest) - 60) < 1.0
    assert np.all((weights > 0.4) & (weights < 0.6))
    # A linear blend of the two examples' vertices cuts the corner; MeshIK follows the elbow.
    assert _rmse_mm(vertices, truth) < 0.2 * _rmse_mm(examples.mean(axis=0), truth)
    assert _rmse_mm(vertices, truth) < 0.5


def test_meshik_jacobian_matches_finite_differences(tube):
    g, _ = tube
    rest = g.rest_vertices
    examples = np.stack(
        [bend_tube(rest, np.radians(a), direction_rad=d) for a, d in ((40, 0), (120, 2), (170, 4))]
    )
    ik = MeshIK(rest, g.faces, examples)
    weights = np.array([0.3, 0.9, -0.2])
    _, jac = ik.blend(weights)
    eps = 1e-6
    for i in range(3):
        step = np.eye(3)[i] * eps
        fd = (ik.blend(weights + step)[0] - ik.blend(weights - step)[0]) / (2 * eps)
        np.testing.assert_allclose(jac[..., i], fd, atol=1e-7 * np.abs(fd).max())
    # The solver's vectorised feature rows and their Jacobian, columns d k + i.
    rows, row_jac = ik._blend_rows(weights, True)
    np.testing.assert_allclose(rows, ik._targets(ik.blend(weights, False)[0]), atol=1e-14)
    for i in range(3):
        step = np.eye(3)[i] * eps
        fd = ik._blend_rows(weights + step, False)[0] - ik._blend_rows(weights - step, False)[0]
        fd /= 2 * eps
        np.testing.assert_allclose(row_jac[:, i::3], fd, atol=1e-7 * np.abs(fd).max())


def test_weight_penalty_keeps_meshik_on_the_penalty_free_example(tube):
    g, ends = tube
    rest = g.rest_vertices
    examples = np.stack([bend_tube(rest, np.radians(a)) for a in (30, 90)])
    truth = bend_tube(rest, np.radians(60))
    system = MeshIK(rest, g.faces, examples).constrain(ends)
    free, w_free = system.solve(truth[ends])
    zero, w_zero = system.solve(truth[ends], weight_penalty=np.zeros(2))
    np.testing.assert_array_equal(w_zero, w_free)
    # A penalty on the 90-degree example leaves the 30-degree one to bend into place.
    held, w_held = system.solve(truth[ends], weight_penalty=np.array([0.0, 10.0]))
    assert abs(w_held[1]) < 0.02 < 0.4 < w_free[1]
    assert _rmse_mm(held, truth) > 2 * _rmse_mm(free, truth)
    with pytest.raises(ValueError, match="weight_penalty"):
        system.solve(truth[ends], weight_penalty=np.array([0.0, -1.0]))


def _strip(count: int) -> tuple[np.ndarray, np.ndarray]:
    """A flat strip of 2 * count triangles along x."""
    top = np.stack([np.arange(count + 1), np.ones(count + 1), np.zeros(count + 1)], 1)
    bottom = top * [1, 0, 1]
    verts = np.concatenate([bottom, top]).astype(float)
    i = np.arange(count)
    faces = np.concatenate(
        [np.stack([i, i + 1, count + 1 + i], 1), np.stack([i + 1, count + 2 + i, count + 1 + i], 1)]
    )
    return verts, faces


def test_rotation_logarithm_stays_consistent_at_180_degrees():
    verts, faces = _strip(40)
    axis = np.array([0.0, 0.6, 0.8])
    # Each triangle turned about one axis by an angle growing along the strip, through 180.
    angles = np.radians(np.linspace(0, 220, len(faces)))
    order = np.argsort(verts[faces].mean(axis=1)[:, 0])
    turn = np.empty(len(faces))
    turn[order] = angles
    rotations = Rotation.from_rotvec(turn[:, None] * axis).as_matrix()[None]
    logs = rotation_logs(rotations, faces)[0]
    np.testing.assert_allclose(logs, turn[:, None] * axis, atol=1e-9)
    # Principal logs would flip past 180 degrees; blending 175 and 185 degrees would cancel.
    principal = Rotation.from_matrix(rotations[0]).as_rotvec()
    assert np.abs(principal - turn[:, None] * axis).max() > 1

    # In MeshIK: two examples, the strip rigidly turned 175 and 185 degrees, blend halfway.
    examples = np.stack(
        [Rotation.from_rotvec(np.radians(a) * axis).apply(verts) for a in (175.0, 185.0)]
    )
    ik = MeshIK(verts, faces, examples)
    blended, _ = ik.blend(np.array([0.5, 0.5]))
    rot, _ = polar_decomposition(blended)
    np.testing.assert_allclose(
        rot, np.broadcast_to(Rotation.from_rotvec(np.pi * axis).as_matrix(), rot.shape), atol=1e-9
    )


def test_meshik_meets_constraints_exactly(tube):
    g, ends = tube
    rest = g.rest_vertices
    examples = np.stack([bend_tube(rest, np.radians(a)) for a in (30, 90)])
    target = bend_tube(rest, np.radians(75), direction_rad=0.3)[ends]
    system = MeshIK(rest, g.faces, examples).constrain(ends)
    vertices, _ = system.solve(target)
    np.testing.assert_array_equal(vertices[ends], target)
    assert np.isfinite(vertices).all()


def test_meshik_rejects_bad_input(tube):
    g, ends = tube
    rest = g.rest_vertices
    with pytest.raises(ValueError, match="examples"):
        MeshIK(rest, g.faces, rest[None, :-1])
    with pytest.raises(ValueError, match="complete|finite"):
        MeshIK(rest, g.faces, np.full((1,) + rest.shape, np.nan))
    ik = MeshIK(rest, g.faces, rest[None])
    with pytest.raises(ValueError, match="constraint_ids"):
        ik.constrain(np.array([], dtype=int))
    with pytest.raises(ValueError, match="constraint_positions"):
        ik.solve(ends, rest[ends][:-1])
