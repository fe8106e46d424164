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


def run() -> None:
    """Entry point that also maps Ctrl-C to a clean exit."""
    try:
        main()
    except KeyboardInterrupt:
        click.echo("clothcap: interrupted", err=True)
        sys.exit(130)
