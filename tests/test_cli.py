"""The clothcap command: --help everywhere, one-line errors, no tracebacks."""

import subprocess
import sys

import click
import pytest
from click.testing import CliRunner

from clothcap.cli import main


def _all_commands(group, prefix=()):
    for name, cmd in group.commands.items():
        yield (*prefix, name)
        if isinstance(cmd, click.Group):
            yield from _all_commands(cmd, (*prefix, name))


@pytest.mark.parametrize(
    "path", [(), *_all_commands(main)], ids=lambda p: " ".join(p) or "clothcap"
)
def test_every_subcommand_has_help(path):
    result = CliRunner().invoke(main, [*path, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage:" in result.output


def test_pattern_new_writes_a_pattern(tmp_path):
    out = tmp_path / "p.json"
    result = CliRunner().invoke(
        main, ["pattern", "new", "tube", "-o", str(out), "--marker-edge", "0.02"]
    )
    assert result.exit_code == 0, result.output
    assert "markers" in result.output and out.exists()


def test_user_error_is_one_line_with_nonzero_exit_and_no_traceback(tmp_path):
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "clothcap",
            "pattern",
            "new",
            "sheet",
            "-o",
            str(tmp_path / "p.json"),
            "--size",
            "width_m=0.001",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("clothcap: error:") and "width" in lines[0]
    assert not (tmp_path / "p.json").exists()


def test_malformed_size_option_is_explained(tmp_path):
    result = CliRunner().invoke(
        main, ["pattern", "new", "sheet", "-o", str(tmp_path / "p.json"), "--size", "wide"]
    )
    assert result.exit_code == 2
    assert "NAME=METRES" in result.output


def test_command_table_imports_none_of_the_library():
    # clothcap --help stays fast: the commands import the library when they run
    code = (
        "import sys, clothcap.cli; "
        "heavy = sorted(m for m in ('numpy', 'scipy', 'cv2', 'tqdm', 'clothcap.stages', "
        "'clothcap.export', 'clothcap.retarget') if m in sys.modules); print(heavy)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip() == "[]"


@pytest.mark.parametrize("path", list(_all_commands(main)), ids=" ".join)
def test_frames_is_a_range_and_n_frames_a_count(path):
    command = main
    for name in path:
        command = command.commands[name]
    for param in command.params:
        if "--frames" in param.opts:
            assert param.metavar == "A:B[:S]", path
        if "--n-frames" in param.opts:
            assert isinstance(param.type, click.IntRange), path


def test_library_defaults_are_the_library_s(tmp_path):
    from clothcap.cli.options import LibraryDefault
    from clothcap.retarget.retarget import POSE_PRIOR
    from clothcap.stages.mesh import MESH_WINDOW_FRAMES

    ctx = click.Context(main)
    run = main.commands["run"]
    (window,) = [p for p in run.params if p.name == "mesh_window"]
    assert isinstance(window.default, LibraryDefault)
    assert window.get_default(ctx) == MESH_WINDOW_FRAMES
    evaluate = main.commands["retarget"].commands["evaluate"]
    (prior,) = [p for p in evaluate.params if p.name == "pose_prior"]
    assert prior.get_default(ctx) == POSE_PRIOR
    with pytest.raises(AttributeError):
        LibraryDefault("clothcap.stages.mesh", "NO_SUCH_DEFAULT")()
