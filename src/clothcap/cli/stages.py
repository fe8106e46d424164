"""The stage commands: ``info``, ``acquire``, ``mesh``, ``export``, ``run``, ``report`` and
``evaluate``, each over a capture folder (docs/formats.md)."""

from __future__ import annotations

from pathlib import Path

import click

from clothcap.cli.options import (
    LibraryDefault,
    capture_argument,
    check_writable,
    force_option,
    format_option,
    frame_range_option,
    json_option,
    mesh_window_option,
    name_option,
    scheduler_option,
    workers_option,
)

# Each command imports the library inside its function: clothcap --help imports none of it.


def tracking_option(fn):
    """``--tracking auto|on|off`` (default: ``clothcap.stages.defaults.ACQUIRE_TRACKING``; off with
    ``--method paper``)."""
    return click.option(
        "--tracking",
        type=click.Choice(["auto", "on", "off"]),
        default=LibraryDefault("clothcap.stages.defaults", "ACQUIRE_TRACKING"),
        show_default=True,
        help="'on': carry identities from frame to frame (chunks of frames in order, each "
        "started by a per-frame solve); 'off': identify every frame on its own, as the paper "
        "does (always with --method paper); 'auto': 'on' for JPEG or video footage, where "
        "frames the search alone finds hard are carried by their neighbours, 'off' for "
        "lossless footage, where tracking gains little for twice the CPU.",
    )(fn)


def _tracking_choice(tracking: str) -> str | None:
    """The ``--tracking`` given, None when it was left at its default."""
    source = click.get_current_context().get_parameter_source("tracking")
    return None if source == click.core.ParameterSource.DEFAULT else tracking


@click.command("info")
@capture_argument
def info(capture: Path) -> None:
    """Validate CAPTURE and print what it holds: cameras, frames, pattern, stage outputs."""
    from clothcap.store.capture import open_capture

    cap = open_capture(capture)
    i = cap.info
    click.echo(
        f"{cap.root}: capture {i.name!r}, {i.n_frames} frames at {i.fps:g} fps "
        f"(frames {i.first_frame}..{i.first_frame + i.n_frames - 1}), footage: {i.footage}"
    )
    for cam in cap.cameras:
        c = cam.centre
        click.echo(
            f"  {cam.name}: {cam.size[0]}x{cam.size[1]} px, f = {cam.matrix[0, 0]:.1f} px, "
            f"centre ({c[0]:.3f}, {c[1]:.3f}, {c[2]:.3f}) m"
        )
    p = cap.pattern
    sigma = "not measured" if p.colour_sigma is None else f"{p.colour_sigma:.4f}"
    click.echo(
        f"  pattern: {p.garment.template}, {p.n_markers} markers of "
        f"{p.garment.marker_edge_m * 1000:.1f} mm, colour sigma {sigma}"
    )
    stages = [d.name for d in sorted(cap.root.iterdir()) if d.is_dir() and d.name != "footage"]
    click.echo(f"  folders: {', '.join(stages) if stages else 'none'}")


@click.command("acquire")
@capture_argument
@frame_range_option
@workers_option(
    "Frames processed in parallel (local worker processes, one thread each).",
    default=LibraryDefault("clothcap.stages.defaults", "ACQUIRE_WORKERS"),
)
@scheduler_option(
    "Run the frames on this Dask scheduler's workers instead (they must see CAPTURE "
    "at the same path) [env: DASK_SCHEDULER_ADDRESS].",
)
@click.option(
    "--sigma",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Colour-model sigma [default: the measured one in pattern.json].",
)
@click.option(
    "--method",
    type=click.Choice(["extended", "paper"]),
    default=LibraryDefault("clothcap.stages.defaults", "ACQUIRE_METHOD"),
    show_default=True,
    help="'paper': the paper's detection and correspondence alone (appendix A, sections 3-4); "
    "'extended' adds small-marker detection, proximity correspondence and guided detection.",
)
@tracking_option
@force_option("Recompute frames that are already complete.")
def acquire(
    capture: Path, frames, workers: int, scheduler, sigma, method: str, tracking, force: bool
) -> None:
    """Detect, identify and reconstruct the markers of CAPTURE's frames.

    Writes detect/CAM/NNNNNN.npz and correspond/NNNNNN.npz per frame; frames already
    complete are skipped, so an interrupted run resumes where it stopped.
    """
    from clothcap.stages.acquire import (
        acquire_capture,
        acquire_params,
        parse_frames,
        tracking_params,
    )
    from clothcap.stages.scaleout import scheduler_address
    from clothcap.store.capture import open_capture

    scheduler_address(scheduler)  # a malformed address fails before any work
    cap = open_capture(capture)
    chosen = parse_frames(frames, cap)
    detect_params, correspond_params = acquire_params(method)
    summary = acquire_capture(
        cap,
        chosen,
        workers=workers,
        scheduler=scheduler,
        sigma=sigma,
        detect_params=detect_params,
        correspond_params=correspond_params,
        force=force,
        tracking=tracking_params(_tracking_choice(tracking), method, cap.compressed),
    )
    skipped = len(summary.frames) - len(summary.computed)
    click.echo(
        f"{cap.root / 'correspond'}: {len(summary.computed)} frame(s) acquired"
        + (f", {skipped} already complete" if skipped else "")
        + (f", {len(summary.problems)} with missing views" if summary.problems else "")
    )
    for warning in summary.warnings:
        click.echo(f"clothcap: warning: {warning}", err=True)


@click.command("mesh")
@capture_argument
@mesh_window_option(
    "--window",
    "Frames per processing window (memory stays bounded); 0: the whole sequence at once.",
)
@force_option("Remesh even if the mesh file is up to date.")
def mesh(capture: Path, window: int, force: bool) -> None:
    """Turn CAPTURE's identified markers into one mesh sequence (mesh/meshes.npz).

    Vertices are placed from the recovered marker centres (paper 5.1), holes are filled
    linearly and then with MeshIK from other frames (5.2), and the sequence is smoothed
    without blurring folds (5.3).
    """
    from clothcap.mesh.sequence import smoothing_note
    from clothcap.stages.mesh import mesh_capture
    from clothcap.store.capture import open_capture
    from clothcap.store.layout import mesh_path

    cap = open_capture(capture, check_footage=False)
    seq = mesh_capture(cap, window_frames=window or None, force=force)
    filled = float((seq.filled_by > 0).mean())
    click.echo(
        f"{mesh_path(cap.root)}: {seq.n_frames} frames, {seq.vertices.shape[1]} vertices, "
        f"{100 * filled:.1f}% of vertex positions filled, {len(seq.skipped_frames)} skipped"
    )
    note = smoothing_note(seq, first_frame=cap.info.first_frame)
    if note:
        click.echo(f"{mesh_path(cap.root)}: {note}")


@click.command("export")
@capture_argument
@format_option("usd/abc/glb carry per-vertex observed/filled flags; obj/ply write a folder.")
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    default=None,
    help="File (folder for obj/ply) to write "
    "[default: CAPTURE/export/NAME.FORMAT, CAPTURE/export/NAME_obj/, CAPTURE/export/NAME_ply/].",
)
@name_option
def export(capture: Path, fmt: str, out, name) -> None:
    """Write CAPTURE's mesh sequence for Blender, Maya, Houdini, USD and glTF viewers.

    USD, Alembic, OBJ and glTF carry the pattern's UVs; USD, OBJ and glTF also write the
    printed pattern as the texture (USD: NAME_print.png beside the file; glTF: inside it).
    """
    from clothcap.export import check_export_options
    from clothcap.stages.export import export_capture
    from clothcap.store.capture import open_capture

    cap = open_capture(capture, check_footage=False)
    check_export_options(fmt, cap.info.name if name is None else name, out)
    click.echo(f"{export_capture(cap, fmt, out, name=name)}: {fmt} mesh sequence")


@click.command("run")
@capture_argument
@workers_option(
    "Frames acquired in parallel (local worker processes, one thread each).",
    default=LibraryDefault("clothcap.stages.defaults", "ACQUIRE_WORKERS"),
)
@scheduler_option("Acquire on this Dask scheduler's workers [env: DASK_SCHEDULER_ADDRESS].")
@mesh_window_option(
    "--mesh-window", "Frames per mesh-processing window; 0: the whole sequence at once."
)
@format_option("Export format.")
@name_option
@tracking_option
@force_option("Recompute every stage.")
def run_cmd(
    capture: Path, workers: int, scheduler, mesh_window: int, fmt: str, name, tracking, force: bool
) -> None:
    """The main job: measure, acquire, mesh, export and report CAPTURE.

    Each stage is skipped when its results are already up to date.
    """
    from clothcap.stages.acquire import tracking_params
    from clothcap.stages.scaleout import scheduler_address
    from clothcap.store.capture import open_capture
    from clothcap.workflow import run_capture

    # Every option is checked before the first stage starts.
    scheduler_address(scheduler)
    cap = open_capture(capture)
    check_writable(cap.root, "CAPTURE")
    lines = run_capture(
        cap,
        workers=workers,
        scheduler=scheduler,
        export_format=fmt,
        mesh_window=mesh_window or None,
        force=force,
        export_name=name,
        tracking=tracking_params(_tracking_choice(tracking), compressed=cap.compressed),
    )
    for line in lines:
        click.echo(line)


@click.command("report")
@capture_argument
@click.option(
    "--out",
    "-o",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="HTML file to write [default: CAPTURE/report.html].",
)
@click.option(
    "--compare",
    "others",
    multiple=True,
    type=click.Path(exists=True, file_okay=False, path_type=Path),
    help="Another capture of the same footage with its own results (e.g. a copy acquired "
    "with --tracking off): its per-frame recovery is plotted beside CAPTURE's. Repeatable.",
)
def report(capture: Path, out, others) -> None:
    """Write a self-contained HTML report of CAPTURE: tables, plots, overlays, 3D viewer.

    With --compare, a "Runs compared" section plots each run's recovery per frame (of the
    visible markers too, on synthetic captures), e.g. tracked against per-frame
    identification.
    """
    from clothcap.analysis.capture_report import report_capture
    from clothcap.store.capture import open_capture

    if out is not None:
        check_writable(out, "--out")
    compare = [open_capture(o, check_footage=False) for o in others]
    path = report_capture(open_capture(capture, check_footage=False), out, compare=compare)
    click.echo(f"{path}: report")


@click.command("evaluate")
@capture_argument
@json_option
def evaluate(capture: Path, as_json: bool) -> None:
    """Score CAPTURE's results against its ground truth (synthetic captures)."""
    import json

    from clothcap.analysis.evaluate import evaluate_acquisition
    from clothcap.store.capture import open_capture
    from clothcap.store.results import check_results_current, load_results

    cap = open_capture(capture, check_footage=False)
    check_results_current(cap)  # (the mesh scores remesh these results themselves)
    results = load_results(cap)
    scores = evaluate_acquisition(cap, results)
    if (cap.root / "mesh").exists():
        from clothcap.analysis.evaluate import evaluate_mesh

        scores.update(evaluate_mesh(cap, results))
    if as_json:
        click.echo(json.dumps(scores, indent=1))
    else:
        for k, v in scores.items():
            if isinstance(v, list):
                v = f"[{len(v)} values]"
            click.echo(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")
