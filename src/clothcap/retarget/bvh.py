"""BVH motion capture in the clothcap world: joint positions in metres, z up (paper section 6.2).

The paper drives MeshIK's hip and knee proxy points from skeletal mocap. Files are parsed and
posed with bvhio (``readAsBvh``, ``convertBvhToHierarchy``, ``loadPose``, ``PositionWorld``);
this module names the joints, converts units and axes, resamples in time and gives a
skeleton other bone lengths (``conform_bones``).

Joint names. A BVH joint's position is where its bone starts, so the anatomical hip is the
joint whose child is the knee (its bone is the femur) and the knee the one whose child is the
ankle (the tibia). The supported conventions (matched case-insensitively; the one matching the
most required joints wins):

=========  ==========  =================  ===========  =========
canonical  cmu-3dsmax  cmu-motionbuilder  cmu-asf      daz-poser
=========  ==========  =================  ===========  =========
pelvis     Hips        Hips               root         hip
hip_l      LeftHip     LeftUpLeg          lfemur       lThigh
knee_l     LeftKnee    LeftLeg            ltibia       lShin
ankle_l    LeftAnkle   LeftFoot           lfoot        lFoot
=========  ==========  =================  ===========  =========

(right side alike: Right*/r*.) In the 3ds Max conversion (CMU 131_*), ``LHipJoint`` sits at
the pelvis (zero offset) and only carries the pelvis-to-hip offset to ``LeftHip``; in the
DAZ/Poser one (CMU 10_*) ``lButtock`` plays that part for ``lThigh``. ``read_bvh`` checks the
chain (hip below pelvis, knee below hip, ankle below knee). The pelvis is the skeleton's root.

Units (``unit``: metres per file unit): a number, or ``m``, ``cm``, ``mm``, ``inch``, ``cmu``
(CMU's ASF length unit, 1/0.45 inch = 0.05644 m), or ``auto``: the unit among these that makes
the median hip-to-ankle leg length (thigh + shin, pose-independent) closest to 0.8 m in ratio.
Neighbouring units differ by at least 2.2x, so a leg of 0.54-1.19 m picks the right one:
CMU 131_* (14.2 units) gives ``cmu``, CMU 10_* (82 units) gives ``cm``.

Axes: BVH is y up; clothcap is z up: ``(x, y, z)_bvh -> (x, -z, y)`` (a rotation; the inverse of
the y-up export in clothcap.export). In the rest pose of these files the feet point +z, i.e. -y in
clothcap, with the left leg at +x.
"""

from __future__ import annotations

import dataclasses
import math
import re
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from clothcap.errors import ClothcapError

#: The joints retargeting needs, in this order at the front of ``Motion.joint_names``.
REQUIRED_JOINTS = ("pelvis", "hip_l", "knee_l", "ankle_l", "hip_r", "knee_r", "ankle_r")

#: Named units, metres per file unit.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45}

#: (3, 3): clothcap (z up) coordinates of BVH (y up) coordinates, ``p_c = CLOTHCAP_FROM_BVH @ p``.
CLOTHCAP_FROM_BVH = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

#: Hip-to-ankle length of an adult leg (metres), the target of ``unit="auto"``.
TYPICAL_LEG_M = 0.8

# canonical -> file joint name, per convention; see the module docstring.
_CONVENTIONS: dict[str, dict[str, str]] = {
    "cmu-3dsmax": {
        "pelvis": "Hips",
        "hip_l": "LeftHip",
        "knee_l": "LeftKnee",
        "ankle_l": "LeftAnkle",
        "hip_r": "RightHip",
        "knee_r": "RightKnee",
        "ankle_r": "RightAnkle",
    },
    "cmu-motionbuilder": {
        "pelvis": "Hips",
        "hip_l": "LeftUpLeg",
        "knee_l": "LeftLeg",
        "ankle_l": "LeftFoot",
        "hip_r": "RightUpLeg",
        "knee_r": "RightLeg",
        "ankle_r": "RightFoot",
    },
    "cmu-asf": {
        "pelvis": "root",
        "hip_l": "lfemur",
        "knee_l": "ltibia",
        "ankle_l": "lfoot",
        "hip_r": "rfemur",
        "knee_r": "rtibia",
        "ankle_r": "rfoot",
    },
    "daz-poser": {
        "pelvis": "hip",
        "hip_l": "lThigh",
        "knee_l": "lShin",
        "ankle_l": "lFoot",
        "hip_r": "rThigh",
        "knee_r": "rShin",
        "ankle_r": "rFoot",
    },
}

_LEGS = {"l": ("hip_l", "knee_l", "ankle_l"), "r": ("hip_r", "knee_r", "ankle_r")}


@dataclass(frozen=True)
class Motion:
    """A skeletal motion clip in the clothcap world.

    Attributes
    ----------
    joint_names : (J,) str
        ``REQUIRED_JOINTS`` first, then the file's other joints under their file names.
    positions : (T, J, 3) float, metres
        World joint positions (z up).
    root_rotation : (T, 3, 3) float
        The pelvis's orientation: a rest-pose offset ``d`` from the pelvis (clothcap axes,
        metres) is at ``positions[t, 0] + root_rotation[t] @ d``.
    fps : float, frames per second
        The clip's frame rate.
    source : str
        The file read.
    metres_per_unit : float, metres
        The unit the file was read in, metres per file unit.
    file_joint_names : (J,) str
        Each joint's name in the file (empty: same as joint_names).
    """

    joint_names: tuple[str, ...]
    positions: np.ndarray
    root_rotation: np.ndarray
    fps: float
    source: str
    metres_per_unit: float = 1.0
    file_joint_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        j = len(self.joint_names)
        if self.positions.ndim != 3 or self.positions.shape[1:] != (j, 3):
            raise ValueError(f"positions must be (T, {j}, 3), got {self.positions.shape}")
        if self.root_rotation.shape != (len(self.positions), 3, 3):
            raise ValueError(f"root_rotation must be (T, 3, 3), got {self.root_rotation.shape}")
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be positive, got {self.fps}")

    @property
    def n_frames(self) -> int:
        return len(self.positions)

    def joint(self, name: str) -> np.ndarray:
        """(T, 3) float, metres: world positions of the joint called ``name``."""
        try:
            return self.positions[:, self.joint_names.index(name)]
        except ValueError:
            raise ClothcapError(f"{self.source}: no joint {name!r} in the motion") from None


def joint_map(names: Iterable[str]) -> dict[str, str]:
    """Canonical joint -> file joint name, by the supported convention matching most joints.

    Parameters
    ----------
    names : iterable of str
        File joint names.

    Returns
    -------
    dict of str to str
        One entry per ``REQUIRED_JOINTS`` member found (case-insensitive); missing ones are
        absent.
    """
    return _best_convention([str(n) for n in names])[1]


def read_bvh(
    path: str | Path, *, unit: float | str = "auto", frames: slice | None = None
) -> Motion:
    """Read a BVH clip: world joint positions (metres, z up) and the pelvis's orientation.

    Parameters
    ----------
    path : str or Path
        The .bvh file.
    unit : float or str
        Metres per file unit, a name in ``UNITS``, or ``"auto"`` (see the module docstring).
    frames : slice or None
        Which of the file's frames to keep (positive step); None keeps all. The fps is divided
        by the step.

    Returns
    -------
    Motion
        ``REQUIRED_JOINTS`` first, then the file's other joints.

    Raises
    ------
    ClothcapError
        Naming the file if it does not parse, lacks ``REQUIRED_JOINTS`` (the message lists the
        missing ones and the names found), or its leg chains are not hip -> knee -> ankle; or
        when ``frames`` is not a slice with a positive step that selects some frames.
    """
    with warnings.catch_warnings():  # bvhio's own "import glm" warns; not ours to act on
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        import bvhio  # parser and poser; imported here to keep clothcap's start-up fast

    path = Path(path)
    scale = _unit_scale(unit)
    if frames is not None and not isinstance(frames, slice):
        raise ClothcapError(f"frames must be a slice or None, got {frames!r}")
    if frames is not None and frames.step is not None and frames.step <= 0:
        raise ClothcapError(f"frames: the step must be positive, got {frames.step}")
    n_file_frames = _check_text(path)
    keep = range(n_file_frames)[frames if frames is not None else slice(None)]
    if len(keep) == 0:
        raise ClothcapError(f"{path}: frames {frames} selects none of its {n_file_frames} frames")

    try:
        container = bvhio.readAsBvh(str(path))
    except (SyntaxError, ValueError, IndexError, TypeError, UnicodeDecodeError) as e:
        raise ClothcapError(f"{path}: not a readable BVH file: {_parse_message(e)}") from None
    layout = container.Root.layout()
    names = [j.Name for j, _, _ in layout]
    parent = {j.Name: p.Name for p, _, _ in layout for j in p.Children}
    if len(set(names)) != len(names):
        dup = sorted({n for n in names if names.count(n) > 1})
        raise ClothcapError(f"{path}: joint names used more than once: {', '.join(dup)}")
    convention, mapping = _best_convention(names)
    missing = [c for c in REQUIRED_JOINTS if c not in mapping]
    if missing:
        wanted = ", ".join(f"{c} ({_CONVENTIONS[convention][c]})" for c in missing)
        raise ClothcapError(
            f"{path}: missing joints needed for retargeting: {wanted} "
            f"[closest naming convention: {convention}]; joints found: {', '.join(names)}"
        )
    _check_chains(path, mapping, parent)

    for joint, _, _ in layout:
        joint.Keyframes = [joint.Keyframes[i] for i in keep]
    root_keys = container.Root.Keyframes
    quat_xyzw = np.array(
        [[k.Rotation.x, k.Rotation.y, k.Rotation.z, k.Rotation.w] for k in root_keys]
    )
    hierarchy = bvhio.convertBvhToHierarchy(container.Root).loadRestPose(recursive=True)
    joints = [j for j, _, _ in hierarchy.layout()]
    # bvhio poses one frame at a time (PyGLM, float32: ~1e-5 file units).
    file_positions = np.empty((len(keep), len(joints), 3))
    for f in range(len(keep)):
        hierarchy.loadPose(f)
        file_positions[f] = np.array([j.PositionWorld for j in joints])

    index = {j.Name: i for i, j in enumerate(joints)}
    if scale is None:
        scale = _auto_unit(path, file_positions, {c: index[f] for c, f in mapping.items()})
    mapped = set(mapping.values())
    others = [n for n in names if n not in mapped]
    file_order = [mapping[c] for c in REQUIRED_JOINTS] + others
    # A file joint that happens to carry a canonical name but is not mapped keeps a prefix.
    out_names = list(REQUIRED_JOINTS) + [f"bvh:{n}" if n in REQUIRED_JOINTS else n for n in others]
    positions = scale * file_positions[:, [index[n] for n in file_order]] @ CLOTHCAP_FROM_BVH.T
    r_bvh = Rotation.from_quat(quat_xyzw).as_matrix()
    root_rotation = CLOTHCAP_FROM_BVH @ r_bvh @ CLOTHCAP_FROM_BVH.T
    return Motion(
        joint_names=tuple(out_names),
        positions=positions,
        root_rotation=root_rotation,
        fps=_fps(container.FrameTime) / keep.step,
        source=str(path),
        metres_per_unit=float(scale),
        file_joint_names=tuple(file_order),
    )


def leg_segments(motion: Motion) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The leg bones as start and end points.

    Parameters
    ----------
    motion : Motion
        With ``REQUIRED_JOINTS``.

    Returns
    -------
    dict of str to ((T, 3) float, (T, 3) float), metres
        ``thigh_l``, ``shin_l``, ``thigh_r``, ``shin_r``: hip -> knee and knee -> ankle.
    """
    out = {}
    for side, (hip, knee, ankle) in _LEGS.items():
        k = motion.joint(knee)
        out[f"thigh_{side}"] = (motion.joint(hip), k)
        out[f"shin_{side}"] = (k, motion.joint(ankle))
    return out


def resample(motion: Motion, fps: float) -> Motion:
    """The motion at another frame rate, over the same time span from its first frame.

    Positions are interpolated linearly, the root rotation by slerp.

    Parameters
    ----------
    motion : Motion
        The motion, T frames.
    fps : float, frames per second
        Frame rate of the result (e.g. a capture's 24).

    Returns
    -------
    Motion
        ``floor((T - 1) * fps / motion.fps) + 1`` frames.

    Raises
    ------
    ClothcapError
        When ``fps`` is not a positive number.
    """
    fps = float(fps)
    if not (math.isfinite(fps) and fps > 0):
        raise ClothcapError(f"resample: fps must be a positive number, got {fps}")
    t = motion.n_frames
    # Source-frame coordinate of each output frame; the tolerance absorbs rounding in the ratio.
    n = int(math.floor((t - 1) * fps / motion.fps + 1e-9)) + 1
    u = np.minimum(np.arange(n) * (motion.fps / fps), t - 1)
    if t == 1:
        return dataclasses.replace(motion, fps=fps)
    i0 = np.minimum(np.floor(u).astype(int), t - 2)
    w = (u - i0)[:, None, None]
    positions = (1 - w) * motion.positions[i0] + w * motion.positions[i0 + 1]
    slerp = Slerp(np.arange(t), Rotation.from_matrix(motion.root_rotation))
    return dataclasses.replace(
        motion, positions=positions, root_rotation=slerp(u).as_matrix(), fps=fps
    )


def conform_bones(joints: np.ndarray, parents: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Joint positions with the same bone directions and the given bone lengths.

    Parameters
    ----------
    joints : (T, J, 3) float
        Metres.
    parents : (J,) int
        Each joint's parent, an earlier index; -1 for the root.
    lengths : (J,) float
        Metres, each joint's distance from its parent (the root's ignored).

    Returns
    -------
    (T, J, 3) float
        Metres; the root stays where it is. A bone of zero length keeps the clip's offset.
    """
    joints = np.asarray(joints, dtype=np.float64)
    parents = np.asarray(parents)
    lengths = np.asarray(lengths, dtype=np.float64)
    if joints.ndim != 3 or joints.shape[2] != 3 or parents.shape != (joints.shape[1],):
        raise ValueError(f"joints must be (T, J, 3) with one parent per joint, got {joints.shape}")
    if lengths.shape != parents.shape or np.any(parents >= np.arange(len(parents))):
        raise ValueError("lengths must be (J,) and every parent an earlier joint (or -1)")
    out = joints.copy()
    for j, p in enumerate(parents):
        if p < 0:
            continue
        bone = joints[:, j] - joints[:, p]
        norm = np.linalg.norm(bone, axis=1, keepdims=True)
        scale = np.where(norm > 1e-9, lengths[j] / np.maximum(norm, 1e-300), 1.0)
        out[:, j] = out[:, p] + bone * scale
    return out


def _best_convention(names: list[str]) -> tuple[str, dict[str, str]]:
    lookup = {n.lower(): n for n in names}
    best = max(  # max keeps the first of equals: table order breaks ties
        _CONVENTIONS, key=lambda c: sum(f.lower() in lookup for f in _CONVENTIONS[c].values())
    )
    conv = _CONVENTIONS[best]
    return best, {c: lookup[f.lower()] for c, f in conv.items() if f.lower() in lookup}


def _check_chains(path: Path, mapping: dict[str, str], parent: dict[str, str]) -> None:
    def below(joint: str, ancestor: str) -> bool:
        while joint in parent:
            joint = parent[joint]
            if joint == ancestor:
                return True
        return False

    for hip, knee, ankle in _LEGS.values():
        for lower, upper in ((hip, "pelvis"), (knee, hip), (ankle, knee)):
            if not below(mapping[lower], mapping[upper]):
                raise ClothcapError(
                    f"{path}: joint {mapping[lower]} ({lower}) is not below {mapping[upper]} "
                    f"({upper}) in the hierarchy; each leg must run pelvis -> hip -> knee -> ankle"
                )


def _unit_scale(unit: float | str) -> float | None:
    """Metres per file unit, or None for auto."""
    if isinstance(unit, str):
        key = unit.strip().lower()
        if key == "auto":
            return None
        if key in UNITS:
            return UNITS[key]
    try:
        scale = float(unit)
    except (TypeError, ValueError):
        scale = float("nan")
    if not (math.isfinite(scale) and scale > 0):
        raise ClothcapError(
            f"unit {unit!r}: expected metres per file unit (a positive number), "
            f"one of {', '.join(UNITS)}, or auto"
        )
    return scale


def _auto_unit(path: Path, file_positions: np.ndarray, index: dict[str, int]) -> float:
    legs = [
        np.linalg.norm(file_positions[:, index[k]] - file_positions[:, index[h]], axis=-1)
        + np.linalg.norm(file_positions[:, index[a]] - file_positions[:, index[k]], axis=-1)
        for h, k, a in _LEGS.values()
    ]
    leg = float(np.median(np.concatenate(legs)))
    scales = np.array(list(UNITS.values()))
    best = int(np.argmin(np.abs(np.log(leg * scales / TYPICAL_LEG_M))))
    leg_m = leg * scales[best]
    if not 0.5 <= leg_m <= 1.3:
        raise ClothcapError(
            f"{path}: cannot tell the length unit: the legs are {leg:.4g} file units "
            f"(hip to ankle); give the unit (metres per file unit) explicitly"
        )
    return float(scales[best])


def _fps(frame_time: float) -> float:
    """Frames per second; snapped to an integer within 1e-4 (files round the frame time)."""
    if not (math.isfinite(frame_time) and frame_time > 0):
        raise ClothcapError(f"frame time must be positive, got {frame_time}")
    fps = 1.0 / frame_time
    return float(round(fps)) if abs(fps - round(fps)) <= 1e-4 * fps else fps


_FRAMES = re.compile(r"^\s*Frames:\s*(\S+)\s*$")
_FRAME_TIME = re.compile(r"^\s*Frame\s+Time:\s*(\S+)\s*$")


def _check_text(path: Path) -> int:
    """Check the layout bvhio relies on, and every number in it; return the frame count.

    bvhio reads past the end of a file forever (its line reader loops on EOF), so a file
    truncated in the hierarchy, or with fewer frame lines than it declares, must be caught here.
    Its own line numbers skip blank lines and count keyframes from the first, so every number
    (OFFSET, Frame Time, keyframe values) is checked here too, naming its line in the file;
    NaN and infinity are refused (a pose cannot hold them).
    """
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ClothcapError(f"{path}: cannot read: {e}") from None
    # (line number in the file, text) of the non-blank lines
    lines = [(i, ln) for i, ln in enumerate(text.splitlines(), start=1) if ln.strip()]
    if not lines or lines[0][1].strip() != "HIERARCHY":
        raise ClothcapError(f"{path}: not a BVH file (does not start with HIERARCHY)")
    motion = next((k for k, (_, ln) in enumerate(lines) if ln.strip() == "MOTION"), None)
    if motion is None:
        raise ClothcapError(f"{path}: no MOTION section (truncated in the hierarchy?)")
    header = lines[1:motion]
    opened = sum(ln.split().count("{") for _, ln in header)
    closed = sum(ln.split().count("}") for _, ln in header)
    if opened != closed:
        raise ClothcapError(f"{path}: hierarchy has {opened} '{{' but {closed} '}}'")
    n_channels = 0
    for lineno, ln in header:
        tok = ln.split()
        if tok[0] == "CHANNELS":
            if len(tok) < 2 or not tok[1].isdigit():
                raise ClothcapError(f"{path}: line {lineno}: bad CHANNELS line {ln.strip()!r}")
            n_channels += int(tok[1])
        elif tok[0] == "OFFSET":
            if len(tok) != 4:
                raise ClothcapError(
                    f"{path}: line {lineno}: OFFSET needs 3 numbers, got {len(tok) - 1}"
                )
            _numbers(path, lineno, tok[1:], "OFFSET")
    m_frames = _FRAMES.match(lines[motion + 1][1]) if motion + 1 < len(lines) else None
    m_time = _FRAME_TIME.match(lines[motion + 2][1]) if motion + 2 < len(lines) else None
    if not (m_frames and m_time and m_frames[1].isdigit()):
        raise ClothcapError(f"{path}: MOTION must be followed by 'Frames: N' and 'Frame Time: S'")
    time_line = lines[motion + 2][0]
    frame_time = _numbers(path, time_line, [m_time[1]], "Frame Time")[0]
    if frame_time <= 0:
        raise ClothcapError(
            f"{path}: line {time_line}: Frame Time must be positive, got {m_time[1]}"
        )
    n_frames = int(m_frames[1])
    data = lines[motion + 3 :]
    if n_frames == 0:
        raise ClothcapError(f"{path}: the clip has no frames")
    if len(data) < n_frames:
        raise ClothcapError(f"{path}: ends after {len(data)} of its {n_frames} frames (truncated?)")
    data = data[:n_frames]
    rows = [ln.split() for _, ln in data]
    counts = np.array([len(r) for r in rows])
    bad = np.flatnonzero(counts != n_channels)
    if bad.size:
        raise ClothcapError(
            f"{path}: line {data[bad[0]][0]}: frame {bad[0]} has {counts[bad[0]]} values, the "
            f"hierarchy has {n_channels} channels"
        )
    try:  # all frames at once; the loop below only runs to find a bad value's line
        values = np.array([float(v) for r in rows for v in r]).reshape(n_frames, n_channels)
    except ValueError:
        for f, ((lineno, _), r) in enumerate(zip(data, rows, strict=True)):
            _numbers(path, lineno, r, f"frame {f}")
        raise  # not reached: some row has a non-number
    bad_rows = np.flatnonzero(~np.all(np.isfinite(values), axis=1))
    if bad_rows.size:
        f = int(bad_rows[0])
        _numbers(path, data[f][0], rows[f], f"frame {f}")
    return n_frames


def _numbers(path: Path, lineno: int, tokens: list[str], what: str) -> list[float]:
    """The tokens as finite numbers, or a ClothcapError naming the file, line and token."""
    out = []
    for k, tok in enumerate(tokens):
        try:
            v = float(tok)
        except ValueError:
            v = None
        if v is None or not math.isfinite(v):
            kind = "not a number" if v is None else "not a finite value"
            raise ClothcapError(
                f"{path}: line {lineno}: {what} value {k + 1} is {tok[:20]!r}, {kind}"
            )
        out.append(v)
    return out


def _parse_message(e: Exception) -> str:
    # bvhio's SyntaxError carries (message, (file, line number, column, text)).
    if isinstance(e, SyntaxError) and len(e.args) == 2 and isinstance(e.args[1], tuple):
        info = e.args[1]
        return f"{e.args[0]} (line {info[1]})" if len(info) > 1 else str(e.args[0])
    return f"{type(e).__name__}: {e}"
