"""Camera calibration: board detection, intrinsics, the rig, bundle adjustment, the command.

Ground truth comes from the studio's board sequences (clothcap.synth.board) and OpenCV's own
stereo sample images with OpenCV's reference figures (../shared/data/opencv-stereo-chessboard).
"""

import hashlib
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner
from scipy.spatial.transform import Rotation

from clothcap.camera.board import BoardPoses, detect_board, parse_board
from clothcap.camera.bundle import project_board
from clothcap.camera.calibrate import calibrate_rig
from clothcap.camera.formats import read_calibration
from clothcap.camera.observe import observe_board, read_board_footage
from clothcap.cli import main
from clothcap.errors import ClothcapError
from clothcap.synth.board import (
    FLOOR_ROTATION,
    Rendering,
    board_poses,
    render_board_view,
    visible_cameras,
    write_board_footage,
)
from clothcap.synth.rig import ring_rig

ROOT = Path(__file__).resolve().parents[1]
STEREO = ROOT.parent / "shared" / "data" / "opencv-stereo-chessboard"
STEREO_IDS = ["01", "02", "03", "04", "05", "06", "07", "08", "09", "11", "12", "13", "14"]
BOARD = parse_board("chessboard:9x6:0.06")
FLOOR_CENTRE = (0.24, -0.15, 0.0)  # the floor board's centre (corner 0 at the origin)


def _rig():
    return ring_rig(
        5,
        (0.24, -0.15, 0.45),
        radius_m=1.6,
        heights_m=[1.35, 1.65],
        fov_x_deg=55.0,
        k1_range=(-0.15, -0.05),
        k2_range=(0.0, 0.06),
        seed=3,
    )


def _poses(cameras):
    return board_poses(
        BOARD,
        cameras,
        60,
        seed=1,
        centre=(0.24, -0.15, 0.6),
        spread_m=0.45,
        max_tilt_deg=50.0,
    )


@pytest.fixture(scope="module")
def studio_footage():
    """A 5-camera rig and its rendered board sequence (61 views), cached under .cache/."""
    cameras = _rig()
    poses = _poses(cameras)
    key = json.dumps(
        {
            "v": 1,
            "rendering": repr(Rendering()),
            "board": BOARD.describe(),
            "rot": np.round(poses.rotations, 12).tolist(),
            "t": np.round(poses.translations, 12).tolist(),
            "cams": [
                [c.matrix.tolist(), c.distortions.tolist(), c.rotation.tolist()] for c in cameras
            ],
        }
    )
    root = ROOT / ".cache" / "calibrate" / hashlib.sha1(key.encode()).hexdigest()[:16]
    if not (root / "done").exists():
        write_board_footage(root, BOARD, cameras, poses, seed=0)
        (root / "done").write_text("rendered\n")
    return cameras, poses, root


@pytest.fixture(scope="module")
def stereo_observations():
    """The board found in OpenCV's 13 stereo pairs (square size 1: lengths in squares)."""
    board = parse_board("chessboard:9x6:1")

    def images():
        for vi, i in enumerate(STEREO_IDS):
            for ci, side in enumerate(["left", "right"]):
                img = cv2.imread(str(STEREO / f"{side}{i}.jpg"))
                yield ci, vi, cv2.cvtColor(img, cv2.COLOR_BGR2RGB)

    return board, observe_board(board, ["left", "right"], STEREO_IDS, images())


# --------------------------------------------------------------------------- boards


def test_board_descriptions_parse_and_bad_ones_say_the_form():
    b = parse_board("chessboard:9x6:0.025")
    assert (b.kind, b.corner_grid, b.square_m) == ("chessboard", (9, 6), 0.025)
    assert parse_board(b.describe()) == b
    c = parse_board("charuco:7x5:0.04:0.03:4x4_50")
    assert (c.corner_grid, c.marker_m, c.dictionary) == ((6, 4), 0.03, "DICT_4X4_50")
    assert np.allclose(c.object_points[7], [0.04, 0.04, 0])  # id 7 = row 1, column 1
    for bad, says in [
        ("chessboard:9x6", "chessboard:NXxNY:SQUARE_M"),
        ("chessboard:9by6:0.02", "chessboard:NXxNY:SQUARE_M"),
        ("chessboard:9x7:0.02", "one odd and one even"),
        ("charuco:7x5:0.04:0.05:DICT_4X4_50", "marker must be smaller"),
        ("charuco:7x5:0.04:0.03:DICT_9X9_1", "unknown ArUco dictionary"),
        ("circles:4x11:0.02", "unknown board kind"),
    ]:
        with pytest.raises(ClothcapError, match=says):
            parse_board(bad)


@pytest.mark.parametrize("spin_deg", [0, 90, 180, 270])
def test_detected_chessboard_corners_match_the_truth_in_the_boards_own_numbering(spin_deg):
    # The board turned in its own plane: OpenCV starts its grid at different outer corners,
    # the detection must still number corners as the board does.
    cam = _rig()[0]
    spin = Rotation.from_euler("z", spin_deg, degrees=True).as_matrix()
    R = FLOOR_ROTATION @ spin
    centre = 0.5 * BOARD.object_points.max(axis=0)
    t = np.array(FLOOR_CENTRE) + [0, 0, 0.4] - R @ centre
    img = render_board_view(BOARD, cam, cv2.Rodrigues(R)[0].ravel(), t, seed=spin_deg)
    det = detect_board(BOARD, img)
    assert det is not None
    truth = cam.project(BoardPoses(cv2.Rodrigues(R)[0].reshape(1, 3), t[None]).corners(BOARD)[0])
    err = np.linalg.norm(det.pixels - truth[det.ids], axis=1)
    assert np.array_equal(det.ids, np.arange(54))
    # A wrong numbering is off by whole squares (>= 10 px here), a half-pixel convention slip
    # by 0.5 px; the detector's own bias on this oblique, distorted view is about 0.1 px.
    assert err.max() < 0.4 and np.sqrt(np.mean(err**2)) < 0.15


def test_charuco_corners_keep_their_ids_when_the_board_is_partly_out_of_view():
    board = parse_board("charuco:7x5:0.08:0.06:DICT_4X4_50")
    cam = _rig()[1]
    R = cam.R.T @ Rotation.from_euler("x", 25, degrees=True).as_matrix()  # faces the camera
    # Centre the board off to one side so that its left part leaves the image.
    ahead = cam.centre + 1.4 * cam.R[2] + 0.55 * cam.R[0]
    t = ahead - R @ (0.5 * board.object_points.max(axis=0))
    img = render_board_view(board, cam, cv2.Rodrigues(R)[0].ravel(), t, seed=5)
    det = detect_board(board, img)
    truth = cam.project(BoardPoses(cv2.Rodrigues(R)[0].reshape(1, 3), t[None]).corners(board)[0])
    inside = np.all((truth > 5) & (truth < np.array(cam.size) - 6), axis=1)
    assert det is not None and 6 <= len(det.ids) < board.n_corners
    assert not inside.all() and set(det.ids) <= set(np.flatnonzero(inside))
    err = np.linalg.norm(det.pixels - truth[det.ids], axis=1)
    assert err.max() < 0.5 and np.sqrt(np.mean(err**2)) < 0.2


# OpenCV's 14 coefficients: k1 k2 p1 p2 k3, k4 k5 k6 (rational), s1..s4 (thin prism), tau.
LENS = [-0.2, 0.08, 0.001, -0.002, 0.01, 0.03, -0.01, 0.004, 0.002, -0.001, 0.0015, 0.0007]
LENS += [0.01, -0.02]


@pytest.mark.parametrize("n", [4, 5, 8, 12, 14])
def test_bundle_projection_is_opencvs_projection(n):
    rng = np.random.default_rng(0)
    intr = np.array([[700, 690, 330, 250, *LENS[:n]]])
    cam_r, cam_t = rng.normal(0, 0.3, (1, 3)), np.array([[0.1, -0.05, 1.2]])
    brd_r, brd_t = rng.normal(0, 0.3, (2, 3)), rng.normal(0, 0.1, (2, 3))
    pts = BOARD.object_points[:20]
    view = np.repeat([0, 1], 10)
    ours = project_board(intr, cam_r, cam_t, brd_r, brd_t, pts, np.zeros(20, int), view)
    K = np.array([[700, 0, 330], [0, 690, 250], [0, 0, 1.0]])
    for v in (0, 1):
        world = pts[view == v] @ cv2.Rodrigues(brd_r[v])[0].T + brd_t[v]
        ref, _ = cv2.projectPoints(world, cam_r[0], cam_t[0], K, intr[0, 4:])
        assert np.allclose(ours[view == v], ref.reshape(-1, 2), atol=1e-9)


# --------------------------------------------------------------------------- accuracy


def test_synthetic_rig_camera_centres_within_1mm_and_rotations_within_0_05_degrees(
    studio_footage,
):
    # World frame from the floor board (view 0), which lies exactly on the true world's
    # floor with corner 0 at the origin: no alignment is fitted.
    cameras, poses, root = studio_footage
    footage = read_board_footage(root)
    assert footage.camera_names == tuple(cameras.names) and len(footage.views) == len(poses)
    obs = observe_board(BOARD, footage.camera_names, footage.views, footage.images())
    # The board is found in most views that show it whole (the rest: small, steep or blurred),
    # and where it is found every corner is where the truth puts it.
    assert obs.seen().sum() >= 0.8 * visible_cameras(BOARD, cameras, poses).sum()
    truth = np.zeros_like(obs.pixels)
    corners = poses.corners(BOARD)
    for c, cam in enumerate(cameras):
        rows = obs.camera == c
        truth[rows] = cam.project(corners[obs.view[rows], obs.corner[rows]])
    err = np.linalg.norm(obs.pixels - truth, axis=1)
    assert err.max() < 0.6 and np.sqrt(np.mean(err**2)) < 0.1
    cal = calibrate_rig(BOARD, obs, world="floor")
    est, truth = cal.cameras, cameras
    centre_mm = [
        1000 * np.linalg.norm(e.centre - t.centre) for e, t in zip(est, truth, strict=True)
    ]
    rot_deg = [
        np.rad2deg(np.linalg.norm(Rotation.from_matrix(e.R @ t.R.T).as_rotvec()))
        for e, t in zip(est, truth, strict=True)
    ]
    print("centre error mm", np.round(centre_mm, 3), "rotation error deg", np.round(rot_deg, 4))
    print(cal.report.summary())
    assert max(centre_mm) < 1.0
    assert max(rot_deg) < 0.05
    assert cal.report.rms < 0.15
    # The fitted board poses are the true ones too (1 mm at the board's corners).
    ok = np.all(np.isfinite(cal.board_poses.rotations), axis=1)
    err = np.linalg.norm(cal.board_poses.corners(BOARD)[ok] - poses.corners(BOARD)[ok], axis=2)
    assert err.max() < 1e-3


def test_opencv_stereo_pairs_calibrate_at_least_as_well_as_opencv(stereo_observations):
    # OpenCV's reference (SOURCE.md): mono RMS 0.41 / 0.46 px, stereo RMS 0.45 px,
    # |T| = 3.34 squares, neighbouring-corner spacing 0.998 +- 0.021 squares.
    board, obs = stereo_observations
    assert obs.skipped == ()  # every image has its board (SB alone misses left04, left05)
    cal = calibrate_rig(board, obs, world="camera:left")
    r = cal.report
    left, right = cal.cameras["left"], cal.cameras["right"]
    spacing, spread = r.spacing_m
    baseline = np.linalg.norm(right.translation)
    print(
        f"mono RMS {r.intrinsic_rms[0]:.3f} / {r.intrinsic_rms[1]:.3f} px, bundle RMS "
        f"{r.rms:.3f} px, |T| {baseline:.3f} squares, spacing {spacing:.4f} +- {spread:.4f}"
    )
    assert r.intrinsic_rms[0] <= 0.41 and r.intrinsic_rms[1] <= 0.46
    assert r.rms <= 0.45
    assert abs(spacing - 1.0) <= 0.03 and spread <= 0.03
    assert abs(baseline - 3.34) < 0.05
    assert np.allclose(left.rotation, 0) and np.allclose(left.translation, 0)
    assert r.flagged == ()


# --------------------------------------------------------------------------- bad input


def test_images_without_a_board_are_skipped_and_listed():
    board = parse_board("chessboard:9x6:1")
    blank = np.full((480, 640, 3), 128, np.uint8)
    real = cv2.cvtColor(cv2.imread(str(STEREO / "left01.jpg")), cv2.COLOR_BGR2RGB)
    obs = observe_board(board, ["left"], ["a", "b"], [(0, 0, blank), (0, 1, real)])
    assert obs.skipped == ("left/a",)
    assert set(obs.view) == {1} and len(obs.view) == 54


def test_a_camera_with_too_few_views_is_named(stereo_observations):
    board, obs = stereo_observations
    few = obs.subset((obs.camera == 0) | (obs.view < 3))
    with pytest.raises(ClothcapError, match=r"right \(3\).*fewer than 4 views"):
        calibrate_rig(board, few, world="camera:left")


def test_a_camera_sharing_no_view_with_the_others_is_named(stereo_observations):
    board, obs = stereo_observations
    # A third camera that saw the board only in views nobody else saw.
    V = len(obs.views)
    right = obs.camera == 1
    three = type(obs)(
        obs.camera_names + ("lonely",),
        obs.sizes + (obs.sizes[1],),
        obs.views + tuple(f"x{v}" for v in obs.views),
        np.concatenate([obs.camera, np.full(right.sum(), 2)]),
        np.concatenate([obs.view, obs.view[right] + V]),
        np.concatenate([obs.corner, obs.corner[right]]),
        np.concatenate([obs.pixels, obs.pixels[right]]),
    )
    with pytest.raises(ClothcapError, match="lonely share no board view"):
        calibrate_rig(board, three, world="camera:left")


def test_bad_views_are_flagged_and_left_out_of_the_fit(stereo_observations):
    board, obs = stereo_observations
    clean = calibrate_rig(board, obs, world="camera:left")
    rng = np.random.default_rng(1)
    rows = (obs.camera == 1) & (obs.view == STEREO_IDS.index("05"))
    pixels = obs.pixels.copy()
    pixels[rows] += rng.normal(0, 3.0, (rows.sum(), 2))  # a misdetected board
    bad = type(obs)(
        obs.camera_names, obs.sizes, obs.views, obs.camera, obs.view, obs.corner, pixels
    )
    cal = calibrate_rig(board, bad, world="camera:left")
    assert [(c, v) for c, v, _ in cal.report.flagged] == [("right", "05")]
    assert cal.report.flagged[0][2] > 2.0
    assert cal.report.rms <= 0.45
    moved = np.linalg.norm(cal.cameras["right"].centre - clean.cameras["right"].centre)
    assert moved < 0.01  # squares; the corrupted view would move it far more if kept


def test_unknown_world_frame_and_camera_are_refused(stereo_observations):
    board, obs = stereo_observations
    with pytest.raises(ClothcapError, match="no camera 'middle'"):
        calibrate_rig(board, obs, world="camera:middle")
    with pytest.raises(ClothcapError, match="expected floor, floor:VIEW or camera:NAME"):
        calibrate_rig(board, obs, world="ceiling")
    # The floor board must be in the first view, not silently taken from a later one.
    with pytest.raises(ClothcapError, match=r"first view \(01\), where it should lie"):
        calibrate_rig(board, obs.subset(obs.view > 0), world="floor")
    with pytest.raises(ClothcapError, match="there is no view '15'"):
        calibrate_rig(board, obs, world="floor:15")


# --------------------------------------------------------------------------- command


def _stereo_folder(tmp_path: Path) -> Path:
    src = tmp_path / "stereo"
    for side in ("left", "right"):
        (src / side).mkdir(parents=True)
        for i in STEREO_IDS:
            (src / side / f"{i}.jpg").symlink_to(STEREO / f"{side}{i}.jpg")
    return src


def test_calibrate_command_writes_the_calibration_and_the_report(tmp_path):
    src = _stereo_folder(tmp_path)
    out, report = tmp_path / "rig.yaml", tmp_path / "report"
    args = ["calibrate", str(src), "--board", "chessboard:9x6:1", "--world", "camera:left"]
    res = CliRunner().invoke(main, [*args, "--out", str(out), "--report", str(report)])
    assert res.exit_code == 0, res.output
    cameras = read_calibration(out)
    assert cameras.names == ["left", "right"]
    assert abs(np.linalg.norm(cameras["right"].translation) - 3.34) < 0.05
    doc = json.loads((report / "report.json").read_text())
    assert doc["rms_px"] <= 0.45 and [c["name"] for c in doc["cameras"]] == ["left", "right"]
    assert set(doc["view_rms_px"]["right"]) == set(STEREO_IDS)
    assert "bundle RMS" in (report / "report.txt").read_text()
    png = cv2.imread(str(report / "rig.png"))
    assert png is not None and png.shape[0] > 300 and png.std() > 5


def test_calibrate_command_bad_input_is_one_line_naming_the_problem(tmp_path):
    src = _stereo_folder(tmp_path)
    res = CliRunner().invoke(main, ["calibrate", str(src), "--board", "chessboard:nine"])
    assert res.exit_code == 2
    assert "the form is chessboard:NXxNY:SQUARE_M" in res.output
    (src / "right" / "01.jpg").unlink()
    for i in STEREO_IDS[1:]:
        (src / "right" / f"{i}.jpg").unlink()
    (src / "right" / "01.jpg").symlink_to(STEREO / "right01.jpg")
    res = CliRunner().invoke(main, ["calibrate", str(src), "--board", "chessboard:9x6:1"])
    assert res.exit_code == 2
    assert "right (1) found the board in fewer than 4 views" in res.output


def test_footage_of_a_capture_follows_its_cameras_and_videos_give_every_step_th_frame(tmp_path):
    from clothcap.io.captureinfo import CaptureInfo, save_capture_info

    cap = tmp_path / "capture"
    src = _stereo_folder(cap)
    src.rename(cap / "footage")
    save_capture_info(CaptureInfo("board", 24.0, 0, 13, ("right", "left")), cap)
    footage = read_board_footage(cap)
    assert footage.camera_names == ("right", "left") and footage.views == tuple(STEREO_IDS)
    assert footage.n_images == 26

    videos = tmp_path / "videos"
    videos.mkdir()
    for side in ("left", "right"):
        writer = cv2.VideoWriter(
            str(videos / f"{side}.avi"), cv2.VideoWriter_fourcc(*"MJPG"), 24, (640, 480)
        )
        for i in STEREO_IDS:
            writer.write(cv2.imread(str(STEREO / f"{side}{i}.jpg")))
        writer.release()
    footage = read_board_footage(videos, step=2)
    assert footage.camera_names == ("left", "right")
    assert footage.views == ("000000", "000002", "000004", "000006", "000008", "000010", "000012")
    seen = [(c, v, img.shape) for c, v, img in footage.images()]
    assert seen == [(c, v, (480, 640, 3)) for c in (0, 1) for v in range(7)]
    # The frames are the images, in order: frame 4 of the left video is left05.
    frame = next(img for c, v, img in footage.images() if (c, v) == (0, 2))
    ref = cv2.cvtColor(cv2.imread(str(STEREO / "left05.jpg")), cv2.COLOR_BGR2RGB)
    assert np.abs(frame.astype(float) - ref).mean() < 4
