"""tools/blender_check.py: every export opened in Blender (bpy) equals mesh/meshes.npz.

Runs only where a ``bpy`` interpreter exists ($CLOTHCAP_BPY_PYTHON, or .venv-blender beside
.venv: see the tool's docstring); skipped otherwise.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from clothcap.mesh.meshfile import save_mesh_sequence
from clothcap.mesh.sequence import MeshSequence
from clothcap.store.capture import open_capture
from tests._tiny_capture import copy_capture, tiny_capture

TOOL = Path(__file__).resolve().parent.parent / "tools" / "blender_check.py"
sys.path.insert(0, str(TOOL.parent))
from blender_check import IMPORTERS, find_bpy_python  # noqa: E402

pytestmark = pytest.mark.skipif(find_bpy_python() is None, reason="no bpy interpreter")


def test_every_export_opens_in_blender_equal_to_the_mesh_file(tmp_path):
    root = copy_capture(tiny_capture(12), tmp_path / "cap")
    cap = open_capture(root, check_footage=False)
    # the mesh file from the synthetic truth, every flag code present, one frame skipped
    vertices = np.load(root / "truth" / "markers.npz")["vertices"].astype(np.float64)
    rng = np.random.default_rng(1)
    observed = rng.random(vertices.shape[:2]) < 0.7
    filled = np.where(observed, 0, rng.integers(0, 3, vertices.shape[:2])).astype(np.uint8)
    vertices[4] = np.nan
    observed[4], filled[4] = False, 0
    seq = MeshSequence(cap.pattern.garment.faces, vertices, observed, filled, np.array([4]))
    (root / "mesh").mkdir()
    save_mesh_sequence(seq, root / "mesh" / "meshes.npz")

    proc = subprocess.run(
        [sys.executable, str(TOOL), str(root), "--json", "--name", "2024-05-01 take/1"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = {r["format"]: r for r in json.loads(proc.stdout)}
    assert set(rows) == set(IMPORTERS)
    ulp = float(np.spacing(np.float32(np.nanmax(np.abs(vertices)))))
    for fmt, row in rows.items():
        assert row["frames"] == 12
        # float32 positions exactly; glTF replays base + delta, within one rounding
        assert row["position_error"] <= (ulp if fmt == "glb" else 0.0), row
    for fmt in ("usd", "abc", "obj"):
        assert rows[fmt]["uv_error"] == 0.0, rows[fmt]
    assert rows["glb"]["uv_error"] <= float(np.spacing(np.float32(1))), rows["glb"]  # 1 - v
    assert rows["usd"]["flags"] == rows["abc"]["flags"] == "equal"
    assert rows["usd"]["frame_range"] == rows["abc"]["frame_range"] == "scene 0-11"
    assert rows["glb"]["frame_range"].startswith("action 0-11")
