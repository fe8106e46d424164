"""Calibration formats: camera-group TOML, OpenCV FileStorage YAML/XML and COLMAP text models
hold the same rig, follow their tools' conventions, and bad files are named."""

import dataclasses

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from clothcap.camera import CameraGroup, look_at
from clothcap.camera.formats import (
    load_colmap,
    read_calibration,
    save_colmap,
    save_opencv,
    write_calibration,
)
from clothcap.cli import main
from clothcap.errors import ClothcapError

POINTS = np.random.default_rng(0).uniform(-0.6, 0.6, (40, 3)) + [0, 0, 0.8]


def _rig() -> CameraGroup:
    cams = []
    for i in range(3):
        a = 2.1 * i
        d = [-0.11 + 0.02 * i, 0.03, 0.0012, -0.0007, 0.015 * (i == 1)]
        cams.append(
            look_at(
                f"cam{i}",
                [2 * np.cos(a), 2 * np.sin(a), 1.4 + 0.1 * i],
                [0, 0, 0.8],
                size=(640 + 16 * i, 480),
                fov_x_deg=48 + 3 * i,
                distortions=d,
            )
        )
    return CameraGroup(tuple(cams), {"board": "chessboard:9x6:0.025"})


def _max_pixel_difference(a: CameraGroup, b: CameraGroup) -> float:
    assert a.names == b.names
    assert [c.size for c in a] == [c.size for c in b]
    return max(
        float(np.abs(p.project(POINTS) - q.project(POINTS)).max())
        for p, q in zip(a, b, strict=True)
    )


@pytest.mark.parametrize("name", ["rig.toml", "rig.yaml", "rig.yml", "rig.xml", "colmap"])
def test_every_format_holds_the_same_cameras(tmp_path, name):
    cameras = _rig()
    path = write_calibration(cameras, tmp_path / name)
    back = read_calibration(path)
    assert _max_pixel_difference(cameras, back) < 1e-9
    for p, q in zip(cameras, back, strict=True):
        assert np.allclose(p.centre, q.centre, atol=1e-12)
        assert np.allclose(p.distortions, q.distortions, atol=1e-15)


def test_opencv_file_holds_K_D_R_T_and_image_size_in_opencv_conventions(tmp_path):
    cameras = _rig()
    path = save_opencv(cameras, tmp_path / "rig.yaml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert int(fs.getNode("camera_count").real()) == 3
    names = fs.getNode("camera_names")
    assert [names.at(i).string() for i in range(names.size())] == cameras.names
    node = fs.getNode("cam_1")
    cam = cameras[1]
    assert node.getNode("name").string() == "cam1"
    assert node.getNode("image_size").mat().ravel().tolist() == [656, 480]  # width, height
    assert np.allclose(node.getNode("K").mat(), cam.matrix)
    assert np.allclose(node.getNode("D").mat().ravel(), cam.distortions)
    R, T = node.getNode("R").mat(), node.getNode("T").mat()
    fs.release()
    assert R.shape == (3, 3) and T.shape == (3, 1)
    # World to camera: the camera centre is -R^T T, in metres.
    assert np.allclose(-R.T @ T.ravel(), cam.centre)
    px, _ = cv2.projectPoints(POINTS, cv2.Rodrigues(R)[0], T, cam.matrix, cam.distortions)
    assert np.allclose(px.reshape(-1, 2), cam.project(POINTS))


def test_opencv_sample_calibration_layout_reads_as_one_camera(tmp_path):
    path = tmp_path / "out_camera_data.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    K = np.array([[530.0, 0, 320], [0, 531.0, 241], [0, 0, 1]])
    fs.write("image_width", 640)
    fs.write("image_height", 480)
    fs.write("camera_matrix", K)
    fs.write("distortion_coefficients", np.array([[-0.28, 0.07, 0.001, -0.0001, 0.05]]))
    fs.release()
    cameras = read_calibration(path)
    assert cameras.names == ["out_camera_data"] and cameras[0].size == (640, 480)
    assert np.allclose(cameras[0].matrix, K) and np.allclose(cameras[0].translation, 0)


def test_colmap_principal_point_is_half_a_pixel_from_opencvs(tmp_path):
    cameras = _rig()
    folder = save_colmap(cameras, tmp_path / "model")
    rows = [
        line.split()
        for line in (folder / "cameras.txt").read_text().splitlines()
        if not line.startswith("#")
    ]
    assert [r[1] for r in rows] == ["OPENCV", "FULL_OPENCV", "OPENCV"]  # k3 != 0 needs FULL
    for r, cam in zip(rows, cameras, strict=True):
        fx, fy, cx, cy = map(float, r[4:8])
        assert (int(r[2]), int(r[3])) == cam.size
        assert np.isclose(cx, cam.matrix[0, 2] + 0.5) and np.isclose(cy, cam.matrix[1, 2] + 0.5)
        assert np.allclose([float(v) for v in r[8:12]], cam.distortions[:4])
    images = [
        line.split()
        for line in (folder / "images.txt").read_text().splitlines()
        if line and not line.startswith("#")
    ]
    assert [r[9] for r in images] == ["cam0/000000.png", "cam1/000000.png", "cam2/000000.png"]
    for r, cam in zip(images, cameras, strict=True):
        w, x, y, z = map(float, r[1:5])
        R = cv2.Rodrigues(cam.rotation)[0]
        # Hamilton quaternion (w, x, y, z), world to camera.
        Rq = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
        assert np.allclose(Rq, R) and np.allclose([float(v) for v in r[5:8]], cam.translation)


def test_colmap_reads_our_model_and_projects_every_point_where_we_do(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    cameras = _rig()
    rec = pycolmap.Reconstruction(str(save_colmap(cameras, tmp_path / "model")))
    assert len(rec.rigs) == 1 and len(rec.frames) == 1 and len(rec.images) == 3
    for image in rec.images.values():
        cam = cameras[image.name.split("/")[0]]
        pose = image.cam_from_world()
        px = np.array([rec.cameras[image.camera_id].img_from_cam(pose * p) for p in POINTS])
        assert np.allclose(px - 0.5, cam.project(POINTS), atol=1e-9)  # COLMAP's pixel origin
    # And what COLMAP writes reads back as the same rig.
    out = tmp_path / "colmap-written"
    out.mkdir()
    rec.write_text(str(out))
    assert _max_pixel_difference(cameras, load_colmap(out)) < 1e-9


def test_colmap_rig_is_posed_by_the_first_frame_that_holds_every_camera(tmp_path):
    cameras = _rig()
    folder = save_colmap(cameras, tmp_path / "model")
    # Prepend another frame, in which only camera 1 was exposed, posed elsewhere.
    images = (folder / "images.txt").read_text().splitlines()
    extra = "9 1.0 0.0 0.0 0.0 5.0 5.0 5.0 1 cam0/000001.png"
    head = [line for line in images if line.startswith("#")]
    body = [line for line in images if not line.startswith("#")]
    (folder / "images.txt").write_text("\n".join(head + [extra, "1.0 2.0 -1"] + body) + "\n")
    frames = (folder / "frames.txt").read_text().splitlines()
    frames.insert(3, "2 1 1.0 0.0 0.0 0.0 5.0 5.0 5.0 1 CAMERA 1 9")
    (folder / "frames.txt").write_text("\n".join(frames) + "\n")
    assert _max_pixel_difference(cameras, load_colmap(folder)) < 1e-9


def test_bad_calibration_files_name_the_file_and_the_problem(tmp_path):
    with pytest.raises(ClothcapError, match="no such calibration"):
        read_calibration(tmp_path / "none.json")
    junk = tmp_path / "junk.yaml"
    junk.write_text("this: [is: not\n")
    with pytest.raises(ClothcapError, match="junk.yaml"):
        read_calibration(junk)
    path = save_opencv(_rig(), tmp_path / "rig.yaml")
    path.write_text(path.read_text().replace("   T: !!opencv-matrix", "   X: !!opencv-matrix"))
    with pytest.raises(ClothcapError, match="cam_0 has no matrix 'T'"):
        read_calibration(path)
    folder = save_colmap(_rig(), tmp_path / "model")
    text = (folder / "cameras.txt").read_text().replace("FULL_OPENCV", "FOV")
    (folder / "cameras.txt").write_text(text)
    with pytest.raises(ClothcapError, match=r"cameras.txt:5: camera model FOV"):
        read_calibration(folder)
    with pytest.raises(ClothcapError, match="not a COLMAP text model"):
        read_calibration(tmp_path)
    other = tmp_path / "rig.json"
    other.write_text("{}")
    with pytest.raises(ClothcapError, match="unknown calibration format"):
        read_calibration(other)


def test_convert_command_chains_all_three_formats(tmp_path):
    cameras = _rig()
    write_calibration(cameras, tmp_path / "a.toml")
    runner = CliRunner()
    for src, dst in [("a.toml", "b.yaml"), ("b.yaml", "c"), ("c", "d.toml")]:
        res = runner.invoke(
            main, ["calibration", "convert", str(tmp_path / src), str(tmp_path / dst)]
        )
        assert res.exit_code == 0, res.output
        assert "3 cameras (cam0, cam1, cam2)" in res.output
    assert _max_pixel_difference(cameras, read_calibration(tmp_path / "d.toml")) < 1e-9
    res = runner.invoke(
        main, ["calibration", "convert", str(tmp_path / "a.toml"), str(tmp_path / "e.txt")]
    )
    assert res.exit_code == 2 and "unknown calibration format" in res.output


# --------------------------------------------------------------------------- OpenCV's lens models
# k1 k2 p1 p2 k3 | k4 k5 k6 (rational) | s1..s4 (thin prism) | tau_x tau_y (tilted sensor)
LENS = [-0.21, 0.06, 0.0011, -0.0006, 0.05, 0.03, -0.01, 0.004]
LENS += [0.002, -0.001, 0.0015, 0.0007, 0.01, -0.02]


def _lens_rig(n: int) -> CameraGroup:
    return CameraGroup(
        tuple(
            dataclasses.replace(c, distortions=np.array(LENS[:n]) * (1 + 0.1 * i))
            for i, c in enumerate(_rig())
        )
    )


@pytest.mark.parametrize("name", ["rig.toml", "rig.yaml", "rig.yml", "rig.xml", "colmap"])
def test_rational_lens_of_8_coefficients_round_trips_through_every_format(tmp_path, name):
    cameras = _lens_rig(8)
    back = read_calibration(write_calibration(cameras, tmp_path / name))
    for p, q in zip(cameras, back, strict=True):
        assert q.distortions.shape == (8,)
        np.testing.assert_allclose(q.distortions, p.distortions, rtol=0, atol=1e-15)
    assert _max_pixel_difference(cameras, back) < 1e-9
    if name == "colmap":
        rows = (tmp_path / name / "cameras.txt").read_text().splitlines()
        assert [r.split()[1] for r in rows if not r.startswith("#")] == ["FULL_OPENCV"] * 3


@pytest.mark.parametrize("n", [12, 14])
@pytest.mark.parametrize("name", ["rig.toml", "rig.yaml", "rig.xml"])
def test_thin_prism_and_tilted_lenses_round_trip_through_toml_and_opencv(tmp_path, name, n):
    cameras = _lens_rig(n)
    back = read_calibration(write_calibration(cameras, tmp_path / name))
    for p, q in zip(cameras, back, strict=True):
        np.testing.assert_allclose(q.distortions, p.distortions, rtol=0, atol=1e-15)
    assert _max_pixel_difference(cameras, back) < 1e-9


@pytest.mark.parametrize("n", [12, 14])
def test_colmap_refuses_a_lens_it_cannot_hold_and_writes_nothing(tmp_path, n):
    with pytest.raises(ClothcapError) as info:
        save_colmap(_lens_rig(n), tmp_path / "model")
    msg = str(info.value)
    assert msg.startswith(f"{tmp_path / 'model'}: camera 'cam0' has distortion terms s1, s2")
    assert ("tau_x, tau_y" in msg) == (n == 14) and "no COLMAP camera model holds" in msg
    assert not (tmp_path / "model").exists()
    # Terms that are all zero are the same lens in a shorter model: that COLMAP can hold.
    cameras = CameraGroup(
        tuple(dataclasses.replace(c, distortions=[*LENS[:8], *[0.0] * (n - 8)]) for c in _rig())
    )
    back = load_colmap(save_colmap(cameras, tmp_path / "zeros"))
    assert _max_pixel_difference(cameras, back) < 1e-9


def test_colmap_projects_a_rational_lens_where_we_do(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    cameras = _lens_rig(8)
    rec = pycolmap.Reconstruction(str(save_colmap(cameras, tmp_path / "model")))
    for image in rec.images.values():
        cam = cameras[image.name.split("/")[0]]
        pose = image.cam_from_world()
        px = np.array([rec.cameras[image.camera_id].img_from_cam(pose * p) for p in POINTS])
        assert np.allclose(px - 0.5, cam.project(POINTS), atol=1e-9)


@pytest.mark.parametrize("fmt", ["yaml", "sample"])
def test_opencv_file_with_a_count_opencv_has_no_model_for_is_refused(tmp_path, fmt):
    path = tmp_path / "rig.yaml"
    if fmt == "yaml":
        save_opencv(_rig(), path)
        head, rest = path.read_text().split("cam_1:")
        d = rest.split("   D: ")[1].split("   R: ")[0]
        # The matrix's size and its data disagree: a one-line error too.
        path.write_text(head + "cam_1:" + rest.replace(d, d.replace("cols: 5", "cols: 3")))
        with pytest.raises(ClothcapError, match=r"rig.yaml: cam_1 D is not a readable matrix"):
            read_calibration(path)
        three = d.replace("cols: 5", "cols: 3").split("data:")[0] + "data: [ 0.1, 0, 0 ]\n"
        path.write_text(head + "cam_1:" + rest.replace(d, three))
        where = "cam_1 (camera 'cam1')"
    else:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", 640)
        fs.write("image_height", 480)
        fs.write("camera_matrix", np.array([[530.0, 0, 320], [0, 531.0, 241], [0, 0, 1]]))
        fs.write("distortion_coefficients", np.array([[-0.28, 0.07, 0.001]]))
        fs.release()
        where = "camera_matrix (camera 'rig')"
    with pytest.raises(ClothcapError) as info:
        read_calibration(path)
    assert str(info.value).startswith(f"{path}: {where} has 3 distortion coefficients;")


def test_negative_focal_length_in_opencv_and_colmap_files_is_named(tmp_path):
    cameras = _rig()
    bad = CameraGroup(
        (
            cameras[0],
            dataclasses.replace(cameras[1], matrix=cameras[1].matrix * [[-1], [1], [1]]),
            cameras[2],
        )
    )
    for name, where in (("rig.yaml", "cam_1 (camera 'cam1')"), ("colmap", "image 2")):
        path = write_calibration(bad, tmp_path / name)
        with pytest.raises(ClothcapError, match="focal length must be positive, got fx = -") as e:
            read_calibration(path)
        assert str(e.value).startswith(str(path)) and where in str(e.value)
