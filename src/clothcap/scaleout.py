"""Facade: removed by the import sweep; import from clothcap.stages.scaleout instead."""

from clothcap.stages.scaleout import (
    SCHEDULER_ENV,
    dask_client,
    map_as_completed,
    run_frames,
    scheduler_address,
)

__all__ = ["SCHEDULER_ENV", "dask_client", "map_as_completed", "run_frames", "scheduler_address"]
