"""Options shared by the ``clothcap`` commands, as decorators, and their defaults.

Every default that the library defines is read from the library (``LibraryDefault``), not
copied: the module holding it is imported only when a command runs or shows its ``--help``,
so that ``clothcap --help`` stays fast.
"""

from __future__ import annotations

import contextlib
import importlib
import os
from collections.abc import Callable
from pathlib import Path

import click

from clothcap.errors import ClothcapError

__all__ = [
    "LibraryChoice",
    "LibraryDefault",
    "cache_option",
    "capture_argument",
    "check_writable",
    "force_option",
    "format_option",
    "frame_range_option",
    "json_option",
    "mesh_window_option",
    "n_frames_option",
    "name_option",
    "pose_prior_option",
    "scheduler_option",
    "seed_option",
    "unit_option",
    "workers_option",
]


class LibraryDefault:
    """A default defined in the library: the constant ``name`` of a ``defaults`` module.

    Click calls it for the value and prints ``str()`` of it in ``--help``; both import the
    module then, not when the command line is assembled. The ``defaults`` modules
    (``clothcap.stages.defaults``, ...) import nothing, so ``--help`` imports no algorithm.

    Parameters
    ----------
    module : str
        Module holding the default, e.g. ``"clothcap.stages.defaults"``.
    name : str
        The constant there, which the library's functions take as their default.
    shown : callable, optional
        Turns the value into what the command line takes (e.g. a tuple into ``"1,2"``).
    """

    def __init__(
        self, module: str, name: str, shown: Callable[[object], object] | None = None
    ) -> None:
        self.module, self.name, self.shown = module, name, shown

    def __call__(self) -> object:
        value = getattr(importlib.import_module(self.module), self.name)
        return value if self.shown is None else self.shown(value)

    def __str__(self) -> str:
        return str(self())

    def __repr__(self) -> str:
        return f"{self.module}.{self.name}"


class LibraryChoice(click.Choice):
    """A ``click.Choice`` whose choices a library function returns, read on first use.

    Parameters
    ----------
    load : callable
        Returns the choices.
    case_sensitive : bool
        As ``click.Choice``'s.
    """

    def __init__(self, load: Callable[[], tuple[str, ...]], case_sensitive: bool = True) -> None:
        self._load = load
        self._choices: tuple[str, ...] | None = None
        super().__init__((), case_sensitive=case_sensitive)

    @property
    def choices(self) -> tuple[str, ...]:
        if self._choices is None:
            self._choices = tuple(self._load())
        return self._choices

    @choices.setter
    def choices(self, value) -> None:  # click.Choice.__init__ assigns them; they load later
        pass


def _export_formats() -> tuple[str, ...]:
    """Every export format and alias, from ``clothcap.export``."""
    # imported here, not at the top: clothcap --help imports no library module
    from clothcap.export.options import FORMAT_ALIASES, FORMATS

    return (*FORMATS, *FORMAT_ALIASES)


#: The export formats and their aliases, as ``--format`` takes them.
EXPORT_FORMAT = LibraryChoice(_export_formats, case_sensitive=False)

#: ``CAPTURE``, the capture folder every stage reads and writes.
capture_argument = click.argument("capture", type=click.Path(file_okay=False, path_type=Path))

#: ``--frames A:B``, a range of frames (B exclusive).
frame_range_option = click.option(
    "--frames",
    default=None,
    metavar="A:B[:S]",
    help="Frames to process (B exclusive; every S-th with :S).",
)

#: ``--name`` of export and run: any text; files get a safe form of it (docs/formats.md).
name_option = click.option(
    "--name",
    default=None,
    help="Name of the exported mesh and files [default: the capture's name].",
)

#: ``--pose-prior`` of the retarget commands, defaulting to the library's ``POSE_PRIOR``.
pose_prior_option = click.option(
    "--pose-prior",
    type=click.FloatRange(min=0),
    default=LibraryDefault("clothcap.retarget.defaults", "POSE_PRIOR"),
    show_default=True,
    help="Weight of the pose-space prior on MeshIK's weights (0: the paper's MeshIK).",
)

#: ``--json``: print the scores as one JSON object.
json_option = click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")


def n_frames_option(
    help: str, default: object = None, min: int = 1, show_default: bool = True
) -> Callable:
    """``--n-frames N``, a count of frames (``--frames`` is a range ``A:B``)."""
    return click.option(
        "--n-frames",
        type=click.IntRange(min=min),
        default=default,
        show_default=show_default and default is not None,
        help=help,
    )


def workers_option(help: str, default: object = 1) -> Callable:
    """``--workers N``, processes working in parallel."""
    return click.option(
        "--workers", type=click.IntRange(min=1), default=default, show_default=True, help=help
    )


def scheduler_option(help: str) -> Callable:
    """``--scheduler tcp://HOST:PORT``, a Dask scheduler (env: DASK_SCHEDULER_ADDRESS)."""
    return click.option(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        envvar="DASK_SCHEDULER_ADDRESS",
        help=help,
    )


def format_option(help: str) -> Callable:
    """``--format``, an export format (``fmt``), usd by default."""
    return click.option(
        "--format", "fmt", default="usd", show_default=True, type=EXPORT_FORMAT, help=help
    )


def mesh_window_option(flag: str, help: str, min: int = 0) -> Callable:
    """``flag`` (``--window``, ``--mesh-window``): frames per mesh-processing window."""
    return click.option(
        flag,
        type=click.IntRange(min=min),
        default=LibraryDefault("clothcap.stages.defaults", "MESH_WINDOW_FRAMES"),
        show_default=True,
        help=help,
    )


def seed_option(help: str, default: object = 0) -> Callable:
    """``--seed N``."""
    return click.option("--seed", type=int, default=default, show_default=True, help=help)


def force_option(help: str) -> Callable:
    """``--force``."""
    return click.option("--force", is_flag=True, help=help)


def unit_option(help: str) -> Callable:
    """``--unit``: a BVH length unit (metres per unit, m, cm, mm, inch, cmu or auto)."""
    return click.option("--unit", default="auto", show_default=True, help=help)


def cache_option(help: str) -> Callable:
    """``--cache FOLDER`` of the benchmarks, .cache/bench by default."""
    return click.option(
        "--cache",
        type=click.Path(file_okay=False, path_type=Path),
        default=Path(".cache/bench"),
        show_default=True,
        help=help,
    )


def check_writable(path: Path, option: str) -> None:
    """Refuse, before any work, an output path that cannot be written.

    The nearest existing folder on the way to ``path`` must be a folder this process may
    write into (a regular file in the way, a read-only file system or a missing permission
    fail here instead of after the computation).

    Parameters
    ----------
    path : Path
        The output file or folder.
    option : str
        The option or argument that named it, for the message.

    Raises
    ------
    ClothcapError
        If ``path`` cannot be written.
    """
    path = Path(path)
    probe = path if path.is_dir() else path.parent
    while not probe.exists():
        if probe == probe.parent:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        raise ClothcapError(f"cannot write {path} ({option}): {probe} is a file, not a folder")
    if not os.access(probe, os.W_OK):
        cause = "Permission denied"
        with contextlib.suppress(OSError):
            if os.statvfs(probe).f_flag & os.ST_RDONLY:
                cause = "Read-only file system"
        raise ClothcapError(f"cannot write {path} ({option}): {cause} ({probe})")
