"""``clothcap demo``: the pipeline end to end on the built-in synthetic drop scene."""

from __future__ import annotations

from pathlib import Path

import click

from clothcap.cli.options import LibraryDefault, n_frames_option, workers_option

# Each command imports the library inside its function: clothcap --help imports none of it.


@click.command("demo")
@click.option(
    "--out",
    "-o",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("demo-output"),
    show_default=True,
    help="Folder for the demo.",
)
@n_frames_option("Frames of the drop scene [scene default: 48].")
@workers_option(
    "Processes for rendering and acquisition.",
    default=LibraryDefault("clothcap.synth.defaults", "DEMO_WORKERS"),
)
def demo(out: Path, n_frames, workers: int) -> None:
    """Run the pipeline end to end on the built-in synthetic drop scene.

    Generates the studio's drop capture in OUT/drop (kept if already complete), measures
    the reference colours, acquires every frame and scores it against the ground truth
    (OUT/drop/evaluation.json).
    """
    from clothcap.demo import run_demo

    for line in run_demo(out, n_frames=n_frames, workers=workers):
        click.echo(line)
