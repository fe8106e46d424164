"""``clothcap retarget``: animate a captured garment with motion capture (paper 6.2)."""

from __future__ import annotations

from pathlib import Path

import click

from clothcap.cli.options import (
    LibraryDefault,
    capture_argument,
    check_writable,
    format_option,
    json_option,
    pose_prior_option,
    seed_option,
    unit_option,
)

# Each command imports the library inside its function: clothcap --help imports none of it.


def _stage_default(name: str) -> LibraryDefault:
    """The stages' default ``name`` (``clothcap.stages.defaults``)."""
    return LibraryDefault("clothcap.stages.defaults", name)


class _DefaultGroup(click.Group):
    """A group whose first argument, when not one of its commands, goes to ``run``."""

    def parse_args(self, ctx: click.Context, args: list[str]) -> list[str]:
        if args and args[0] not in self.commands and args[0] not in ("-h", "--help"):
            args = ["run", *args]
        return super().parse_args(ctx, args)


@click.group("retarget", cls=_DefaultGroup)
def retarget_group() -> None:
    """Animate a captured garment with motion capture (paper 6.2).

    \b
    clothcap retarget basis CAPTURE --poses 27     pick the basis poses
    clothcap retarget CAPTURE --bvh FILE --out DIR  (= retarget run) animate them
    clothcap retarget evaluate CAPTURE             score against a synthetic truth
    """


@retarget_group.command("basis")
@capture_argument
@click.option(
    "--poses",
    type=click.IntRange(min=1),
    default=_stage_default("BASIS_POSES"),
    show_default=True,
    help="Basis poses.",
)
@click.option(
    "--min-observed",
    type=click.FloatRange(0, 1),
    default=_stage_default("BASIS_MIN_OBSERVED"),
    show_default=True,
    help="Least fraction of observed (not hole-filled) vertices a frame needs to be picked.",
)
@click.option(
    "--skeleton",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="BVH recorded with the footage [default: CAPTURE/truth/skeleton.npz].",
)
@unit_option("The BVH's length unit.")
@click.option(
    "--offset",
    type=int,
    default=LibraryDefault("clothcap.stages.defaults", "SKELETON_OFFSET"),
    show_default=True,
    help="BVH frame at the first capture frame.",
)
@click.option(
    "--selection",
    type=click.Choice(["cover", "extreme"]),
    default=_stage_default("BASIS_SELECTION"),
    show_default=True,
    help="cover: k-medoids over the cloth's deformation and the skeleton's motion; extreme: "
    "the paper's farthest-point sampling of the deformation.",
)
@seed_option("Seed of the k-medoids.", default=_stage_default("BASIS_SEED"))
def retarget_basis(
    capture: Path, poses: int, min_observed: float, skeleton, unit, offset, selection, seed
) -> None:
    """Pick CAPTURE's basis poses from mesh/meshes.npz into retarget/basis.npz.

    Also draws them with their skeletons in retarget/basis.png (the paper's figure 12).
    """
    from clothcap.analysis.plots import plot_basis_poses
    from clothcap.io.atomic import write_bytes_atomic
    from clothcap.retarget.basis import save_basis
    from clothcap.stages.retarget import basis_path, capture_basis, capture_skeleton
    from clothcap.store.capture import open_capture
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
@capture_argument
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
@format_option("Export format (obj/ply write a folder).")
@unit_option("BVH length unit: metres per unit, m, cm, mm, inch, cmu or auto.")
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Output frame rate [default: the capture's].",
)
@pose_prior_option
def retarget_run(
    capture: Path, bvh: Path, out: Path, fmt: str, unit: str, fps, pose_prior: float
) -> None:
    """Animate CAPTURE's basis (retarget/basis.npz) with the BVH clip and export it.

    The garment follows the clip's hip, knee and ankle joints (proxies in MeshIK) and its
    global position and orientation follow the clip's root (pelvis).
    """
    import statistics

    from clothcap.progress import progress_bar
    from clothcap.stages.retarget import retarget_capture
    from clothcap.store.capture import open_capture

    check_writable(out, "--out")
    cap = open_capture(capture, check_footage=False)
    # a bar on a terminal only, as before: the command prints its summary line
    with progress_bar(None, "retarget", "frame", in_logs=False, leave=False) as bar:
        path, result = retarget_capture(
            cap, bvh, out, fmt=fmt, unit=unit, fps=fps, progress=bar, pose_prior=pose_prior
        )
    ms = 1000 * statistics.median(result.seconds.tolist())
    click.echo(
        f"{path}: {result.vertices.shape[0]} frames at {result.fps:g} fps, "
        f"{ms:.0f} ms per frame (median)"
    )


@retarget_group.command("evaluate")
@capture_argument
@click.option(
    "--max-frames",
    type=click.IntRange(min=1),
    default=None,
    help="Score at most this many frames (evenly spread) [default: all not in the basis].",
)
@pose_prior_option
@json_option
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
    from clothcap.store.capture import open_capture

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
