"""Identities carried through time (issue 17): the tracking pass on the tiny rippling sheet,
scored against its ground truth; planted wrong identities die out; the backward pass helps a
frame made hard from the frames after it; chunks tracked over overlapping windows equal the
sequential run where they overlap; a tracked run resumes to the uninterrupted result and
goes stale with the footage of its window; ``--tracking off`` is the per-frame result."""

import base64
import os
import re
import shutil

import cv2
import numpy as np
import pytest
from scipy.spatial import cKDTree

import clothcap.stages.acquire as acquire_stage
from clothcap.analysis.capture_report import report_capture
from clothcap.analysis.evaluate import load_truth, score_frame, visible_markers
from clothcap.correspond.framefile import load_frame_meta, load_frame_result
from clothcap.correspond.iterate import correspond_frame
from clothcap.correspond.results import FrameResult
from clothcap.correspond.tracking import (
    TrackParams,
    _pixel_pairs,
    marker_speeds,
    merge_labels,
    predict_centres,
    search_schedule,
    track_labels,
    tracking_failed,
)
from clothcap.detect import ImageMarkers, detections_path, save_detections
from clothcap.errors import ClothcapError
from clothcap.stages.acquire import (
    acquire_capture,
    parse_frames,
    track_chunks,
    track_windows,
    tracking_params,
)
from clothcap.store.capture import open_capture
from clothcap.store.layout import frame_result_path
from clothcap.store.results import check_results_current, load_stage_detections
from tests._cli_checks import _cli, _one_line_error
from tests._tiny_capture import copy_capture, tiny_capture

N_FRAMES = 6


@pytest.fixture(scope="module")
def tracked(tmp_path_factory):
    """The tiny capture's first frames acquired with tracking (frame 0: a per-frame solve)."""
    root = copy_capture(tiny_capture(12), tmp_path_factory.mktemp("trk") / "cap")
    acquire_capture(open_capture(root), range(N_FRAMES), tracking=TrackParams(), progress=False)
    return root


def _scores(root, frames):
    """Per frame: (recovered of visible, mislabelled) against the ground truth."""
    cap = open_capture(root, check_footage=False)
    truth = load_truth(cap)
    visible = visible_markers(truth["visible_fraction"])
    out = []
    for f in frames:
        s = score_frame(
            load_frame_result(frame_result_path(root, f)), truth["marker_centres"][f], visible[f]
        )
        out.append((s["visible_recovered"] / s["visible"], s["mislabeled"]))
    return out


def _tracking_pass(root, frame, previous, prediction="velocity"):
    """Frame ``frame`` tracked from ``previous`` [(ids, points), latest first] with the
    stage's algorithms (without guided detection); the result and the markers its tracking
    pass alone reconstructed, as a fraction of the visible ones (the final result is scored
    for wrong ones)."""
    cap = open_capture(root, check_footage=False)
    p = cap.pattern
    markers = [
        load_stage_detections(root / "detect" / c / f"{frame:06d}.npz", root)
        for c in cap.camera_names
    ]
    params = TrackParams(prediction=prediction)
    labels = track_labels(
        cap.cameras,
        markers,
        predict_centres(p.n_markers, previous, prediction),
        p.reference_plane,
        p.neighbours,
        sigma=p.colour_sigma,
        marker_edge_m=p.garment.marker_edge_m,
        params=params,
    )
    res = correspond_frame(
        p, cap.cameras, markers, sigma=p.colour_sigma, frame=frame, tracked=labels
    )
    visible = visible_markers(load_truth(cap)["visible_fraction"])[frame]
    first = res.iterations[0]
    assert first.tracked
    return res, first.reconstructed / visible.sum()


def _recovered(root, frame):
    r = load_frame_result(frame_result_path(root, frame))
    return (r.marker_ids, r.points)


def test_identities_are_carried_from_frame_to_frame(tracked):
    for f in range(1, N_FRAMES):
        res = load_frame_result(frame_result_path(tracked, f))
        first = res.iterations[0]
        assert first.tracked and not any(it.tracked for it in res.iterations[1:])
        # Tracking alone reconstructs nearly every marker; the schedule adds few.
        assert first.reconstructed >= 0.95 * len(res.marker_ids), (f, first)
        run = load_frame_meta(frame_result_path(tracked, f))["run"]
        assert [s[0] for s in run["tracked_window"]] == list(range(N_FRAMES))
    start = load_frame_result(frame_result_path(tracked, 0))
    resolved = load_frame_meta(frame_result_path(tracked, 0))["run"]["backward_resolved"]
    # The window's first frame is solved on its own, and again backward only if that gains.
    assert start.iterations[0].tracked == resolved
    for rec, mis in _scores(tracked, range(N_FRAMES)):
        assert rec >= 0.98 and mis == 0


@pytest.mark.parametrize("broken", [None, "no prediction", "shuffled ids"])
def test_tracking_pass_scores_fail_a_broken_tracker(tracked, broken):
    previous = [_recovered(tracked, 3), _recovered(tracked, 2)]
    prediction = "velocity"
    if broken == "no prediction":
        prediction = "none"
    elif broken == "shuffled ids":
        rng = np.random.default_rng(0)
        previous = [(rng.permutation(ids), pts) for ids, pts in previous]
    res, tracked_fraction = _tracking_pass(tracked, 4, previous, prediction)
    ((rec, mis),) = _scores_of(tracked, res)
    if broken is None:
        assert tracked_fraction >= 0.9 and rec >= 0.98 and mis == 0
    else:
        # A broken tracker's pass recovers next to nothing; the schedule still finds the rest.
        assert tracked_fraction < 0.2
        assert mis == 0


def _scores_of(root, res: FrameResult):
    cap = open_capture(root, check_footage=False)
    truth = load_truth(cap)
    visible = visible_markers(truth["visible_fraction"])[res.frame]
    s = score_frame(res, truth["marker_centres"][res.frame], visible)
    return [(s["visible_recovered"] / s["visible"], s["mislabeled"])]


def _plant(result: FrameResult, rng, n_random: int, n_alike: int, reference) -> FrameResult:
    """The result with some identities exchanged: ``n_random`` random pairs and ``n_alike``
    pairs of markers of the nearest reference colours (which the colour test cannot tell)."""
    ids = result.marker_ids.copy()
    order = rng.permutation(len(ids))
    swap = order[: 2 * n_random].reshape(-1, 2)
    rest = order[2 * n_random :]
    d = np.linalg.norm(reference[ids[rest]][:, None] - reference[ids[rest]][None], axis=2)
    np.fill_diagonal(d, np.inf)
    pairs, used = [], set()
    for a in np.argsort(d.min(axis=1)):
        b = int(np.argmin(d[a]))
        if len(pairs) == n_alike:
            break
        if a in used or b in used:
            continue
        pairs.append((rest[a], rest[b]))
        used.update((a, b))
    swap = np.concatenate([swap, np.asarray(pairs).reshape(-1, 2)])
    points = result.points.copy()
    points[swap[:, 0]], points[swap[:, 1]] = result.points[swap[:, 1]], result.points[swap[:, 0]]
    return FrameResult(
        result.frame,
        result.camera_names,
        result.marker_ids,
        points,
        result.reprojection_px,
        result.observations,
        result.labels,
        result.iterations,
        result.budget,
        result.guided,
    )


def test_planted_wrong_identities_die_out(tracked, tmp_path, monkeypatch):
    root = copy_capture(tiny_capture(12), tmp_path / "cap")
    cap = open_capture(root)
    good = load_frame_result(frame_result_path(tracked, 0))
    planted = _plant(good, np.random.default_rng(1), 10, 10, cap.pattern.reference_plane)
    ((_, planted_wrong),) = _scores_of(root, planted)
    assert planted_wrong >= 30  # 40 exchanged identities, a few exchanged with a close one
    solve = acquire_stage._solve

    def planting(job, capture, rest, frame, *args, **kw):
        """The forward pass's first frame: the planted result; the rest tracked from it."""
        if frame == 0 and not args[3:] and not kw:
            return planted, False
        return solve(job, capture, rest, frame, *args, **kw)

    monkeypatch.setattr(acquire_stage, "_solve", planting)
    acquire_capture(cap, range(N_FRAMES), tracking=TrackParams(), progress=False)
    scores = _scores(root, range(1, N_FRAMES))
    wrong = [m for _, m in scores]
    assert wrong == [0] * (N_FRAMES - 1), wrong  # gone at once (0 measured), none carried on
    assert all(rec >= 0.98 for rec, _ in scores[1:]), scores


def _blur_colours(root, frame, sigmas):
    """Every detection of a frame in every camera with Gaussian noise of ``sigmas`` colour
    sigmas added to its colour (a frame whose colours say little, as under heavy
    compression), in files that still match their images (so the stage reuses them)."""
    cap = open_capture(root, check_footage=False)
    rng = np.random.default_rng(0)
    noise = sigmas * cap.pattern.colour_sigma
    for c in cap.camera_names:
        path = detections_path(root, c, frame)
        det = load_stage_detections(path, root)
        with np.load(path) as z:
            inputs = str(z["inputs"])
        colours = det.colours + rng.normal(0.0, noise, det.colours.shape)
        blurred = ImageMarkers(det.centres, colours, det.ellipses, det.areas, det.links)
        save_detections(path, blurred, inputs=inputs)


def test_backward_pass_helps_a_hard_frame_from_the_frames_after_it(tracked, tmp_path):
    """Frame 0, the window's first (solved on its own), made hard: its detections' colours
    blurred by 5 sigma. Tracked back from frames 1 and 2 it recovers all its visible markers,
    none wrongly; without the backward pass it misses some (0.93 measured)."""
    scores = {}
    for backward in (False, True):
        root = shutil.copytree(tracked, tmp_path / f"b{backward}")  # detections too
        _blur_colours(root, 0, 5.0)
        params = TrackParams(backward=backward)
        acquire_capture(open_capture(root), range(4), tracking=params, progress=False)
        ((scores[backward]),) = _scores(root, [0])
        run = load_frame_meta(frame_result_path(root, 0))["run"]
        assert run["backward_resolved"] == backward
    (alone, alone_wrong), (helped, helped_wrong) = scores[False], scores[True]
    assert alone_wrong == 0 and helped_wrong == 0, scores
    assert alone < 0.96 and helped >= 0.99, scores


def test_merged_labels_keep_the_forward_ones_and_add_only_new_identities():
    forward = [np.array([5, -1, 7, 8, -1, -1]), np.array([3, -1]), np.array([], dtype=np.int64)]
    backward = [np.array([5, 6, 9, -1, 6, 3]), np.array([-1, 4]), np.array([], dtype=np.int64)]
    merged = merge_labels(forward, backward)
    # 5 agreed; 6 backward alone but on two image markers; 7 over 9 (forward wins); 8 forward
    # alone; 3 the forward result has (camera 1); 4 new.
    assert merged[0].tolist() == [5, -1, 7, 8, -1, -1]
    assert merged[1].tolist() == [3, 4] and len(merged[2]) == 0


def test_tracked_run_resumes_to_the_uninterrupted_result_and_goes_stale_with_its_window(
    tracked, tmp_path
):
    root = shutil.copytree(tracked, tmp_path / "cap")  # results too
    cap = open_capture(root)
    for f in (3, 4, 5):  # "killed" before these were written
        frame_result_path(root, f).unlink()
    summary = acquire_capture(cap, range(N_FRAMES), tracking=TrackParams(), progress=False)
    assert summary.computed == [3, 4, 5]
    for f in range(N_FRAMES):
        a = load_frame_result(frame_result_path(root, f))
        b = load_frame_result(frame_result_path(tracked, f))
        assert np.array_equal(a.marker_ids, b.marker_ids)
        assert np.array_equal(a.points, b.points)
    check_results_current(cap)
    # New footage of one frame makes every frame tracked over a window holding it stale.
    image = cap.frame_path(cap.camera_names[0], 5)
    os.utime(image, (os.stat(image).st_atime, os.stat(image).st_mtime + 10))
    with pytest.raises(ClothcapError, match=r"\(0, 1, 2, 3, 4, 5\)"):
        check_results_current(open_capture(root))


def test_chunked_run_equals_the_sequential_one_where_the_chunks_overlap(tracked, tmp_path):
    """Chunks of 3 frames tracked over windows reaching 2 frames into their neighbours:
    where the windows overlap (frames 1-4) the results are the sequential run's."""
    params = TrackParams(chunk_frames=3, overlap_frames=2)
    assert track_windows(list(range(N_FRAMES)), 3, 2) == [
        ([0, 1, 2, 3, 4], [0, 1, 2]),
        ([1, 2, 3, 4, 5], [3, 4, 5]),
    ]
    root = copy_capture(tiny_capture(12), tmp_path / "cap")
    acquire_capture(open_capture(root), range(N_FRAMES), tracking=params, progress=False)
    for f in range(1, 5):
        a = load_frame_result(frame_result_path(root, f))
        b = load_frame_result(frame_result_path(tracked, f))
        assert np.array_equal(a.marker_ids, b.marker_ids), f
        assert np.array_equal(a.points, b.points), f
        window = load_frame_meta(frame_result_path(root, f))["run"]["tracked_window"]
        assert [w[0] for w in window] == ([0, 1, 2, 3, 4] if f < 3 else [1, 2, 3, 4, 5])


def test_chunks_start_where_the_step_changes_or_the_chunk_is_full():
    assert track_chunks(list(range(5)), 2) == [[0, 1], [2, 3], [4]]
    assert track_chunks([0, 2, 4, 5, 6, 9], 24) == [[0, 2, 4], [5, 6], [9]]


def test_constant_velocity_prediction():
    ids = np.array([0, 2])
    x1 = np.array([[0.0, 0, 0], [1, 1, 1]])
    x0 = x1 - [0.1, 0, 0]
    pred = predict_centres(4, [(ids, x1), (ids[:1], x0[:1])])
    assert np.allclose(pred[0], [0.1, 0, 0]) and np.allclose(pred[2], [1, 1, 1])
    assert np.isnan(pred[[1, 3]]).all()
    assert np.isnan(predict_centres(4, [(ids, x1)], "none")).all()


def test_tracking_off_is_the_per_frame_result(tmp_path):
    root = copy_capture(tiny_capture(12), tmp_path / "cap")
    r = _cli("acquire", root, "--frames", "0:2", "--tracking", "off")
    assert r.exit_code == 0, r.output
    cap = open_capture(root)
    for f in (0, 1):
        stored = load_frame_result(frame_result_path(root, f))
        markers = [
            load_stage_detections(root / "detect" / c / f"{f:06d}.npz", root)
            for c in cap.camera_names
        ]
        images = [cap.read_frame(c, f) for c in cap.camera_names]
        direct = correspond_frame(
            cap.pattern,
            cap.cameras,
            markers,
            sigma=cap.pattern.colour_sigma,
            frame=f,
            images=images,
        )
        assert np.array_equal(stored.marker_ids, direct.marker_ids)
        assert np.array_equal(stored.points, direct.points)
        meta = load_frame_meta(frame_result_path(root, f))
        assert "tracked_from" not in meta["run"] and "tracking" not in meta["run"]["settings"]
        assert all("tracked" not in it for it in meta["iterations"])


def test_tracking_auto_tracks_lossy_footage_only(tmp_path):
    assert tracking_params("auto", compressed=True) == TrackParams()
    assert tracking_params("auto", compressed=False) is None
    assert tracking_params(None, "paper", compressed=True) is None
    assert (
        tracking_params("on") == TrackParams() and tracking_params("off", compressed=True) is None
    )
    with pytest.raises(ClothcapError, match="--tracking"):
        tracking_params("sometimes")
    # The command's default: JPEG footage is tracked, the same footage as PNG per frame.
    roots = {}
    for name in ("png", "jpeg"):
        roots[name] = copy_capture(tiny_capture(12), tmp_path / name)
    for path in sorted((roots["jpeg"] / "footage").rglob("*.png")):
        cv2.imwrite(
            str(path.with_suffix(".jpg")), cv2.imread(str(path)), [cv2.IMWRITE_JPEG_QUALITY, 90]
        )
        path.unlink()
    for name, root in roots.items():
        r = _cli("acquire", root, "--frames", "0:3")
        assert r.exit_code == 0, (name, r.output, r.stderr)
        meta = load_frame_meta(frame_result_path(root, 2))
        assert ("tracking" in meta["run"]["settings"]) == (name == "jpeg"), name


def test_frames_take_a_step(tmp_path):
    cap = open_capture(tiny_capture(12), check_footage=False)
    assert parse_frames("0:12:2", cap) == [0, 2, 4, 6, 8, 10]
    assert parse_frames("3::4", cap) == [3, 7, 11]
    assert parse_frames("1:4", cap) == [1, 2, 3]
    for bad in ("0:12:0", "0:12:x", "0:1:2:3"):
        with pytest.raises(ClothcapError, match="--frames"):
            parse_frames(bad, cap)


def test_report_shows_what_tracking_carried_per_frame(tracked, tmp_path):
    out = report_capture(open_capture(tracked), tmp_path / "report.html")
    text = out.read_text()
    assert "tracked percentage (mean" in text and "recovered of visible percentage (mean" in text


def test_report_compares_tracked_and_per_frame_runs_frame_by_frame(tracked, tmp_path):
    # The same footage acquired per frame beside the tracked run: one curve per run.
    alone = copy_capture(tiny_capture(12), tmp_path / "alone")
    r = _cli("acquire", alone, "--frames", f"0:{N_FRAMES}", "--tracking", "off")
    assert r.exit_code == 0, r.output
    out = tmp_path / "compare.html"
    r = _cli("report", tracked, "--compare", alone, "-o", out)
    assert r.exit_code == 0, (r.output, r.stderr)
    page = out.read_text()
    assert 'id="section-runs"' in page
    section = page.split('id="section-runs"', 1)[1].split("</section>", 1)[0]
    cell = r'<td class="num">(.*?)</td>'
    rows = re.findall(r"<tr><th>(.*?)</th>" + cell + cell, section)
    mine = {(label, series): float(mean) for label, series, mean in rows}
    for root, label in ((tracked, "cap (tracked)"), (alone, "alone (per frame)")):
        scores = _scores(root, range(N_FRAMES))
        expect = 100 * np.mean([v for v, _ in scores])
        got = mine[(label, "recovered of visible percentage")]
        assert abs(got - expect) < 0.01, (label, got, expect)
    # The plot draws both runs' lines and names them.
    uri = re.search(r'src="data:image/svg\+xml;base64,([^"]+)"', section).group(1)
    svg = base64.b64decode(uri).decode()
    assert "cap (tracked)" in svg and "alone (per frame)" in svg


def test_report_compare_refuses_a_run_without_results_or_shared_frames(tracked, tmp_path):
    empty = copy_capture(tiny_capture(12), tmp_path / "empty")
    r = _cli("report", tracked, "--compare", empty, "-o", tmp_path / "a.html")
    _one_line_error(r, empty, "no acquisition results")
    assert not (tmp_path / "a.html").exists()
    r = _cli("acquire", empty, "--frames", f"{N_FRAMES}:{N_FRAMES + 2}", "--tracking", "off")
    assert r.exit_code == 0, r.output
    r = _cli("report", tracked, "--compare", empty, "-o", tmp_path / "b.html")
    _one_line_error(r, empty, "share no frame")


def test_chunks_on_two_workers_equal_the_chunks_in_one_process(tmp_path):
    """Chunks of 3 frames, each tracked over a window started by a per-frame solve, on a
    local Dask cluster of two workers: the same results as in this process."""
    params = TrackParams(chunk_frames=3)
    one = copy_capture(tiny_capture(12), tmp_path / "one")
    two = copy_capture(tiny_capture(12), tmp_path / "two")
    acquire_capture(open_capture(one), range(N_FRAMES), tracking=params, progress=False)
    acquire_capture(open_capture(two), range(N_FRAMES), tracking=params, workers=2, progress=False)
    for f in range(N_FRAMES):
        a = load_frame_result(frame_result_path(one, f))
        b = load_frame_result(frame_result_path(two, f))
        assert np.array_equal(a.marker_ids, b.marker_ids) and np.array_equal(a.points, b.points)
        if f > 0:  # the second chunk's first frame too: tracked from the window before it
            assert a.iterations[0].tracked


def test_search_after_tracking_is_short_only_when_tracking_carried_most_identities():
    labels = [np.array([0, 1, 2, -1]), np.array([2, 1, 0]), np.array([3])]
    params = TrackParams(schedule=(0,), full_search_below=0.9)
    assert search_schedule(labels, 3, (3, 2, 1, 0), params) == (0,)  # 0, 1, 2 in two views
    assert search_schedule(labels, 4, (3, 2, 1, 0), params) == (3, 2, 1, 0)  # 3 of 4 < 0.9
    assert search_schedule(labels, 0, (3, 2, 1, 0), params) == (3, 2, 1, 0)


def test_a_frame_whose_tracking_pass_fails_is_solved_on_its_own_too(tracked):
    """Identities predicted where other markers are (shuffled ids) and given without the
    colour test or the margin: the tracking pass keeps few of them, and the stage then also
    solves the frame without tracking (keeping the result that recovers more); with the
    right ids it does not."""
    rng = np.random.default_rng(0)
    previous = [_recovered(tracked, 3), _recovered(tracked, 2)]
    bad_prev = [(rng.permutation(ids), pts) for ids, pts in previous]
    cap = open_capture(tracked, check_footage=False)
    p = cap.pattern
    markers = [
        load_stage_detections(tracked / "detect" / c / "000004.npz", tracked)
        for c in cap.camera_names
    ]
    for prev, failed in ((previous, False), (bad_prev, True)):
        labels = track_labels(
            cap.cameras,
            markers,
            predict_centres(p.n_markers, prev),
            p.reference_plane,
            p.neighbours,
            sigma=p.colour_sigma,
            marker_edge_m=p.garment.marker_edge_m,
            params=TrackParams(sigma_scale=1e3, colour_gate=1e-300, ambiguity_margin=0.0),
        )
        res = correspond_frame(
            p, cap.cameras, markers, sigma=p.colour_sigma, frame=4, tracked=labels
        )
        assert tracking_failed(res, labels) == failed


def test_candidate_pairs_are_those_within_each_identitys_own_pixel_bound():
    rng = np.random.default_rng(0)
    centres = rng.uniform(0, 100, (300, 2))
    points = rng.uniform(0, 100, (200, 2))
    bound = rng.uniform(0.5, 12.0, 200)
    rows, cols = _pixel_pairs(cKDTree(centres), points, bound)
    d = np.linalg.norm(centres[:, None] - points[None], axis=2)
    want = set(zip(*np.nonzero(d < bound[None]), strict=True))
    assert set(zip(rows.tolist(), cols.tolist(), strict=True)) == want
    assert len(rows) == len(want)


def test_marker_speeds_are_the_motion_between_the_last_two_frames():
    ids = np.array([0, 2])
    x1 = np.array([[0.0, 0, 0], [1, 1, 1]])
    speeds = marker_speeds(4, [(ids, x1), (ids[:1], x1[:1] - [0.3, 0.4, 0])])
    assert np.isclose(speeds[0], 0.5) and np.isnan(speeds[[1, 2, 3]]).all()
    assert np.isnan(marker_speeds(4, [(ids, x1)])).all()
