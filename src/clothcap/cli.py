"""The ``clothcap`` command: one verb per pipeline stage, each with ``--help``.

User errors (ClothcapError, bad arguments) print one line and exit with status 2; no
traceback. Each stage reads and writes the capture folder (docs/formats.md).
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
from pathlib import Path

import click

from clothcap import __version__
from clothcap.errors import ClothcapError

#: What a command prints when Ctrl-C stops it (exit status 130, as a shell reports SIGINT).
INTERRUPTED = "clothcap: interrupted; rerun the same command to resume"

#: ``.NAME.tmp-XXXX[.SUFFIX]``, the temporary name ``clothcap.io.atomic`` writes NAME under.
_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.tmp-[^/]*$")


class _Group(click.Group):
    """A click group that turns user errors into one line and exit code 2, and Ctrl-C into 130.

    ClothcapError prints as it is; an OSError reaching here is a write that failed (readers
    turn read problems into ClothcapError), printed as ``cannot write PATH: CAUSE``.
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


def _check_writable(path: Path, option: str) -> None:
    """Refuse, before any work, an output path that cannot be written.

    The nearest existing folder on the way to ``path`` must be a folder this process may
    write into (a regular file in the way, a read-only file system or a missing permission
    fail here instead of after the computation).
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


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="clothcap")
def main() -> None:
    """Capture the shape of moving cloth from synchronized multi-camera video.

    The pipeline: pattern -> synth (or real footage) -> acquire -> mesh -> export -> report.
    See docs/formats.md for every file a stage reads or writes.
    """


# --------------------------------------------------------------------------- pattern
@main.group(cls=_Group)
def pattern() -> None:
    """Garment patterns: make one, print it, measure its reference colours."""


@pattern.command("new")
@click.argument("template", type=click.Choice(["sheet", "tube", "pants"]))
@click.option(
    "--out",
    "-o",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Pattern file to write (JSON).",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the colour draw.")
@click.option(
    "--marker-edge",
    type=float,
    default=None,
    help="Triangle edge length in metres (template default if omitted).",
)
@click.option(
    "--min-distance",
    type=float,
    default=0.4,
    show_default=True,
    help="Minimum colour-plane distance between edge neighbours.",
)
@click.option(
    "--size",
    "sizes",
    multiple=True,
    metavar="NAME=METRES",
    help="Template size, e.g. width_m=0.8 (sheet: width_m, height_m; tube: "
    "circumference_m, length_m; pants: leg_circumference_m, leg_length_m, "
    "waist_height_m). Repeatable.",
)
def pattern_new(template, out, seed, marker_edge, min_distance, sizes) -> None:
    """Make a garment pattern from TEMPLATE with random marker colours."""
    from clothcap.pattern import new_pattern, save_pattern

    _check_writable(out, "--out")
    kwargs = {}
    for item in sizes:
        name, _, value = item.partition("=")
        try:
            kwargs[name.strip()] = float(value)
        except ValueError:
            raise ClothcapError(
                f"--size {item!r}: expected NAME=METRES, e.g. width_m=0.8"
            ) from None
    pat = new_pattern(
        template,
        seed=seed,
        min_neighbour_distance=min_distance,
        marker_edge_m=marker_edge,
        **kwargs,
    )
    save_pattern(pat, out)
    g = pat.garment
    click.echo(
        f"{out}: {template}, {pat.n_markers} markers, {g.n_vertices} vertices, "
        f"{len(g.panel_names)} panel(s), marker edge {g.marker_edge_m * 1000:.1f} mm"
    )


@pattern.command("print")
@click.argument("pattern_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "--out",
    "-o",
    type=click.Path(dir_okay=False, path_type=Path),
    required=True,
    help="Print file to write: .png (raster at --dpi) or .pdf (vectors).",
)
@click.option("--dpi", type=float, default=150.0, show_default=True, help="PNG pixels per inch.")
@click.option(
    "--gap",
    "gap_mm",
    type=float,
    default=None,
    help="White gap between printed triangles, millimetres [default: 1.5, or a tenth of "
    "the marker edge if smaller].",
)
@click.option(
    "--page",
    type=click.Choice(["a4", "letter", "a3"], case_sensitive=False),
    default="a4",
    show_default=True,
    help="PDF paper size of the tiles.",
)
@click.option(
    "--overlap",
    "overlap_mm",
    type=float,
    default=10.0,
    show_default=True,
    help="PDF: layout shared by neighbouring tiles, millimetres.",
)
@click.option("--landscape", is_flag=True, help="PDF: tiles on landscape paper.")
@click.option(
    "--single-page",
    is_flag=True,
    help="PDF: one page of exactly the layout's size (for a fabric printing service).",
)
def pattern_print(pattern_file, out, dpi, gap_mm, page, overlap_mm, landscape, single_page) -> None:
    """Write PATTERN_FILE's panels at true physical size, ready to print on fabric or paper."""
    import functools

    from tqdm import tqdm

    from clothcap.pattern import load_pattern
    from clothcap.pattern.printing import (
        image_size_px,
        layout_pattern,
        pdf_tiles,
        print_format,
        save_pdf,
        save_png,
    )

    kind = print_format(out)
    _check_writable(out, "--out")
    gap_m = None if gap_mm is None else gap_mm * 1e-3
    layout = layout_pattern(load_pattern(pattern_file), gap_m=gap_m)
    progress = functools.partial(tqdm, leave=False, disable=None)
    w_mm, h_mm = (s * 1e3 for s in layout.size_m)
    if kind == "png":
        w_px, h_px = image_size_px(layout, dpi)
        save_png(layout, out, dpi=dpi, progress=progress)
        click.echo(f"{out}: {w_mm:.1f} x {h_mm:.1f} mm, {w_px} x {h_px} pixels at {dpi:g} DPI")
    else:
        overlap_m = overlap_mm * 1e-3
        save_pdf(
            layout,
            out,
            page=page,
            overlap_m=overlap_m,
            single_page=single_page,
            landscape=landscape,
            progress=progress,
        )
        if single_page:
            click.echo(f"{out}: 1 page of {w_mm:.1f} x {h_mm:.1f} mm")
        else:
            tiles = pdf_tiles(layout, page, overlap_m=overlap_m, landscape=landscape)
            click.echo(
                f"{out}: {w_mm:.1f} x {h_mm:.1f} mm on {len(tiles)} {page.upper()} "
                f"page(s), {tiles[0].n_rows} rows x {tiles[0].n_cols} columns, "
                f"overlap {overlap_mm:g} mm"
            )


@pattern.command("measure")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
def pattern_measure(capture: Path) -> None:
    """Measure CAPTURE's reference colours and colour sigma from its flat-cloth images.

    Reads flat/CAM.png (the printed cloth laid flat, seen by each camera), identifies the
    markers, and writes their mean observed colours and the colour model's sigma into the
    capture's pattern.json.
    """
    from clothcap.io.capture import open_capture
    from clothcap.stages.measure import measure_capture

    cap = open_capture(capture, check_footage=False)
    res = measure_capture(cap)
    seen = int((res.reference.observations > 0).sum())
    click.echo(
        f"{cap.root / 'pattern.json'}: reference colours of {seen}/{cap.pattern.n_markers} "
        f"markers from {len(res.reference.identified)} flat image(s); colour sigma "
        f"{res.sigma:.4f} from {len(res.sigma_frames)} capture frame(s) "
        f"(flat images alone: {res.sigma_flat:.4f})"
    )


# --------------------------------------------------------------------------- info
@main.command("info")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
def info(capture: Path) -> None:
    """Validate CAPTURE and print what it holds: cameras, frames, pattern, stage outputs."""
    from clothcap.io.capture import open_capture

    cap = open_capture(capture)
    i = cap.info
    click.echo(
        f"{cap.root}: capture {i.name!r}, {i.n_frames} frames at {i.fps:g} fps "
        f"(frames {i.first_frame}..{i.first_frame + i.n_frames - 1}), footage: {i.footage}"
    )
    for cam in cap.calibration:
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


# --------------------------------------------------------------------------- synth
@main.command("synth")
@click.argument("scene", type=click.Choice(["drop", "sleeve", "pants"]))
@click.option(
    "--out",
    "-o",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Capture folder to write.",
)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    default=None,
    help="Frames to simulate and render [drop, sleeve: 48; pants: 120].",
)
@click.option(
    "--cameras",
    type=click.IntRange(min=1),
    default=None,
    help="Cameras in the rig [drop: 6, sleeve: 10, pants: 8].",
)
@click.option("--size", default=None, metavar="WxH", help="Image size in pixels [640x480].")
@click.option(
    "--width",
    type=click.IntRange(min=8),
    default=None,
    help="Image width in pixels [640]; give --height too.",
)
@click.option(
    "--height",
    type=click.IntRange(min=8),
    default=None,
    help="Image height in pixels [480]; give --width too.",
)
@click.option(
    "--marker-edge",
    type=float,
    default=None,
    help="Marker triangle edge in metres [drop: 0.03, sleeve: 0.02; pants: fixed 0.027].",
)
@click.option(
    "--bvh",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="pants: the motion-capture clip the legs follow [CMU 131_01.bvh].",
)
@click.option(
    "--unit",
    default="auto",
    show_default=True,
    help="pants: BVH length unit: metres per unit, m, cm, mm, inch, cmu or auto.",
)
@click.option(
    "--sim-cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="pants: folder keeping the cloth simulation, reused when its inputs match.",
)
@click.option(
    "--noise",
    type=click.FloatRange(min=0),
    default=0.003,
    show_default=True,
    help="Gaussian read-noise sigma, fraction of full scale (shot noise is added).",
)
@click.option(
    "--jpeg",
    type=click.IntRange(1, 100),
    default=None,
    metavar="Q",
    help="Write the footage as JPEG of quality Q instead of PNG.",
)
@click.option(
    "--seed",
    type=int,
    default=0,
    show_default=True,
    help="Seed of the pattern, the simulation, the rig and the noise.",
)
@click.option(
    "--supersample",
    type=click.IntRange(1, 8),
    default=2,
    show_default=True,
    help="Anti-aliasing: SxS samples per pixel at edges (1 = off).",
)
@click.option(
    "--defocus",
    type=click.FloatRange(min=0),
    default=0.0,
    show_default=True,
    help="Gaussian defocus blur sigma, pixels.",
)
@click.option(
    "--motion-blur",
    type=click.FloatRange(0, 1),
    default=0.0,
    show_default=True,
    help="Shutter open time as a fraction of the frame interval.",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Processes rendering frames in parallel.",
)
@click.option(
    "--force", is_flag=True, help="Write into a non-empty folder that is not a synthetic capture."
)
def synth(
    scene,
    out,
    frames,
    cameras,
    width,
    height,
    size,
    marker_edge,
    bvh,
    unit,
    sim_cache,
    noise,
    jpeg,
    seed,
    supersample,
    defocus,
    motion_blur,
    workers,
    force,
) -> None:
    """Simulate SCENE, film it with a camera rig and write a capture with its ground truth.

    Scenes: drop (a sheet dropped on a cup), sleeve (a sleeve on a bending arm) and pants
    (pants on walking legs driven by motion capture, --bvh). Besides the capture
    (capture.toml, calibration.toml, pattern.json, footage/), writes flat/ (each camera's
    view of the flat cloth) and truth/ (pants: with skeleton.npz; see docs/formats.md).
    """
    import time

    from clothcap.synth.scenes import make_scene

    if (width is None) != (height is None):
        raise ClothcapError("--width and --height go together: give both or neither")
    if size is not None:
        if width is not None:
            raise ClothcapError("give --size or --width/--height, not both")
        width, height = _parse_size(size)
    size = None if width is None else (width, height)
    if scene != "pants" and (bvh is not None or sim_cache is not None or unit != "auto"):
        raise ClothcapError(f"--bvh, --unit and --sim-cache are for the pants scene, not {scene}")
    _check_writable(out, "--out")
    if sim_cache is not None:
        _check_writable(sim_cache, "--sim-cache")
    start = time.perf_counter()
    path = make_scene(
        scene,
        out,
        n_frames=frames,
        n_cameras=cameras,
        size=size,
        marker_edge_m=marker_edge,
        noise=noise,
        jpeg_quality=jpeg,
        seed=seed,
        progress=True,
        force=force,
        supersample=supersample,
        defocus_sigma_px=defocus,
        motion_blur=motion_blur,
        workers=workers,
        bvh=bvh,
        unit=unit,
        sim_cache=sim_cache,
    )
    from clothcap.io.capture import open_capture

    cap = open_capture(path)
    click.echo(
        f"{path}: {scene}, {cap.info.n_frames} frames x {len(cap.cameras)} cameras, "
        f"{cap.pattern.n_markers} markers, {time.perf_counter() - start:.1f} s"
    )


def _parse_size(text: str) -> tuple[int, int]:
    """``WxH`` -> (W, H) pixels, each at least 8."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ClothcapError(f"--size {text!r}: expected WxH in pixels, e.g. 640x480") from None
    if min(w, h) < 8:
        raise ClothcapError(f"--size {text!r}: images must be at least 8x8 pixels")
    return w, h


# --------------------------------------------------------------------------- acquire
@main.command("acquire")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option("--frames", default=None, metavar="A:B", help="Frames to process (B exclusive).")
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Frames processed in parallel (worker processes of a local Dask cluster).",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="tcp://HOST:PORT",
    envvar="DASK_SCHEDULER_ADDRESS",
    help="Run the frames on this Dask scheduler's workers instead (they must see CAPTURE "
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
    default="extended",
    show_default=True,
    help="'paper': the paper's detection and correspondence alone (appendix A, sections 3-4); "
    "'extended' adds small-marker detection, proximity correspondence and guided detection.",
)
@click.option("--force", is_flag=True, help="Recompute frames that are already complete.")
def acquire(
    capture: Path, frames, workers: int, scheduler, sigma, method: str, force: bool
) -> None:
    """Detect, identify and reconstruct the markers of CAPTURE's frames.

    Writes detect/CAM/NNNNNN.npz and correspond/NNNNNN.npz per frame; frames already
    complete are skipped, so an interrupted run resumes where it stopped.
    """
    from clothcap.io.capture import open_capture
    from clothcap.stages.acquire import acquire_capture, acquire_params, parse_frames
    from clothcap.stages.scaleout import scheduler_address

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
    )
    skipped = len(summary.frames) - len(summary.computed)
    click.echo(
        f"{cap.root / 'correspond'}: {len(summary.computed)} frame(s) acquired"
        + (f", {skipped} already complete" if skipped else "")
        + (f", {len(summary.problems)} with missing views" if summary.problems else "")
    )
    for warning in summary.warnings:
        click.echo(f"clothcap: warning: {warning}", err=True)


# --------------------------------------------------------------------------- mesh
@main.command("mesh")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--window",
    type=click.IntRange(min=0),
    default=48,
    show_default=True,
    help="Frames per processing window (memory stays bounded); 0: the whole sequence at once.",
)
@click.option("--force", is_flag=True, help="Remesh even if the mesh file is up to date.")
def mesh(capture: Path, window: int, force: bool) -> None:
    """Turn CAPTURE's identified markers into one mesh sequence (mesh/meshes.npz).

    Vertices are placed from the recovered marker centres (paper 5.1), holes are filled
    linearly and then with MeshIK from other frames (5.2), and the sequence is smoothed
    without blurring folds (5.3).
    """
    from clothcap.io.capture import open_capture
    from clothcap.mesh.sequence import smoothing_note
    from clothcap.stages.mesh import mesh_capture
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


# --------------------------------------------------------------------------- export
#: io.export.FORMATS and its aliases, spelled out so that --help needs no heavy import.
#: ``--pose-prior`` of the retarget commands; its default is ``retarget.POSE_PRIOR`` (tested).
_POSE_PRIOR_OPTION = click.option(
    "--pose-prior",
    type=click.FloatRange(min=0),
    default=0.03,
    show_default=True,
    help="Weight of the pose-space prior on MeshIK's weights (0: the paper's MeshIK).",
)
_EXPORT_FORMAT = click.Choice(
    ["usd", "abc", "alembic", "pc2", "mdd", "obj", "ply", "glb", "gltf"], case_sensitive=False
)
#: ``--name`` of export and run: any text; files get a safe form of it (docs/formats.md).
_EXPORT_NAME_OPTION = click.option(
    "--name",
    default=None,
    help="Name of the exported mesh and files [default: the capture's name].",
)


@main.command("export")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--format",
    "fmt",
    default="usd",
    show_default=True,
    type=_EXPORT_FORMAT,
    help="usd/abc/glb carry per-vertex observed/filled flags; obj/ply write a folder.",
)
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    default=None,
    help="File (folder for obj/ply) to write "
    "[default: CAPTURE/export/NAME.FORMAT, CAPTURE/export/NAME_obj/, CAPTURE/export/NAME_ply/].",
)
@_EXPORT_NAME_OPTION
def export(capture: Path, fmt: str, out, name) -> None:
    """Write CAPTURE's mesh sequence for Blender, Maya, Houdini, USD and glTF viewers.

    USD, Alembic, OBJ and glTF carry the pattern's UVs; USD, OBJ and glTF also write the
    printed pattern as the texture (USD: NAME_print.png beside the file; glTF: inside it).
    """
    from clothcap.export import check_export_options
    from clothcap.io.capture import open_capture
    from clothcap.stages.export import export_capture

    cap = open_capture(capture, check_footage=False)
    check_export_options(fmt, cap.info.name if name is None else name, out)
    click.echo(f"{export_capture(cap, fmt, out, name=name)}: {fmt} mesh sequence")


# --------------------------------------------------------------------------- run
@main.command("run")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Frames acquired in parallel (worker processes of a local Dask cluster).",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="tcp://HOST:PORT",
    envvar="DASK_SCHEDULER_ADDRESS",
    help="Acquire on this Dask scheduler's workers [env: DASK_SCHEDULER_ADDRESS].",
)
@click.option(
    "--mesh-window",
    type=click.IntRange(min=0),
    default=48,
    show_default=True,
    help="Frames per mesh-processing window; 0: the whole sequence at once.",
)
@click.option(
    "--format", "fmt", default="usd", show_default=True, type=_EXPORT_FORMAT, help="Export format."
)
@_EXPORT_NAME_OPTION
@click.option("--force", is_flag=True, help="Recompute every stage.")
def run_cmd(
    capture: Path, workers: int, scheduler, mesh_window: int, fmt: str, name, force: bool
) -> None:
    """The main job: measure, acquire, mesh, export and report CAPTURE.

    Each stage is skipped when its results are already up to date.
    """
    from clothcap.io.capture import open_capture
    from clothcap.stages.scaleout import scheduler_address
    from clothcap.workflow import run_capture

    # Every option is checked before the first stage starts.
    scheduler_address(scheduler)
    cap = open_capture(capture)
    _check_writable(cap.root, "CAPTURE")
    lines = run_capture(
        cap,
        workers=workers,
        scheduler=scheduler,
        export_format=fmt,
        mesh_window=mesh_window or None,
        force=force,
        export_name=name,
    )
    for line in lines:
        click.echo(line)


# --------------------------------------------------------------------------- report
@main.command("report")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--out",
    "-o",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="HTML file to write [default: CAPTURE/report.html].",
)
def report(capture: Path, out) -> None:
    """Write a self-contained HTML report of CAPTURE: tables, plots, overlays, 3D viewer."""
    from clothcap.analysis.capture_report import report_capture
    from clothcap.io.capture import open_capture

    if out is not None:
        _check_writable(out, "--out")
    click.echo(f"{report_capture(open_capture(capture, check_footage=False), out)}: report")


# --------------------------------------------------------------------------- evaluate
@main.command("evaluate")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def evaluate(capture: Path, as_json: bool) -> None:
    """Score CAPTURE's results against its ground truth (synthetic captures)."""
    import json

    from clothcap.analysis.evaluate import evaluate_acquisition
    from clothcap.io.capture import open_capture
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


# --------------------------------------------------------------------------- demo
@main.command("demo")
@click.option(
    "--out",
    "-o",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("demo-output"),
    show_default=True,
    help="Folder for the demo.",
)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    default=None,
    help="Frames of the drop scene [scene default: 48].",
)
@click.option(
    "--workers",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Processes for rendering and acquisition.",
)
def demo(out: Path, frames, workers: int) -> None:
    """Run the pipeline end to end on the built-in synthetic drop scene.

    Generates the studio's drop capture in OUT/drop (kept if already complete), measures
    the reference colours, acquires every frame and scores it against the ground truth
    (OUT/drop/evaluation.json).
    """
    from clothcap.synth.demo import run_demo

    for line in run_demo(out, n_frames=frames, workers=workers):
        click.echo(line)


# --------------------------------------------------------------------------- bench
@main.group(cls=_Group)
def bench() -> None:
    """Benchmarks: print JSON with medians of time per frame and peak memory."""


def _bench_scene_options(default_frames: int):
    """The options every scene benchmark takes: frames per scene and the capture cache."""

    def decorate(fn):
        fn = click.option(
            "--cache",
            type=click.Path(file_okay=False, path_type=Path),
            default=Path(".cache/bench"),
            show_default=True,
            help="Folder for the benchmark captures (made once).",
        )(fn)
        return click.option(
            "--frames",
            type=click.IntRange(min=2),
            default=default_frames,
            show_default=True,
            help="Frames per benchmark scene.",
        )(fn)

    return decorate


@bench.command("acquire")
@_bench_scene_options(6)
def bench_acquire_cmd(frames: int, cache: Path) -> None:
    """Acquisition seconds per frame on drop and on a pants-scale sheet (one core)."""
    import json

    from clothcap.bench.acquire import bench_acquire

    click.echo(json.dumps(bench_acquire(cache, n_frames=frames), indent=1))


@bench.command("long")
@click.option(
    "--frames", type=click.IntRange(min=1), default=1000, show_default=True, help="Capture length."
)
@click.option(
    "--rendered",
    type=click.IntRange(min=1),
    default=4,
    show_default=True,
    help="Distinct frames rendered and cycled through the capture.",
)
@click.option(
    "--timed-frames",
    type=click.IntRange(min=1),
    default=16,
    show_default=True,
    help="Frames acquisition is timed on, per worker count.",
)
@click.option(
    "--workers",
    default="1,2",
    show_default=True,
    help="Worker counts to time acquisition with, comma-separated.",
)
@click.option(
    "--window", type=click.IntRange(min=1), default=48, show_default=True, help="Mesh window."
)
@click.option(
    "--whole-frames",
    type=click.IntRange(min=2),
    default=None,
    help="Also mesh this many frames both windowed and as one whole sequence (memory growth).",
)
@click.option(
    "--cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path(".cache/bench"),
    show_default=True,
    help="Folder for the benchmark captures (made once).",
)
def bench_long_cmd(frames, rendered, timed_frames, workers, window, whole_frames, cache) -> None:
    """Frames per second and peak memory of acquisition and mesh processing on a long
    pants-scale capture (each stage its own process; memory of its whole process tree)."""
    import json

    from clothcap.bench.long import bench_long

    try:
        counts = tuple(int(w) for w in workers.split(","))
    except ValueError:
        raise ClothcapError(f"--workers {workers!r}: expected counts like 1,2") from None
    out = bench_long(
        cache,
        frames,
        rendered=rendered,
        timed_frames=timed_frames,
        workers=counts,
        window=window,
        whole_frames=whole_frames,
    )
    click.echo(json.dumps(out, indent=1))


# --------------------------------------------------------------------------- calibrate
@main.command("calibrate")
@click.argument("source", type=click.Path(exists=True, file_okay=False, path_type=Path))
@click.option(
    "--board",
    required=True,
    help="The board: chessboard:NXxNY:SQUARE_M (inner corners, metres) or "
    "charuco:SXxSY:SQUARE_M:MARKER_M:DICTIONARY, e.g. chessboard:9x6:0.025.",
)
@click.option(
    "--out",
    "-o",
    type=click.Path(path_type=Path),
    default=None,
    help="Calibration to write: .toml (camera-group), .yaml/.yml/.xml (OpenCV) or a folder "
    "(COLMAP text) [SOURCE/calibration.toml].",
)
@click.option(
    "--world",
    default="floor",
    show_default=True,
    help="World frame: floor (the board in the first view lies on the floor: origin at its "
    "corner 0, z up), floor:VIEW (that view), or camera:NAME.",
)
@click.option(
    "--report",
    "report_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Folder to write report.json, report.txt and rig.png into.",
)
@click.option(
    "--step",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Use every STEP-th video frame.",
)
@click.option(
    "--min-views",
    type=click.IntRange(min=3),
    default=4,
    show_default=True,
    help="Views each camera must find the board in.",
)
def calibrate(source, board, out, world, report_dir, step, min_views) -> None:
    """Calibrate the cameras of SOURCE from synchronized images of a board.

    SOURCE is a capture folder (its footage/), or a folder with one sub-folder of images per
    camera (matched by file name) or one video per camera. Images without the board are
    skipped and listed; views that fit far worse than the rest are flagged and left out.
    """
    from tqdm import tqdm

    from clothcap.camera.board import parse_board
    from clothcap.camera.calibrate import calibrate_rig
    from clothcap.camera.calibreport import write_report
    from clothcap.camera.formats import write_calibration
    from clothcap.camera.observe import observe_board, read_board_footage

    brd = parse_board(board)
    for path, option in ((out, "--out"), (report_dir, "--report")):
        if path is not None:
            _check_writable(path, option)
    footage = read_board_footage(source, step=step)
    with tqdm(total=footage.n_images, desc="finding the board", unit="image") as bar:
        obs = observe_board(brd, footage.cameras, footage.views, footage.images(), bar.update)
    cal = calibrate_rig(brd, obs, world=world, min_views=min_views)
    out = out if out is not None else source / "calibration.toml"
    write_calibration(cal.cameras, out)
    if report_dir is not None:
        write_report(cal, brd, report_dir)
    click.echo(cal.report.summary())
    if obs.skipped:
        shown = ", ".join(obs.skipped[:8]) + (" ..." if len(obs.skipped) > 8 else "")
        click.echo(f"no board in: {shown}")
    click.echo(f"{out}: {len(cal.cameras)} cameras")


@main.group("calibration", cls=_Group)
def calibration() -> None:
    """Calibration files: convert between camera-group TOML, OpenCV YAML and COLMAP text."""


@calibration.command("convert")
@click.argument("src", type=click.Path(exists=True, path_type=Path))
@click.argument("dst", type=click.Path(path_type=Path))
def calibration_convert(src, dst) -> None:
    """Convert the calibration SRC into DST; formats by extension (.toml, .yaml/.yml/.xml)
    or folder (COLMAP text model)."""
    from clothcap.camera.formats import read_calibration, write_calibration

    _check_writable(dst, "DST")
    group = read_calibration(src)
    write_calibration(group, dst)
    click.echo(f"{dst}: {len(group)} cameras ({', '.join(group.names)})")


@bench.command("mesh")
@_bench_scene_options(12)
def bench_mesh_cmd(frames: int, cache: Path) -> None:
    """Mesh-processing seconds per frame on drop and on a pants-scale sheet."""
    import json

    from clothcap.bench.mesh import bench_mesh

    click.echo(json.dumps(bench_mesh(cache, n_frames=frames), indent=1))


# --------------------------------------------------------------------------- retarget
class _DefaultGroup(_Group):
    """A group whose first argument, when not one of its commands, goes to ``run``."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("-h", "--help"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


@main.group("retarget", cls=_DefaultGroup)
def retarget_group() -> None:
    """Animate a captured garment with motion capture (paper 6.2).

    \b
    clothcap retarget basis CAPTURE --poses 27     pick the basis poses
    clothcap retarget CAPTURE --bvh FILE --out DIR  (= retarget run) animate them
    clothcap retarget evaluate CAPTURE             score against a synthetic truth
    """


@retarget_group.command("basis")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--poses", type=click.IntRange(min=1), default=27, show_default=True, help="Basis poses."
)
@click.option(
    "--min-observed",
    type=click.FloatRange(0, 1),
    default=0.0,
    show_default=True,
    help="Least fraction of observed (not hole-filled) vertices a frame needs to be picked.",
)
@click.option(
    "--skeleton",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="BVH recorded with the footage [default: CAPTURE/truth/skeleton.npz].",
)
@click.option("--unit", default="auto", show_default=True, help="The BVH's length unit.")
@click.option(
    "--offset", type=int, default=0, show_default=True, help="BVH frame at the first capture frame."
)
@click.option(
    "--selection",
    type=click.Choice(["cover", "extreme"]),
    default="cover",
    show_default=True,
    help="cover: k-medoids over the cloth's deformation and the skeleton's motion; extreme: "
    "the paper's farthest-point sampling of the deformation.",
)
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the k-medoids.")
def retarget_basis(
    capture: Path, poses: int, min_observed: float, skeleton, unit, offset, selection, seed
) -> None:
    """Pick CAPTURE's basis poses from mesh/meshes.npz into retarget/basis.npz.

    Also draws them with their skeletons in retarget/basis.png (the paper's figure 12).
    """
    from clothcap.analysis.plots import plot_basis_poses
    from clothcap.io.atomic import write_bytes_atomic
    from clothcap.io.capture import open_capture
    from clothcap.retarget.basis import save_basis
    from clothcap.stages.retarget import basis_path, capture_basis, capture_skeleton
    from clothcap.store.results import check_mesh_current

    cap = open_capture(capture, check_footage=False)
    check_mesh_current(cap)  # the basis poses come from mesh/meshes.npz
    motion = capture_skeleton(cap, skeleton, unit=unit, offset=offset)
    basis = capture_basis(
        cap, poses, skeleton=motion, min_observed=min_observed, selection=selection, seed=seed
    )
    path = save_basis(basis, basis_path(cap.root))
    frames = ", ".join(str(f) for f in basis.frames)
    click.echo(f"{path}: {basis.n_poses} poses ({selection}), frames {frames}")
    garment = cap.pattern.garment
    png = plot_basis_poses(
        basis.meshes,
        basis.faces,
        basis.joints,
        basis.joint_parents,
        basis.frames,
        garment.face_panel if len(garment.faces) == len(basis.faces) else None,
    )
    click.echo(f"{write_bytes_atomic(path.with_suffix('.png'), png)}: the poses drawn")


@retarget_group.command("run")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--bvh",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    required=True,
    help="Motion-capture clip to animate the garment with.",
)
@click.option(
    "--out",
    "-o",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Folder for the animated mesh sequence (CLIP.FORMAT).",
)
@click.option(
    "--format",
    "fmt",
    default="usd",
    show_default=True,
    type=_EXPORT_FORMAT,
    help="Export format (obj/ply write a folder).",
)
@click.option(
    "--unit",
    default="auto",
    show_default=True,
    help="BVH length unit: metres per unit, m, cm, mm, inch, cmu or auto.",
)
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Output frame rate [default: the capture's].",
)
@_POSE_PRIOR_OPTION
def retarget_run(
    capture: Path, bvh: Path, out: Path, fmt: str, unit: str, fps, pose_prior: float
) -> None:
    """Animate CAPTURE's basis (retarget/basis.npz) with the BVH clip and export it.

    The garment follows the clip's hip, knee and ankle joints (proxies in MeshIK) and its
    global position and orientation follow the clip's root (pelvis).
    """
    import statistics

    from tqdm import tqdm

    from clothcap.io.capture import open_capture
    from clothcap.stages.retarget import retarget_capture

    _check_writable(out, "--out")
    cap = open_capture(capture, check_footage=False)
    with tqdm(desc="retarget", unit="frame", disable=None, leave=False) as bar:

        def progress(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        path, result = retarget_capture(
            cap, bvh, out, fmt=fmt, unit=unit, fps=fps, progress=progress, pose_prior=pose_prior
        )
    ms = 1000 * statistics.median(result.seconds.tolist())
    click.echo(
        f"{path}: {result.vertices.shape[0]} frames at {result.fps:g} fps, "
        f"{ms:.0f} ms per frame (median)"
    )


@retarget_group.command("evaluate")
@click.argument("capture", type=click.Path(file_okay=False, path_type=Path))
@click.option(
    "--max-frames",
    type=click.IntRange(min=1),
    default=None,
    help="Score at most this many frames (evenly spread) [default: all not in the basis].",
)
@_POSE_PRIOR_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object.")
def retarget_evaluate(capture: Path, max_frames, pose_prior: float, as_json: bool) -> None:
    """Retarget a synthetic CAPTURE's own skeleton motion; score it against the simulation.

    Frames in the basis are left out. Writes retarget/evaluation.json and
    retarget/evaluation.svg (the error per frame; gaps are the basis frames).
    """
    import json

    import numpy as np

    from clothcap.analysis.evaluate import evaluate_retarget
    from clothcap.analysis.plots import plot_per_frame
    from clothcap.io.atomic import write_text_atomic
    from clothcap.io.capture import open_capture

    cap = open_capture(capture, check_footage=False)
    scores = evaluate_retarget(cap, max_frames=max_frames, pose_prior=pose_prior)
    write_text_atomic(cap.root / "retarget" / "evaluation.json", json.dumps(scores, indent=1))
    per_frame = np.full(cap.info.n_frames, np.nan)
    per_frame[np.asarray(scores["frames"]) - cap.info.first_frame] = scores[
        "retarget_frame_rmse_mm"
    ]
    write_text_atomic(
        cap.root / "retarget" / "evaluation.svg",
        plot_per_frame({"retarget_rmse_mm": per_frame}, fps=cap.info.fps),
    )
    if as_json:
        click.echo(json.dumps(scores, indent=1))
    else:
        for k, v in scores.items():
            if isinstance(v, list):
                v = f"[{len(v)} values]"
            elif isinstance(v, dict):
                v = ", ".join(f"{name} {x:.4g}" for name, x in v.items()) or "-"
            click.echo(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")


@bench.command("retarget")
@click.option(
    "--capture",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="A capture with retarget/basis.npz and a skeleton [default: the pants simulation, "
    "its basis picked from the simulated cloth].",
)
@click.option(
    "--frames",
    type=click.IntRange(min=1),
    default=48,
    show_default=True,
    help="Frames to retarget.",
)
@click.option("--poses", type=click.IntRange(min=1), default=27, show_default=True)
@click.option(
    "--cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path(".cache/bench"),
    show_default=True,
    help="Folder for the pants simulation (made once).",
)
@_POSE_PRIOR_OPTION
def bench_retarget_cmd(capture, frames: int, poses: int, cache: Path, pose_prior: float) -> None:
    """Retargeting milliseconds per frame (median) with 27 basis poses (paper: 5-10 s)."""
    import json

    from clothcap.bench.retarget import bench_retarget

    click.echo(
        json.dumps(
            bench_retarget(
                cache, capture=capture, n_frames=frames, n_poses=poses, pose_prior=pose_prior
            ),
            indent=1,
        )
    )


def run() -> None:
    """Entry point that also maps a Ctrl-C outside a command (while parsing) to exit 130."""
    try:
        main()
    except KeyboardInterrupt:
        click.echo(INTERRUPTED, err=True)
        sys.exit(130)
