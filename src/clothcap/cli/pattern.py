"""``clothcap pattern``: make a garment pattern, print it, measure its reference colours."""

from __future__ import annotations

from pathlib import Path

import click

from clothcap.cli.options import LibraryDefault, capture_argument, check_writable, seed_option
from clothcap.errors import ClothcapError

# Each command imports the library inside its function: clothcap --help imports none of it.


@click.group()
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
@seed_option(
    "Seed of the colour draw.",
    default=LibraryDefault("clothcap.pattern.defaults", "PATTERN_SEED"),
)
@click.option(
    "--marker-edge",
    type=float,
    default=None,
    help="Triangle edge length in metres (template default if omitted).",
)
@click.option(
    "--min-distance",
    type=float,
    default=LibraryDefault("clothcap.pattern.defaults", "MIN_NEIGHBOUR_DISTANCE"),
    show_default=True,
    help="Minimum colour-plane distance between edge neighbours.",
)
@click.option(
    "--palette",
    type=click.Choice(["uniform", "camera"]),
    default="uniform",
    show_default=True,
    help="Colours: uniform (saturation 0.3-1) or camera (saturation 0.5-1, spread apart "
    "by farthest-point sampling, for real cameras).",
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
def pattern_new(template, out, seed, marker_edge, min_distance, palette, sizes) -> None:
    """Make a garment pattern from TEMPLATE with random marker colours."""
    from clothcap.pattern import new_pattern, save_pattern

    check_writable(out, "--out")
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
        palette=palette,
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
    from clothcap.pattern import load_pattern
    from clothcap.pattern.printing import (
        image_size_px,
        layout_pattern,
        pdf_tiles,
        print_format,
        save_pdf,
        save_png,
    )
    from clothcap.progress import progress_bar

    kind = print_format(out)
    check_writable(out, "--out")
    gap_m = None if gap_mm is None else gap_mm * 1e-3
    layout = layout_pattern(load_pattern(pattern_file), gap_m=gap_m)
    overlap_m = overlap_mm * 1e-3
    unit = "band" if kind == "png" else "page"
    # a bar on a terminal only, as before: the command prints its summary line
    with progress_bar(None, "print", unit, in_logs=False, leave=False) as progress:
        if kind == "png":
            save_png(layout, out, dpi=dpi, progress=progress)
        else:
            save_pdf(
                layout,
                out,
                page=page,
                overlap_m=overlap_m,
                single_page=single_page,
                landscape=landscape,
                progress=progress,
            )
    w_mm, h_mm = (s * 1e3 for s in layout.size_m)
    if kind == "png":
        w_px, h_px = image_size_px(layout, dpi)
        click.echo(f"{out}: {w_mm:.1f} x {h_mm:.1f} mm, {w_px} x {h_px} pixels at {dpi:g} DPI")
    elif single_page:
        click.echo(f"{out}: 1 page of {w_mm:.1f} x {h_mm:.1f} mm")
    else:
        tiles = pdf_tiles(layout, page, overlap_m=overlap_m, landscape=landscape)
        click.echo(
            f"{out}: {w_mm:.1f} x {h_mm:.1f} mm on {len(tiles)} {page.upper()} "
            f"page(s), {tiles[0].n_rows} rows x {tiles[0].n_cols} columns, "
            f"overlap {overlap_mm:g} mm"
        )


@pattern.command("measure")
@capture_argument
def pattern_measure(capture: Path) -> None:
    """Measure CAPTURE's reference colours and colour sigma from its flat-cloth images.

    Reads flat/CAM.png (the printed cloth laid flat, seen by each camera), identifies the
    markers, and writes their mean observed colours and the colour model's sigma into the
    capture's pattern.json.
    """
    from clothcap.stages.measure import measure_capture
    from clothcap.store.capture import open_capture

    cap = open_capture(capture, check_footage=False)
    res = measure_capture(cap)
    seen = int((res.reference.observations > 0).sum())
    if res.frame_sigmas:
        source = (
            f"from {len(res.frame_sigmas)} capture frame(s) (flat images alone: "
            f"{res.sigma_flat:.4f})"
        )
    else:
        source = (
            "(no bootstrap frame's correspondence worked to estimate it; flat images alone: "
            f"{res.sigma_flat:.4f})"
        )
    click.echo(
        f"{cap.root / 'pattern.json'}: reference colours of {seen}/{cap.pattern.n_markers} "
        f"markers from {len(res.reference.identified)} flat image(s); colour sigma "
        f"{res.sigma:.4f} {source}"
        + (
            "; markers identified on the bootstrap frames at sigma "
            + ", ".join(f"{s:.4f}: {n}" for s, n in res.checked)
            if res.checked
            else ""
        )
    )
