"""Every path in a capture folder (docs/formats.md), in one place.

::

    CAPTURE/capture.toml, calibration.toml, pattern.json, footage/, flat/   (inputs)
    CAPTURE/detect/CAM/NNNNNN.npz         one camera's detections of a frame
    CAPTURE/correspond/NNNNNN.npz         one frame's acquisition result
    CAPTURE/correspond/summary.json       timings, problems and motion blur of every frame
    CAPTURE/mesh/meshes.npz               the mesh sequence
    CAPTURE/mesh/parts/                   its window parts (``clothcap.mesh.windows``)
    CAPTURE/export/                       exports; CAPTURE/report.html, timings.json,
    CAPTURE/evaluation.json               report, stage wall times, ground-truth scores
    CAPTURE/.clothcap.lock                held while a stage writes (``capture_lock``)

The capture's inputs are read by ``clothcap.store.capture`` (``open_capture``); this module
names the stages' outputs.
"""

from __future__ import annotations

import os
from pathlib import Path

# The detection file's path is defined next to its format (detect/ may not import the store).
from clothcap.detect import detections_path

#: The lock file a stage holds while it writes (``clothcap.store.capture_lock``).
LOCK_NAME = ".clothcap.lock"


def frame_result_path(root: str | os.PathLike, frame: int) -> Path:
    """``CAPTURE/correspond/NNNNNN.npz``, the result of one frame.

    Parameters
    ----------
    root : path of the capture folder
    frame : absolute frame number

    Returns
    -------
    Path
    """
    return Path(root) / "correspond" / f"{int(frame):06d}.npz"


def acquire_summary_path(root: str | os.PathLike) -> Path:
    """``CAPTURE/correspond/summary.json``, the acquisition's timings, problems and blur.

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    Path
    """
    return Path(root) / "correspond" / "summary.json"


def mesh_path(root: str | os.PathLike) -> Path:
    """``CAPTURE/mesh/meshes.npz``, the mesh sequence of a capture.

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    Path
    """
    return Path(root) / "mesh" / "meshes.npz"


def mesh_parts_folder(root: str | os.PathLike) -> Path:
    """``CAPTURE/mesh/parts/``, the mesh windows' parts.

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    Path
    """
    return Path(root) / "mesh" / "parts"


def export_folder(root: str | os.PathLike) -> Path:
    """``CAPTURE/export/``, where exports go by default.

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    Path
    """
    return Path(root) / "export"


def report_path(root: str | os.PathLike) -> Path:
    """``CAPTURE/report.html``, the capture's report.

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    Path
    """
    return Path(root) / "report.html"


def timings_path(root: str | os.PathLike) -> Path:
    """``CAPTURE/timings.json``, the stages' wall times of the last ``clothcap run``.

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    Path
    """
    return Path(root) / "timings.json"


def evaluation_path(root: str | os.PathLike) -> Path:
    """``CAPTURE/evaluation.json``, the ground-truth scores (the demo's).

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    Path
    """
    return Path(root) / "evaluation.json"


def lock_path(root: str | os.PathLike) -> Path:
    """``CAPTURE/.clothcap.lock``, the file ``capture_lock`` holds.

    Parameters
    ----------
    root : path of the capture folder

    Returns
    -------
    Path
    """
    return Path(root) / LOCK_NAME


__all__ = [
    "LOCK_NAME",
    "acquire_summary_path",
    "detections_path",
    "evaluation_path",
    "export_folder",
    "frame_result_path",
    "lock_path",
    "mesh_parts_folder",
    "mesh_path",
    "report_path",
    "timings_path",
]
