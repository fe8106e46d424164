"""The ``clothcap`` command: one verb per pipeline stage, each with ``--help``.

User errors (ClothcapError, bad arguments) print one line and exit with status 2; no
traceback. Each stage reads and writes the capture folder (docs/formats.md).

The commands live one group to a module (``pattern``, ``synth``, ``calibrate``, ``stages``,
``retarget``, ``bench``, ``demo``); their shared options in ``options``. Each imports the
library inside its function, so that ``clothcap --help`` imports none of it.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

import click

from clothcap import __version__
from clothcap.cli import bench, calibrate, demo, pattern, retarget, stages, synth
from clothcap.errors import ClothcapError

__all__ = ["INTERRUPTED", "main", "run"]

#: What a command prints when Ctrl-C stops it (exit status 130, as a shell reports SIGINT).
INTERRUPTED = "clothcap: interrupted; rerun the same command to resume"

#: ``.NAME.tmp-XXXX[.SUFFIX]``, the temporary name ``clothcap.io.atomic`` writes NAME under.
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.tmp-[^/]*$")


class _Group(click.Group):
    """A click group that turns user errors into one line and exit code 2, and Ctrl-C into 130.

    ClothcapError prints as it is; an OSError reaching here is a write that failed (readers
    turn read problems into ClothcapError), printed as ``cannot write PATH: CAUSE``. Every
    command runs inside ``main``'s ``invoke``, so this covers the sub-groups' commands too.
    """

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ClothcapError as exc:
            click.echo(f"clothcap: error: {exc}", err=True)
            ctx.exit(2)
        except OSError as exc:
            click.echo(f"clothcap: error: {_write_error(exc)}", err=True)
            ctx.exit(2)
        except KeyboardInterrupt:
            click.echo(f"\n{INTERRUPTED}", err=True)
            ctx.exit(130)


def _write_error(exc: OSError) -> str:
    """``cannot write PATH: CAUSE`` of a failed write (PATH the target, not a temporary)."""
    name = exc.filename2 if exc.filename2 is not None else exc.filename
    cause = exc.strerror or str(exc) or type(exc).__name__
    if name is None:
        return f"cannot write: {cause}"
    path = Path(os.fsdecode(name))
    tmp = _TEMPORARY.match(path.name)
    if tmp is not None:
        # ".meshes.npz.tmp-ab12.npz" -> "meshes.npz"
        path = path.with_name(tmp["name"])
    return f"cannot write {path}: {cause}"


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="clothcap")
def main() -> None:
    """Capture the shape of moving cloth from synchronized multi-camera video.

    The pipeline: pattern -> synth (or real footage) -> acquire -> mesh -> export -> report.
    See docs/formats.md for every file a stage reads or writes.
    """


for _command in (
    pattern.pattern,
    stages.info,
    synth.synth,
    stages.acquire,
    stages.mesh,
    stages.export,
    stages.run_cmd,
    stages.report,
    stages.evaluate,
    demo.demo,
    bench.bench,
    calibrate.calibrate,
    calibrate.calibration,
    retarget.retarget_group,
):
    main.add_command(_command)


def run() -> None:
    """Entry point that also maps a Ctrl-C outside a command (while parsing) to exit 130."""
    try:
        main()
    except KeyboardInterrupt:
        click.echo(INTERRUPTED, err=True)
        sys.exit(130)
