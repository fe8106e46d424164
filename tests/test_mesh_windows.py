"""Mesh processing in overlapping time windows (issue 8, part 1: sequence-wide passes in
bounded memory) against the whole-sequence pass and the ground truth of a bending sleeve."""

import numpy as np
import pytest

from clothcap.bench.shapes import bend_tube
from clothcap.mesh import MeshParams, process_sequence
from clothcap.mesh.windows import MemoryStore, plan_windows, process_windows
from clothcap.pattern import new_pattern

T = 48


@pytest.fixture(scope="module")
def tube():
    return new_pattern("tube", circumference_m=0.3, length_m=0.5, marker_edge_m=0.02)


def _sleeve(tube, hidden_fn, seed=2):
    """A sleeve bending back and forth over T frames; markers with 0.5 mm noise, hidden
    where ``hidden_fn(marker_rest_centres, rng)`` (T, M) is False."""
    g = tube.garment
    angles = np.radians(45 + 40 * np.sin(np.linspace(0, 3 * np.pi, T)))
    truth = np.stack(
        [
            bend_tube(g.rest_vertices, a, direction_rad=0.3 * np.sin(i / 7))
            for i, a in enumerate(angles)
        ]
    )
    centres = truth[:, g.faces].mean(axis=2)
    rng = np.random.default_rng(seed)
    seen = hidden_fn(g.rest_vertices[g.faces].mean(axis=1), rng)
    ids = [np.flatnonzero(s) for s in seen]
    pts = [c[i] + rng.normal(0, 0.0005, (len(i), 3)) for c, i in zip(centres, ids, strict=True)]
    return truth, ids, pts


def _windows(tube, ids, pts, **kw):
    keys = [f"{i}" for i in range(len(ids))]
    seq, _ = process_windows(tube, lambda a, b: (ids[a:b], pts[a:b]), keys, **kw)
    return seq


def _random_discs(mc, rng):
    centres = mc[rng.integers(len(mc), size=T)]
    return np.linalg.norm(mc[None] - centres[:, None], axis=2) > 0.06


def _persistent_hole(mc, rng):
    """Random discs, and from frame T/5 to 4T/5 one large disc drifting 6 cm: a region
    hidden for 29 consecutive frames, longer than any window and its margins."""
    seen = _random_discs(mc, rng)
    drift = mc[rng.integers(len(mc))] + np.linspace(-0.03, 0.03, T)[:, None] * [0, 0, 1.0]
    span = slice(T // 5, 4 * T // 5)
    seen[span] &= (np.linalg.norm(mc[None] - drift[:, None], axis=2) > 0.07)[span]
    return seen


def _rms_mm(d):
    return 1000 * float(np.sqrt(np.mean(np.sum(d**2, axis=-1))))


def test_windows_overlap_by_the_example_margin_and_the_smoothing_reach():
    w = plan_windows(100, 48, 24, 9)
    assert [x.core for x in w] == [(0, 48), (48, 96), (96, 100)]
    assert [x.fill for x in w] == [(0, 72), (24, 100), (72, 100)]
    assert [x.smooth for x in w] == [(0, 57), (39, 100), (87, 100)]


def test_one_window_over_the_sequence_is_the_whole_sequence_pass(tube):
    _, ids, pts = _sleeve(tube, _random_discs)
    ids, pts = ids[:20], pts[:20]
    whole = process_sequence(tube, ids, pts)
    one = _windows(tube, ids, pts, window_frames=None)
    for name in ("vertices", "observed", "filled_by", "skipped_frames"):
        assert np.array_equal(getattr(one, name), getattr(whole, name)), name


def test_windowed_smoothing_is_the_whole_sequence_smoothing_to_rounding(tube):
    truth, ids, pts = _sleeve(tube, lambda mc, rng: np.ones((T, len(mc)), bool))
    whole = process_sequence(tube, ids, pts)
    windowed = _windows(tube, ids, pts, window_frames=16, margin_frames=8)
    assert whole.observed.all()
    # smoothing moved the vertices (so the comparison means something) ...
    unsmoothed = process_sequence(tube, ids, pts, params=MeshParams(smooth=False))
    assert np.abs(unsmoothed.vertices - whole.vertices).max() > 2e-4
    # ... and the windows, each with 6 frames of reach either side, agree to rounding
    assert np.abs(windowed.vertices - whole.vertices).max() < 1e-9


def test_windows_fill_a_region_hidden_longer_than_a_window_as_well_as_the_whole_pass(tube):
    truth, ids, pts = _sleeve(tube, _persistent_hole)
    whole = process_sequence(tube, ids, pts)
    store = MemoryStore()
    windowed = _windows(tube, ids, pts, window_frames=16, margin_frames=8, store=store)
    assert sum(name.startswith("fill-") for name in store.parts) == 3
    holes = ~whole.observed
    assert np.array_equal(windowed.observed, whole.observed) and holes.sum() > 2000
    err_whole = _rms_mm(whole.vertices[holes] - truth[holes])
    err_windows = _rms_mm(windowed.vertices[holes] - truth[holes])
    # measured: 0.63 mm whole, 0.61 mm windowed (10.6 mm without the example library)
    assert err_windows < 1.1 * err_whole + 0.1, (err_windows, err_whole)
    # the two passes differ by 0.22 mm RMS in the holes and 0.03 mm elsewhere (measured)
    assert _rms_mm(windowed.vertices[holes] - whole.vertices[holes]) < 0.5
    assert _rms_mm(windowed.vertices[~holes] - whole.vertices[~holes]) < 0.1


def test_a_clip_too_short_to_smooth_is_left_unsmoothed_by_windows_as_by_the_whole_pass(tube):
    _, ids, pts = _sleeve(tube, _random_discs)
    ids, pts = ids[:8], pts[:8]  # shorter than the smoothing window (11 frames)
    whole = process_sequence(tube, ids, pts)
    windowed = _windows(tube, ids, pts, window_frames=3, margin_frames=2)
    unsmoothed = process_sequence(tube, ids, pts, params=MeshParams(smooth=False))
    assert whole.unsmoothed_frames.tolist() == windowed.unsmoothed_frames.tolist() == list(range(8))
    assert np.array_equal(whole.vertices, unsmoothed.vertices)
    # Each window sees 3 frames and the reach of 5: judged by the whole run, not the window.
    _, ids, pts = _sleeve(tube, _random_discs)
    windowed = _windows(tube, ids[:14], pts[:14], window_frames=3, margin_frames=2)
    assert len(windowed.unsmoothed_frames) == 0
    raw = _windows(
        tube, ids[:14], pts[:14], window_frames=3, margin_frames=2, params=MeshParams(smooth=False)
    )
    assert np.abs(windowed.vertices - raw.vertices).max() > 1e-4  # smoothed
