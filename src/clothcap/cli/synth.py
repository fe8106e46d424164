"""``clothcap synth``: simulate a scene, film it and write a capture with its ground truth."""

from __future__ import annotations

from pathlib import Path

import click

from clothcap.cli.options import (
    LibraryDefault,
    check_writable,
    force_option,
    n_frames_option,
    seed_option,
    unit_option,
    workers_option,
)
from clothcap.errors import ClothcapError

# Each command imports the library inside its function: clothcap --help imports none of it.


def _scene_default(name: str) -> LibraryDefault:
    """The studio's default ``name`` (``clothcap.synth.defaults``), as ``make_scene``'s."""
    return LibraryDefault("clothcap.synth.defaults", name)


@click.command("synth")
@click.argument("scene", type=click.Choice(["drop", "sleeve", "pants"]))
@click.option(
    "--out",
    "-o",
    type=click.Path(file_okay=False, path_type=Path),
    required=True,
    help="Capture folder to write.",
)
@n_frames_option("Frames to simulate and render [drop, sleeve: 48; pants: 120].")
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
@unit_option("pants: BVH length unit: metres per unit, m, cm, mm, inch, cmu or auto.")
@click.option(
    "--sim-cache",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="pants: folder keeping the cloth simulation, reused when its inputs match.",
)
@click.option(
    "--noise",
    type=click.FloatRange(min=0),
    default=_scene_default("NOISE_SIGMA"),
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
@seed_option(
    "Seed of the pattern, the simulation, the rig and the noise.",
    default=_scene_default("SCENE_SEED"),
)
@click.option(
    "--supersample",
    type=click.IntRange(1, 8),
    default=_scene_default("SUPERSAMPLE"),
    show_default=True,
    help="Anti-aliasing: SxS samples per pixel at edges (1 = off).",
)
@click.option(
    "--defocus",
    type=click.FloatRange(min=0),
    default=_scene_default("DEFOCUS_SIGMA_PX"),
    show_default=True,
    help="Gaussian defocus blur sigma, pixels.",
)
@click.option(
    "--motion-blur",
    type=click.FloatRange(0, 1),
    default=_scene_default("MOTION_BLUR"),
    show_default=True,
    help="Shutter open time as a fraction of the frame interval.",
)
@click.option(
    "--camera",
    "camera",
    type=click.Choice(["clean", "real"]),
    default="clean",
    show_default=True,
    help="clean: the kind studio. real: soft and indirect light, a Bayer sensor with noise, "
    "per-camera gain and white balance, k1 -0.15..-0.05, print on fabric (docs/studio.md).",
)
@click.option(
    "--imperfections",
    default=None,
    metavar="LIST",
    help="--camera real with only these imperfections, comma-separated: light, sensor, "
    "colour_response (exposure, gain, white balance), fabric, lens; or all, none [all]. "
    "Each one off is the clean studio's (docs/studio.md, 'What each imperfection costs').",
)
@click.option(
    "--shutter",
    default=None,
    metavar="SECONDS",
    help="Exposure time, e.g. 1/250 or 0.004: motion blur from a real shutter "
    "(replaces --motion-blur).",
)
@click.option(
    "--mp4",
    is_flag=True,
    help="Deliver one H.264 video per camera, footage/CAM.mp4 (4:2:0), instead of images.",
)
@click.option(
    "--bitrate",
    type=click.FloatRange(min=0.05),
    default=3.0,
    show_default=True,
    help="--mp4: video bitrate, Mbit/s.",
)
@click.option(
    "--distance-scale",
    type=click.FloatRange(min=0.1),
    default=1.0,
    show_default=True,
    help="Cameras this much further than the framing that just fits the cloth "
    "(1.3-1.5: markers of 15-25 pixels, the whole garment in view).",
)
@click.option(
    "--palette",
    type=click.Choice(["uniform", "camera"]),
    default="uniform",
    show_default=True,
    help="Pattern colours: uniform (saturation 0.3-1) or camera (saturation 0.5-1, spread "
    "apart by farthest-point sampling; drop and sleeve).",
)
@workers_option("Processes rendering frames in parallel.", default=_scene_default("RENDER_WORKERS"))
@force_option("Write into a non-empty folder that is not a synthetic capture.")
def synth(
    scene,
    out,
    n_frames,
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
    camera,
    imperfections,
    shutter,
    mp4,
    bitrate,
    distance_scale,
    palette,
    workers,
    force,
) -> None:
    """Simulate SCENE, film it with a camera rig and write a capture with its ground truth.

    Scenes: drop (a sheet dropped on a cup), sleeve (a sleeve on a bending arm) and pants
    (pants on walking legs driven by motion capture, --bvh). Besides the capture
    (capture.toml, calibration.toml, pattern.json, footage/), writes flat/ (each camera's
    view of the flat cloth) and truth/ (pants: with skeleton.npz; see docs/formats.md).
    Prints the median visible marker's pixel count.
    """
    import time

    import numpy as np

    from clothcap.store.capture import open_capture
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
    if mp4 and jpeg is not None:
        raise ClothcapError("give --jpeg or --mp4, not both")
    shutter_s = None if shutter is None else _parse_seconds(shutter)
    parts = None
    if imperfections is not None:
        if camera != "real":
            raise ClothcapError("--imperfections is for --camera real")
        parts = _parse_imperfections(imperfections)
    check_writable(out, "--out")
    if sim_cache is not None:
        check_writable(sim_cache, "--sim-cache")
    start = time.perf_counter()
    path = make_scene(
        scene,
        out,
        n_frames=n_frames,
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
        camera=camera,
        shutter_s=shutter_s,
        video_bitrate=round(bitrate * 1e6) if mp4 else None,
        distance_scale=distance_scale,
        workers=workers,
        bvh=bvh,
        unit=unit,
        sim_cache=sim_cache,
        palette=palette,
        imperfections=parts,
    )
    cap = open_capture(path)
    with np.load(path / "truth" / "visibility.npz") as vis:
        pixels = vis["visible_pixels"]
    median = float(np.median(pixels[pixels > 0])) if (pixels > 0).any() else 0.0
    click.echo(
        f"{path}: {scene}, {cap.info.n_frames} frames x {len(cap.camera_names)} cameras, "
        f"{cap.pattern.n_markers} markers, median visible marker {median:.0f} px, "
        f"{time.perf_counter() - start:.1f} s"
    )


def _parse_seconds(text: str) -> float:
    """``1/250`` or ``0.004`` -> seconds (positive)."""
    try:
        if "/" in text:
            num, den = text.split("/")
            value = float(num) / float(den)
        else:
            value = float(text)
    except (ValueError, ZeroDivisionError):
        raise ClothcapError(f"--shutter {text!r}: expected seconds, e.g. 1/250 or 0.004") from None
    if not value > 0:
        raise ClothcapError(f"--shutter {text!r}: the exposure time must be positive")
    return value


def _parse_imperfections(text: str):
    """``light,sensor``, ``all`` or ``none`` -> RealImperfections."""
    from clothcap.synth.sensor import RealImperfections  # CLI start-up: imported when used

    names = [n.strip() for n in text.split(",") if n.strip()]
    if names == ["all"]:
        return RealImperfections()
    if names == ["none"]:
        return RealImperfections.only(())
    if not names:
        raise ClothcapError(f"--imperfections {text!r}: give a comma-separated list, all or none")
    try:
        return RealImperfections.only(names)
    except ClothcapError as exc:
        raise ClothcapError(f"--imperfections {text!r}: {exc}") from None


def _parse_size(text: str) -> tuple[int, int]:
    """``WxH`` -> (W, H) pixels, each at least 8."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ClothcapError(f"--size {text!r}: expected WxH in pixels, e.g. 640x480") from None
    if min(w, h) < 8:
        raise ClothcapError(f"--size {text!r}: images must be at least 8x8 pixels")
    return w, h
