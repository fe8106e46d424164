"""Writing a scene's capture: the studio's lights and camera ring around a simulated garment,
the rendered footage and flat images, and the ground truth (docs/formats.md).

``write_capture`` renders a simulated motion with a camera rig and writes the capture folder
that ``open_capture`` reads, plus ``flat/`` (each camera's image of the flat, unworn cloth)
and ``truth/`` (marker centres, vertices, marker-id images and visibility). The scenes
(``clothcap.synth.scenes``, ``clothcap.synth.pants``) describe themselves as a ``SceneSpec``
and use ``scene_rig`` and ``prepare_out_dir`` from here (progress: ``clothcap.progress``).
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import shutil
import tomllib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from clothcap.camera.calibfile import save_calibration
from clothcap.camera.model import Camera, CameraGroup
from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.io.captureinfo import CaptureInfo, save_capture_info
from clothcap.pattern.design import Pattern
from clothcap.pattern.patternfile import save_pattern
from clothcap.progress import progress_bar
from clothcap.store.lock import capture_lock
from clothcap.synth.delivery import VideoWriter
from clothcap.synth.fabric import Fabric
from clothcap.synth.render import (
    PointLight,
    PrintedCloth,
    RenderOptions,
    SceneGeometry,
    Studio,
    Surface,
    marker_pixel_counts,
    printed_cloth,
    render_view,
    shutter_path_px,
    unoccluded_marker_pixels,
    view_rays,
)
from clothcap.synth.rig import ring_rig
from clothcap.synth.sensor import ColourResponse, RealImperfections, camera_colour_response

__all__ = [
    "SceneSpec",
    "flat_layout",
    "flat_views",
    "prepare_out_dir",
    "scene_rig",
    "studio_lights",
    "write_capture",
    "REAL_LIGHT",
    "SHUTTER_MAX_INSTANTS",
    "SHUTTER_STEP_PX",
]

#: The real camera's light (``Studio`` fields): the point lights become spheres of 15 cm
#: radius sampled by 2 shadow rays per pixel sample, and 64 rays per mesh vertex gather one
#: bounce of indirect light (``render._indirect_light``).
REAL_LIGHT = {"light_radius_m": 0.15, "light_samples": 2, "indirect_samples": 64}
#: A shutter is traced at enough instants that the fastest cloth point moves at most this
#: many pixels between two in any camera (a smear, not ghost copies), at least
#: supersample^2 and at most ``SHUTTER_MAX_INSTANTS``.
SHUTTER_STEP_PX = 1.5
SHUTTER_MAX_INSTANTS = 48


@dataclass(frozen=True)
class SceneSpec:
    """A scene's defaults.

    Attributes
    ----------
    template : str
        Garment template.
    size_m : dict
        The template's sizes, metres.
    marker_edge_m : float
        Metres.
    simulate : str
        Name of the simulation function (``clothcap.synth.cloth``; the pants':
        ``clothcap.synth.pants``).
    n_frames : int
    fps : float
    n_cameras : int
    size : (int, int)
        (width, height), pixels.
    fov_x_deg : float
        Degrees.
    elevations_deg : tuple of float
        Camera elevations above the target, cycled over the cameras.
    """

    template: str
    size_m: dict
    marker_edge_m: float
    simulate: str
    n_frames: int = 48
    fps: float = 24.0
    n_cameras: int = 6
    size: tuple[int, int] = (640, 480)
    fov_x_deg: float = 50.0
    elevations_deg: tuple[float, ...] = (35.0, 55.0)


def studio_lights(target: np.ndarray, irradiance: float = 0.3) -> Studio:
    """Three point lights 2 m above and 2 m around ``target``, plus ambient light.

    Parameters
    ----------
    target : (3,) float
        Metres.
    irradiance : float
        Linear irradiance each light gives a surface at the target facing it.

    Returns
    -------
    Studio
    """
    target = np.asarray(target, dtype=np.float64)
    lights = []
    for azimuth in np.deg2rad([25.0, 145.0, 265.0]):
        position = target + np.array([2.0 * np.cos(azimuth), 2.0 * np.sin(azimuth), 2.0])
        r2 = float(np.sum((position - target) ** 2))
        lights.append(PointLight(position, np.full(3, irradiance * r2)))
    return Studio(tuple(lights))


def _flat_uv(pattern: Pattern) -> np.ndarray:
    """(M, 3, 2) metres: the panels side by side in their flat layout, centred on 0."""
    g = pattern.garment
    uv = g.face_uv.copy()
    x0 = 0.0
    for p in range(len(g.panel_names)):
        sel = g.face_panel == p
        lo, hi = uv[sel, :, 0].min(), uv[sel, :, 0].max()
        uv[sel, :, 0] += x0 - lo
        x0 += hi - lo + 2 * g.marker_edge_m
    return uv - (uv.reshape(-1, 2).min(axis=0) + uv.reshape(-1, 2).max(axis=0)) / 2


def flat_layout(
    pattern: Pattern,
    camera: Camera,
    fill: float = 0.85,
    centre_uv: tuple[float, float] = (0.0, 0.0),
    distance_m: float | None = None,
) -> np.ndarray:
    """The flat, unworn cloth facing ``camera``, printed side towards it.

    Panels are laid side by side in their flat layout (``face_uv``), panel u along the
    image's x, v up the image. By default the whole layout fills ``fill`` of the view;
    ``centre_uv`` (metres, layout coordinates on the optical axis) and ``distance_m`` show a
    part of it closer up.

    Parameters
    ----------
    pattern : Pattern
    camera : Camera
    fill : float
        Share of the view the whole layout fills (without ``distance_m``).
    centre_uv : (float, float)
        Metres, the layout point on the optical axis.
    distance_m : float, optional
        The layout's distance from the camera.

    Returns
    -------
    (M, 3, 3) float
        Metres, each marker's corners in world coordinates.
    """
    uv = _flat_uv(pattern) - np.asarray(centre_uv, dtype=np.float64)
    if distance_m is None:
        w, h = camera.size
        fx, fy = camera.matrix[0, 0], camera.matrix[1, 1]
        extent = np.abs(uv.reshape(-1, 2)).max(axis=0) * 2
        distance_m = max(extent[0] * fx / (fill * w), extent[1] * fy / (fill * h))
    R = camera.R
    centre = camera.centre + distance_m * R[2]
    return centre + uv[..., :1] * R[0] - uv[..., 1:] * R[1]


def flat_views(
    pattern: Pattern, camera: Camera, min_edge_px: float = 14.0, fill: float = 0.85
) -> list[np.ndarray]:
    """The flat cloth as one camera photographs it: one view of the whole layout when its
    markers are at least ``min_edge_px`` across, else overlapping close-up tiles (as one
    photographs a large garment in parts, so markers are as large as in the footage).

    Parameters
    ----------
    pattern : Pattern
    camera : Camera
    min_edge_px : float
        The least marker size in the images, pixels.
    fill : float
        Share of the view a layout or tile fills.

    Returns
    -------
    list of (M, 3, 3) float
        Corner arrays (``flat_layout``), one per view.
    """
    whole = flat_layout(pattern, camera, fill)
    w, h = camera.size
    fx, fy = camera.matrix[0, 0], camera.matrix[1, 1]
    distance = float(camera.depth(whole.reshape(-1, 3)).mean())
    edge = pattern.garment.marker_edge_m
    if edge * fx / distance >= min_edge_px:
        return [whole]
    near = edge * fx / min_edge_px
    view = np.array([fill * w * near / fx, fill * h * near / fy])
    uv = _flat_uv(pattern).reshape(-1, 2)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    counts = np.ceil((hi - lo) / view).astype(int)
    # Tile centres spread so neighbouring tiles overlap and the outer ones reach the edges.
    axes = [
        np.linspace(lo[k] + view[k] / 2, hi[k] - view[k] / 2, counts[k])
        if counts[k] > 1
        else np.array([(lo[k] + hi[k]) / 2])
        for k in range(2)
    ]
    return [
        flat_layout(pattern, camera, centre_uv=(cu, cv), distance_m=near)
        for cv in axes[1]
        for cu in axes[0]
    ]


def scene_rig(
    spec: SceneSpec,
    motion,
    seed: int,
    fill: float = 0.9,
    coverage: float = 1.0,
    *,
    distance_scale: float = 1.0,
    k1_range: tuple[float, float] | None = None,
) -> CameraGroup:
    """The scene's ring rig, aimed at the middle of everything the clip shows.

    Cameras look from ``spec.elevations_deg`` at the centre of the cloth's bounding box over
    the whole clip, each as close as it can be while every cloth vertex of every frame stays
    within ``fill`` of its (undistorted) view.

    Parameters
    ----------
    spec : SceneSpec
    motion : ClothMotion
        ``vertices`` (T, V, 3), metres.
    seed : int
        Seed of the cameras' azimuths and lenses (``ring_rig``).
    fill : float in (0, 1]
        Share of each view's half-width and half-height framed.
    coverage : float in (0, 1]
        Share of the vertex positions (all vertices of all frames) that must fit; below 1
        the box and distances are quantiles, so rare extremes (the pants' deep squat) do
        not shrink the cloth in every frame.
    distance_scale : float
        Cameras this many times further than the fitting distance (a wider framing: markers
        cover ``1 / distance_scale**2`` of the pixels).
    k1_range : (float, float), optional
        The lenses' radial distortion k1 range (default ``ring_rig``'s).

    Returns
    -------
    CameraGroup
    """
    lens = {} if k1_range is None else {"k1_range": tuple(k1_range)}
    points = np.asarray(motion.vertices, dtype=np.float64).reshape(-1, 3)
    tail = 0.5 * (1.0 - coverage)
    lo, hi = np.quantile(points, [tail, 1.0 - tail], axis=0)
    target = (lo + hi) / 2
    elev = np.deg2rad(np.asarray(spec.elevations_deg))
    n = spec.n_cameras
    elev = elev[np.arange(n) % len(elev)]

    def rig(distance: np.ndarray) -> CameraGroup:
        return ring_rig(
            n,
            target,
            radius_m=distance * np.cos(elev),
            heights_m=target[2] + distance * np.sin(elev),
            size=spec.size,
            fov_x_deg=spec.fov_x_deg,
            seed=seed,
            **lens,
        )

    # The same seed gives the same azimuths, so the second rig only moves cameras along
    # their lines of sight to the distance that fits the points.
    first = rig(np.ones(n))
    distance = np.empty(n)
    for i, cam in enumerate(first):
        local = (points - target) @ cam.R.T  # camera axes: x right, y down, z forward
        half = np.array([cam.size[0], cam.size[1]]) / (2 * np.diag(cam.matrix)[:2]) * fill
        need = (np.abs(local[:, :2]) / half - local[:, 2:3]).max(axis=1)
        distance[i] = np.quantile(need, coverage)
    return rig(distance * distance_scale)


def prepare_out_dir(out: Path, force: bool) -> Path:
    """The folder a scene's capture is written to, made ready.

    An earlier synthetic capture there is removed with everything derived from it (under the
    capture's lock); a folder holding anything else is refused unless ``force``.

    Parameters
    ----------
    out : Path
        The capture folder.
    force : bool
        Write into a non-empty folder that is not a synthetic capture.

    Returns
    -------
    Path
        ``out``, existing.
    """
    if out.exists() and not out.is_dir():
        raise ClothcapError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()):
        toml = out / "capture.toml"
        if not toml.exists():
            if not force:
                raise ClothcapError(
                    f"{out}: folder is not empty and is not a capture; use --force to write "
                    "into it anyway"
                )
        else:
            try:
                synthetic = "synthetic" in tomllib.loads(toml.read_text(encoding="utf-8"))
            except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
                synthetic = False
            if not synthetic and not force:
                raise ClothcapError(
                    f"{out}: holds a real (non-synthetic) capture; use --force to overwrite it"
                )
            # An earlier capture being replaced: drop what this writer made and everything
            # derived from it, so no stale frame, camera, truth file or stage result
            # survives to be presented as this capture's. Not while a stage writes it.
            with capture_lock(out):
                for sub in _WRITTEN + _DERIVED:
                    path = out / sub
                    if path.is_dir() and not path.is_symlink():
                        shutil.rmtree(path)
                    elif path.exists() or path.is_symlink():
                        path.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ClothcapError(f"cannot write {out}: {exc.strerror}") from None
    return out


#: What ``write_capture`` writes besides the three capture files it overwrites.
_WRITTEN = ("footage", "truth", "flat")
#: What the pipeline stages derive from a capture (docs/formats.md).
_DERIVED = (
    "detect",
    "correspond",
    "mesh",
    "export",
    "retarget",
    "report.html",
    "timings.json",
    "evaluation.json",
)


# --------------------------------------------------------------------------- rendering
def _geometry_at(
    pattern: Pattern,
    motion,
    time: float,
    gap_fraction: float,
    fabric: Fabric | None = None,
    print_seed: int | None = None,
) -> SceneGeometry:
    """The scene at fractional frame index ``time`` (linear in between, clamped at the ends);
    ``fabric`` and ``print_seed`` as ``printed_cloth``'s."""
    n = motion.vertices.shape[0]
    t = float(np.clip(time, 0, n - 1))
    i = min(int(np.floor(t)), n - 2) if n > 1 else 0
    a = t - i if n > 1 else 0.0
    j = min(i + 1, n - 1)

    def at(track: np.ndarray) -> np.ndarray:
        return track[i] if a == 0 else (1 - a) * track[i] + a * track[j]

    cloth = printed_cloth(
        pattern,
        at(motion.vertices),
        gap_fraction=gap_fraction,
        fabric=fabric,
        print_seed=print_seed,
    )
    surfaces = tuple(
        Surface(o.name, at(o.vertices), o.faces, np.asarray(o.rgb, dtype=np.float64))
        for o in motion.obstacles
    )
    return SceneGeometry(cloth, surfaces, motion.floor_z)


@dataclass(frozen=True)
class _Job:
    """What every frame render needs (sent once to each worker process)."""

    pattern: Pattern
    motion: object
    cameras: CameraGroup
    studio: Studio
    options: RenderOptions
    seed: int
    gap_fraction: float
    fabric: Fabric | None = None
    print_seed: int | None = None
    colours: tuple[ColourResponse, ...] | None = None

    def geometry_at(self, time: float) -> SceneGeometry:
        return _geometry_at(
            self.pattern, self.motion, time, self.gap_fraction, self.fabric, self.print_seed
        )

    def colour(self, camera: int) -> ColourResponse | None:
        return None if self.colours is None else self.colours[camera]


def _shutter_instants(job: _Job, index: int) -> int:
    """How many instants frame ``index``'s shutter is traced at: supersample^2, or enough
    that the fastest cloth point moves at most ``SHUTTER_STEP_PX`` in any camera between two
    (at most ``SHUTTER_MAX_INSTANTS``)."""
    s2 = job.options.supersample**2
    vertices = np.asarray(job.motion.vertices)
    edges = index + job.options.motion_blur * (np.linspace(0, 1, s2 + 1) - 0.5)
    at = [_interpolate(vertices, t) for t in edges]
    path = max(shutter_path_px(cam, at) for cam in job.cameras)
    return int(np.clip(np.ceil(path / SHUTTER_STEP_PX), s2, SHUTTER_MAX_INSTANTS))


def _interpolate(track: np.ndarray, time: float) -> np.ndarray:
    """``track`` (T, ...) linearly interpolated at ``time`` (clamped to the track)."""
    n = track.shape[0]
    t = float(np.clip(time, 0, n - 1))
    i = min(int(np.floor(t)), n - 2) if n > 1 else 0
    a = t - i if n > 1 else 0.0
    return track[i] if a == 0 else (1 - a) * track[i] + a * track[min(i + 1, n - 1)]


def _render_frame(job: _Job, rays: list, index: int):
    """Render every camera at frame ``index``: (Render, visible pixels, expected pixels)."""
    geometry = job.geometry_at(index)
    shutter = ()
    s2 = job.options.supersample**2
    if job.options.motion_blur > 0 and s2 > 1:
        n = _shutter_instants(job, index)
        times = index + job.options.motion_blur * ((np.arange(n) + 0.5) / n - 0.5)
        shutter = tuple(job.geometry_at(t) for t in times)
    tracers: dict = {}
    out = []
    for ci, cam in enumerate(job.cameras):
        seed = int(np.random.SeedSequence([job.seed, index, ci]).generate_state(1)[0])
        r = render_view(
            cam,
            geometry,
            job.studio,
            job.options,
            seed=seed,
            rays=rays[ci],
            shutter=shutter,
            colour=job.colour(ci),
            tracers=tracers,
        )
        expected = unoccluded_marker_pixels(cam, geometry.cloth, rays[ci])
        counts = marker_pixel_counts(r.marker_ids, job.pattern.n_markers)
        out.append((r, counts, expected))
    return out


def write_capture(
    out: Path,
    pattern: Pattern,
    motion,
    cameras: CameraGroup,
    options: RenderOptions,
    *,
    name: str,
    seed: int = 0,
    extra: dict | None = None,
    studio: Studio | None = None,
    gap_fraction: float = 0.09,
    first_frame: int = 0,
    progress: bool = True,
    workers: int = 1,
    video_bitrate: int | None = None,
) -> Path:
    """Render ``motion`` with ``cameras`` and write the capture folder ``out`` with its truth.

    With the real camera (``options.real``), the studio's lights become soft and gather
    indirect light (``REAL_LIGHT``, unless ``studio`` already does), the print sits on
    fabric (``Fabric()``, the garment's printer profile seeded by ``seed``), every camera
    has its own gain and white balance (``camera_colour_response``), and the flat shots are
    taken by the same cameras (JPEG when the footage is compressed); each of the light,
    fabric and colour response only while ``options.imperfections`` has it on (the lens is
    the rig's, the exposure ``options.exposure``).

    Parameters
    ----------
    out : Path
        The capture folder (``prepare_out_dir``).
    pattern : Pattern
        The garment's pattern, written as ``pattern.json``.
    motion : ClothMotion
        ``vertices`` (T, V, 3) metres, ``obstacles``, ``fps``, ``floor_z``.
    cameras : CameraGroup
        The rig, written as ``calibration.toml``.
    options : RenderOptions
    name : str
        The capture's name.
    seed : int
        Seed of the sensor noise.
    extra : dict, optional
        More keys of the ``[synthetic]`` table of ``capture.toml``.
    studio : Studio, optional
        The lights (default ``studio_lights`` around the cloth's bounding box).
    gap_fraction : float
        White gap between printed triangles over the marker edge.
    first_frame : int
        Frame number of the motion's first frame.
    progress : bool
        Show progress (``clothcap.progress.progress_bar``).
    workers : int
        Processes rendering frames in parallel.
    video_bitrate : int, optional
        Deliver each camera's footage as one H.264 video ``footage/CAM.mp4`` of this many
        bits per second (``clothcap.synth.delivery``) instead of image files.

    Returns
    -------
    Path
        ``out``.
    """
    out = Path(out)
    vertices = np.asarray(motion.vertices, dtype=np.float64)
    if vertices.ndim != 3 or vertices.shape[1:] != (pattern.garment.n_vertices, 3):
        raise ValueError(f"motion vertices must be (T, {pattern.garment.n_vertices}, 3)")
    n_frames = vertices.shape[0]
    if studio is None:
        lo, hi = vertices.reshape(-1, 3).min(axis=0), vertices.reshape(-1, 3).max(axis=0)
        studio = studio_lights((lo + hi) / 2)
    if video_bitrate is not None and options.jpeg_quality is not None:
        raise ClothcapError("deliver the footage as JPEG images or as video, not both")
    real = options.real is not None
    parts = options.imperfections if real else RealImperfections.only(())
    if parts.light and not studio.global_illumination:
        studio = dataclasses.replace(studio, **REAL_LIGHT)
    ext = ".png" if options.jpeg_quality is None else ".jpg"
    synthetic = dict(extra or {})
    synthetic.update(
        {
            "seed": int(seed),
            "gap_fraction": float(gap_fraction),
            "supersample": int(options.supersample),
            "noise_sigma": float(options.noise_sigma),
            "full_well": float(options.full_well),
            "defocus_sigma_px": float(options.defocus_sigma_px),
            "motion_blur": float(options.motion_blur),
            "jpeg_quality": 0 if options.jpeg_quality is None else int(options.jpeg_quality),
            "lights_m": [
                np.asarray(li.position_m).round(6).tolist()
                for li in studio.lights
                if isinstance(li, PointLight)
            ],
        }
    )
    colours = None
    if parts.colour_response:
        colours = tuple(camera_colour_response(seed, ci) for ci in range(len(cameras)))
    if real:
        # What is off is not recorded, so every key describes what the images went through.
        synthetic.update({"camera": "real", "imperfections": list(parts.enabled)})
        synthetic["exposure"] = float(options.exposure)
        if parts.sensor:
            synthetic.update(
                {f"sensor_{k}": v for k, v in dataclasses.asdict(options.real).items()}
            )
        if studio.global_illumination:
            synthetic.update({k: getattr(studio, k) for k in REAL_LIGHT})
        if parts.fabric:
            synthetic.update({f"fabric_{k}": v for k, v in dataclasses.asdict(Fabric()).items()})
        if colours is not None:
            synthetic["camera_gain"] = [round(c.gain, 6) for c in colours]
            synthetic["camera_white_balance"] = [c.white_balance.round(6).tolist() for c in colours]
    if video_bitrate is not None:
        synthetic["video_bitrate"] = int(video_bitrate)
    info = CaptureInfo(
        name=name,
        fps=float(motion.fps),
        first_frame=int(first_frame),
        n_frames=n_frames,
        camera_names=tuple(cameras.names),
        footage="images" if video_bitrate is None else "video",
        extra={"synthetic": synthetic},
    )
    save_capture_info(info, out)
    save_calibration(cameras, out / "calibration.toml")
    save_pattern(pattern, out / "pattern.json")
    job = _Job(pattern, motion, cameras, studio, options, int(seed), float(gap_fraction))
    if parts.fabric:
        job = dataclasses.replace(job, fabric=Fabric(), print_seed=int(seed))
    job = dataclasses.replace(job, colours=colours)
    rays = [view_rays(c, options.supersample) for c in cameras]
    flat_jpeg = options.jpeg_quality or (85 if video_bitrate is not None else None)
    _write_flat(out, job, rays, flat_jpeg if real else None)

    n_cams, m = len(cameras), pattern.n_markers
    visible = np.zeros((n_frames, n_cams, m), dtype=np.int32)
    expected = np.zeros((n_frames, n_cams, m), dtype=np.int32)
    bar = progress_bar(n_frames, f"{name}: render", "frame", enabled=progress)
    videos = []
    if video_bitrate is not None:
        videos = [
            VideoWriter(out / "footage" / f"{c.name}.mp4", c.size, motion.fps, video_bitrate)
            for c in cameras
        ]
    try:
        for t, views in _frames(job, n_frames, workers, rays):
            frame = first_frame + t
            for ci, (r, counts, unoccluded) in enumerate(views):
                cam = cameras.names[ci]
                if videos:
                    videos[ci].write(r.image)
                else:
                    path = out / "footage" / cam / f"{frame:06d}{ext}"
                    _write_image(path, r.image, r.encoded)
                _write_png(
                    out / "truth" / "ids" / cam / f"{frame:06d}.png",
                    (r.marker_ids + 1).astype(np.uint16),
                )
                visible[t, ci] = counts
                expected[t, ci] = unoccluded
            bar.update(1)
        for v in videos:
            v.close()
        videos = []
    finally:
        for v in videos:
            v.abort()
        bar.close()

    faces = pattern.garment.faces
    _write_npz(
        out / "truth" / "markers.npz",
        marker_centres=vertices[:, faces].mean(axis=2),
        vertices=vertices,
        frames=np.arange(first_frame, first_frame + n_frames),
    )
    fraction = np.divide(visible, expected, out=np.zeros(expected.shape), where=expected > 0)
    _write_npz(
        out / "truth" / "visibility.npz",
        visible_pixels=visible,
        expected_pixels=expected,
        visible_fraction=fraction.astype(np.float32),
    )
    obstacles = {}
    for o in motion.obstacles:
        obstacles[f"{o.name}_faces"] = np.asarray(o.faces)
        obstacles[f"{o.name}_vertices"] = np.asarray(o.vertices, dtype=np.float64)
    _write_npz(out / "truth" / "obstacles.npz", **obstacles)
    return out


def _frames(job: _Job, n_frames: int, workers: int, rays: list):
    """(frame index, views) for every frame, in order, rendered by ``workers`` processes."""
    if workers <= 1:
        for t in range(n_frames):
            yield t, _render_frame(job, rays, t)
        return
    with concurrent.futures.ProcessPoolExecutor(
        max_workers=workers, initializer=_init_worker, initargs=(job,)
    ) as pool:
        yield from enumerate(pool.map(_pool_render_frame, range(n_frames)))


# A worker process's job and eye rays: set once by the pool initializer, because the rays
# are slow to compute and the same for every frame the process renders.
_WORKER: dict = {}


def _init_worker(job: _Job) -> None:
    _WORKER["job"] = job
    _WORKER["rays"] = [view_rays(c, job.options.supersample) for c in job.cameras]


def _pool_render_frame(index: int):
    return _render_frame(_WORKER["job"], _WORKER["rays"], index)


def _write_flat(out: Path, job: _Job, rays: list, jpeg_quality: int | None = None) -> None:
    """flat/CAM.png (or tiles flat/CAM/NN.png; ``.jpg`` of ``jpeg_quality``, 4:2:0, if
    given) and truth/flat.npz: each camera's views of the flat cloth facing it."""
    corners, ids, names = [], [], []
    m = job.pattern.n_markers
    for ci, cam in enumerate(job.cameras):
        views = flat_views(job.pattern, cam)
        for k, flat in enumerate(views):
            cloth: PrintedCloth = printed_cloth(
                job.pattern,
                flat.reshape(-1, 3),
                np.arange(3 * m).reshape(m, 3),
                gap_fraction=job.gap_fraction,
                fabric=job.fabric,
                print_seed=job.print_seed,
            )
            seed = int(np.random.SeedSequence([job.seed, 1 << 20, ci, k]).generate_state(1)[0])
            options = job.options
            if options.real is not None:  # a still, compressed as the footage is (or not)
                options = dataclasses.replace(options, jpeg_quality=jpeg_quality)
            r = render_view(
                cam,
                SceneGeometry(cloth),
                job.studio,
                options,
                seed=seed,
                rays=rays[ci],
                colour=job.colour(ci),
            )
            ext = ".png" if r.encoded is None or options.real is None else ".jpg"
            name = f"{cam.name}{ext}" if len(views) == 1 else f"{cam.name}/{k:02d}{ext}"
            _write_image(out / "flat" / name, r.image, r.encoded if ext == ".jpg" else None)
            corners.append(flat)
            ids.append(r.marker_ids)
            names.append(cam.name)
    _write_npz(
        out / "truth" / "flat.npz",
        corners=np.stack(corners),
        ids=np.stack(ids),
        cameras=np.array(names),
    )


def _write_image(path: Path, rgb: np.ndarray, encoded: bytes | None) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    if encoded is not None:
        with atomic_path(path) as tmp:
            tmp.write_bytes(encoded)
        return
    _write_png(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))


def _write_png(path: Path, image: np.ndarray) -> None:
    with atomic_path(path) as tmp:
        if not cv2.imwrite(str(tmp), image):
            raise ClothcapError(f"{path}: could not write image")


def _write_npz(path: Path, **arrays) -> None:
    with atomic_path(path) as tmp:
        np.savez_compressed(tmp, **arrays)
