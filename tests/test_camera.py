"""Camera model and the camera-group TOML calibration file."""

import numpy as np
import pytest

from clothcap import ClothcapError
from clothcap.camera import CameraGroup, load_calibration, look_at, save_calibration


@pytest.fixture
def camera():
    return look_at(
        "cam0", [1.2, -0.8, 0.9], [0, 0, 0.1], distortions=[0.08, -0.03, 0.001, -0.0005, 0.0]
    )


def test_eye_rays_pass_through_the_points_they_were_projected_from(camera):
    rng = np.random.default_rng(0)
    points = rng.uniform(-0.2, 0.2, (50, 3))
    origins, dirs = camera.rays(camera.project(points))
    v = points - origins
    dist = np.linalg.norm(v - (v * dirs).sum(1, keepdims=True) * dirs, axis=1)
    assert dist.max() < 1e-9
    np.testing.assert_allclose(origins[0], [1.2, -0.8, 0.9])


def test_look_at_centres_the_target_and_keeps_world_up_on_screen_up(camera):
    cam = look_at("c", [2, 0, 1], [0, 0, 1])
    px = cam.project(np.array([[0, 0, 1.0], [0, 0, 1.5]]))
    np.testing.assert_allclose(px[0], [(640 - 1) / 2, (480 - 1) / 2], atol=1e-9)
    assert px[1, 1] < px[0, 1]  # higher in the world is higher in the image
    assert cam.depth(np.array([[0, 0, 1.0]]))[0] == pytest.approx(2.0)


def test_projection_matrix_agrees_with_projection_without_distortion():
    cam = look_at("c", [1, 1, 1], [0, 0, 0])
    X = np.array([[0.1, -0.05, 0.02]])
    h = cam.projection @ np.append(X[0], 1)
    np.testing.assert_allclose(h[:2] / h[2], cam.project(X)[0])


def test_calibration_round_trips_exactly(tmp_path, camera):
    cameras = CameraGroup((camera, look_at("cam1", [-1, 1, 1], [0, 0, 0])), {"note": "test"})
    back = load_calibration(save_calibration(cameras, tmp_path / "calibration.toml"))
    assert back.names == ["cam0", "cam1"]
    for a, b in zip(cameras, back, strict=True):
        assert a.size == b.size
        for field in ("matrix", "distortions", "rotation", "translation"):
            np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert back.metadata == {"note": "test"}


def test_calibration_is_readable_as_aniposelib_layout(tmp_path, camera):
    import tomllib

    path = save_calibration(CameraGroup((camera,)), tmp_path / "c.toml")
    doc = tomllib.loads(path.read_text())
    assert set(doc["cam_0"]) == {"name", "size", "matrix", "distortions", "rotation", "translation"}
    assert "metadata" in doc


@pytest.mark.parametrize(
    "edit, message",
    [
        (lambda t: t.replace("translation = [", "translation = [nan, 0.0, 0.0] #"), "NaN"),
        (lambda t: t.replace("[[", "[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [", 1), "malformed"),
        (lambda t: t.replace("size = [640, 480]", "size = [0, 480]"), "image size"),
        (lambda t: t.replace("rotation", "rotatio"), "missing 'rotation'"),
        (lambda t: t + "\n[[[", "not a readable TOML"),
        (lambda t: t.replace("[cam_0]", "[camera]"), "no \\[cam_N\\] tables"),
    ],
)
def test_bad_calibration_is_refused_naming_the_file(tmp_path, camera, edit, message):
    path = save_calibration(CameraGroup((camera,)), tmp_path / "rig.toml")
    path.write_text(edit(path.read_text()))
    with pytest.raises(ClothcapError, match=message) as info:
        load_calibration(path)
    assert "rig.toml" in str(info.value)


def test_singular_intrinsics_are_refused(tmp_path, camera):
    path = save_calibration(CameraGroup((camera,)), tmp_path / "rig.toml")
    text = path.read_text()
    row0 = text.split("matrix = [[")[1].split("]")[0]
    path.write_text(text.replace(row0, "0.0, 0.0, 0.0", 1))
    with pytest.raises(ClothcapError, match="intrinsic"):
        load_calibration(path)


# --------------------------------------------------------------------------- OpenCV's lens models
# Every coefficient OpenCV has: k1 k2 p1 p2 k3 | k4 k5 k6 (rational) | s1..s4 | tau_x tau_y.
LENS = [-0.21, 0.06, 0.0011, -0.0006, 0.05, 0.03, -0.01, 0.004]
LENS += [0.002, -0.001, 0.0015, 0.0007, 0.01, -0.02]
POINTS = np.random.default_rng(1).uniform(-0.6, 0.6, (300, 3)) + [0, 0, 0.1]  # 9 in 10 in view


@pytest.mark.parametrize("n", [4, 5, 8, 12, 14])
def test_every_opencv_lens_model_projects_and_undistorts_as_opencv_does(n):
    import cv2

    cam = look_at("c", [1.2, -0.8, 0.9], [0, 0, 0.1], distortions=LENS[:n])
    assert cam.distortions.shape == (n,)  # kept as given, neither cut nor padded
    px = cam.project(POINTS)
    ref, _ = cv2.projectPoints(
        POINTS, cam.rotation, cam.translation, cam.matrix, np.array(LENS[:n])
    )
    np.testing.assert_array_equal(px, ref.reshape(-1, 2))
    # Undistorting the projections gives back each point's normalised image coordinates.
    xc = cam.world_to_camera(POINTS)
    np.testing.assert_allclose(cam.undistort(px), xc[:, :2] / xc[:, 2:], atol=1e-12)
    origins, dirs = cam.rays(px)
    v = POINTS - origins
    assert np.linalg.norm(v - (v * dirs).sum(1, keepdims=True) * dirs, axis=1).max() < 1e-9
    # The last model's own terms move the pixels: none of them is dropped.
    if n > 4:
        shorter = {5: 4, 8: 5, 12: 8, 14: 12}[n]
        less = look_at("c", [1.2, -0.8, 0.9], [0, 0, 0.1], distortions=LENS[:shorter])
        assert np.abs(less.project(POINTS) - px).max() > 0.3


@pytest.mark.parametrize("n", [8, 14])
def test_triangulation_honours_every_coefficient(n):
    from clothcap.reconstruct import triangulate, triangulate_linear

    cams = CameraGroup(
        tuple(
            look_at(f"c{k}", [2 * np.cos(a), 2 * np.sin(a), 0.6], [0, 0, 0], distortions=LENS[:n])
            for k, a in enumerate(np.linspace(0, 2 * np.pi, 4, endpoint=False))
        )
    )
    pts = POINTS - [0, 0, 0.1]
    px = np.stack([c.project(pts) for c in cams], axis=1)
    assert np.abs(triangulate_linear(cams, px) - pts).max() < 1e-9
    assert np.abs(triangulate(cams, px) - pts).max() < 1e-9


@pytest.mark.parametrize("n", [0, 3, 6, 13, 15])
def test_a_distortion_count_opencv_has_no_model_for_is_refused(tmp_path, camera, n):
    with pytest.raises(ValueError, match=f"{n} distortion coefficients; OpenCV's models have 4"):
        look_at("c", [1, 1, 1], [0, 0, 0], distortions=[0.01] * n)
    path = save_calibration(CameraGroup((camera,)), tmp_path / "rig.toml")
    text = path.read_text()
    old = text.split("distortions = ")[1].split("\n")[0]
    path.write_text(text.replace(old, repr([0.01] * n)))
    with pytest.raises(ClothcapError) as info:
        load_calibration(path)
    assert str(info.value).startswith(f"{path}: [cam_0] (camera 'cam0') has {n} distortion")


@pytest.mark.parametrize("n", [4, 5, 8, 12, 14])
def test_calibration_toml_keeps_every_coefficient(tmp_path, n):
    cam = look_at("c", [1.2, -0.8, 0.9], [0, 0, 0.1], distortions=LENS[:n])
    back = load_calibration(save_calibration(CameraGroup((cam,)), tmp_path / "c.toml"))[0]
    np.testing.assert_array_equal(back.distortions, cam.distortions)


def test_negative_focal_length_is_refused_naming_the_file_and_camera(tmp_path, camera):
    path = save_calibration(CameraGroup((camera,)), tmp_path / "rig.toml")
    text = path.read_text()
    fx = text.split("matrix = [[")[1].split(",")[0]
    path.write_text(text.replace(f"[[{fx},", f"[[-{fx},", 1))
    with pytest.raises(ClothcapError) as info:
        load_calibration(path)
    msg = str(info.value)
    assert msg.startswith(f"{path}: [cam_0] (camera 'cam0') matrix is not a valid intrinsic")
    assert f"the focal length must be positive, got fx = -{float(fx):g}" in msg
    assert "singular" not in msg
