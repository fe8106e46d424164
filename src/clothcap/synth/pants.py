"""The ``pants`` studio scene: a pair of pants on legs driven by motion capture (paper 6.1).

The paper's hardest capture: 3060 markers on a pair of pants, 8 cameras at 640x480, the legs
hiding each other's inner sides (figure 8). Here the pants (``new_pattern("pants", ...)``,
about 3000 markers) are simulated with MuJoCo flex cloth on legs made of capsules (thighs,
shins, and one across the hips) posed from a CMU motion-capture clip's hip, knee and ankle
joints; the waist's top ring is attached to the pelvis and follows it rigidly.

The template's rest layout is only rough (edges near the crotch stretched up to 2x), and
MuJoCo takes the initial shape as the cloth's rest shape, so the layout is first relaxed to
the flat panels' edge lengths (``pants_rest_shape``). The simulation starts with the legs
straight below the hips of the clip's first pose, lets the cloth settle while the capsules
grow to full size, blends to the clip's first pose, and then plays the clip. The cloth rests
on a floor at z = 0 (in the clip's crouch the hems reach it), or lower where the clip kneels:
the driven body pushes with any force, so cloth caught between a knee and the floor needs
room (``floor_height``; the default clip's left knee reaches 3 mm below z = 0, and the floor
lies at -13 mm). The cloth's contacts reach 5 mm (collision radius and margin), and MuJoCo
finds a contact only at the start of a step: at the cloth's 3.8 ms step the clip's kicks
(the body's surface at up to 7.7 m/s, 29 mm a step) landed the legs around cloth that had
been out of reach, and vertices passed 10-17 mm into them (issue 14). The body's motion is
known in advance, so each frame takes as many steps as keep every point of the capsules'
surfaces within the contact margin (3 mm) of where it was a step before (``body_substeps``:
11 steps in a slow frame, 107 in the fastest kick), with contacts as stiff as
that step allows (a time constant of 4 ms instead of two 3.8 ms steps): cloth meeting a
surface at speed v sinks about 0.37 v times the time constant past where the contact
starts pushing.

By default the clip is played in place (``studio_motion``): the pelvis's horizontal travel is
removed, as on a treadmill, so that a fixed camera ring sees the garment at full resolution.
The studio (``pants_rig``, ``pants_lights``): 8 sideways cameras in two rings, at knee height
and 30 degrees up, framing 99% of the cloth's positions over the clip (markers then cover
about 40 pixels of an image, the paper's 56); six lights, three of them low fill lights.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation, Slerp

from clothcap.camera.model import CameraGroup
from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.pattern.design import Pattern, new_pattern
from clothcap.progress import Progress, advance, progress_bar
from clothcap.retarget.basis import save_skeleton
from clothcap.retarget.bvh import REQUIRED_JOINTS, Motion, conform_bones, read_bvh, resample
from clothcap.synth import cloth as cloth_module
from clothcap.synth.cloth import (
    CONTACT_MARGIN_M,
    CONTACT_TIMECONST_S,
    ClothMaterial,
    ClothMotion,
    ObstacleTrack,
    _all_vertices,
    _build,
    _capsule_mesh,
)
from clothcap.synth.cloth import _check_clip as check_clip
from clothcap.synth.render import PointLight, RenderOptions, Studio
from clothcap.synth.studio import SceneSpec, prepare_out_dir, scene_rig, write_capture

__all__ = [
    "PANTS_MARKER_EDGE_M",
    "PANTS_COVERAGE",
    "PANTS_MATERIAL",
    "PANTS_SCENE",
    "PANTS_SIZE_M",
    "PANTS_SPEC",
    "Legs",
    "MAX_SWEEP_M",
    "body_substeps",
    "default_clip",
    "floor_height",
    "leg_capsules",
    "make_pants_scene",
    "pants_lights",
    "pants_rig",
    "pants_rest_shape",
    "simulated_pants",
    "simulate_pants",
    "studio_motion",
]

#: The pants pattern's sizes (metres): about 3000 markers with ``PANTS_MARKER_EDGE_M``.
PANTS_SIZE_M = {"leg_circumference_m": 0.56, "leg_length_m": 0.7, "waist_height_m": 0.2}
PANTS_MARKER_EDGE_M = 0.027

#: Trousers slide over the legs.
PANTS_MATERIAL = ClothMaterial(friction=0.3)

#: The default clip, its start (seconds) and the environment variable naming the clip folder.
DEFAULT_CLIP = "131_01.bvh"
DEFAULT_START_S = 1.5
MOCAP_DIR_ENV = "CLOTHCAP_MOCAP_DIR"

#: Metres the driven body's surface may move in a MuJoCo step (``body_substeps``): the contact
#: margin, so that a surface reaches the cloth's collision sphere before the vertex inside it.
MAX_SWEEP_M = CONTACT_MARGIN_M

_PELVIS, _HIP_L, _KNEE_L, _ANKLE_L, _HIP_R, _KNEE_R, _ANKLE_R = range(7)


@dataclass(frozen=True)
class Legs:
    """The wearer's body as capsules, metres.

    Attributes
    ----------
    thigh_radius_m, shin_radius_m : float, metres
        Leg capsules (hip to knee, knee to ankle).
    hips_radius_m : float, metres
        The capsule from one hip joint to the other.
    waist_above_pelvis_m : float, metres
        Height of the waist's top edge above the pelvis joint.
    rgb : (3,) float
        Albedo of the skin, linear RGB.
    """

    thigh_radius_m: float = 0.05
    shin_radius_m: float = 0.042
    hips_radius_m: float = 0.065
    waist_above_pelvis_m: float = 0.0
    rgb: tuple[float, float, float] = (0.45, 0.3, 0.22)


def default_clip() -> Path:
    """The default motion clip: ``$CLOTHCAP_MOCAP_DIR/131_01.bvh``, else the shared data."""
    folder = os.environ.get(MOCAP_DIR_ENV)
    candidates = [Path(folder)] if folder else []
    candidates.append(Path(__file__).resolve().parents[4] / "shared" / "data" / "cmu-mocap")
    for c in candidates:
        if (c / DEFAULT_CLIP).exists():
            return c / DEFAULT_CLIP
    raise ClothcapError(
        f"no motion clip {DEFAULT_CLIP} in {', '.join(str(c) for c in candidates)}; "
        f"set {MOCAP_DIR_ENV} to the folder of CMU BVH clips or give the clip (--bvh)"
    )


def studio_motion(
    motion: Motion,
    n_frames: int,
    fps: float,
    *,
    start_s: float = DEFAULT_START_S,
    in_place: bool = True,
) -> Motion:
    """The part of a clip the studio films, resampled to the capture's frame rate.

    Parameters
    ----------
    motion : Motion
        The clip (``read_bvh``).
    n_frames : int
        Frames to keep from ``start_s`` on.
    fps : float, frames per second
        The capture's frame rate.
    start_s : float, seconds
        Where in the clip filming starts.
    in_place : bool
        Remove the pelvis's horizontal travel (every joint moves with it), so the pelvis stays
        above where it starts.

    Returns
    -------
    Motion
        ``n_frames`` poses.

    Raises
    ------
    ClothcapError
        When the clip does not hold ``n_frames`` frames from ``start_s`` on.
    """
    clip = resample(motion, fps)
    first = int(round(start_s * fps))
    if first < 0 or first + int(n_frames) > clip.n_frames or n_frames < 1:
        raise ClothcapError(
            f"{motion.source}: {clip.n_frames} frames at {fps:g} fps; cannot take {n_frames} "
            f"from {start_s:g} s"
        )
    sl = slice(first, first + int(n_frames))
    positions = clip.positions[sl].copy()
    if in_place:
        travel = positions[:, _PELVIS, :2] - positions[0, _PELVIS, :2]
        positions[:, :, :2] -= travel[:, None]
    return dataclasses.replace(clip, positions=positions, root_rotation=clip.root_rotation[sl])


def pants_rest_shape(garment, *, passes: tuple[float, ...] = (0.05, 0.01, 0.002)) -> np.ndarray:
    """The pants' rest layout relaxed to the flat panels' edge lengths.

    Parameters
    ----------
    garment : Garment
        The ``pants`` garment.
    passes : tuple of float
        Weights of the pull towards the previous pass's shape (in marker edges), one
        least-squares pass each; the small last one leaves edges within about 1% of flat.

    Returns
    -------
    (V, 3) float, metres
        The legs hang along -z, the waist above.
    """
    f = garment.faces
    edges = np.unique(
        np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), 1), axis=0
    )
    # Flat lengths from each marker's layout corners (every edge of a marker).
    uv = garment.face_uv
    flat = {}
    for a, b in ((0, 1), (1, 2), (2, 0)):
        key = np.sort(np.stack([f[:, a], f[:, b]], 1), axis=1)
        length = np.linalg.norm(uv[:, a] - uv[:, b], axis=1)
        flat.update(zip(map(tuple, key.tolist()), length.tolist(), strict=True))
    rest_len = np.array([flat[tuple(e)] for e in edges.tolist()])
    n, m = garment.n_vertices, len(edges)
    cols = (3 * edges[:, :, None] + np.arange(3)).reshape(m, 6)
    sparsity = sp.vstack(
        [
            sp.csr_matrix((np.ones(6 * m), (np.repeat(np.arange(m), 6), cols.ravel())), (m, 3 * n)),
            sp.eye(3 * n),
        ]
    )
    x = garment.rest_vertices.astype(np.float64).copy()
    scale = garment.marker_edge_m
    for weight in passes:
        anchor = x.copy()

        def residuals(flat_x, anchor=anchor, weight=weight):
            p = flat_x.reshape(-1, 3)
            stretch = np.linalg.norm(p[edges[:, 0]] - p[edges[:, 1]], axis=1) / rest_len - 1
            return np.concatenate([stretch, weight * (flat_x - anchor.ravel()) / scale])

        x = least_squares(
            residuals, x.ravel(), jac_sparsity=sparsity, method="trf", x_scale="jac", max_nfev=50
        ).x.reshape(-1, 3)
    return x


def floor_height(capsules: dict, material: ClothMaterial) -> float:
    """The studio floor's height: z = 0, or lower where the body comes near it.

    The body is driven: where a capsule comes closer to the floor than two rest clearances
    of the cloth (collision radius plus contact margin, above and below it), the cloth under
    it is squeezed with any force the solver takes and sinks into the floor (the default
    clip's kneeling knee, 3 mm below z = 0 at frame 43, pushed hem vertices 4-7 mm below
    the floor). The floor lies that clearance below the body's lowest point instead.

    Parameters
    ----------
    capsules : dict
        ``leg_capsules`` of every pose the body takes.
    material : ClothMaterial
        The cloth's material (its collision radius and contact margin).

    Returns
    -------
    float, metres
        The floor's z, at most 0.
    """
    lowest = min(float(np.minimum(a[:, 2], b[:, 2]).min()) - r for a, b, r in capsules.values())
    return min(0.0, lowest - 2 * (material.radius_m + CONTACT_MARGIN_M))


def leg_capsules(motion: Motion, legs: Legs = Legs()) -> dict[str, tuple]:
    """The body's capsules at every pose of ``motion``.

    Parameters
    ----------
    motion : Motion
        With ``REQUIRED_JOINTS``.
    legs : Legs
        The body's capsule radii, metres.

    Returns
    -------
    dict of str to (start, end, radius)
        ``thigh_l``, ``shin_l``, ``thigh_r``, ``shin_r`` and ``hips`` -> start (T, 3) and end
        (T, 3) float, metres, and radius, metres.
    """
    p = motion.positions
    return {
        "thigh_l": (p[:, _HIP_L], p[:, _KNEE_L], legs.thigh_radius_m),
        "shin_l": (p[:, _KNEE_L], p[:, _ANKLE_L], legs.shin_radius_m),
        "thigh_r": (p[:, _HIP_R], p[:, _KNEE_R], legs.thigh_radius_m),
        "shin_r": (p[:, _KNEE_R], p[:, _ANKLE_R], legs.shin_radius_m),
        "hips": (p[:, _HIP_L], p[:, _HIP_R], legs.hips_radius_m),
    }


def body_substeps(capsules: dict, n_sub: int, max_sweep_m: float = MAX_SWEEP_M) -> np.ndarray:
    """MuJoCo steps for each frame of the driven body's motion: at least ``n_sub``, and so many
    that no point of the capsules' surfaces moves more than ``max_sweep_m`` in a step.

    MuJoCo finds a contact only once the cloth is within its reach (collision radius plus
    contact margin) of a surface at the start of a step, and the driven body moves at any
    speed: a shin kicking at 5 m/s crosses 19 mm in a 3.8 ms step and lands around cloth
    that was out of reach (issue 14). Moving at most the contact margin a step, a surface
    meets the cloth's collision sphere before it reaches the vertex.

    Parameters
    ----------
    capsules : dict
        ``leg_capsules`` of the body's poses, one per frame (T frames).
    n_sub : int
        Fewest steps a frame (the cloth's own step).
    max_sweep_m : float
        Metres a surface point may move in a step.

    Returns
    -------
    numpy.ndarray
        (T - 1,) int, the steps from frame k to frame k + 1.

    Raises
    ------
    ClothcapError
        For ``max_sweep_m`` not positive or ``n_sub`` below 1.
    """
    if not max_sweep_m > 0 or int(n_sub) < 1:
        raise ClothcapError(f"need max_sweep_m > 0 and n_sub >= 1, got {max_sweep_m}, {n_sub}")
    sweep = np.zeros(0)
    for a, b, r in capsules.values():
        # Rigid motion moves the points of a segment at most as far as one of its ends, and
        # turns the surface about the axis by at most the turn's arc of the radius; an end
        # turning about the other travels the arc of its chord.
        length = float(np.linalg.norm(b[0] - a[0]))  # the capsule's geom (``_body_xml``)
        rot = _from_down(b - a)
        tip = a + length * rot.apply([0.0, 0.0, -1.0])
        turn = (rot[:-1].inv() * rot[1:]).magnitude()  # radians a frame
        chord = np.maximum(
            np.linalg.norm(np.diff(a, axis=0), axis=1), np.linalg.norm(np.diff(tip, axis=0), axis=1)
        )
        arc = np.where(turn > 1e-9, turn / (2 * np.sin(np.maximum(turn, 1e-9) / 2)), 1.0)
        travel = chord * arc + r * turn
        sweep = np.maximum(sweep, travel) if len(sweep) else travel
    return np.maximum(int(n_sub), np.ceil(sweep / max_sweep_m - 1e-9)).astype(np.int64)


def simulate_pants(
    pattern: Pattern,
    motion: Motion,
    n_frames: int | None = None,
    fps: float = 24.0,
    seed: int = 0,
    *,
    legs: Legs = Legs(),
    material=None,
    floor: bool = True,
    timestep: float = 0.004,
    settle_s: float = 0.5,
    blend_s: float = 0.5,
    progress: Progress | None = None,
):
    """Simulate the pants worn on legs that follow ``motion``.

    Parameters
    ----------
    pattern : Pattern
        Of the ``pants`` template.
    motion : Motion
        With ``REQUIRED_JOINTS``, at ``fps`` (``studio_motion``), world metres.
    n_frames : int, optional
        Output frames (default: all of the motion's); frame k is the clip's.
    fps : float, frames per second
        Frame rate of the motion and of the output.
    seed : int
        Seeds a 0.05 mm jitter of the initial cloth (different seeds, different folds; the same
        seed, identical output).
    legs : Legs
        The body's capsules.
    material : ClothMaterial, optional
        Default ``PANTS_MATERIAL``.
    floor : bool
        A floor plane the cloth rests on (the driven legs ignore it), at z = 0 or lower where
        the body comes near it (``floor_height``).
    timestep : float, seconds
        MuJoCo's longest step, at most ``cloth.MAX_TIMESTEP_S``; frames where the body moves
        fast take shorter ones (``body_substeps``).
    settle_s, blend_s : float, seconds
        Lead-in before frame 0: standing with straight legs while the capsules grow to full
        size, then blending to the clip's first pose.
    progress : Progress, optional
        Told of each frame simulated (``clothcap.progress``).

    Returns
    -------
    ClothMotion
        ``vertices`` (T, V, 3) metres in the pattern's vertex order, the five capsules as
        ObstacleTracks, ``floor_z`` (None without the floor).

    Raises
    ------
    ClothcapError
        For a pattern of another template, a motion without ``REQUIRED_JOINTS`` first or at
        another frame rate, ``n_frames`` outside [1, T], or a bad clip length or timestep.
    """
    import mujoco  # heavy import (the simulator), only when simulating

    garment = pattern.garment
    if garment.template != "pants":
        raise ClothcapError(f"the pants scene needs a pants pattern, got {garment.template!r}")
    if tuple(motion.joint_names[: len(REQUIRED_JOINTS)]) != REQUIRED_JOINTS:
        raise ClothcapError(f"{motion.source}: joints must start {', '.join(REQUIRED_JOINTS)}")
    if abs(motion.fps - fps) > 1e-6 * fps:
        raise ClothcapError(f"{motion.source}: at {motion.fps:g} fps, expected {fps:g}")
    n_frames = motion.n_frames if n_frames is None else int(n_frames)
    if not 1 <= n_frames <= motion.n_frames:
        raise ClothcapError(f"n_frames must be in [1, {motion.n_frames}], got {n_frames}")
    n_frames, fps, dt, n_sub = check_clip(n_frames, fps, timestep)
    material = PANTS_MATERIAL if material is None else material

    track = _lead_in(motion, n_frames, fps, settle_s, blend_s)
    n_lead = track.n_frames - n_frames
    rest, ring = _dressed_rest(garment, track, legs, seed)
    capsules = leg_capsules(track, legs)
    floor_z = floor_height(capsules, material) if floor else None
    rotations = Slerp(np.arange(track.n_frames), Rotation.from_matrix(track.root_rotation))

    def poses(u: float):
        """Driven bodies (the capsules, then the pelvis) at fractional frame u: (B, 3), (B,)."""
        starts = np.array([_lerp(a, u) for a, _, _ in capsules.values()])
        ends = np.array([_lerp(b, u) for _, b, _ in capsules.values()])
        pos = np.concatenate([starts, _lerp(track.positions[:, _PELVIS], u)[None]])
        rot = Rotation.concatenate([_from_down(ends - starts), rotations([u])])
        return pos, rot

    geoms = _body_xml(capsules, poses(0.0), ring, material, floor_z)
    model, data, used = _build(garment, rest, geoms, material, dt, pins=None, selfcollide="none")
    joints = [model.joint(name).id for name in (*capsules, "pelvis")]
    qpos_adr = model.jnt_qposadr[joints][:, None] + np.arange(7)
    dof_adr = model.jnt_dofadr[joints][:, None] + np.arange(6)
    radius = np.array([r for _, _, r in capsules.values()])
    geom_ids = [model.geom(name).id for name in capsules]
    grow_frames = max(1e-9, 0.6 * settle_s * fps)
    # Steps of each frame: the body's surface moves at most MAX_SWEEP_M a step.
    steps = body_substeps(capsules, n_sub)

    def drive(u0: float, u1: float) -> None:
        # Kinematic body: every driven body is set where the clip has it at the end of this
        # step (fractional frame u1), with the velocity that takes it there from u0, so
        # contacts see the body's motion.
        h = model.opt.timestep
        model.geom_size[geom_ids, 0] = min(1.0, 0.5 + 0.5 * u0 / grow_frames) * radius
        pos, rot = poses(u1)
        prev_pos, prev_rot = poses(u0)
        data.qpos[qpos_adr[:, :3]] = pos
        data.qpos[qpos_adr[:, 3:]] = rot.as_quat()[:, [3, 0, 1, 2]]
        data.qvel[dof_adr[:, :3]] = (pos - prev_pos) / h
        data.qvel[dof_adr[:, 3:]] = (prev_rot.inv() * rot).as_rotvec() / h  # body frame

    frames = np.empty((n_frames, model.nflexvert, 3))
    for frame in range(track.n_frames):
        if frame:
            n = int(steps[frame - 1])
            model.opt.timestep = 1.0 / (fps * n)
            # The contacts as stiff as the step allows (``cloth._build``): cloth meeting a
            # surface at speed v sinks about 0.37 v times their time constant past it.
            timeconst = max(CONTACT_TIMECONST_S, 2 * model.opt.timestep)
            model.geom_solref[:, 0] = timeconst
            model.flex_solref[:, 0] = timeconst
            for j in range(n):
                drive(frame - 1 + j / n, frame - 1 + (j + 1) / n)
                mujoco.mj_step(model, data)
        if frame < n_lead:
            continue
        # mj_step leaves positions of the step's start in data (one step behind the driven
        # legs): the frame holds the state at its time.
        mujoco.mj_fwdPosition(model, data)
        frames[frame - n_lead] = data.flexvert_xpos
        if not np.isfinite(frames[frame - n_lead]).all():
            raise ClothcapError(f"the cloth simulation diverged at frame {frame - n_lead}")
        advance(progress)
    vertices = _all_vertices(garment, rest, used, frames)
    clip = dataclasses.replace(
        track, positions=track.positions[n_lead:], root_rotation=track.root_rotation[n_lead:]
    )
    return ClothMotion(vertices, _obstacles(clip, legs), float(fps), floor_z=floor_z)


#: The studio's defaults (paper 6.1: 8 cameras at 640x480, 24 fps). The cameras stand in two
#: interleaved rings, at knee height (5 degrees above the cloth's middle) and at 30 degrees:
#: legs are upright, so low cameras see them face on (on the 120-frame studio clip, 12 frames:
#: 79% of markers in two or more views against 74% from 15 and 40 degrees).
PANTS_SCENE = dict(
    n_frames=120,
    fps=24.0,
    n_cameras=8,
    size=(640, 480),
    fov_x_deg=50.0,
    elevations_deg=(5.0, 30.0),
)
#: The pants scene in the registry's terms (``clothcap.synth.scenes.SCENES["pants"]``).
PANTS_SPEC = SceneSpec(
    template="pants",
    size_m=dict(PANTS_SIZE_M),
    marker_edge_m=PANTS_MARKER_EDGE_M,
    simulate="simulate_pants",
    n_frames=PANTS_SCENE["n_frames"],
    fps=PANTS_SCENE["fps"],
    n_cameras=PANTS_SCENE["n_cameras"],
    size=PANTS_SCENE["size"],
    fov_x_deg=PANTS_SCENE["fov_x_deg"],
    elevations_deg=PANTS_SCENE["elevations_deg"],
)


def make_pants_scene(
    out_dir: str | Path,
    *,
    bvh: str | Path | None = None,
    unit: float | str = "auto",
    start_s: float = DEFAULT_START_S,
    in_place: bool = True,
    n_frames: int | None = None,
    n_cameras: int | None = None,
    size: tuple[int, int] | None = None,
    seed: int = 0,
    noise: float | None = None,
    supersample: int | None = None,
    jpeg_quality: int | None = None,
    defocus_sigma_px: float = 0.0,
    motion_blur: float = 0.0,
    cache_dir: str | Path | None = None,
    progress: bool = True,
    force: bool = False,
    workers: int = 1,
    options: RenderOptions | None = None,
    rig_options: dict | None = None,
    video_bitrate: int | None = None,
) -> Path:
    """Simulate, film and write the pants scene as a capture folder with its ground truth.

    Like ``scenes.make_scene`` (whose writer, ``studio.write_capture``, it uses), plus
    ``truth/skeleton.npz``: the skeleton's joint positions and root orientation at every frame
    (``save_skeleton``). The cameras are mounted sideways (``pants_rig``): the standing
    subject is taller than wide; the studio has fill lights at knee height (``pants_lights``).

    Parameters
    ----------
    out_dir : str or Path
        The capture folder (an earlier synthetic capture there is replaced).
    bvh : str or Path, optional
        The motion clip (default ``default_clip()``).
    unit : float or str
        Its length unit (``read_bvh``).
    start_s : float, seconds
        Where in the clip filming starts (``studio_motion``).
    in_place : bool
        Keep the pelvis above where it starts (``studio_motion``).
    n_frames, n_cameras, size : optional
        Defaults ``PANTS_SCENE`` (120 frames, 8 cameras, 640x480).
    seed : int
        Seed of the pattern colours, the simulation, the rig and the sensor noise.
    noise, supersample, jpeg_quality, defocus_sigma_px, motion_blur : optional
        RenderOptions (defaults: the renderer's).
    cache_dir : str or Path, optional
        Reuse (or keep) the simulation there (``simulated_pants``).
    progress : bool
        Show progress bars.
    force : bool
        Write into a non-empty folder that is not a synthetic capture.
    workers : int
        Processes rendering frames in parallel.
    options : RenderOptions, optional
        The whole camera (the real one: ``scenes.make_scene``); given, it replaces noise ..
        motion_blur.
    rig_options : dict, optional
        ``pants_rig``'s ``distance_scale`` and ``k1_range``.
    video_bitrate : int, optional
        Deliver H.264 video, bits per second (``studio.write_capture``).

    Returns
    -------
    Path
        The capture folder.

    Raises
    ------
    ClothcapError
        For a scene of no frames, cameras or pixels, ``workers < 1``, a folder that may not
        be written, or an unreadable clip.
    """
    base = PANTS_SPEC
    spec = dataclasses.replace(
        base,
        n_frames=base.n_frames if n_frames is None else int(n_frames),
        n_cameras=base.n_cameras if n_cameras is None else int(n_cameras),
        size=base.size if size is None else (int(size[0]), int(size[1])),
    )
    if spec.n_frames < 1 or spec.n_cameras < 1 or min(spec.size) < 8:
        raise ClothcapError("a scene needs at least 1 frame, 1 camera and 8x8 pixel images")
    if int(workers) < 1:
        raise ClothcapError(f"workers must be at least 1, got {workers}")
    if options is None:
        options = RenderOptions()
        options = dataclasses.replace(
            options,
            noise_sigma=options.noise_sigma if noise is None else float(noise),
            supersample=options.supersample if supersample is None else int(supersample),
            jpeg_quality=jpeg_quality,
            defocus_sigma_px=float(defocus_sigma_px),
            motion_blur=float(motion_blur),
        )
    clip_path = default_clip() if bvh is None else Path(bvh)
    out = prepare_out_dir(Path(out_dir), force)
    bar = progress_bar(spec.n_frames, "pants: simulate", "frame", enabled=progress)
    try:
        pattern, cloth, motion = simulated_pants(
            cache_dir,
            n_frames=spec.n_frames,
            seed=seed,
            start_s=start_s,
            bvh=clip_path,
            unit=unit,
            in_place=in_place,
            progress=bar,
        )
    finally:
        bar.update(bar.total - bar.n)  # a cached simulation is done at once
        bar.close()
    extra = {
        "scene": "pants",
        "seed": int(seed),
        "template": "pants",
        "n_markers": pattern.n_markers,
        "marker_edge_m": spec.marker_edge_m,
        "floor_z": cloth.floor_z,
        "obstacles": [o.name for o in cloth.obstacles],
        "clip": clip_path.name,
        "clip_start_s": float(start_s),
        "in_place": bool(in_place),
    }
    points = cloth.vertices.reshape(-1, 3)
    write_capture(
        out,
        pattern,
        cloth,
        pants_rig(spec, cloth, seed, **(rig_options or {})),
        options,
        name="pants",
        seed=seed,
        extra=extra,
        studio=pants_lights((points.min(axis=0) + points.max(axis=0)) / 2),
        progress=progress,
        workers=workers,
        video_bitrate=video_bitrate,
    )
    save_skeleton(motion, out / "truth" / "skeleton.npz", np.arange(spec.n_frames))
    return out


#: The share of the cloth's vertex positions over the clip that each camera frames: a studio
#: frames the performance, not its rarest extremes (a flapping cuff, the deepest crouch).
PANTS_COVERAGE = 0.99


def pants_lights(target: np.ndarray, irradiance: float = 0.18):
    """The pants studio's six point lights, 2 m around ``target``, plus ambient light.

    Three 2 m above the floor (as ``studio.studio_lights``) and three fill lights at knee
    height (0.3 m) between them, so that neither leg leaves the other in deep shadow.

    Parameters
    ----------
    target : (3,) float, metres
        The point the lights surround.
    irradiance : float
        Linear irradiance each light gives a surface at the target facing it.

    Returns
    -------
    Studio
        The lights.

    Raises
    ------
    ClothcapError
        When ``target`` is not a finite 3D point.
    """
    target = np.asarray(target, dtype=np.float64)
    if target.shape != (3,) or not np.isfinite(target).all():
        raise ClothcapError(f"the lights' target must be a finite 3D point, got {target}")
    lights = []
    for azimuth_deg, height_m in (
        (25, 2.0),
        (145, 2.0),
        (265, 2.0),
        (85, 0.3),
        (205, 0.3),
        (325, 0.3),
    ):
        a = np.deg2rad(azimuth_deg)
        position = np.array([target[0] + 2.0 * np.cos(a), target[1] + 2.0 * np.sin(a), height_m])
        r2 = float(np.sum((position - target) ** 2))
        lights.append(PointLight(position, np.full(3, irradiance * r2)))
    return Studio(tuple(lights))


def pants_rig(
    spec,
    cloth,
    seed: int,
    fill: float = 0.95,
    coverage: float = PANTS_COVERAGE,
    **lens,
):
    """The studio's ring of cameras, each mounted sideways (rolled 90 degrees).

    Portrait cameras (the image size's sides swapped) look from ``spec.elevations_deg`` at
    the middle of the cloth's positions over the clip, each as close as it can be while
    ``coverage`` of the cloth's vertex positions (all vertices of all frames) stay within
    ``fill`` of its undistorted view; each is then turned about its optical axis into a
    camera of ``spec.size``: the same sensor and pixels, the picture turned a quarter. The
    rig's lenses have radial distortion only, which the turn leaves unchanged.

    Parameters
    ----------
    spec : SceneSpec
        The scene (camera count, size, elevations).
    cloth : ClothMotion
        The simulated cloth the cameras frame.
    seed : int
        Seed of the rig's random choices (``studio.scene_rig``).
    fill : float in (0, 1]
        Share of the view's half-width and half-height framed.
    coverage : float in (0, 1]
        Share of the vertex positions framed (1: every one).
    **lens
        ``studio.scene_rig``'s ``distance_scale`` and ``k1_range``.

    Returns
    -------
    CameraGroup
        The cameras, each of ``spec.size``.

    Raises
    ------
    ClothcapError
        When ``fill`` or ``coverage`` is outside (0, 1], or a lens has tangential distortion.
    """
    if not (0 < fill <= 1 and 0 < coverage <= 1):
        raise ClothcapError(f"fill and coverage must be in (0, 1], got {fill}, {coverage}")
    w, h = spec.size
    portrait = scene_rig(
        dataclasses.replace(spec, size=(h, w)), cloth, seed, fill, coverage, **lens
    )
    roll = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # x' = y, y' = -x
    cameras = []
    for cam in portrait:
        if np.any(np.asarray(cam.distortions)[2:4] != 0):
            raise ClothcapError("pants_rig needs lenses without tangential distortion")
        k = cam.matrix
        matrix = np.array([[k[1, 1], 0.0, k[1, 2]], [0.0, k[0, 0], h - k[0, 2]], [0, 0, 1.0]])
        rotation = Rotation.from_matrix(roll @ cam.R).as_rotvec()
        cameras.append(
            dataclasses.replace(
                cam,
                size=(w, h),
                matrix=matrix,
                rotation=rotation,
                translation=roll @ np.asarray(cam.translation, dtype=np.float64),
            )
        )
    return CameraGroup(tuple(cameras), {**(portrait.metadata or {}), "mount": "sideways"})


#: Bump when ``simulate_pants`` changes what it computes: ``simulated_pants`` caches by it.
SIMULATION_VERSION = 4


def simulated_pants(
    cache_dir: str | Path | None,
    *,
    n_frames: int = PANTS_SCENE["n_frames"],
    seed: int = 0,
    start_s: float = DEFAULT_START_S,
    bvh: str | Path | None = None,
    unit: float | str = "auto",
    in_place: bool = True,
    progress: Progress | None = None,
):
    """The studio's pants simulated on its clip (``simulate_pants``), cached in ``cache_dir``.

    The cache file holds the vertices, keyed by the parameters, ``SIMULATION_VERSION``, the
    body and material, and the source of ``clothcap.synth.cloth`` (whose helpers simulate);
    the capsules are rebuilt from the skeleton.

    Parameters
    ----------
    cache_dir : str or Path or None
        Folder of the cache; None: no cache.
    n_frames : int
        Frames simulated.
    seed : int
        Seed of the pattern colours and of the simulation.
    start_s : float, seconds
        Where in the clip filming starts (``studio_motion``).
    bvh : str or Path, optional
        The motion clip (default ``default_clip()``).
    unit : float or str
        Its length unit (``read_bvh``).
    in_place : bool
        Keep the pelvis above where it starts (``studio_motion``).
    progress : Progress, optional
        Passed to ``simulate_pants``.

    Returns
    -------
    pattern : Pattern
        The pants pattern.
    cloth : ClothMotion
        The simulated cloth.
    skeleton : Motion
        One pose per frame.
    """
    clip_path = default_clip() if bvh is None else Path(bvh)
    fps = PANTS_SCENE["fps"]
    pattern = new_pattern("pants", seed=seed, marker_edge_m=PANTS_MARKER_EDGE_M, **PANTS_SIZE_M)
    motion = studio_motion(
        read_bvh(clip_path, unit=unit), int(n_frames), fps, start_s=start_s, in_place=in_place
    )
    path = None
    if cache_dir is not None:
        params = dict(
            n_frames=int(n_frames),
            seed=int(seed),
            start_s=float(start_s),
            clip=str(clip_path),
            unit=str(unit),
            in_place=bool(in_place),
            version=SIMULATION_VERSION,
            legs=repr(Legs()),
            material=repr(PANTS_MATERIAL),
        )
        source = Path(cloth_module.__file__).read_bytes()
        key = hashlib.sha256(json.dumps(params, sort_keys=True).encode() + source).hexdigest()
        path = Path(cache_dir) / f"pants-sim-{key[:16]}.npz"
    if path is not None and path.exists():
        with np.load(path) as data:
            vertices, floor_z = data["vertices"], float(data["floor_z"])
        cloth = cloth_module.ClothMotion(vertices, _obstacles(motion, Legs()), fps, floor_z)
    else:
        cloth = simulate_pants(pattern, motion, int(n_frames), fps, seed, progress=progress)
        if path is not None:
            with atomic_path(path, suffix=".npz") as tmp:
                np.savez_compressed(tmp, vertices=cloth.vertices, floor_z=cloth.floor_z)
    return pattern, cloth, motion


# --------------------------------------------------------------------------- helpers
def _lerp(track: np.ndarray, u: float) -> np.ndarray:
    """Linear interpolation of a (T, ...) track at fractional frame u (clamped)."""
    u = float(np.clip(u, 0, len(track) - 1))
    i = min(int(np.floor(u)), len(track) - 2) if len(track) > 1 else 0
    a = u - i
    return track[i] if len(track) == 1 else (1 - a) * track[i] + a * track[i + 1]


def _lead_in(motion: Motion, n_frames: int, fps: float, settle_s: float, blend_s: float):
    """The clip with lead-in poses before it: straight legs, then a blend to its first pose.

    The root keeps the clip's first position and orientation throughout the lead-in; the
    frame before the clip's first is the lead-in's last.
    """
    first = motion.positions[0]
    parents = np.array([-1, 0, 1, 2, 0, 4, 5])
    joints = first[:7]
    lengths = np.linalg.norm(joints - joints[np.maximum(parents, 0)], axis=1)
    stance = joints.copy()
    for hip, knee, ankle in ((_HIP_L, _KNEE_L, _ANKLE_L), (_HIP_R, _KNEE_R, _ANKLE_R)):
        stance[knee] = stance[hip] - [0.0, 0.0, lengths[knee]]
        stance[ankle] = stance[knee] - [0.0, 0.0, lengths[ankle]]
    n_settle = max(1, int(round(settle_s * fps)))
    n_blend = max(1, int(round(blend_s * fps)))
    s = np.arange(1, n_blend + 1) / n_blend
    s = 3 * s**2 - 2 * s**3
    blend = (1 - s)[:, None, None] * stance + s[:, None, None] * joints
    blend = conform_bones(blend, parents, lengths)
    lead = np.concatenate([np.repeat(stance[None], n_settle, axis=0), blend[:-1]])
    # The clip's other joints (spine, arms, ...) hold their first pose.
    lead = np.concatenate([lead, np.repeat(first[None, 7:], len(lead), axis=0)], axis=1)
    positions = np.concatenate([lead, motion.positions[:n_frames]])
    rotations = np.concatenate(
        [np.repeat(motion.root_rotation[:1], len(lead), axis=0), motion.root_rotation[:n_frames]]
    )
    return dataclasses.replace(motion, positions=positions, root_rotation=rotations)


def _dressed_rest(garment, track: Motion, legs: Legs, seed: int):
    """The relaxed pants placed on the standing body; and the waist's top ring (vertex ids)."""
    rest = pants_rest_shape(garment)
    waist = garment.panel_names.index("waist")
    sel = garment.face_panel == waist
    top_v = garment.face_uv[sel][:, :, 1].max()
    corners = np.abs(garment.face_uv[sel][:, :, 1] - top_v) < 1e-9
    ring = np.unique(garment.faces[sel][corners])
    # The template's left leg lies at -x and the BVH's at +x: turn the pants half round.
    rest = rest * np.array([-1.0, -1.0, 1.0])
    heading = track.root_rotation[0] @ np.array([0.0, -1.0, 0.0])  # the pelvis's front
    yaw = np.arctan2(heading[1], heading[0]) + np.pi / 2
    c, s = np.cos(yaw), np.sin(yaw)
    rest = rest @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    p = track.positions[0]
    mid_hips = 0.5 * (p[_HIP_L] + p[_HIP_R])
    ring_centre = rest[ring].mean(axis=0)
    shift = np.array(
        [
            mid_hips[0] - ring_centre[0],
            mid_hips[1] - ring_centre[1],
            p[_PELVIS, 2] + legs.waist_above_pelvis_m - ring_centre[2],
        ]
    )
    rest = rest + shift
    jitter = np.random.default_rng(seed).normal(0.0, 5e-5, rest.shape)
    jitter[ring] = 0.0
    return rest + jitter, ring


def _fmt(values) -> str:
    return " ".join(f"{v:.9g}" for v in np.ravel(values))


def _body_xml(capsules: dict, poses0, ring: np.ndarray, material, floor_z) -> str:
    """MJCF of the driven bodies (capsules along their local -z, the pelvis), of the floor
    and of the waist ring's connection to the pelvis.

    The bodies have free joints set kinematically every step; capsules collide with the cloth
    only (contype 1, conaffinity 0, as the sleeve's arm), and so does the floor (the same
    bits: the two never collide with each other). The connections need an
    ``<equality>`` section, which ``cloth._build`` has no slot for: the worldbody is closed
    around it and reopened (MJCF merges repeated worldbody sections).
    """
    pos0, rot0 = poses0
    quat0 = rot0.as_quat()[:, [3, 0, 1, 2]]

    def frame(i: int) -> str:
        return f'pos="{_fmt(pos0[i])}" quat="{_fmt(quat0[i])}"'

    bodies = [
        f'<body name="{name}" {frame(i)} gravcomp="1"><freejoint name="{name}"/>'
        f'<geom name="{name}" type="capsule" fromto="0 0 0 0 0 {-np.linalg.norm(b[0] - a[0]):.9g}" '
        f'size="{r:.9g}" friction="{material.friction:.9g}" contype="1" conaffinity="0" '
        'density="1000"/></body>'
        for i, (name, (a, b, r)) in enumerate(capsules.items())
    ]
    bodies.append(
        f'<body name="pelvis" {frame(len(capsules))} gravcomp="1"><freejoint name="pelvis"/>'
        '<inertial pos="0 0 0" mass="5" diaginertia="0.05 0.05 0.05"/></body>'
    )
    connects = "".join(
        f'<connect body1="cloth_{i}" body2="pelvis" anchor="0 0 0" solref="0.002 1" '
        'solimp="0.999 0.9999 0.001"/>'
        for i in ring
    )
    if floor_z is not None:
        bodies.append(
            f'<geom name="floor" type="plane" pos="0 0 {floor_z:.9g}" size="5 5 0.1" '
            f'friction="{material.friction:.9g}" contype="1" conaffinity="0"/>'
        )
    return "".join(bodies) + f"</worldbody><equality>{connects}</equality><worldbody>"


def _from_down(direction: np.ndarray) -> Rotation:
    """Rotations (n) turning -z onto each of ``direction`` (n, 3) (legs point down: near
    identity, far from the 180-degree turn where the axis is undefined)."""
    d = direction / np.linalg.norm(direction, axis=1, keepdims=True)
    axis = np.cross([0.0, 0.0, -1.0], d)
    sine = np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.arctan2(sine, -d[:, 2:3])
    return Rotation.from_rotvec(axis / np.maximum(sine, 1e-12) * angle)


def _obstacles(motion: Motion, legs: Legs) -> tuple:
    """The body's capsules as ObstacleTracks, one pose per frame of ``motion``."""
    return tuple(
        ObstacleTrack(name, *_capsule_track(a, b, r), tuple(legs.rgb))
        for name, (a, b, r) in leg_capsules(motion, legs).items()
    )


def _capsule_track(start: np.ndarray, end: np.ndarray, radius: float):
    """A capsule's closed convex mesh at every frame: faces (F, 3), vertices (T, Vo, 3)."""
    length = float(np.linalg.norm(end - start, axis=1).mean())
    faces, v = _capsule_mesh(radius, length)  # axis from the origin along +x
    v = v @ np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]).T  # +x -> -z
    rot = _from_down(end - start).as_matrix()  # (T, 3, 3)
    return faces, v @ np.swapaxes(rot, 1, 2) + start[:, None]
