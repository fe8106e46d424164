"""Facade: removed by the import sweep; import from clothcap.bench instead."""

from clothcap.bench.acquire import bench_acquire
from clothcap.bench.long import bench_long, long_capture
from clothcap.bench.mesh import bench_mesh
from clothcap.bench.scenes import ACQUIRE_SCENES, prepare_scene

__all__ = [
    "ACQUIRE_SCENES",
    "bench_acquire",
    "bench_long",
    "bench_mesh",
    "long_capture",
    "prepare_scene",
]
