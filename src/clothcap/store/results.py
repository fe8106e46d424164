"""Reading the stages' outputs back from a capture folder, and checking they are current.

A stage output is *current* when the fingerprint it records (``clothcap.store.fingerprints``)
is what its inputs give now; readers (mesh, export, report, retarget) refuse stale ones with
a one-line error naming the stage to rerun.
"""

from __future__ import annotations

import json
import zipfile
import zlib
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from clothcap.correspond.framefile import load_frame_meta, load_frame_result
from clothcap.detect import ImageMarkers, detections_path, load_detections
from clothcap.errors import ClothcapError
from clothcap.mesh import load_mesh_sequence
from clothcap.store.capture import Capture
from clothcap.store.fingerprints import frame_key, mesh_inputs, result_inputs, stored_inputs
from clothcap.store.layout import frame_result_path, mesh_path


def load_results(capture: Capture, frames: Iterable[int] | None = None) -> dict:
    """The frame results present in ``correspond/``.

    Parameters
    ----------
    capture : Capture
    frames : iterable of int, optional
        Frames to load (all of the capture's by default; missing ones are left out).

    Returns
    -------
    dict
        frame -> FrameResult.
    """
    frames = capture.info.frames if frames is None else frames
    out = {}
    for f in frames:
        p = frame_result_path(capture.root, f)
        if p.exists():
            out[f] = load_frame_result(p)
    return out


def load_stage_detections(path: Path, root: Path) -> ImageMarkers:
    """The detections in ``path``; a file that does not load names the stage to rerun.

    Parameters
    ----------
    path : a detection file (``detections_path``)
    root : the capture folder (named in the error)

    Returns
    -------
    ImageMarkers

    Raises
    ------
    ClothcapError
        When the file does not load.
    """
    try:
        return load_detections(path)
    except ClothcapError as exc:
        raise ClothcapError(f"{exc}; run 'clothcap acquire {root}' to recompute it") from None


def matching_detections(path: Path, inputs: str | None) -> ImageMarkers | None:
    """The detections in ``path`` if they load and were made from ``inputs``.

    Parameters
    ----------
    path : a detection file
    inputs : the fingerprint they must record (``detection_inputs``); None: no image

    Returns
    -------
    ImageMarkers or None
    """
    if inputs is None or not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            stored = str(z["inputs"]) if "inputs" in z.files else None
        if stored != inputs:
            return None
        return load_detections(path)
    except (ClothcapError, OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error):
        return None


def _detections_load(path: Path) -> bool:
    try:
        load_detections(path)
    except ClothcapError:
        return False
    return True


def frame_complete(
    root: Path, frame: int, inputs: str, settings: dict, default: dict | None = None
) -> bool:
    """Whether a frame's acquisition result is complete and current.

    Parameters
    ----------
    root : the capture folder
    frame : absolute frame number
    inputs : the fingerprint its result must record (``frame_inputs``)
    settings : the settings it must record (sigma, detect and correspond reprs)
    default : the settings a result that records none is taken to have been made with

    Returns
    -------
    bool
        True when the result loads, records ``inputs`` and ``settings`` and its detection
        files load.
    """
    path = frame_result_path(root, frame)
    if not path.exists():
        return False
    try:
        load_frame_result(path)
        run = load_frame_meta(path).get("run") or {}
    except ClothcapError:
        return False
    if not isinstance(run, dict) or run.get("inputs") != inputs:
        return False
    if run.get("settings", default) != settings:
        return False
    # A detection file that does not load is not complete either (the report reads them).
    return all(_detections_load(detections_path(root, c, frame)) for c in run.get("views", ()))


def check_results_current(capture: Capture, frames: Iterable[int] | None = None) -> list[int]:
    """Refuse acquisition results that do not derive from the capture's current inputs.

    Every frame result in ``correspond/`` records the fingerprint of what it was made from
    (calibration, pattern, sigma, parameters, its images; see ``acquire_inputs``) and the
    settings it was made with; a result whose fingerprint is not what those settings give
    now is stale: its calibration, pattern or footage changed since. A result without a
    run record (not written by the acquire stage) is taken as it is.

    Parameters
    ----------
    capture : Capture
    frames : iterable of int, optional
        Frames to check (all of the capture's by default).

    Returns
    -------
    list of int
        The frames that have a result (all current).

    Raises
    ------
    ClothcapError
        Naming the unreadable result, or the stale frames and the stage to rerun.
    """
    root = capture.root
    frames = capture.info.frames if frames is None else frames
    present, stale, cache = [], [], {}
    for f in frames:
        path = frame_result_path(root, f)
        if not path.exists():
            continue
        try:
            run = load_frame_meta(path).get("run")
        except ClothcapError as exc:
            raise ClothcapError(f"{exc}; run 'clothcap acquire {root}' to recompute it") from None
        present.append(f)
        if run is None:
            continue  # not made by the acquire stage (written through the API): no record
        if not isinstance(run, dict) or run.get("inputs") != result_inputs(capture, f, run, cache):
            stale.append(f)
    if stale:
        shown = ", ".join(str(f) for f in stale[:8]) + (" ..." if len(stale) > 8 else "")
        where = frame_result_path(root, stale[0]) if len(stale) == 1 else root / "correspond"
        raise ClothcapError(
            f"{where}: the results of {len(stale)} frame(s) ({shown}) were made from another "
            "calibration, pattern or footage than the capture's now; run "
            f"'clothcap acquire {root}' again"
        )
    return present


def frame_keys(capture: Capture) -> list[str]:
    """Each frame's ``frame_key`` from its current result (``check_results_current``).

    Parameters
    ----------
    capture : Capture

    Returns
    -------
    list of str
        One per frame of the capture (``"none"`` where there is no result).
    """
    check_results_current(capture)
    keys = []
    for f in capture.info.frames:
        path = frame_result_path(capture.root, f)
        keys.append(frame_key(load_frame_result(path) if path.exists() else None))
    return keys


def check_mesh_current(capture: Capture) -> Path:
    """Refuse a mesh file that does not derive from the current acquisition results.

    ``mesh/meshes.npz`` records the fingerprint of the frame results (marker ids and
    points) and the pattern it was made from; a reader (export, report, retarget) calls
    this first. A mesh file without a fingerprint (not written by the mesh stage, e.g. an
    imported one) is taken as it is.

    Parameters
    ----------
    capture : Capture

    Returns
    -------
    Path
        The mesh file (present and current).

    Raises
    ------
    ClothcapError
        When it is missing, stale (naming the stage to rerun), or its results are stale.
    """
    root = capture.root
    path = mesh_path(root)
    if not path.exists():
        raise ClothcapError(f"{path}: no mesh sequence; run 'clothcap mesh {root}' first")
    stored = stored_inputs(path)
    if stored is None:
        load_mesh_sequence(path)  # a file that does not load says so
        return path  # one not made by the mesh stage (written through the API): no record
    stored = stored.split(".")
    current = mesh_inputs(capture, frame_keys(capture), "").split(".")
    if stored[:2] != current[:2]:
        raise ClothcapError(
            f"{path}: made from other acquisition results or another pattern than the "
            f"capture's now; run 'clothcap mesh {root}' again"
        )
    return path


def load_json(path: Path) -> dict:
    """A JSON document of the capture (e.g. ``timings.json``); {} if missing or unreadable.

    Parameters
    ----------
    path : the file

    Returns
    -------
    dict
    """
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return {}


__all__ = [
    "check_mesh_current",
    "check_results_current",
    "frame_complete",
    "frame_keys",
    "load_json",
    "load_results",
    "load_stage_detections",
    "matching_detections",
]
