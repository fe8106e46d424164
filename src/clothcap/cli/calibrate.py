"""``clothcap calibrate`` (the rig from images of a board) and ``clothcap calibration
convert`` (between camera-group TOML, OpenCV YAML and COLMAP text)."""

from __future__ import annotations

from pathlib import Path

import click

from clothcap.cli.options import LibraryDefault, check_writable

# Each command imports the library inside its function: clothcap --help imports none of it.


@click.command("calibrate")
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
    default=LibraryDefault("clothcap.camera.defaults", "CALIBRATION_WORLD"),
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
    default=LibraryDefault("clothcap.camera.defaults", "BOARD_FOOTAGE_STEP"),
    show_default=True,
    help="Use every STEP-th video frame.",
)
@click.option(
    "--min-views",
    type=click.IntRange(min=3),
    default=LibraryDefault("clothcap.camera.defaults", "CALIBRATION_MIN_VIEWS"),
    show_default=True,
    help="Views each camera must find the board in.",
)
def calibrate(source, board, out, world, report_dir, step, min_views) -> None:
    """Calibrate the cameras of SOURCE from synchronized images of a board.

    SOURCE is a capture folder (its footage/), or a folder with one sub-folder of images per
    camera (matched by file name) or one video per camera. Images without the board are
    skipped and listed; views that fit far worse than the rest are flagged and left out.
    """
    from clothcap.camera.board import parse_board
    from clothcap.camera.calibrate import calibrate_rig
    from clothcap.camera.calibreport import write_report
    from clothcap.camera.formats import write_calibration
    from clothcap.camera.observe import observe_board, read_board_footage
    from clothcap.progress import progress_bar

    brd = parse_board(board)
    for path, option in ((out, "--out"), (report_dir, "--report")):
        if path is not None:
            check_writable(path, option)
    footage = read_board_footage(source, step=step)
    with progress_bar(footage.n_images, "finding the board", "image") as bar:
        obs = observe_board(brd, footage.camera_names, footage.views, footage.images(), bar)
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


@click.group("calibration")
def calibration() -> None:
    """Calibration files: convert between camera-group TOML, OpenCV YAML and COLMAP text."""


@calibration.command("convert")
@click.argument("src", type=click.Path(exists=True, path_type=Path))
@click.argument("dst", type=click.Path(path_type=Path))
def calibration_convert(src, dst) -> None:
    """Convert the calibration SRC into DST; formats by extension (.toml, .yaml/.yml/.xml)
    or folder (COLMAP text model)."""
    from clothcap.camera.formats import read_calibration, write_calibration

    check_writable(dst, "DST")
    cameras = read_calibration(src)
    write_calibration(cameras, dst)
    click.echo(f"{dst}: {len(cameras)} cameras ({', '.join(cameras.names)})")
