"""The ``clothcap`` command: one verb per pipeline stage, each with ``--help``.

User errors (ClothcapError, bad arguments) print one line and exit with status 2; no
traceback. Each stage reads and writes the capture folder (docs/formats.md).
"""

from __future__ import annotations

import sys
from pathlib import Path

import click

from clothcap import __version__
from clothcap.errors import ClothcapError


class _Group(click.Group):
    """A click group that turns ClothcapError into a one-line message and exit code 2."""

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except ClothcapError as exc:
            click.echo(f"clothcap: error: {exc}", err=True)
            ctx.exit(2)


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
@click.argument("scene", type=click.Choice(["drop", "sleeve"]))
@click.option("--out", "-o", type=click.Path(file_okay=False, path_type=Path), required=True,
              help="Capture folder to write.")
@click.option("--frames", type=click.IntRange(min=1), default=None,
              help="Frames to simulate and render [scene default: 48].")
@click.option("--cameras", type=click.IntRange(min=1), default=None,
              help="Cameras in the rig [drop: 6, sleeve: 10].")
@click.option("--width", type=click.IntRange(min=8), default=None,
              help="Image width in pixels [640]; give --height too.")
@click.option("--height", type=click.IntRange(min=8), default=None,
              help="Image height in pixels [480]; give --width too.")
@click.option("--marker-edge", type=float, default=None,
              help="Marker triangle edge in metres [drop: 0.03, sleeve: 0.012].")
@click.option("--noise", type=click.FloatRange(min=0), default=0.003, show_default=True,
              help="Gaussian read-noise sigma, fraction of full scale (shot noise is added).")
@click.option("--jpeg", type=click.IntRange(1, 100), default=None, metavar="Q",
              help="Write the footage as JPEG of quality Q instead of PNG.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the pattern, the simulation, the rig and the noise.")
@click.option("--supersample", type=click.IntRange(1, 8), default=2, show_default=True,
              help="Anti-aliasing: SxS samples per pixel at edges (1 = off).")
@click.option("--defocus", type=click.FloatRange(min=0), default=0.0, show_default=True,
              help="Gaussian defocus blur sigma, pixels.")
@click.option("--motion-blur", type=click.FloatRange(0, 1), default=0.0, show_default=True,
              help="Shutter open time as a fraction of the frame interval.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True,
              help="Processes rendering frames in parallel.")
@click.option("--force", is_flag=True,
              help="Write into a non-empty folder that is not a synthetic capture.")
def synth(scene, out, frames, cameras, width, height, marker_edge, noise, jpeg, seed,
          supersample, defocus, motion_blur, workers, force) -> None:
    """Simulate SCENE, film it with a camera rig and write a capture with its ground truth.

    Scenes: drop (a sheet dropped on a cup) and sleeve (a sleeve on a bending arm). Besides
    the capture (capture.toml, calibration.toml, pattern.json, footage/), writes flat/ (each
    camera's view of the flat cloth) and truth/ (see docs/formats.md).
    """
    import time

    from clothcap.synth.scenes import make_scene

    if (width is None) != (height is None):
        raise ClothcapError("--width and --height go together: give both or neither")
    size = None if width is None else (width, height)
    start = time.perf_counter()
    path = make_scene(scene, out, n_frames=frames, n_cameras=cameras, size=size,
                      marker_edge_m=marker_edge, noise=noise, jpeg_quality=jpeg, seed=seed,
                      progress=True, force=force, supersample=supersample,
                      defocus_sigma_px=defocus, motion_blur=motion_blur, workers=workers)
    from clothcap.io.capture import open_capture

    cap = open_capture(path)
    click.echo(f"{path}: {scene}, {cap.info.n_frames} frames x {len(cap.cameras)} cameras, "
               f"{cap.pattern.n_markers} markers, {time.perf_counter() - start:.1f} s")


def run() -> None:
    """Entry point that also maps Ctrl-C to a clean exit."""
    try:
        main()
    except KeyboardInterrupt:
        click.echo("clothcap: interrupted", err=True)
        sys.exit(130)
