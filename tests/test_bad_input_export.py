"""Bad input to export (issue 18, parts 1 and 5; the corpus is listed in docs/reliability.md):
any name a user gives exports in every format, nothing is written outside the output folder,
bad export options are refused with one line before any work, and no earlier result is lost.
"""

import re
import shutil
from pathlib import Path

import numpy as np
import pytest

from clothcap import export as ex
from clothcap.mesh import load_mesh_sequence
from clothcap.pattern.texture import pattern_texture
from clothcap.store.capture import open_capture
from clothcap.store.layout import mesh_path
from tests._cli_checks import _cli, _one_line_error, _outputs
from tests._tiny_capture import copy_capture, tiny_capture

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def meshed(tmp_path_factory):
    """The tiny capture, acquired and meshed (read-only: tests copy it)."""
    root = copy_capture(tiny_capture(12), tmp_path_factory.mktemp("exp") / "cap")
    assert _cli("acquire", root).exit_code == 0
    assert _cli("mesh", root, "--window", "4").exit_code == 0
    return root


@pytest.fixture
def cap(meshed, tmp_path):
    return Path(shutil.copytree(meshed, tmp_path / "out" / "cap"))


def _files(folder: Path) -> set:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def _rename(root: Path, name: str) -> None:
    toml = root / "capture.toml"
    text = toml.read_text()
    toml.write_text(re.sub(r'(?m)^name = ".*"$', f'name = "{name}"', text, count=1))
    assert open_capture(root, check_footage=False).info.name == name


@pytest.mark.parametrize("name", ["take 1", "2024-05-01_take1"])
@pytest.mark.parametrize("via", ["capture.toml", "--name"])
def test_ordinary_names_export_in_every_format_and_read_back(cap, name, via):
    if via == "capture.toml":
        _rename(cap, name)
    args = ["--name", name] if via == "--name" else []
    c = open_capture(cap, check_footage=False)
    seq = load_mesh_sequence(mesh_path(cap))
    uvs = pattern_texture(c.pattern).face_uvs.astype(np.float32)
    stem = ex.export_file_stem(name)
    for fmt in sorted(ex.FORMATS):
        result = _cli("export", cap, "--format", fmt, *args)
        assert result.exit_code == 0, (fmt, result.output, result.stderr)
        path = ex.default_export_path(cap / "export", fmt, name)
        assert result.output.startswith(f"{path}: "), result.output
        back = ex.read_mesh_sequence(path, fmt)
        tol = np.spacing(np.float32(np.abs(seq.vertices).max())) if fmt == "glb" else 0
        assert np.abs(back.vertices - seq.vertices.astype(np.float32)).max() <= tol
        if fmt in ex.UV_FORMATS:
            uv_tol = np.spacing(np.float32(1)) if fmt == "glb" else 0
            assert np.abs(back.uvs - uvs).max() <= uv_tol, fmt
        if fmt in ex.FLAG_FORMATS:
            assert back.flags is not None and back.flags.shape == seq.observed.shape
    names = sorted(p.name for p in (cap / "export").iterdir())
    expected = [f"{stem}.{k}" for k in ("abc", "glb", "mdd", "pc2", "usd")]
    expected += [f"{stem}_obj", f"{stem}_ply", f"{stem}_print.png"]
    assert names == sorted(expected)


def test_usd_prim_is_an_identifier_and_keeps_the_users_name(cap):
    from pxr import Usd

    assert _cli("export", cap, "--name", "2024-05-01_take1").exit_code == 0
    stage = Usd.Stage.Open(str(cap / "export" / "2024-05-01_take1.usd"))
    prim = stage.GetDefaultPrim()
    assert (prim.GetName(), prim.GetDisplayName()) == ("_2024_05_01_take1", "2024-05-01_take1")


@pytest.mark.parametrize("via", ["capture.toml", "--name"])
def test_a_name_with_dot_dot_writes_nothing_outside_the_export_folder(cap, via):
    outside = cap.parent
    if via == "capture.toml":
        _rename(cap, "../../escaped")
    args = ["--name", "../../escaped"] if via == "--name" else []
    before = _files(outside)
    for fmt in sorted(ex.FORMATS):
        result = _cli("export", cap, "--format", fmt, *args)
        assert result.exit_code == 0, (fmt, result.stderr)
    new = _files(outside) - before
    assert new and all(p.startswith("cap/export/") or p == "cap/export" for p in new), new
    assert not list(outside.parent.glob("escaped*")) and not list(outside.glob("escaped*"))


def test_obj_and_ply_defaults_do_not_collide(cap):
    assert _cli("export", cap, "--format", "obj").exit_code == 0
    obj = _outputs(cap)
    result = _cli("export", cap, "--format", "ply")
    assert result.exit_code == 0, result.stderr
    after = _outputs(cap)
    assert {k: after[k] for k in obj} == obj  # the obj export is intact
    assert any(k.startswith("export/tiny_ply/") for k in after)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--name", ""], ["export name", "non-empty"]),
        (["--name", "take\n1"], ["export name", "control characters"]),
        (["--format", "usd", "--out", "{cap}/export/x.obj"], ["x.obj", "must end in"]),
        (["--format", "glb", "--out", "{cap}/export"], ["export", "must end in"]),
        (["--format", "obj", "--out", "{cap}/capture.toml"], ["capture.toml", "not a folder"]),
        (["--format", "abc", "--out", "{cap}/capture.toml/x.abc"], ["capture.toml", "not a"]),
    ],
)
def test_bad_export_options_are_refused_and_earlier_exports_kept(cap, args, words):
    assert _cli("export", cap, "--format", "usd").exit_code == 0
    assert _cli("export", cap, "--format", "obj").exit_code == 0
    before = _outputs(cap)
    toml = (cap / "capture.toml").read_bytes()
    args = [a.replace("{cap}", str(cap)) for a in args]
    _one_line_error(_cli("export", cap, *args), *words)
    assert _outputs(cap) == before
    assert (cap / "capture.toml").read_bytes() == toml


def test_foreign_files_in_the_sequence_folder_are_refused_and_kept(cap):
    folder = cap / "export" / "tiny_obj"
    folder.mkdir(parents=True)
    (folder / "notes.txt").write_text("keep me")
    _one_line_error(_cli("export", cap, "--format", "obj"), folder, "notes.txt")
    assert [p.name for p in folder.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize(
    ("args", "words"),
    [(["--name", ""], ["export name"]), (["--name", "a\tb"], ["control characters"])],
)
def test_run_refuses_a_bad_export_name_before_acquiring(tmp_path, args, words):
    root = copy_capture(tiny_capture(12), tmp_path / "cap")
    _one_line_error(_cli("run", root, *args), *words)
    assert not (root / "detect").exists() and not (root / "correspond").exists()
    assert not (root / "mesh").exists()


def test_run_exports_under_the_given_name(cap):
    result = _cli("run", cap, "--format", "obj", "--name", "take 1")
    assert result.exit_code == 0, result.stderr
    assert f"export: {cap / 'export' / 'take 1_obj'}" in result.output
    assert len(list((cap / "export" / "take 1_obj").glob("take 1_*.obj"))) == 12
