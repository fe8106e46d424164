"""Nothing lost: ``clothcap run`` killed with SIGKILL resumes to the uninterrupted result, no
partial file ever looks complete, and a stage recomputes exactly what its changed inputs
touch (issue 8, part 2)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from clothcap.camera.calibfile import load_calibration, save_calibration
from clothcap.correspond.framefile import load_frame_result
from clothcap.detect import detections_path, load_detections
from clothcap.errors import ClothcapError
from clothcap.mesh import MeshParams, load_mesh_sequence
from clothcap.mesh.windows import _example_library, plan_windows, smoothing_radius
from clothcap.pattern.patternfile import load_pattern, save_pattern
from clothcap.stages.acquire import acquire_capture
from clothcap.stages.mesh import mesh_capture
from clothcap.store.capture import open_capture
from clothcap.store.layout import frame_result_path, mesh_path
from clothcap.workflow import run_capture
from tests._tiny_capture import copy_capture, tiny_capture

pytestmark = pytest.mark.slow

WINDOW = 4  # mesh windows of 4 frames: 3 windows over the 12 frames


@pytest.fixture(scope="module")
def tiny():
    return tiny_capture(12)


@pytest.fixture(scope="module")
def reference(tiny, tmp_path_factory):
    """An uninterrupted run."""
    root = copy_capture(tiny, tmp_path_factory.mktemp("ref") / "cap")
    for _ in run_capture(open_capture(root), mesh_window=WINDOW, progress=False):
        pass
    return root


def _start_run(root: Path) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "clothcap", "run", str(root), "--mesh-window", str(WINDOW)]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _kill_when(proc: subprocess.Popen, ready, timeout_s: float = 120.0) -> None:
    """SIGKILL ``proc`` as soon as ``ready()`` holds (it must not have finished first)."""
    t_end = time.monotonic() + timeout_s
    while not ready():
        assert proc.poll() is None, f"run ended before the kill point: {proc.communicate()}"
        assert time.monotonic() < t_end, "kill point never reached"
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait(30)
    assert proc.returncode == -signal.SIGKILL


def _finish(root: Path) -> str:
    out = subprocess.run(
        [sys.executable, "-m", "clothcap", "run", str(root), "--mesh-window", str(WINDOW)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr
    return out.stdout


def _nothing_partial_looks_complete(root: Path) -> int:
    """Every file under a stage folder with a final name loads; returns temporaries seen."""
    temps = 0
    for path in sorted(root.rglob("*")):
        if not path.is_file() or path.parts[len(root.parts)] in ("footage", "flat", "truth"):
            continue
        if path.name.startswith(".") and ".tmp-" in path.name:
            temps += 1
            continue
        if path.parent.name == "correspond" and path.suffix == ".npz":
            load_frame_result(path)
        elif path.parts[len(root.parts)] == "detect":
            load_detections(path)
        elif path == mesh_path(root):
            load_mesh_sequence(path)
        elif path.suffix == ".npz":
            with np.load(path) as z:
                [z[k] for k in z.files]
        elif path.suffix == ".json":
            json.loads(path.read_text())
    return temps


def _assert_same_outputs(a: Path, b: Path) -> None:
    cap = open_capture(a)
    for f in cap.info.frames:
        ra, rb = (
            load_frame_result(frame_result_path(a, f)),
            load_frame_result(frame_result_path(b, f)),
        )
        for name in ("marker_ids", "points", "reprojection_px", "observations"):
            assert np.array_equal(getattr(ra, name), getattr(rb, name)), (f, name)
        assert all(np.array_equal(x, y) for x, y in zip(ra.labels, rb.labels, strict=True))
        for c in cap.camera_names:
            da = load_detections(detections_path(a, c, f))
            db = load_detections(detections_path(b, c, f))
            assert np.array_equal(da.centres, db.centres) and np.array_equal(da.links, db.links)
    ma, mb = load_mesh_sequence(mesh_path(a)), load_mesh_sequence(mesh_path(b))
    assert np.array_equal(ma.vertices, mb.vertices, equal_nan=True)
    assert np.array_equal(ma.observed, mb.observed)
    assert np.array_equal(ma.filled_by, mb.filled_by)
    assert np.array_equal(ma.skipped_frames, mb.skipped_frames)


def _no_temporaries_left(root: Path) -> None:
    left = [p for p in root.rglob(".*.tmp-*")]
    assert not left, left


def test_run_killed_during_acquisition_resumes_to_the_uninterrupted_result(
    tiny, reference, tmp_path
):
    root = copy_capture(tiny, tmp_path / "cap")
    proc = _start_run(root)
    _kill_when(proc, lambda: any((root / "correspond").glob("[0-9]*.npz")))
    done = len(list((root / "correspond").glob("[0-9]*.npz")))
    assert 1 <= done < 12
    _nothing_partial_looks_complete(root)
    out = _finish(root)
    assert f"acquire: {12 - done} frame(s) computed, {done} up to date" in out
    _no_temporaries_left(root)
    _assert_same_outputs(root, reference)


def test_run_killed_during_mesh_processing_resumes_window_by_window(tiny, reference, tmp_path):
    root = copy_capture(tiny, tmp_path / "cap")
    proc = _start_run(root)
    _kill_when(proc, lambda: any((root / "mesh" / "parts").glob("fill-*.npz")))
    assert len(list((root / "correspond").glob("[0-9]*.npz"))) == 12
    assert not mesh_path(root).exists()
    _nothing_partial_looks_complete(root)
    kept = {p.name: p.stat().st_mtime_ns for p in (root / "mesh" / "parts").glob("*.npz")}
    out = _finish(root)
    assert "acquire: 0 frame(s) computed, 12 up to date" in out
    for name, mtime in kept.items():  # finished windows were not recomputed
        assert (root / "mesh" / "parts" / name).stat().st_mtime_ns == mtime
    _no_temporaries_left(root)
    _assert_same_outputs(root, reference)


def test_stale_temporary_files_are_removed_and_never_loaded(reference, tmp_path):
    root = copy_capture(reference, tmp_path / "cap")
    for _ in run_capture(open_capture(root), mesh_window=WINDOW, progress=False):
        pass
    # What a writer killed mid-write leaves: a temporary name holding garbage.
    junk = [
        root / "correspond" / ".000003.npz.tmp-dead.npz",
        root / "detect" / open_capture(root).camera_names[0] / ".000003.npz.tmp-dead.npz",
        root / "mesh" / ".meshes.npz.tmp-dead.npz",
    ]
    for p in junk:
        p.write_bytes(b"PK\x03\x04 half a zip")
    lines = list(run_capture(open_capture(root), mesh_window=WINDOW, progress=False))
    assert "acquire: 0 frame(s) computed, 12 up to date" in lines
    assert "mesh: up to date" in lines
    assert not any(p.exists() for p in junk)


def _mtimes(paths):
    return {p: p.stat().st_mtime_ns for p in paths}


def test_changed_sigma_recomputes_correspondence_but_reuses_detections(reference, tmp_path):
    root = copy_capture(reference, tmp_path / "cap")
    list(run_capture(open_capture(root), mesh_window=WINDOW, progress=False))
    cap = open_capture(root)
    detections = _mtimes((root / "detect").rglob("*.npz"))
    # touching files (same content) changes nothing
    for p in (root / "pattern.json", root / "calibration.toml", root / "flat"):
        os.utime(p)
    assert acquire_capture(open_capture(root), progress=False).computed == []
    pattern = load_pattern(root / "pattern.json")
    save_pattern(
        pattern.with_reference(pattern.reference_plane, 1.25 * pattern.colour_sigma),
        root / "pattern.json",
    )
    summary = acquire_capture(open_capture(root), progress=False)
    assert summary.computed == list(cap.info.frames)
    assert _mtimes(detections) == detections  # detection does not depend on sigma
    assert acquire_capture(open_capture(root), progress=False).computed == []


def test_new_calibration_recomputes_every_frame(reference, tmp_path):
    root = copy_capture(reference, tmp_path / "cap")
    list(run_capture(open_capture(root), mesh_window=WINDOW, progress=False))
    cameras = load_calibration(root / "calibration.toml")
    cam = cameras.cameras[1]
    moved = type(cam)(
        name=cam.name,
        size=cam.size,
        matrix=cam.matrix,
        distortions=cam.distortions,
        rotation=cam.rotation,
        translation=cam.translation + np.array([0.001, 0.0, 0.0]),
    )
    cams = tuple(moved if c.name == cam.name else c for c in cameras.cameras)
    save_calibration(type(cameras)(cams, cameras.metadata), root / "calibration.toml")
    assert acquire_capture(open_capture(root), progress=False).computed == list(range(12))


def test_mesh_recomputes_only_windows_whose_frames_changed(reference, tmp_path):
    root = copy_capture(reference, tmp_path / "cap")
    cap = open_capture(root)
    acquire_capture(cap, progress=False)
    kwargs = dict(window_frames=WINDOW, margin_frames=2, progress=False)
    first = mesh_capture(cap, **kwargs)
    parts = _mtimes((root / "mesh" / "parts").glob("*.npz"))
    again = mesh_capture(cap, **kwargs)  # nothing changed: nothing recomputed
    assert _mtimes(parts) == parts and np.array_equal(first.vertices, again.vertices)
    # A frame outside the example library loses its markers: only the fill windows whose
    # frames (core and margins) include it are redone. (A library frame is an input of
    # every window.)
    windows = plan_windows(12, WINDOW, 2, smoothing_radius(MeshParams()))
    results = {f: load_frame_result(root / "correspond" / f"{f:06d}.npz") for f in range(12)}

    def load_frames(a, b):
        return [results[f].marker_ids for f in range(a, b)], [
            results[f].points for f in range(a, b)
        ]

    library = set(_example_library(cap.pattern, load_frames, windows, MeshParams(), 16).tolist())
    frame = next(f for f in range(12) if f not in library)
    (root / "correspond" / f"{frame:06d}.npz").unlink()
    mesh_capture(cap, **kwargs)
    now = _mtimes(parts)
    fills = sorted(p for p in parts if p.name.startswith("fill-"))
    expected = [w.fill[0] <= frame < w.fill[1] for w in windows]
    assert [now[p] != parts[p] for p in fills] == expected
    assert not all(expected)
    assert mesh_capture(cap, **kwargs).observed[frame].sum() == 0


def test_acquire_method_paper_runs_without_our_passes_and_extended_recomputes(tiny, tmp_path):
    from click.testing import CliRunner

    from clothcap.cli.stages import acquire
    from clothcap.stages.acquire import ACQUIRE_METHODS, acquire_params
    from clothcap.store.results import load_results

    assert tuple(acquire.params[[p.name for p in acquire.params].index("method")].type.choices) == (
        ACQUIRE_METHODS
    )
    with pytest.raises(ClothcapError, match="unknown acquisition method"):
        acquire_params("scholz")
    # The paper's method has none of our detection or correspondence extensions.
    detect, correspond = acquire_params("paper")
    assert detect.small_min_area is None and detect.luma_cells is False
    assert detect.unmix_sigma_px == 0
    assert correspond.proximity_radius_edges is None and correspond.guided is None
    assert correspond.two_view_shift_edges is None
    root = copy_capture(tiny, tmp_path / "cap")
    runner = CliRunner()
    paper = runner.invoke(acquire, [str(root), "--frames", "0:2", "--method", "paper"])
    assert paper.exit_code == 0, paper.output
    results = load_results(open_capture(root), [0, 1])
    assert sorted(results) == [0, 1]
    for r in results.values():
        assert not any(it.proximity for it in r.iterations)
        assert [it.n_neighbours for it in r.iterations] == [3, 2, 1, 0]
    extended = runner.invoke(acquire, [str(root), "--frames", "0:2"])
    assert extended.exit_code == 0 and "2 frame(s) acquired" in extended.output, extended.output
    for r in load_results(open_capture(root), [0, 1]).values():
        assert any(it.proximity for it in r.iterations)
