"""The import layers of retargeting and the synthetic studio (issue 15): the retargeting
algorithm imports no capture store, stage, analysis, benchmark or studio, and the pants scene
does not import the scene registry that imports it; function-local imports count too."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "clothcap"

#: Where an algorithm module may not reach: everything above the algorithms.
ABOVE_ALGORITHMS = ("synth", "stages", "store", "analysis", "bench", "pipeline", "cli", "scaleout")


def _imports(path: Path) -> set[str]:
    """Every clothcap module a source file imports, at any depth (function-local too)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return {m for m in out if m.startswith("clothcap.")}


@pytest.mark.parametrize("name", ["retarget.py", "basis.py", "bvh.py", "proxies.py"])
def test_retargeting_imports_nothing_above_the_algorithms(name):
    imported = _imports(PACKAGE / "retarget" / name)
    above = sorted(m for m in imported if m.split(".")[1] in ABOVE_ALGORITHMS)
    assert above == [], f"retarget/{name} imports {above}"


def test_the_pants_scene_does_not_import_the_scene_registry():
    imported = _imports(PACKAGE / "synth" / "pants.py")
    assert "clothcap.synth.studio" in imported
    assert not any(m.startswith("clothcap.synth.scenes") for m in imported)
