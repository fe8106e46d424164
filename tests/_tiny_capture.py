"""A tiny synthetic capture for the reliability tests: a 0.5 m sheet of 5 cm markers (228)
rippling in place, 3 cameras at 320x240, measured (pattern.json has its reference colours
and sigma). Rendered once and cached under ``.cache/tests/`` keyed by its parameters.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.pattern import new_pattern
from clothcap.stages.measure import measure_capture
from clothcap.store.capture import open_capture
from clothcap.synth.render import RenderOptions
from clothcap.synth.scenes import SCENES
from clothcap.synth.studio import scene_rig, write_capture
from tests._cachelock import building

CACHE = Path(__file__).resolve().parent.parent / ".cache" / "tests"


@dataclasses.dataclass(frozen=True)
class _Motion:
    vertices: np.ndarray
    obstacles: tuple
    fps: float
    floor_z: float | None


def ripple(rest: np.ndarray, n_frames: int) -> np.ndarray:
    """(T, V, 3) metres: the flat sheet lifted 0.3 m and rippling, a new phase each frame."""
    out = np.repeat(rest[None], n_frames, axis=0)
    t = np.arange(n_frames)[:, None]
    out[..., 2] = 0.3 + 0.05 * np.sin(rest[:, 0] * 12 + 0.3 * t) + 0.03 * np.cos(rest[:, 1] * 9)
    return out


def tiny_capture(n_frames: int = 12, *, seed: int = 0) -> Path:
    """The cached tiny capture of ``n_frames`` frames (do not write into it: copy it)."""
    with building(CACHE / f"tiny-sheet-f{n_frames}-s{seed}"):
        return _tiny_capture(n_frames, seed)


def _tiny_capture(n_frames: int, seed: int) -> Path:
    root = CACHE / f"tiny-sheet-f{n_frames}-s{seed}"
    try:
        if open_capture(root).pattern.colour_sigma is not None:
            return root
    except ClothcapError:
        pass
    shutil.rmtree(root, ignore_errors=True)
    pattern = new_pattern("sheet", seed=seed, marker_edge_m=0.05, width_m=0.5, height_m=0.5)
    motion = _Motion(ripple(pattern.garment.rest_vertices, n_frames), (), 24.0, 0.0)
    spec = dataclasses.replace(SCENES["drop"], n_cameras=3, size=(320, 240))
    tmp = root.with_name(root.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    write_capture(
        tmp,
        pattern,
        motion,
        scene_rig(spec, motion, seed),
        RenderOptions(),
        name="tiny",
        seed=seed,
        progress=False,
        workers=1,
    )
    measure_capture(open_capture(tmp))
    tmp.rename(root)
    return root


def copy_capture(root: Path, dest: Path) -> Path:
    """A private copy of a capture's inputs (no stage outputs), for tests that write."""
    outputs = ("detect", "correspond", "mesh", "export", "report.html", "timings.json", ".*")
    shutil.copytree(root, dest, ignore=shutil.ignore_patterns(*outputs))
    return dest
