"""Short synthetic-studio captures for the end-to-end tests, made once and cached.

A capture is simulated over the scene's whole clip (the cloth needs time to fall and fold)
but only a few late frames are rendered, by the rig the whole clip would have (so markers are
as small in the images as in the full scene). Cached under ``.cache/tests/`` keyed by its
parameters; a cache entry is reused only when ``open_capture`` accepts it.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
from pathlib import Path

from clothcap.errors import ClothcapError
from clothcap.pattern import new_pattern
from clothcap.store.capture import open_capture
from clothcap.synth import cloth
from clothcap.synth.render import RenderOptions
from clothcap.synth.scenes import SCENES
from clothcap.synth.studio import scene_rig, write_capture
from tests._cachelock import building

CACHE = Path(__file__).resolve().parent.parent / ".cache" / "tests"

#: ``CLOTHCAP_STUDIO_SEED_SHIFT=k`` shifts every studio capture's seed by k (pattern colours,
#: simulation jitter, rig, noise): the check that an end-to-end test's thresholds hold on
#: other trajectories of the chaotic cloth, not only on the one they were set on
#: (docs/reliability.md, "Thresholds over perturbed trajectories").
SEED_SHIFT = int(os.environ.get("CLOTHCAP_STUDIO_SEED_SHIFT", "0"))


def studio_capture(
    scene: str,
    frames: range,
    *,
    seed: int = 0,
    n_cameras: int | None = None,
    size: tuple[int, int] | None = None,
    tag: str = "",
) -> Path:
    """A capture of ``scene`` holding the simulated ``frames`` (absolute frame numbers).

    n_cameras, size : override the scene's rig (default: the scene's own)
    """
    seed += SEED_SHIFT
    size_key = "" if size is None else f"-{size[0]}x{size[1]}"
    key = f"{scene}-f{frames.start}-{frames.stop}-s{seed}-c{n_cameras}{size_key}-fullrig{tag}"
    key += "-" + _synth_source_key()
    root = CACHE / key
    with building(root):
        return _studio_capture(root, scene, frames, seed, n_cameras, size)


def _studio_capture(root, scene, frames, seed, n_cameras, size) -> Path:
    try:
        open_capture(root)
        return root
    except ClothcapError:
        shutil.rmtree(root, ignore_errors=True)
    spec = SCENES[scene]
    if n_cameras is not None:
        spec = dataclasses.replace(spec, n_cameras=n_cameras)
    if size is not None:
        spec = dataclasses.replace(spec, size=tuple(size))
    pattern = new_pattern(spec.template, seed=seed, marker_edge_m=spec.marker_edge_m, **spec.size_m)
    motion = getattr(cloth, spec.simulate)(pattern, n_frames=spec.n_frames, fps=spec.fps, seed=seed)
    sl = slice(frames.start, frames.stop)
    clip = dataclasses.replace(
        motion,
        vertices=motion.vertices[sl],
        obstacles=tuple(dataclasses.replace(o, vertices=o.vertices[sl]) for o in motion.obstacles),
    )
    tmp = root.with_name(root.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    write_capture(
        tmp,
        pattern,
        clip,
        scene_rig(spec, motion, seed),
        RenderOptions(),
        name=scene,
        seed=seed,
        extra={"scene": scene, "seed": seed},
        first_frame=frames.start,
        progress=False,
        workers=2,
    )
    tmp.rename(root)
    return root


def _synth_source_key() -> str:
    """A digest of the studio's source: a cached capture is remade when the simulation, the
    renderer or the scene writing changes."""
    package = Path(cloth.__file__).parent
    names = ("cloth.py", "render.py", "rig.py", "scenes.py", "studio.py")
    src = b"".join((package / n).read_bytes() for n in names if (package / n).exists())
    return hashlib.sha256(src).hexdigest()[:12]


def fresh_copy(root: Path, dest: Path) -> Path:
    """A private copy of a cached capture without stage outputs, for tests that write."""
    shutil.copytree(root, dest, ignore=shutil.ignore_patterns("detect", "correspond", "mesh"))
    return dest
