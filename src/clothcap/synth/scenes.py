"""Synthetic captures: a simulated garment filmed by a camera rig, with its ground truth.

``make_scene(name, out)`` simulates a scene (``clothcap.synth.cloth``), places a ring rig
around it, renders every camera at every frame and writes a capture folder that
``open_capture`` reads, plus ``flat/`` (each camera's image of the flat, unworn cloth) and
``truth/`` (marker centres, vertices, marker-id images and visibility); see docs/formats.md.
This module is the registry of scenes (``SCENES``); the writing is ``clothcap.synth.studio``.

Scenes (after the paper's table in section 6.1):

- ``drop``: a 0.6 x 0.57 m sheet of 3 cm markers (858) dropped onto a cup; 6 cameras at
  640x480; 48 frames at 24 fps.
- ``sleeve``: a 0.36 x 0.585 m tube of 2 cm markers (1224) on an arm bending at the elbow;
  10 cameras at 640x480; 48 frames at 24 fps. (Smaller markers are an option, ``--marker-edge``:
  at 1.2 cm, 3360 markers, they cover about 17 pixels at 640x480, too few to detect well.)
- ``pants``: pants of 2.7 cm markers (3096) on legs driven by motion capture, 8 cameras at
  640x480, 120 frames at 24 fps (``clothcap.synth.pants``, which ``make_scene`` hands it to).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.pattern.design import new_pattern
from clothcap.progress import progress_bar
from clothcap.synth import cloth
from clothcap.synth.defaults import (
    DEFOCUS_SIGMA_PX,
    MOTION_BLUR,
    NOISE_SIGMA,
    RENDER_WORKERS,
    SCENE_SEED,
    SUPERSAMPLE,
)
from clothcap.synth.pants import PANTS_SPEC, make_pants_scene
from clothcap.synth.render import RenderOptions
from clothcap.synth.sensor import REAL_K1_RANGE, RealCamera, RealImperfections, scene_exposure
from clothcap.synth.studio import (
    SceneSpec,
    prepare_out_dir,
    scene_rig,
    write_capture,
)

__all__ = [
    "SCENES",
    "make_scene",
]


SCENES = {
    "drop": SceneSpec(
        template="sheet",
        size_m={"width_m": 0.6, "height_m": 0.57},
        marker_edge_m=0.03,
        simulate="simulate_drop",
        n_cameras=6,
        elevations_deg=(35.0, 55.0),
    ),
    "sleeve": SceneSpec(
        template="tube",
        size_m={"circumference_m": 0.36, "length_m": 0.585},
        marker_edge_m=0.02,
        simulate="simulate_sleeve",
        n_cameras=10,
        elevations_deg=(20.0, 50.0, -5.0),
    ),
    "pants": PANTS_SPEC,
}


def make_scene(
    name: str,
    out_dir: str | Path,
    *,
    n_frames: int | None = None,
    n_cameras: int | None = None,
    size: tuple[int, int] | None = None,
    marker_edge_m: float | None = None,
    noise: float = NOISE_SIGMA,
    jpeg_quality: int | None = None,
    seed: int = SCENE_SEED,
    progress: bool = True,
    force: bool = False,
    supersample: int = SUPERSAMPLE,
    defocus_sigma_px: float = DEFOCUS_SIGMA_PX,
    motion_blur: float = MOTION_BLUR,
    workers: int = RENDER_WORKERS,
    bvh: str | Path | None = None,
    unit: float | str = "auto",
    sim_cache: str | Path | None = None,
    camera: str = "clean",
    shutter_s: float | None = None,
    video_bitrate: int | None = None,
    distance_scale: float = 1.0,
    palette: str = "uniform",
    imperfections: RealImperfections | None = None,
    render_frames: range | None = None,
) -> Path:
    """Simulate, film and write the synthetic scene ``name`` as a capture folder.

    Parameters
    ----------
    name : str
        ``drop``, ``sleeve`` or ``pants`` (``SCENES``; pants: ``pants.make_pants_scene``).
    out_dir : str or path
        Folder to write; refused when it is non-empty and not a capture unless ``force``; an
        earlier synthetic capture there is replaced.
    n_frames, n_cameras, size, marker_edge_m : optional
        Override the scene's defaults.
    noise : float
        Gaussian read-noise sigma, fraction of full scale (linear).
    jpeg_quality : int, optional
        Write footage as JPEG of this quality instead of PNG.
    seed : int
        Seed of the pattern colours, the simulation, the rig and the sensor noise.
    progress : bool
        Show progress (``clothcap.progress.progress_bar``).
    force : bool
        Write into a non-empty folder that is not a synthetic capture.
    supersample, defocus_sigma_px, motion_blur
        RenderOptions.
    workers : int
        Processes rendering frames in parallel.
    bvh, unit, sim_cache : optional
        Pants only: the motion clip and its length unit, and a folder keeping the
        simulation for reuse.
    camera : str
        ``clean`` (the kind studio) or ``real`` (``RealCamera``, ``REAL_LIGHT``: soft and
        indirect light, a Bayer sensor with per-camera gain and white balance, lens
        distortion k1 in [-0.15, -0.05], print on fabric; docs/studio.md).
    shutter_s : float, optional
        Exposure time, seconds (a real shutter: motion blur ``shutter_s * fps`` of the frame
        interval); replaces ``motion_blur``.
    video_bitrate : int, optional
        Deliver one H.264 video per camera at this many bits per second.
    distance_scale : float
        Cameras this much further away than the framing that just fits the cloth (1.3 to
        1.5: a rig framing the whole garment, markers of 15-25 pixels).
    palette : {"uniform", "camera"}
        The pattern's colours (``new_pattern``); drop and sleeve only.
    imperfections : RealImperfections, optional
        With ``camera="real"``: which of its imperfections are on (default all; the lens
        switches the rig's k1 range, the colour response the scene's exposure too).
    render_frames : range, optional
        Drop and sleeve: render only these frames (indices into the simulated clip, which
        keeps its full length and its rig), numbered as in the full clip.

    Returns
    -------
    Path
        The capture folder.

    Raises
    ------
    ClothcapError
        For an unknown scene, a motion clip or simulation cache given to a scene other than
        pants, a scene of no frames, cameras or pixels, ``workers < 1``, more markers than 16-bit
        id images hold, a marker edge or a palette other than uniform given to pants, or a
        folder that may not be written; imperfections without the real camera, render frames
        given to pants or outside the clip.

    Examples
    --------
    >>> make_scene("drop", "captures/drop", n_frames=12, progress=False)  # doctest: +SKIP
    PosixPath('captures/drop')
    """
    if name not in SCENES:
        raise ClothcapError(f"unknown scene {name!r}; choose from {sorted(SCENES)}")
    if camera not in ("clean", "real"):
        raise ClothcapError(f"unknown camera {camera!r}; choose clean or real")
    if shutter_s is not None:
        motion_blur = float(shutter_s) * SCENES[name].fps
        if not 0 <= motion_blur <= 1:
            raise ClothcapError(
                f"a shutter of {shutter_s:g} s is longer than the frame interval "
                f"(1/{SCENES[name].fps:g} s)"
            )
    if not distance_scale > 0:
        raise ClothcapError(f"the rig's distance scale must be positive, got {distance_scale}")
    real = camera == "real"
    if imperfections is not None and not real:
        raise ClothcapError("imperfections are the real camera's: give camera='real' too")
    parts = (imperfections or RealImperfections()) if real else RealImperfections.only(())
    rig_options = {"distance_scale": float(distance_scale)}
    if parts.lens:
        rig_options["k1_range"] = REAL_K1_RANGE
    options = RenderOptions(
        supersample=supersample,
        noise_sigma=noise,
        defocus_sigma_px=defocus_sigma_px,
        motion_blur=motion_blur,
        jpeg_quality=jpeg_quality,
        # The real sensor has its own noise; --defocus adds to its lens blur.
        real=RealCamera(blur_sigma_px=float(np.hypot(0.5, defocus_sigma_px))) if real else None,
        exposure=scene_exposure(seed) if parts.colour_response else 1.0,
        imperfections=parts,
    )
    if name == "pants":
        if marker_edge_m is not None:
            raise ClothcapError("the pants scene's marker edge is fixed (2.7 cm, 3096 markers)")
        if palette != "uniform":
            raise ClothcapError(
                f"palette {palette!r} is for the drop and sleeve scenes; pants are uniform"
            )
        if render_frames is not None:
            raise ClothcapError("render frames are for the drop and sleeve scenes, not pants")
        return make_pants_scene(
            out_dir,
            bvh=bvh,
            unit=unit,
            n_frames=n_frames,
            n_cameras=n_cameras,
            size=size,
            seed=seed,
            noise=noise,
            supersample=supersample,
            jpeg_quality=jpeg_quality,
            defocus_sigma_px=defocus_sigma_px,
            motion_blur=motion_blur,
            cache_dir=sim_cache,
            progress=progress,
            force=force,
            workers=workers,
            options=options if real or shutter_s is not None else None,
            rig_options=rig_options,
            video_bitrate=video_bitrate,
        )
    if bvh is not None or sim_cache is not None:
        raise ClothcapError(f"the {name} scene takes no motion clip or simulation cache")
    spec = SCENES[name]
    spec = dataclasses.replace(
        spec,
        n_frames=spec.n_frames if n_frames is None else int(n_frames),
        n_cameras=spec.n_cameras if n_cameras is None else int(n_cameras),
        size=spec.size if size is None else (int(size[0]), int(size[1])),
        marker_edge_m=spec.marker_edge_m if marker_edge_m is None else float(marker_edge_m),
    )
    if spec.n_frames < 1 or spec.n_cameras < 1 or min(spec.size) < 8:
        raise ClothcapError("a scene needs at least 1 frame, 1 camera and 8x8 pixel images")
    if int(workers) < 1:
        raise ClothcapError(f"workers must be at least 1, got {workers}")
    if render_frames is not None and (
        len(render_frames) == 0
        or render_frames.step != 1
        or render_frames.start < 0
        or render_frames.stop > spec.n_frames
    ):
        raise ClothcapError(
            f"render frames {render_frames}: need a non-empty range of step 1 within the "
            f"clip's {spec.n_frames} frames"
        )
    out = prepare_out_dir(Path(out_dir), force)

    pattern = new_pattern(
        spec.template,
        seed=seed,
        marker_edge_m=spec.marker_edge_m,
        palette=palette,
        **spec.size_m,
    )
    if pattern.n_markers >= 65535:
        raise ClothcapError(f"{pattern.n_markers} markers do not fit 16-bit id images")
    sim_bar = progress_bar(spec.n_frames, f"{name}: simulate", "frame", enabled=progress)
    try:
        motion = getattr(cloth, spec.simulate)(
            pattern, n_frames=spec.n_frames, fps=spec.fps, seed=seed, progress=sim_bar
        )
    finally:
        sim_bar.close()
    cameras = scene_rig(spec, motion, seed, **rig_options)
    first_frame = 0
    if render_frames is not None:
        first_frame = render_frames.start
        sl = slice(render_frames.start, render_frames.stop)
        motion = dataclasses.replace(
            motion,
            vertices=motion.vertices[sl],
            obstacles=tuple(
                dataclasses.replace(o, vertices=o.vertices[sl]) for o in motion.obstacles
            ),
        )
    extra = {
        "scene": name,
        "seed": int(seed),
        "template": spec.template,
        "n_markers": pattern.n_markers,
        "marker_edge_m": spec.marker_edge_m,
        "floor_z": motion.floor_z if motion.floor_z is not None else "none",
        "obstacles": [o.name for o in motion.obstacles],
    }
    write_capture(
        out,
        pattern,
        motion,
        cameras,
        options,
        name=name,
        seed=seed,
        extra=extra,
        first_frame=first_frame,
        progress=progress,
        workers=workers,
        video_bitrate=video_bitrate,
    )
    return out
