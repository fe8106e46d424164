"""Facade: removed by the import sweep; import from clothcap.stages, clothcap.store,
clothcap.progress, clothcap.workflow, clothcap.analysis.capture_report and
clothcap.synth.demo instead.

Where each name lives now:

    progress_bar, PlainProgress                     clothcap.progress
    capture_lock, remove_stale_temporaries          clothcap.store.lock
    frame_result_path, mesh_path                    clothcap.store.layout
    acquire_inputs                                  clothcap.store.fingerprints
    load_results, check_results_current,
    check_mesh_current                              clothcap.store.results
    Measurement, measure_capture                    clothcap.stages.measure
    AcquireSummary, ACQUIRE_METHODS, acquire_params,
    acquire_capture, parse_frames                   clothcap.stages.acquire
    MESH_WINDOW_FRAMES, MESH_MARGIN_FRAMES,
    mesh_capture                                    clothcap.stages.mesh
    export_capture, export_flags                    clothcap.stages.export
    report_capture                                  clothcap.analysis.capture_report
    RUN_STAGES, run_capture                         clothcap.workflow
    run_demo                                        clothcap.synth.demo
"""

from clothcap.analysis.capture_report import report_capture
from clothcap.progress import PlainProgress, progress_bar
from clothcap.stages.acquire import (
    ACQUIRE_METHODS,
    AcquireSummary,
    _acquire_frame,
    _job_context,
    acquire_capture,
    acquire_params,
    parse_frames,
)
from clothcap.stages.export import export_capture, export_flags
from clothcap.stages.export import hold_previous as _hold_previous
from clothcap.stages.measure import Measurement, measure_capture
from clothcap.stages.mesh import MESH_MARGIN_FRAMES, MESH_WINDOW_FRAMES, mesh_capture
from clothcap.store.fingerprints import acquire_inputs
from clothcap.store.layout import frame_result_path, mesh_path
from clothcap.store.lock import capture_lock, remove_stale_temporaries
from clothcap.store.results import check_mesh_current, check_results_current, load_results
from clothcap.synth.demo import run_demo
from clothcap.workflow import RUN_STAGES, run_capture

__all__ = [
    "ACQUIRE_METHODS",
    "MESH_MARGIN_FRAMES",
    "MESH_WINDOW_FRAMES",
    "RUN_STAGES",
    "AcquireSummary",
    "Measurement",
    "PlainProgress",
    "_acquire_frame",
    "_hold_previous",
    "_job_context",
    "acquire_capture",
    "acquire_inputs",
    "acquire_params",
    "capture_lock",
    "check_mesh_current",
    "check_results_current",
    "export_capture",
    "export_flags",
    "frame_result_path",
    "load_results",
    "measure_capture",
    "mesh_capture",
    "mesh_path",
    "parse_frames",
    "progress_bar",
    "remove_stale_temporaries",
    "report_capture",
    "run_capture",
    "run_demo",
]
