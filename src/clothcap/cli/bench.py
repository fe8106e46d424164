"""``clothcap bench``: the benchmarks, each printing JSON (medians of time per frame, peak
memory)."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import click

from clothcap.cli.options import (
    LibraryDefault,
    cache_option,
    mesh_window_option,
    n_frames_option,
    pose_prior_option,
)
from clothcap.errors import ClothcapError

# Each command imports the library inside its function: clothcap --help imports none of it.


@click.group()
def bench() -> None:
    """Benchmarks: print JSON with medians of time per frame and peak memory."""


def _bench_default(name: str, shown: Callable | None = None) -> LibraryDefault:
    """The benchmarks' default ``name`` (``clothcap.bench.defaults``)."""
    return LibraryDefault("clothcap.bench.defaults", name, shown)


def _scene_options(bench_module: str) -> Callable:
    """The options every scene benchmark takes: frames per scene and the capture cache."""

    def decorate(fn: Callable) -> Callable:
        fn = cache_option("Folder for the benchmark captures (made once).")(fn)
        return n_frames_option(
            "Frames per benchmark scene.",
            default=_bench_default(f"{bench_module.upper()}_FRAMES"),
            min=2,
        )(fn)

    return decorate


@bench.command("acquire")
@_scene_options("acquire")
@click.option(
    "--scene",
    "scenes",
    multiple=True,
    help="Time only this scene (repeatable): drop, pants_scale_sheet, pants or real (the "
    "pants under the real camera) [all of them].",
)
def bench_acquire_cmd(n_frames: int, cache: Path, scenes: tuple[str, ...]) -> None:
    """Acquisition seconds per frame on one core: the drop, a pants-scale sheet, the pants,
    and the pants under the real camera (row ``real``)."""
    from clothcap.bench.acquire import bench_acquire

    result = bench_acquire(cache, n_frames=n_frames, scenes=scenes or None)
    click.echo(json.dumps(result, indent=1))


@bench.command("mesh")
@_scene_options("mesh")
def bench_mesh_cmd(n_frames: int, cache: Path) -> None:
    """Mesh-processing seconds per frame on drop and on a pants-scale sheet."""
    from clothcap.bench.mesh import bench_mesh

    click.echo(json.dumps(bench_mesh(cache, n_frames=n_frames), indent=1))


@bench.command("long")
@n_frames_option("Capture length.", default=_bench_default("LONG_FRAMES"))
@click.option(
    "--rendered",
    type=click.IntRange(min=1),
    default=_bench_default("LONG_RENDERED"),
    show_default=True,
    help="Distinct frames rendered and cycled through the capture.",
)
@click.option(
    "--timed-frames",
    type=click.IntRange(min=1),
    default=_bench_default("LONG_TIMED_FRAMES"),
    show_default=True,
    help="Frames acquisition is timed on, per worker count.",
)
@click.option(
    "--workers",
    default=_bench_default("LONG_WORKERS", shown=lambda v: ",".join(map(str, v))),
    show_default=True,
    help="Worker counts to time acquisition with, comma-separated.",
)
@mesh_window_option("--window", "Mesh window.", min=1)
@click.option(
    "--whole-frames",
    type=click.IntRange(min=2),
    default=None,
    help="Also mesh this many frames both windowed and as one whole sequence (memory growth).",
)
@click.option(
    "--scheduler",
    default=None,
    help="Also time acquisition on the workers of this running Dask scheduler (tcp://HOST:PORT).",
)
@cache_option("Folder for the benchmark captures (made once).")
def bench_long_cmd(
    n_frames, rendered, timed_frames, workers, window, whole_frames, scheduler, cache
) -> None:
    """Frames per second and peak memory of acquisition and mesh processing on a long
    pants-scale capture (each stage its own process; memory of its whole process tree)."""
    from clothcap.bench.long import bench_long
    from clothcap.stages.scaleout import scheduler_address

    try:
        counts = tuple(int(w) for w in workers.split(","))
    except ValueError:
        raise ClothcapError(f"--workers {workers!r}: expected counts like 1,2") from None
    out = bench_long(
        cache,
        n_frames,
        rendered=rendered,
        timed_frames=timed_frames,
        workers=counts,
        window=window,
        whole_frames=whole_frames,
        scheduler=scheduler_address(scheduler),
    )
    click.echo(json.dumps(out, indent=1))


@bench.command("retarget")
@click.option(
    "--capture",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="A capture with retarget/basis.npz and a skeleton [default: the pants simulation, "
    "its basis picked from the simulated cloth].",
)
@n_frames_option("Frames to retarget.", default=_bench_default("RETARGET_FRAMES"))
@click.option(
    "--poses",
    type=click.IntRange(min=1),
    default=_bench_default("RETARGET_POSES"),
    show_default=True,
)
@cache_option("Folder for the pants simulation (made once).")
@pose_prior_option
def bench_retarget_cmd(capture, n_frames: int, poses: int, cache: Path, pose_prior: float) -> None:
    """Retargeting milliseconds per frame (median) with 27 basis poses (paper: 5-10 s)."""
    from clothcap.bench.retarget import bench_retarget

    click.echo(
        json.dumps(
            bench_retarget(
                cache, capture=capture, n_frames=n_frames, n_poses=poses, pose_prior=pose_prior
            ),
            indent=1,
        )
    )
