"""Acquisition end to end on the synthetic studio, against its ground truth (issue targets:
recovered_fraction_of_visible >= 0.95, mislabeled_fraction <= 0.002, reprojection_px_mean
<= 0.3, rmse_mm <= 2)."""

import shutil

import cv2
import numpy as np
import pytest

from clothcap.analysis.evaluate import evaluate_acquisition
from clothcap.correspond import CorrespondParams
from clothcap.detect import DetectParams
from clothcap.stages.acquire import acquire_capture
from clothcap.stages.measure import measure_capture
from clothcap.store.capture import open_capture
from clothcap.store.layout import frame_result_path
from clothcap.store.results import load_results
from tests._studio import fresh_copy, studio_capture

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def drop(tmp_path_factory):
    root = fresh_copy(studio_capture("drop", range(40, 43)), tmp_path_factory.mktemp("d") / "drop")
    measure_capture(open_capture(root))
    return open_capture(root)


@pytest.fixture(scope="module")
def sleeve(tmp_path_factory):
    root = fresh_copy(studio_capture("sleeve", range(44, 46)), tmp_path_factory.mktemp("s") / "sl")
    measure_capture(open_capture(root))
    return open_capture(root)


def _scores(capture):
    acquire_capture(capture, progress=False)
    return evaluate_acquisition(capture, load_results(capture))


def _check_targets(s):
    assert s["recovered_fraction_of_visible"] >= 0.95, s
    assert s["mislabeled_fraction"] <= 0.002, s
    assert s["reprojection_px_mean"] <= 0.3, s
    assert s["rmse_mm"] <= 2.0, s


def test_pattern_measure_recovers_reference_colours_and_sigma(drop):
    p = drop.pattern
    assert p.colour_sigma is not None and 0 < p.colour_sigma < 0.05
    # The measured reference differs from the printed colour (camera response), but stays
    # close to it: the studio's cameras see the printed colours through sRGB and shading.
    d = np.hypot(*(p.reference_plane - p.printed_plane).T)
    assert np.median(d) < 0.1


def test_drop_meets_acquisition_targets(drop):
    s = _scores(drop)
    _check_targets(s)
    assert s["recovered_fraction"] > 0.5
    assert 9.7 < s["bits_needed"] < 9.8


def test_sleeve_meets_the_label_position_and_reprojection_targets(sleeve):
    # 2 cm markers on a bending tube, filmed by the rig that frames the whole clip: many are
    # small or steeply turned in every view.
    s = _scores(sleeve)
    assert s["mislabeled_fraction"] <= 0.002, s
    assert s["reprojection_px_mean"] <= 0.3, s
    assert s["rmse_mm"] <= 2.0, s


def test_sleeve_recovers_95_percent_of_visible_markers(sleeve):
    # Guided detection finds the slivers at grazing angles that the blob detector misses.
    assert _scores(sleeve)["recovered_fraction_of_visible"] >= 0.95


def _scores_with(capture, tmp_path, name, **params):
    cap = open_capture(fresh_copy(capture.root, tmp_path / name))
    acquire_capture(cap, progress=False, **params)
    return evaluate_acquisition(cap, load_results(cap))


def test_small_marker_proximity_and_guided_passes_recover_sleeve_markers_the_paper_misses(
    sleeve, tmp_path
):
    # The same clip with the paper's method alone (no small-marker detection pass, no
    # proximity pass, no guided detection): the extensions recover markers it cannot,
    # without mislabels.
    paper = _scores_with(
        sleeve,
        tmp_path,
        "paper",
        detect_params=DetectParams(small_min_area=None),
        correspond_params=CorrespondParams(proximity_radius_edges=None, guided=None),
    )
    ours = _scores(sleeve)  # (acquires only the frames not yet acquired)
    assert paper["mislabeled_fraction"] <= 0.002 and ours["mislabeled_fraction"] <= 0.002
    gain = ours["recovered_fraction_of_visible"] - paper["recovered_fraction_of_visible"]
    assert gain > 0.02, (paper, ours)


def test_guided_detection_recovers_sleeve_markers_the_blob_detector_misses(sleeve, tmp_path):
    # Switched off, the sleeve loses the markers whose second view is a sliver; switched on,
    # they come back without mislabels and with the reprojection and position targets kept.
    off = _scores_with(sleeve, tmp_path, "off", correspond_params=CorrespondParams(guided=None))
    ours = _scores(sleeve)
    assert ours["recovered_fraction_of_visible"] - off["recovered_fraction_of_visible"] > 0.02
    assert ours["mislabeled_fraction"] <= 0.002, ours
    assert ours["reprojection_px_mean"] <= 0.3 and ours["rmse_mm"] <= 2.0, ours


def test_acquisition_resumes_and_skips_complete_frames(drop, tmp_path):
    root = fresh_copy(drop.root, tmp_path / "c")
    cap = open_capture(root)
    first = acquire_capture(cap, [40], progress=False)
    assert first.computed == [40]
    again = acquire_capture(cap, progress=False)
    assert again.computed == [41, 42]
    # a truncated result file does not count as complete
    path = frame_result_path(root, 41)
    path.write_bytes(path.read_bytes()[:100])
    assert acquire_capture(cap, progress=False).computed == [41]


def test_missing_camera_image_is_processed_with_the_other_cameras(drop, tmp_path):
    root = fresh_copy(drop.root, tmp_path / "c")
    cam = open_capture(root).camera_names[0]
    (root / "footage" / cam / "000041.png").unlink()
    cap = open_capture(root, check_footage=False)
    summary = acquire_capture(cap, [41], progress=False)
    assert list(summary.problems) == [41] and cam in summary.problems[41][0]
    res = load_results(cap, [41])[41]
    assert len(res.marker_ids) > 0.5 * cap.pattern.n_markers
    assert np.all(res.observations[:, 0] == -1)


def test_frame_where_nothing_is_found_yields_an_empty_result(drop, tmp_path):
    root = fresh_copy(drop.root, tmp_path / "c")
    for cam in open_capture(root).camera_names:
        path = root / "footage" / cam / "000042.png"
        cv2.imwrite(str(path), np.zeros(cv2.imread(str(path)).shape, np.uint8))
    cap = open_capture(root)
    acquire_capture(cap, [42], progress=False)
    assert len(load_results(cap, [42])[42].marker_ids) == 0
    shutil.rmtree(root)
