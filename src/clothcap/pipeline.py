"""Facade: removed by the import sweep; import from the modules in ``_HOMES`` instead.

Every name the stage runners' old module had, at its new home (imported on first use, so
that ``from clothcap.pipeline import acquire_capture`` costs what importing the acquire
stage costs, not the report's and the studio's imports too).
"""

from __future__ import annotations

import importlib

#: name -> (new module, name there)
_HOMES = {
    "PlainProgress": ("clothcap.progress", "PlainProgress"),
    "progress_bar": ("clothcap.progress", "progress_bar"),
    "capture_lock": ("clothcap.store.lock", "capture_lock"),
    "remove_stale_temporaries": ("clothcap.store.lock", "remove_stale_temporaries"),
    "frame_result_path": ("clothcap.store.layout", "frame_result_path"),
    "mesh_path": ("clothcap.store.layout", "mesh_path"),
    "acquire_inputs": ("clothcap.store.fingerprints", "acquire_inputs"),
    "load_results": ("clothcap.store.results", "load_results"),
    "check_results_current": ("clothcap.store.results", "check_results_current"),
    "check_mesh_current": ("clothcap.store.results", "check_mesh_current"),
    "Measurement": ("clothcap.stages.measure", "Measurement"),
    "measure_capture": ("clothcap.stages.measure", "measure_capture"),
    "ACQUIRE_METHODS": ("clothcap.stages.acquire", "ACQUIRE_METHODS"),
    "AcquireSummary": ("clothcap.stages.acquire", "AcquireSummary"),
    "acquire_capture": ("clothcap.stages.acquire", "acquire_capture"),
    "acquire_params": ("clothcap.stages.acquire", "acquire_params"),
    "parse_frames": ("clothcap.stages.acquire", "parse_frames"),
    "_acquire_frame": ("clothcap.stages.acquire", "_acquire_frame"),
    "_job_context": ("clothcap.stages.acquire", "_job_context"),
    "MESH_MARGIN_FRAMES": ("clothcap.stages.mesh", "MESH_MARGIN_FRAMES"),
    "MESH_WINDOW_FRAMES": ("clothcap.stages.mesh", "MESH_WINDOW_FRAMES"),
    "mesh_capture": ("clothcap.stages.mesh", "mesh_capture"),
    "export_capture": ("clothcap.stages.export", "export_capture"),
    "export_flags": ("clothcap.stages.export", "export_flags"),
    "_hold_previous": ("clothcap.stages.export", "hold_previous"),
    "report_capture": ("clothcap.analysis.capture_report", "report_capture"),
    "RUN_STAGES": ("clothcap.workflow", "RUN_STAGES"),
    "run_capture": ("clothcap.workflow", "run_capture"),
    "run_demo": ("clothcap.demo", "run_demo"),
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    try:
        module, attr = _HOMES[name]
    except KeyError:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}") from None
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_HOMES))
