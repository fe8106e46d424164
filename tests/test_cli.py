"""The clothcap command: --help everywhere, one-line errors, no tracebacks."""

import inspect
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from clothcap.cli import main

ROOT = Path(__file__).resolve().parents[1]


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


#: What ``--help`` may not load: the numerical, vision, simulation, mesh, JIT, cluster and USD
#: libraries (each --help stays near 0.1 s instead of 1-2 s).
_HEAVY = ("numpy", "scipy", "cv2", "mujoco", "trimesh", "numba", "dask", "pxr", "matplotlib")


def test_help_of_every_command_imports_no_heavy_library():
    # one process builds every --help, as click shows them (defaults and choices included)
    code = f"""
import sys
from click.testing import CliRunner
from tests.test_cli import _all_commands
from clothcap.cli import main
for path in [(), *_all_commands(main)]:
    result = CliRunner().invoke(main, [*path, "--help"])
    assert result.exit_code == 0, (path, result.output)
print(sorted(m for m in sys.modules if m.split(".")[0] in {_HEAVY!r}))
"""
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT
    )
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


def _parameter_default(function, name):
    return inspect.signature(function).parameters[name].default


def test_library_defaults_are_the_library_s(tmp_path):
    from clothcap.cli.options import LibraryDefault
    from clothcap.retarget.retarget import Retargeter
    from clothcap.stages.acquire import acquire_capture
    from clothcap.stages.mesh import mesh_capture
    from clothcap.synth.render import RenderOptions
    from clothcap.synth.scenes import make_scene
    from clothcap.workflow import run_capture

    ctx = click.Context(main)
    run = main.commands["run"]
    (window,) = [p for p in run.params if p.name == "mesh_window"]
    assert isinstance(window.default, LibraryDefault)
    # the command line shows the defaults the library's functions take
    assert window.get_default(ctx) == _parameter_default(mesh_capture, "window_frames")
    assert window.get_default(ctx) == _parameter_default(run_capture, "mesh_window")
    evaluate = main.commands["retarget"].commands["evaluate"]
    (prior,) = [p for p in evaluate.params if p.name == "pose_prior"]
    assert prior.get_default(ctx) == _parameter_default(Retargeter, "pose_prior")
    (noise,) = [p for p in main.commands["synth"].params if p.name == "noise"]
    assert noise.get_default(ctx) == _parameter_default(make_scene, "noise")
    assert noise.get_default(ctx) == RenderOptions().noise_sigma
    (workers,) = [p for p in main.commands["acquire"].params if p.name == "workers"]
    assert workers.get_default(ctx) == _parameter_default(acquire_capture, "workers")
    with pytest.raises(AttributeError):
        LibraryDefault("clothcap.stages.defaults", "NO_SUCH_DEFAULT")()
