"""Garment motion for the synthetic studio: MuJoCo flex cloth on the garment's own mesh.

The garment's triangle mesh is the flex, so every simulated triangle is exactly one marker
and the output vertices are in the pattern's vertex order. The cloth is a thin shell
(``elastic2d="both"``: membrane stretch and bending) integrated by MuJoCo's ``discrete``
integrator, which treats the stiff membrane implicitly; elasticity needs that integrator.
Thin cloth tunnels through obstacles at long steps without any warning, so the step is at
most 4 ms and frames are sub-stepped.

Scenes (world: z up, metres, floor at z = 0):

- ``simulate_drop``: the paper's cloth drop (section 6.1): a sheet starts flat and slightly
  tilted a few centimetres above a cup standing on the floor and drapes over it.
- ``simulate_sleeve``: a tube sleeve on a horizontal arm (two capsules) whose elbow bends
  through about 100 degrees; the sleeve's shoulder ring is pinned to the upper arm.

Obstacles are returned as triangle meshes per frame (each a convex part), for the renderer
and for ``penetration_depth``. Cloth vertices rest about 5 mm off surfaces: the cloth's 2 mm
collision radius plus the 3 mm contact margin that catches fast cloth a step early.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, cKDTree
from scipy.spatial.transform import Rotation

from clothcap.errors import ClothcapError
from clothcap.pattern.design import Pattern
from clothcap.progress import Progress, advance

__all__ = [
    "ClothMaterial",
    "ClothMotion",
    "ObstacleTrack",
    "edge_strain",
    "penetration_depth",
    "simulate_drop",
    "simulate_sleeve",
]

#: Longest MuJoCo step, seconds: at 1/48 s thin cloth falls through the cup without warning.
MAX_TIMESTEP_S = 0.004
#: Distance (metres) at which a cloth-obstacle contact starts pushing: the contact's spring
#: rests there, so cloth vertices rest this far plus their collision radius off surfaces.
CONTACT_MARGIN_M = 0.003
#: Time constant (seconds) of the contacts' spring, or twice the step if that is longer: the
#: stiffest MuJoCo takes (its ``refsafe`` clamps shorter ones to 2 steps).
CONTACT_TIMECONST_S = 0.004

# The drop's cup (the paper's "rag tossed onto a cup"), metres.
CUP_RADIUS_M = 0.085
CUP_HEIGHT_M = 0.14


_CUP_RGB = (0.62, 0.62, 0.66)
_ARM_RGB = (0.55, 0.34, 0.24)


@dataclass(frozen=True)
class ObstacleTrack:
    """A rigid part an obstacle is made of, as a closed convex triangle mesh per frame.

    Attributes
    ----------
    name : str
        The part's name (e.g. ``cup``, ``forearm``).
    faces : (F, 3) int
        Counter-clockwise seen from outside.
    vertices : (T, Vo, 3) float, metres
        Per output frame.
    rgb : (3,) float
        Albedo, linear RGB in [0, 1].
    """

    name: str
    faces: np.ndarray
    vertices: np.ndarray
    rgb: tuple[float, float, float]


@dataclass(frozen=True)
class ClothMotion:
    """A simulated clip.

    Attributes
    ----------
    vertices : (T, V, 3) float64, metres
        Garment vertices per output frame, in the order of ``garment.rest_vertices``.
    obstacles : tuple of ObstacleTrack
        The rigid parts the cloth collides with.
    fps : float, frames per second
        Output frame rate.
    floor_z : float or None, metres
        Height of the floor plane, None without a floor.
    """

    vertices: np.ndarray
    obstacles: tuple[ObstacleTrack, ...]
    fps: float
    floor_z: float | None


@dataclass(frozen=True)
class ClothMaterial:
    """The cloth as a MuJoCo shell.

    Attributes
    ----------
    young_pa : float, Pa
        Young's modulus; with ``thickness_m`` it sets the membrane stiffness (3000 N/m by
        default, about 1% stretch under the scenes' loads).
    thickness_m : float, metres
        Bending rigidity grows with its cube.
    poisson : float in [0, 0.5)
        Poisson's ratio.
    damping_s : float, seconds
        Rayleigh damping of the elastic forces.
    density_kg_m2 : float, kg per square metre
        Mass per area of cloth.
    friction : float
        Sliding friction against obstacles and floor.
    radius_m : float, metres
        The collision half-thickness of the cloth.
    """

    young_pa: float = 3e6
    thickness_m: float = 0.001
    poisson: float = 0.3
    damping_s: float = 0.02
    density_kg_m2: float = 0.2
    friction: float = 0.5
    radius_m: float = 0.002


#: The drop's rag: catches on the cup top and on the floor.
DROP_MATERIAL = ClothMaterial(friction=0.5)
#: A shirt sleeve slides over the arm.
SLEEVE_MATERIAL = ClothMaterial(friction=0.2)


# --------------------------------------------------------------------------- scenes
def simulate_drop(
    pattern: Pattern,
    n_frames: int = 48,
    fps: float = 24.0,
    seed: int = 0,
    *,
    timestep: float = 0.002,
    progress: Progress | None = None,
    material: ClothMaterial = DROP_MATERIAL,
) -> ClothMotion:
    """Drop a sheet onto a cup standing on the floor.

    The sheet starts flat, turned about z by a random angle, tilted by up to 6 degrees and
    shifted by up to 3 cm (all drawn from ``seed``), its lowest point 2-4 cm above the cup's
    top; it touches the cup after about two frames and drapes to the floor within about ten.

    Parameters
    ----------
    pattern : Pattern
        Of the ``sheet`` template.
    n_frames : int
        Output frames; frame 0 is the start, frame k at k / fps seconds.
    fps : float, frames per second
        Output frame rate.
    seed : int
        The same seed gives bit-identical output.
    timestep : float, seconds
        MuJoCo's step, at most ``MAX_TIMESTEP_S``.
    progress : Progress, optional
        Told of each frame simulated (``clothcap.progress``).
    material : ClothMaterial
        The cloth's material.

    Returns
    -------
    ClothMotion
        With the cup as one ObstacleTrack and ``floor_z`` 0.

    Raises
    ------
    ClothcapError
        For a pattern of another template, or a non-positive ``n_frames`` or ``fps``, or a
        timestep outside (0, ``MAX_TIMESTEP_S``].
    """
    garment = pattern.garment
    if garment.template != "sheet":
        raise ClothcapError(f"the drop scene needs a sheet pattern, got {garment.template!r}")
    n_frames, fps, dt, n_sub = _check_clip(n_frames, fps, timestep)
    rng = np.random.default_rng(seed)
    yaw = rng.uniform(0, 2 * np.pi)
    tilt_axis = rng.uniform(0, 2 * np.pi)
    tilt = np.deg2rad(rng.uniform(0, 6.0))
    offset = rng.uniform(-0.03, 0.03, 2)
    gap = rng.uniform(0.02, 0.04)
    rest = garment.rest_vertices - garment.rest_vertices.mean(axis=0)
    rotation = _rotvec(tilt * np.array([np.cos(tilt_axis), np.sin(tilt_axis), 0.0])) @ _rotz(yaw)
    start = rest @ rotation.T
    start[:, :2] += offset
    start[:, 2] += CUP_HEIGHT_M + material.radius_m + gap - start[:, 2].min()

    cup_faces, cup_vertices = _cylinder_mesh(CUP_RADIUS_M, CUP_HEIGHT_M)
    geoms = (
        '<geom name="floor" type="plane" size="5 5 0.1" friction="{f}"/>'
        '<geom name="cup" type="cylinder" size="{r:.9g} {h:.9g}" pos="0 0 {h:.9g}" '
        'friction="{f}"/>'
    ).format(f=material.friction, r=CUP_RADIUS_M, h=CUP_HEIGHT_M / 2)
    model, data, used = _build(garment, start, geoms, material, dt, pins=None, selfcollide="auto")
    frames = _run(model, data, n_frames, n_sub, progress)
    vertices = _all_vertices(garment, start, used, frames)
    cup = ObstacleTrack("cup", cup_faces, np.repeat(cup_vertices[None], n_frames, axis=0), _CUP_RGB)
    return ClothMotion(vertices=vertices, obstacles=(cup,), fps=fps, floor_z=0.0)


@dataclass(frozen=True)
class _Arm:
    """The sleeve scene's arm, sized to the sleeve (metres, radians)."""

    shoulder: np.ndarray  # (3,), the sleeve's pinned ring is centred here
    upper_length: float
    upper_radius: float
    fore_length: float
    fore_radius: float
    bend: float  # final elbow angle
    plane_tilt: float  # bending plane's turn about the arm (0: forearm rises vertically)

    @property
    def elbow(self) -> np.ndarray:
        return self.shoulder + [self.upper_length, 0.0, 0.0]

    @property
    def inner(self) -> np.ndarray:
        """Unit direction from the arm's axis to the inside of the bend."""
        return _rotx(self.plane_tilt) @ np.array([0.0, 0.0, 1.0])

    @property
    def hinge_axis(self) -> np.ndarray:
        """A positive turn about it lifts the forearm towards ``inner``."""
        return np.cross([1.0, 0.0, 0.0], self.inner)

    @property
    def hinge(self) -> np.ndarray:
        """A point on the elbow's hinge axis, 1.6 upper-arm radii inside the arm's axis.

        Off the arm, on the bend's inner side: the forearm's root swings forward, out of the
        crease, so the inner sleeve has room to fold instead of being swept into the upper
        arm (a hinge on the axis pinches it; measured peak edge stretch 7-8% with the hinge
        at 0.6 radii, 4-8% at 1 radius, 4-4.4% at 1.6 radii). The price is a gap of up to
        about 0.65 upper-arm radii between the capsules on the outside of the full bend.
        """
        return self.elbow + 1.6 * self.upper_radius * self.inner


def _arm_for(garment, seed: int) -> tuple[_Arm, float]:
    """The arm for a tube sleeve, and the sleeve's roll about its axis (radians)."""
    rng = np.random.default_rng(seed)
    radius = float(garment.panel_period_m[0]) / (2 * np.pi)
    length = float(np.ptp(garment.rest_vertices[:, 2]))
    arm = _Arm(
        shoulder=np.array([0.0, 0.0, 1.0]),
        upper_length=0.5 * length,
        upper_radius=0.6 * radius,
        fore_length=0.6 * length,
        fore_radius=0.48 * radius,
        bend=np.deg2rad(100.0 + rng.uniform(-8.0, 8.0)),
        plane_tilt=np.deg2rad(rng.uniform(-15.0, 15.0)),
    )
    return arm, rng.uniform(0, 2 * np.pi)


def simulate_sleeve(
    pattern: Pattern,
    n_frames: int = 48,
    fps: float = 24.0,
    seed: int = 0,
    *,
    timestep: float = 0.002,
    progress: Progress | None = None,
    material: ClothMaterial = SLEEVE_MATERIAL,
    settle_s: float = 0.25,
) -> ClothMotion:
    """A sleeve on a horizontal arm whose elbow bends, folding the sleeve at the elbow.

    The arm is two capsules sized to the sleeve: the upper arm (radius 0.6 of the sleeve's,
    half the sleeve long) is fixed, the forearm (radius 0.48 of the sleeve's, 0.6 of its
    length) turns about a hinge axis just off the arm on the bend's inner side (see
    ``_Arm.hinge``), driven kinematically from
    straight to 92-108 degrees between 10% and 85% of the clip, with a smooth start and
    stop. The bending plane is within 15 degrees of vertical (forearm rising). The sleeve's
    shoulder ring is pinned around the shoulder end of the upper arm; the rest of it hangs
    loose. Before frame 0 the sleeve settles on the straight arm for ``settle_s``. ``seed``
    draws the bend angle, the bending plane and the sleeve's roll about its axis.

    Parameters
    ----------
    pattern : Pattern
        Of the ``tube`` template.
    n_frames, fps, seed, timestep, progress
        As for ``simulate_drop``.
    material : ClothMaterial
        The cloth's material.
    settle_s : float, seconds
        Settling before frame 0.

    Returns
    -------
    ClothMotion
        With ``upper_arm`` and ``forearm`` ObstacleTracks, no floor.

    Raises
    ------
    ClothcapError
        For a pattern of another template, or a non-positive ``n_frames`` or ``fps``, or a
        timestep outside (0, ``MAX_TIMESTEP_S``].
    """
    import mujoco  # heavy import (the simulator), only when simulating

    garment = pattern.garment
    if garment.template != "tube":
        raise ClothcapError(f"the sleeve scene needs a tube pattern, got {garment.template!r}")
    n_frames, fps, dt, n_sub = _check_clip(n_frames, fps, timestep)
    if not 0 <= settle_s <= 5:
        raise ClothcapError(f"settle time must be in [0, 5] s, got {settle_s}")
    arm, roll = _arm_for(garment, seed)
    rest = garment.rest_vertices
    axis_z = rest[:, 2] - rest[:, 2].min()
    centred = np.stack(
        [axis_z, rest[:, 1] - rest[:, 1].mean(), -(rest[:, 0] - rest[:, 0].mean())], axis=1
    )
    start = centred @ _rotx(roll).T + arm.shoulder
    pins = np.flatnonzero(axis_z <= 1e-9)

    # The upper arm reaches a little behind the shoulder ring.
    a = arm.shoulder - [0.1 * arm.upper_length, 0, 0]
    upper_faces, upper_local = _capsule_mesh(arm.upper_radius, 1.1 * arm.upper_length)
    upper_local = upper_local + a
    below = arm.elbow - arm.hinge  # forearm axis start, from the hinge (forearm body frame)
    fore_faces, fore_local = _capsule_mesh(arm.fore_radius, arm.fore_length)
    fore_local = fore_local + below
    geoms = (
        f'<geom name="upper_arm" type="capsule" fromto="{_fmt(a)} {_fmt(arm.elbow)}" '
        f'size="{arm.upper_radius:.9g}" contype="1" conaffinity="0" '
        f'friction="{material.friction}"/>'
        f'<body name="forearm" pos="{_fmt(arm.hinge)}">'
        f'<joint name="elbow" type="hinge" axis="{_fmt(arm.hinge_axis)}" armature="10"/>'
        f'<geom name="forearm" type="capsule" fromto="{_fmt(below)} '
        f'{_fmt(below + [arm.fore_length, 0, 0])}" size="{arm.fore_radius:.9g}" '
        f'contype="1" conaffinity="0" mass="1" friction="{material.friction}"/></body>'
    )
    model, data, used = _build(garment, start, geoms, material, dt, pins=pins, selfcollide="none")
    joint = model.joint("elbow")
    qpos, qvel = int(joint.qposadr[0]), int(joint.dofadr[0])
    body = model.body("forearm").id
    duration = (n_frames - 1) / fps
    settle_steps = int(round(settle_s / dt))

    def drive(step: int) -> None:
        # Kinematic elbow: the joint's angle and speed are set before every step; its large
        # armature keeps the cloth's reaction from moving it within a step.
        t = (step - settle_steps) * dt
        data.qpos[qpos], data.qvel[qvel] = _elbow_angle(t, duration, arm.bend)

    for step in range(settle_steps):
        drive(step)
        mujoco.mj_step(model, data)
    fore_track = np.empty((n_frames,) + fore_local.shape)

    def record(frame: int) -> None:
        fore_track[frame] = fore_local @ data.xmat[body].reshape(3, 3).T + data.xpos[body]

    frames = _run(
        model, data, n_frames, n_sub, progress, drive=drive, first_step=settle_steps, record=record
    )
    vertices = _all_vertices(garment, start, used, frames)
    upper = ObstacleTrack(
        "upper_arm", upper_faces, np.repeat(upper_local[None], n_frames, axis=0), _ARM_RGB
    )
    fore = ObstacleTrack("forearm", fore_faces, fore_track, _ARM_RGB)
    return ClothMotion(vertices=vertices, obstacles=(upper, fore), fps=fps, floor_z=None)


def _elbow_angle(t: float, duration: float, bend: float) -> tuple[float, float]:
    """Elbow angle (radians) and speed (rad/s) at clip time t: a smooth ramp to ``bend``
    between 10% and 85% of the clip (zero speed at both ends)."""
    t0, t1 = 0.1 * duration, 0.85 * duration
    if t1 <= t0 or t <= t0:
        return 0.0, 0.0
    s = min((t - t0) / (t1 - t0), 1.0)
    angle = bend * (s - np.sin(2 * np.pi * s) / (2 * np.pi))
    speed = bend / (t1 - t0) * (1 - np.cos(2 * np.pi * s)) if s < 1 else 0.0
    return float(angle), float(speed)


# --------------------------------------------------------------------------- measures
def _edges(faces: np.ndarray) -> np.ndarray:
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    return np.unique(np.sort(e, axis=1), axis=0)


def edge_strain(
    rest_vertices: np.ndarray,
    faces: np.ndarray,
    vertices: np.ndarray,
    *,
    stretch_only: bool = False,
) -> np.ndarray:
    """Largest edge strain of every frame.

    Parameters
    ----------
    rest_vertices : (V, 3) float, metres
        The rest layout (edge rest lengths).
    faces : (M, 3) int
        The triangles.
    vertices : (T, V, 3) float, metres
        The frames.
    stretch_only : bool
        Only lengthening counts (``max(len / rest - 1, 0)``), as the paper's strain constraint
        bounds stretch; otherwise ``|len / rest - 1|``.

    Returns
    -------
    (T,) float, dimensionless
        The largest over the mesh's edges.
    """
    rest_vertices = np.asarray(rest_vertices, dtype=np.float64)
    faces = np.asarray(faces)
    frames = np.asarray(vertices, dtype=np.float64)
    if rest_vertices.ndim != 2 or rest_vertices.shape[1] != 3:
        raise ValueError("rest_vertices must be (V, 3)")
    if frames.ndim != 3 or frames.shape[1:] != rest_vertices.shape:
        raise ValueError(f"vertices must be (T, {len(rest_vertices)}, 3) like rest_vertices")
    if (
        faces.ndim != 2
        or faces.shape[1] != 3
        or faces.min() < 0
        or faces.max() >= len(rest_vertices)
    ):
        raise ValueError("faces must be (M, 3) indices into the vertices")
    e = _edges(faces)
    rest = np.linalg.norm(rest_vertices[e[:, 0]] - rest_vertices[e[:, 1]], axis=1)
    if np.any(rest <= 0):
        raise ValueError("rest layout has zero-length edges")
    length = np.linalg.norm(frames[:, e[:, 0]] - frames[:, e[:, 1]], axis=2)
    strain = length / rest - 1
    worst = np.maximum(strain, 0).max(axis=1) if stretch_only else np.abs(strain).max(axis=1)
    return worst


def penetration_depth(motion: ClothMotion) -> np.ndarray:
    """How deep the deepest cloth vertex is inside any obstacle or below the floor, per frame.

    Each obstacle mesh is convex (checked), so a point's depth is its distance to the
    nearest face plane when it is behind all of them.

    Parameters
    ----------
    motion : ClothMotion
        The simulated cloth and its obstacles.

    Returns
    -------
    (T,) float, metres
        0 where no vertex is inside an obstacle or below the floor.

    Raises
    ------
    ClothcapError
        When an obstacle is not convex in some frame.
    """
    vertices = np.asarray(motion.vertices, dtype=np.float64)
    if vertices.ndim != 3 or vertices.shape[2] != 3:
        raise ValueError("motion.vertices must be (T, V, 3)")
    depth = np.zeros(len(vertices))
    if motion.floor_z is not None:
        depth = np.maximum(motion.floor_z - vertices[:, :, 2].min(axis=1, initial=np.inf), 0.0)
    for obstacle in motion.obstacles:
        track = np.asarray(obstacle.vertices, dtype=np.float64)
        if track.shape[0] != len(vertices) or track.ndim != 3 or track.shape[2] != 3:
            raise ValueError(f"obstacle {obstacle.name!r}: vertices must be (T, Vo, 3)")
        for t in range(len(vertices)):
            planes = ConvexHull(track[t]).equations  # (F, 4): outward unit normal, offset
            scale = np.ptp(track[t], axis=0).max()
            on_hull = (track[t] @ planes[:, :3].T + planes[:, 3]).max(axis=1)
            if on_hull.min() < -1e-6 * scale:
                raise ClothcapError(
                    f"obstacle {obstacle.name!r} is not convex at frame {t}: "
                    "penetration depth needs convex parts"
                )
            signed = vertices[t] @ planes[:, :3].T + planes[:, 3]  # (V, F), > 0 outside
            inside = -signed.max(axis=1)
            depth[t] = max(depth[t], float(inside.max(initial=0.0)))
    return depth


# --------------------------------------------------------------------------- MuJoCo
def _check_material(material: ClothMaterial) -> None:
    m = material
    positive = (m.young_pa, m.thickness_m, m.damping_s, m.density_kg_m2, m.radius_m)
    if not (all(np.isfinite(positive)) and min(positive) > 0 and 0 <= m.poisson < 0.5):
        raise ClothcapError(f"bad cloth material {material}: moduli, sizes must be positive")
    if not np.isfinite(m.friction) or m.friction < 0:
        raise ClothcapError(f"cloth friction must be non-negative, got {m.friction}")


def _check_clip(n_frames: int, fps: float, timestep: float) -> tuple[int, float, float, int]:
    """Validated (n_frames, fps, step seconds, steps per frame): the step divides a frame."""
    if int(n_frames) != n_frames or n_frames < 1:
        raise ClothcapError(f"n_frames must be a positive integer, got {n_frames}")
    if not np.isfinite(fps) or fps <= 0:
        raise ClothcapError(f"fps must be positive, got {fps}")
    if not 0 < timestep <= MAX_TIMESTEP_S:
        raise ClothcapError(
            f"timestep must be in (0, {MAX_TIMESTEP_S}] s (cloth tunnels through obstacles at "
            f"longer steps), got {timestep}"
        )
    n_sub = max(1, int(np.ceil(1.0 / (fps * timestep) - 1e-9)))
    return int(n_frames), float(fps), 1.0 / (fps * n_sub), n_sub


def _fmt(values) -> str:
    return " ".join(f"{v:.9g}" for v in np.ravel(values))


def _build(garment, start, geoms: str, material: ClothMaterial, dt: float, pins, selfcollide: str):
    """MuJoCo model and data of the flex cloth at ``start`` (V, 3) among ``geoms``.

    Vertices that no face uses are left out of the flex (MuJoCo drops them); returns the
    used vertex ids, whose order the flex keeps.
    """
    import mujoco  # heavy import (the simulator), only when simulating

    _check_material(material)
    used = np.unique(garment.faces)
    remap = np.full(garment.n_vertices, -1)
    remap[used] = np.arange(len(used))
    d1 = garment.face_uv[:, 1] - garment.face_uv[:, 0]
    d2 = garment.face_uv[:, 2] - garment.face_uv[:, 0]
    area = 0.5 * np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]).sum()  # m^2, flat panels
    pin_xml = f'<pin id="{_fmt(remap[pins])}"/>' if pins is not None and len(pins) else ""
    m = material
    # MuJoCo takes the larger friction of a contacting pair: geoms carry the material's too.
    # It averages the pair's solref (and solimp): with the geoms' default solref (0.02 s) the
    # cloth's contacts were 3 times slower than the cloth's own and let the legs push cloth
    # 11 mm into them. Every geom has the cloth's contact parameters, so the pair has them.
    solref = f"{max(CONTACT_TIMECONST_S, 2 * dt):.9g} 1"
    xml = f"""
<mujoco>
  <option timestep="{dt:.12g}" integrator="discrete" solver="CG" tolerance="1e-5"
          iterations="100"/>
  <default><geom solref="{solref}"/></default>
  <worldbody>
    {geoms}
    <flexcomp name="cloth" type="direct" dim="2" radius="{m.radius_m:.9g}"
              mass="{m.density_kg_m2 * area:.9g}" point="{_fmt(start[used])}"
              element="{" ".join(map(str, remap[garment.faces].ravel()))}">
      <contact condim="3" friction="{m.friction:.9g}" solref="{solref}"
               margin="{CONTACT_MARGIN_M:.9g}" selfcollide="{selfcollide}"/>
      <elasticity young="{m.young_pa:.9g}" poisson="{m.poisson:.9g}"
                  thickness="{m.thickness_m:.9g}" damping="{m.damping_s:.9g}" elastic2d="both"/>
      {pin_xml}
    </flexcomp>
  </worldbody>
</mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    if not np.allclose(data.flexvert_xpos, start[used], atol=1e-7):
        raise RuntimeError("MuJoCo reordered the flex vertices")
    return model, data, used


def _run(
    model,
    data,
    n_frames: int,
    n_sub: int,
    progress: Progress | None,
    drive=None,
    first_step=0,
    record=None,
):
    """Step the model; flex vertices (T, n_used, 3) at each frame (frame 0: the start).

    ``drive(step)`` runs before every step. A frame holds the state at its time: ``mj_step``
    leaves positions of the step's start in ``data``, one step behind ``qpos`` (and behind
    driven obstacles: 11 mm behind a leg at 3 m/s), so they are recomputed first.
    """
    import mujoco  # heavy import (the simulator), only when simulating

    out = np.empty((n_frames, model.nflexvert, 3))
    step = first_step
    for frame in range(n_frames):
        if frame:
            for _ in range(n_sub):
                if drive is not None:
                    drive(step)
                mujoco.mj_step(model, data)
                step += 1
            mujoco.mj_fwdPosition(model, data)
        out[frame] = data.flexvert_xpos
        if not np.isfinite(out[frame]).all():
            raise ClothcapError(f"the cloth simulation diverged at frame {frame}")
        if record is not None:
            record(frame)
        advance(progress)
    return out


def _all_vertices(garment, start: np.ndarray, used: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """(T, V, 3) with every garment vertex: a vertex no face uses (not in the flex) keeps its
    offset from the nearest used vertex, so the array follows the pattern's vertex order."""
    out = np.empty((len(frames), garment.n_vertices, 3))
    out[:, used] = frames
    unused = np.setdiff1d(np.arange(garment.n_vertices), used)
    if len(unused):
        _, near = cKDTree(start[used]).query(start[unused])
        out[:, unused] = frames[:, near] + (start[unused] - start[used][near])
    return out


# --------------------------------------------------------------------------- geometry
def _rotx(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rotz(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def _rotvec(v: np.ndarray) -> np.ndarray:
    return Rotation.from_rotvec(v).as_matrix()


def _cylinder_mesh(radius: float, height: float) -> tuple[np.ndarray, np.ndarray]:
    """A closed cylinder standing on z = 0 (trimesh): faces (F, 3), vertices (Vo, 3)."""
    import trimesh  # heavy import (about 1 s), only for the obstacles' meshes

    mesh = trimesh.creation.cylinder(radius=radius, height=height, sections=64)
    return np.asarray(mesh.faces, dtype=np.int64), np.asarray(mesh.vertices) + [0, 0, height / 2]


def _capsule_mesh(radius: float, length: float) -> tuple[np.ndarray, np.ndarray]:
    """A capsule whose axis runs from the origin along +x for ``length`` (trimesh)."""
    import trimesh  # heavy import (about 1 s), only for the obstacles' meshes

    mesh = trimesh.creation.capsule(height=length, radius=radius, count=[32, 16])
    v = np.asarray(mesh.vertices)  # axis along z, centred
    return np.asarray(mesh.faces, dtype=np.int64), np.stack(
        [v[:, 2] + length / 2, v[:, 1], -v[:, 0]], axis=1
    )
