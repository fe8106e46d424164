"""The long-capture benchmark's capture: cycled footage, and the frames showing the same
images as an acquired frame given its results under their own fingerprints (the stages'
public API: ``acquire_job``, ``plan_frame``, ``frame_complete``)."""

from __future__ import annotations

import numpy as np

from clothcap.bench.long import _reuse_results, long_capture
from clothcap.stages.acquire import acquire_capture
from clothcap.store import check_results_current, load_results
from clothcap.store.capture import open_capture
from tests._tiny_capture import tiny_capture


def test_frames_of_a_long_capture_take_the_results_of_their_twins_and_are_up_to_date(tmp_path):
    source = open_capture(tiny_capture(12))
    capture = long_capture(source, tmp_path / "long", 15)
    assert capture.info.n_frames == 15
    assert capture.frame_path(capture.camera_names[0], 13).resolve() == (
        source.frame_path(source.camera_names[0], 1).resolve()
    )
    acquire_capture(capture, range(12), progress=False)
    assert _reuse_results(capture, range(12)) == 3
    assert check_results_current(capture) == list(range(15))
    assert acquire_capture(capture, progress=False).computed == []  # all current
    results = load_results(capture)
    for f, twin in ((12, 0), (13, 1), (14, 2)):
        assert results[f].frame == f
        assert np.array_equal(results[f].marker_ids, results[twin].marker_ids)
        assert np.array_equal(results[f].points, results[twin].points)
