"""Synthetic scenes: the capture folder, its ground truth and the flat shots.

A short ``drop`` clip (3 frames, 2 cameras, 640x480) is generated once and cached under
.cache/synth/, keyed by its parameters and by the source of the synth package.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

import clothcap.synth.scenes as scenes_module
from clothcap.cli import main
from clothcap.errors import ClothcapError
from clothcap.pattern import plane_distance, rgb_to_plane
from clothcap.store.capture import open_capture
from clothcap.synth.rig import ring_rig
from clothcap.synth.scenes import SCENES, make_scene

ROOT = Path(__file__).resolve().parents[1]
CLIP = {"name": "drop", "n_frames": 3, "n_cameras": 2, "size": (640, 480), "seed": 4}


def _cached_scene(**params) -> Path:
    package = Path(scenes_module.__file__).parent
    names = ("cloth.py", "render.py", "rig.py", "scenes.py", "studio.py")
    src = b"".join((package / n).read_bytes() for n in names if (package / n).exists())
    key = hashlib.sha256(json.dumps(params, sort_keys=True).encode() + src).hexdigest()[:16]
    out = ROOT / ".cache" / "synth" / f"{params['name']}-{key}"
    if not (out / "truth" / "visibility.npz").exists():
        # Build beside the cache entry and rename, so concurrent runs never see half a scene.
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        args = {k: v for k, v in params.items() if k != "name"}
        make_scene(params["name"], tmp, progress=False, **args)
        try:
            tmp.rename(out)
        except OSError:  # another run finished first
            shutil.rmtree(tmp, ignore_errors=True)
    return out


@pytest.fixture(scope="module")
def clip() -> Path:
    return _cached_scene(**CLIP)


def _ids(path: Path) -> np.ndarray:
    return cv2.imread(str(path), cv2.IMREAD_UNCHANGED).astype(np.int64) - 1


def test_open_capture_succeeds_on_a_generated_scene(clip):
    cap = open_capture(clip)
    assert cap.info.n_frames == 3 and len(cap.camera_names) == 2
    assert cap.info.extra["synthetic"]["scene"] == "drop"
    assert cap.pattern.n_markers == 858
    img = cap.read_frame(cap.camera_names[0], 0)
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8
    assert all(len(cap.read_flat(c)) == 1 for c in cap.camera_names)  # one flat shot each


def test_true_marker_centre_projects_onto_centroid_of_its_id_pixels(clip):
    cap = open_capture(clip)
    truth = np.load(clip / "truth" / "markers.npz")
    vis = np.load(clip / "truth" / "visibility.npz")
    m = cap.pattern.n_markers
    errors = []
    for t, frame in enumerate(truth["frames"]):
        for c, cam in enumerate(cap.cameras):
            ids = _ids(clip / "truth" / "ids" / cam.name / f"{frame:06d}.png")
            # Unoccluded and front-facing: (nearly) all of the printed area is seen, and big
            # enough that the pixel grid does not move its centroid.
            good = (vis["visible_fraction"][t, c] > 0.98) & (vis["visible_pixels"][t, c] >= 60)
            yy, xx = np.indices(ids.shape)
            sel = ids.ravel() >= 0
            k = ids.ravel()[sel]
            n = np.bincount(k, minlength=m)
            centroid = (
                np.stack(
                    [np.bincount(k, xx.ravel()[sel], m), np.bincount(k, yy.ravel()[sel], m)], 1
                )
                / np.maximum(n, 1)[:, None]
            )
            projected = cam.project(truth["marker_centres"][t][good])
            errors.append(projected - centroid[good])
    errors = np.concatenate(errors)
    distance = np.linalg.norm(errors, axis=1)
    assert len(errors) > 200
    # The id image samples pixel centres, so a marker edge parallel to the pixel rows moves
    # the centroid by up to a third of a pixel on its own (2/3 x half a row); a few markers
    # with two such edges reach 0.6 px. Ignoring the distortion or a half-pixel slip costs
    # pixels, and would show as bias.
    assert np.percentile(distance, 99) < 0.5
    assert distance.max() < 0.75
    assert np.median(distance) < 0.2
    assert np.abs(errors.mean(axis=0)).max() < 0.05


def test_visibility_counts_the_id_images_and_fractions_stay_in_range(clip):
    cap = open_capture(clip)
    vis = np.load(clip / "truth" / "visibility.npz")
    truth = np.load(clip / "truth" / "markers.npz")
    m = cap.pattern.n_markers
    assert vis["visible_pixels"].shape == (3, 2, m)
    for t, frame in enumerate(truth["frames"]):
        for c, cam in enumerate(cap.camera_names):
            ids = _ids(clip / "truth" / "ids" / cam / f"{frame:06d}.png")
            counts = np.bincount(ids[ids >= 0], minlength=m)
            assert np.array_equal(counts, vis["visible_pixels"][t, c])
    frac = vis["visible_fraction"]
    assert frac.dtype == np.float32
    assert frac.min() >= 0 and frac.max() <= 1.05
    assert np.all(frac[vis["expected_pixels"] == 0] == 0)
    assert np.all(vis["visible_pixels"] <= vis["expected_pixels"])
    faces = cap.pattern.garment.faces
    assert np.allclose(truth["marker_centres"], truth["vertices"][:, faces].mean(axis=2))


def test_flat_shot_shows_every_marker_in_its_printed_colour(clip):
    cap = open_capture(clip)
    flat = np.load(clip / "truth" / "flat.npz")
    m = cap.pattern.n_markers
    assert list(flat["cameras"]) == list(cap.camera_names)
    for c, cam in enumerate(cap.camera_names):
        (image,), ids = cap.read_flat(cam), flat["ids"][c]
        # Interior pixels: the 3x3 neighbourhood holds one marker.
        same = np.ones(ids.shape, bool)
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                same &= np.roll(ids, (dy, dx), axis=(0, 1)) == ids
        sel = same & (ids >= 0)
        k = ids[sel]
        n = np.bincount(k, minlength=m)
        assert (n >= 8).all()  # every marker is seen, at a useful size
        rgb = np.stack([np.bincount(k, image[sel][:, i] / 255.0, m) for i in range(3)], 1)
        d = plane_distance(rgb_to_plane(rgb / n[:, None]), rgb_to_plane(cap.pattern.printed_rgb))
        assert np.median(d) < 0.04 and d.max() < 0.15
        # The flat cloth faces the camera: its corners project inside the image.
        px = cap.cameras[cam].project(flat["corners"][c].reshape(-1, 3))
        assert px.min() >= 0 and (px.max(axis=0) < [640, 480]).all()


def test_same_seed_same_footage_different_seed_different(tmp_path):
    small = {"n_frames": 2, "n_cameras": 1, "size": (160, 120), "progress": False}
    a = make_scene("drop", tmp_path / "a", seed=1, **small)
    b = make_scene("drop", tmp_path / "b", seed=1, **small)
    c = make_scene("drop", tmp_path / "c", seed=2, **small)
    frame = Path("footage") / "cam0" / "000001.png"
    assert (a / frame).read_bytes() == (b / frame).read_bytes()
    assert (a / frame).read_bytes() != (c / frame).read_bytes()
    truth = [np.load(x / "truth" / "markers.npz")["vertices"] for x in (a, b)]
    assert np.array_equal(*truth)


def test_refuses_a_non_empty_folder_that_is_not_a_capture(tmp_path):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(ClothcapError, match="not a capture"):
        make_scene("drop", tmp_path, n_frames=1, n_cameras=1, size=(32, 24), progress=False)
    result = CliRunner().invoke(main, ["synth", "drop", "--out", str(tmp_path), "--n-frames", "1"])
    assert result.exit_code == 2
    assert "--force" in result.output
    assert (tmp_path / "notes.txt").read_text() == "mine"


def test_cli_lists_the_scenes():
    result = CliRunner().invoke(main, ["synth", "--help"])
    assert result.exit_code == 0
    for name in SCENES:
        assert name in result.output


def test_ring_rig_looks_at_the_target_with_small_seeded_distortion():
    target = np.array([0.1, -0.2, 0.3])
    cameras = ring_rig(6, target, radius_m=1.2, heights_m=(0.8, 1.4), seed=3)
    assert cameras.names == [f"cam{i}" for i in range(6)]
    for i, cam in enumerate(cameras):
        # The target is on the optical axis, near the (jittered) principal point.
        px = cam.project(target[None])[0]
        assert np.abs(px - cam.matrix[:2, 2]).max() < 1e-6
        assert np.hypot(*(cam.centre[:2] - target[:2])) == pytest.approx(1.2)
        assert cam.centre[2] == pytest.approx((0.8, 1.4)[i % 2])
        assert -0.12 <= cam.distortions[0] <= -0.03 and 0 <= cam.distortions[1] <= 0.06
    again = ring_rig(6, target, radius_m=1.2, heights_m=(0.8, 1.4), seed=3)
    other = ring_rig(6, target, radius_m=1.2, heights_m=(0.8, 1.4), seed=4)
    assert all(
        np.array_equal(a.distortions, b.distortions) for a, b in zip(cameras, again, strict=True)
    )
    assert not np.array_equal(cameras[0].distortions, other[0].distortions)
