"""The benchmarks' defaults, in a module that imports nothing.

The ``bench_*`` functions and ``clothcap bench X --help`` read them here.
"""

from __future__ import annotations

__all__ = [
    "ACQUIRE_FRAMES",
    "LONG_FRAMES",
    "LONG_RENDERED",
    "LONG_TIMED_FRAMES",
    "LONG_WORKERS",
    "MESH_FRAMES",
    "RETARGET_FRAMES",
    "RETARGET_POSES",
]

#: ``bench_acquire`` and ``bench_mesh``: frames per benchmark scene.
ACQUIRE_FRAMES = 6
MESH_FRAMES = 12
#: ``bench_long``: capture length, distinct frames rendered, frames acquisition is timed on,
#: and the worker counts it is timed with.
LONG_FRAMES = 1000
LONG_RENDERED = 4
LONG_TIMED_FRAMES = 16
LONG_WORKERS = (1, 2)
#: ``bench_retarget``: frames retargeted and basis poses.
RETARGET_FRAMES = 48
RETARGET_POSES = 27
