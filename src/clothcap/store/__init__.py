"""The capture folder: its layout, every path in it, footage reading, locks and the one
fingerprint that ties each stage output to its inputs (docs/formats.md).

- ``layout``: every path (``frame_result_path``, ``mesh_path``, ``detections_path``, ...)
- ``lock``: ``capture_lock``, ``remove_stale_temporaries``
- ``fingerprints``: what each output was made from (``acquire_inputs``, ``mesh_inputs``)
- ``results``: reading outputs back, refusing stale ones (``check_results_current``)
- ``parts``: the mesh windows' parts (``PartFolder``)

The capture's inputs (``capture.toml``, calibration, pattern, footage) are read by
``clothcap.store.capture.open_capture``; the fingerprint routine is ``clothcap.io.fingerprint``.
"""

from clothcap.io.fingerprint import fingerprint
from clothcap.store.capture import Capture, open_capture
from clothcap.store.fingerprints import (
    acquire_inputs,
    acquire_inputs_of,
    default_acquire_settings,
    detection_inputs,
    footage_stamp,
    frame_inputs,
    frame_key,
    mesh_inputs,
    mesh_settings,
    result_inputs,
    stored_inputs,
)
from clothcap.store.layout import (
    LOCK_NAME,
    acquire_summary_path,
    detections_path,
    evaluation_path,
    export_folder,
    frame_result_path,
    lock_path,
    mesh_parts_folder,
    mesh_path,
    report_path,
    timings_path,
)
from clothcap.store.lock import capture_lock, remove_stale_temporaries
from clothcap.store.parts import PartFolder
from clothcap.store.results import (
    check_mesh_current,
    check_results_current,
    frame_complete,
    frame_keys,
    load_json,
    load_results,
    load_stage_detections,
    matching_detections,
)

__all__ = [
    "LOCK_NAME",
    "Capture",
    "PartFolder",
    "acquire_inputs",
    "acquire_inputs_of",
    "acquire_summary_path",
    "capture_lock",
    "check_mesh_current",
    "check_results_current",
    "default_acquire_settings",
    "detection_inputs",
    "detections_path",
    "evaluation_path",
    "export_folder",
    "fingerprint",
    "footage_stamp",
    "frame_complete",
    "frame_inputs",
    "frame_key",
    "frame_result_path",
    "frame_keys",
    "load_json",
    "load_results",
    "load_stage_detections",
    "lock_path",
    "matching_detections",
    "mesh_inputs",
    "mesh_parts_folder",
    "mesh_path",
    "mesh_settings",
    "open_capture",
    "remove_stale_temporaries",
    "report_path",
    "result_inputs",
    "stored_inputs",
    "timings_path",
]
