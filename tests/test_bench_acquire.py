"""``clothcap bench acquire``'s rows: the ``real`` row (the pants under the real camera) is
timed like the others from its cached capture, ``--scene`` picks rows, an unknown one is a
one-line error before anything is rendered; the mesh benchmark keeps its three scenes."""

from __future__ import annotations

from clothcap.bench.acquire import bench_acquire
from clothcap.bench.scenes import ACQUIRE_SCENES, MESH_SCENES
from tests._cli_checks import _cli, _one_line_error
from tests._tiny_capture import copy_capture, tiny_capture


def test_the_real_row_is_the_pants_under_the_real_camera_and_not_a_mesh_scene():
    real = ACQUIRE_SCENES["real"]
    assert real["scene"] == "pants" and real["camera"] == "real"
    assert real["shutter_s"] == 1 / 250
    assert "real" not in MESH_SCENES and set(MESH_SCENES) < set(ACQUIRE_SCENES)


def test_bench_acquire_times_only_the_chosen_row_from_its_cached_capture(tmp_path):
    # The tiny capture stands in for the cached real-camera pants (no render here).
    copy_capture(tiny_capture(4), tmp_path / "real-4")
    out = bench_acquire(tmp_path, n_frames=4, scenes=["real"])
    assert set(out) == {"real", "peak_rss_mb"}
    row = out["real"]
    assert row["markers"] == 228 and row["cameras"] == 3 and row["frames_timed"] == 4
    assert row["cpu_seconds_per_frame_median"] > 0
    assert row["tracked_frames_timed"] == 3


def test_an_unknown_bench_scene_is_a_one_line_error_and_renders_nothing(tmp_path):
    result = _cli("bench", "acquire", "--scene", "pants", "--scene", "nope", "--cache", tmp_path)
    _one_line_error(result, "nope", "real")
    assert list(tmp_path.iterdir()) == []
