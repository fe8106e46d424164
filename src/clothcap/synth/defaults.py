"""The studio's defaults, in a module that imports nothing.

The renderer, ``make_scene`` and the demo take their defaults from here, and so does
``clothcap synth --help``, which then imports no renderer (nor OpenCV, Embree, ...).
"""

from __future__ import annotations

__all__ = [
    "DEFOCUS_SIGMA_PX",
    "DEMO_WORKERS",
    "MOTION_BLUR",
    "NOISE_SIGMA",
    "RENDER_WORKERS",
    "SCENE_SEED",
    "SUPERSAMPLE",
]

#: ``RenderOptions``: s x s samples per pixel, and the read noise (fraction of full scale).
SUPERSAMPLE = 2
NOISE_SIGMA = 0.003
#: ``make_scene``: its seed, the defocus blur (pixels), motion blur (fraction of a frame
#: time the shutter is open) and the processes rendering frames in parallel.
SCENE_SEED = 0
DEFOCUS_SIGMA_PX = 0.0
MOTION_BLUR = 0.0
RENDER_WORKERS = 1
#: ``run_demo``: processes rendering and acquiring.
DEMO_WORKERS = 2
