"""What each stage output of a capture was made from, as fingerprints (``io.fingerprint``).

- a frame result (``correspond/NNNNNN.npz``, its ``run.inputs``): ``frame_inputs`` of
  ``acquire_inputs`` (calibration, pattern, sigma, parameters, version) and the frame's
  footage stamps (``footage_stamp``); a tracked frame's (``run.tracked_window``) covers the
  tracking parameters and the per-frame fingerprints of every frame of the window it was
  tracked over, forward and backward (``tracked_inputs``), so it goes stale with any of
  them (``run.tracked_from``, of results tracked forward only, covers the results it was
  tracked from);
- a detection file (``detect/CAM/NNNNNN.npz``): ``detection_inputs``;
- the mesh file (``mesh/meshes.npz``): ``mesh_inputs``, ``FRAMES.PATTERN.SETTINGS``.

The values are those every stored capture records: changing how one is computed makes
every stored result out of date.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path

import numpy as np

from clothcap import __version__
from clothcap.correspond.framefile import load_frame_meta
from clothcap.correspond.iterate import CorrespondParams
from clothcap.detect import DetectParams
from clothcap.errors import ClothcapError
from clothcap.io.fingerprint import fingerprint
from clothcap.store.capture import Capture
from clothcap.store.layout import frame_result_path


def acquire_inputs(
    capture: Capture, sigma: float, detect_params=None, correspond_params=None
) -> str:
    """Fingerprint of everything a frame's correspondence depends on besides its images.

    The calibration, the pattern (geometry, neighbours, reference colours), sigma, the
    detection and correspondence parameters and the clothcap version: a frame result
    recorded with another fingerprint is recomputed.

    Parameters
    ----------
    capture : Capture
    sigma : colour-model sigma
    detect_params : DetectParams, optional (the defaults if None)
    correspond_params : CorrespondParams, optional (the defaults if None)

    Returns
    -------
    str
        The fingerprint.
    """
    return acquire_inputs_of(
        capture,
        float(sigma),
        repr(detect_params or DetectParams()),
        repr(correspond_params or CorrespondParams()),
    )


def acquire_inputs_of(capture: Capture, sigma: float, detect: str, correspond: str) -> str:
    """``acquire_inputs`` from the parameters' reprs (as a frame result records them).

    Parameters
    ----------
    capture : Capture
    sigma : colour-model sigma
    detect, correspond : ``repr`` of the DetectParams and CorrespondParams

    Returns
    -------
    str
        The fingerprint.
    """
    p, g = capture.pattern, capture.pattern.garment
    cameras = [
        (c.name, tuple(c.size), c.matrix, c.distortions, c.rotation, c.translation)
        for c in capture.cameras
    ]
    pattern = (g.faces, g.face_uv, g.face_panel, g.panel_period_m, g.rest_vertices)
    pattern += (float(g.marker_edge_m), p.neighbours, p.reference_plane, p.printed_rgb)
    return fingerprint("acquire", __version__, cameras, pattern, float(sigma), detect, correspond)


def default_acquire_settings(capture: Capture) -> dict | None:
    """The settings of a plain ``acquire`` (what a frame result made before results
    recorded their settings is taken to have been made with).

    Parameters
    ----------
    capture : Capture

    Returns
    -------
    dict or None
        ``sigma``, ``detect`` and ``correspond`` (reprs); None if sigma is not measured.
    """
    if capture.pattern.colour_sigma is None:
        return None
    return {
        "sigma": float(capture.pattern.colour_sigma),
        "detect": repr(DetectParams()),
        "correspond": repr(CorrespondParams()),
    }


def footage_stamp(capture: Capture, camera: str, frame: int):
    """What identifies a camera's image of a frame: file name, size and mtime.

    Parameters
    ----------
    capture : Capture
    camera : camera name
    frame : absolute frame number

    Returns
    -------
    tuple (name, size, mtime_ns) or None
        None when the image (or the camera's video) is missing. A video's has the camera's
        frame offset appended when it is not 0 (the same file then shows other frames).
    """
    if capture.info.footage == "images":
        path = capture.frame_path(camera, frame)
    else:
        path = capture.video_path(camera)
    if path is None:
        return None
    try:
        st = path.stat()
    except OSError:
        return None
    offset = capture.info.offset(camera) if capture.info.footage == "video" else 0
    if offset:
        return (path.name, st.st_size, st.st_mtime_ns, offset)
    return (path.name, st.st_size, st.st_mtime_ns)


def frame_inputs(acquire: str, frame: int, stamps) -> str:
    """A frame result's fingerprint.

    Parameters
    ----------
    acquire : the run's ``acquire_inputs``
    frame : absolute frame number
    stamps : every camera's ``footage_stamp`` of the frame, in calibration order

    Returns
    -------
    str
    """
    return fingerprint(acquire, int(frame), stamps)


def tracked_inputs(inputs: str, tracking: str, sources) -> str:
    """A tracked frame result's fingerprint.

    Parameters
    ----------
    inputs : the frame's ``frame_inputs``
    tracking : ``repr`` of the TrackParams
    sources : (frame, inputs) of each frame of the window it was tracked over, in order
        (each frame's ``frame_inputs``), or of each result it was tracked from, the latest
        first

    Returns
    -------
    str
    """
    return fingerprint(inputs, "tracked", tracking, [(int(f), str(i)) for f, i in sources])


def detection_inputs(detect: str, stamp) -> str | None:
    """A detection file's fingerprint.

    Parameters
    ----------
    detect : ``repr`` of the DetectParams
    stamp : the image's ``footage_stamp`` (None: no image)

    Returns
    -------
    str or None
        None when there is no image.
    """
    return None if stamp is None else fingerprint("detect", detect, stamp)


def result_inputs(capture: Capture, frame: int, run: dict, cache: dict) -> str | None:
    """The fingerprint a frame result would carry if made now with its recorded settings.

    Parameters
    ----------
    capture : Capture
    frame : absolute frame number
    run : the result's ``run`` record
    cache : dict kept across the frames of one check (``acquire_inputs`` per settings)

    Returns
    -------
    str or None
        None when the record's settings are unreadable.
    """
    settings = run.get("settings") or default_acquire_settings(capture)
    if not isinstance(settings, dict):
        return None
    try:
        key = (float(settings["sigma"]), str(settings["detect"]), str(settings["correspond"]))
    except (KeyError, TypeError, ValueError):
        return None
    if key not in cache:
        cache[key] = acquire_inputs_of(capture, *key)
    stamps = [footage_stamp(capture, c, frame) for c in capture.camera_names]
    inputs = frame_inputs(cache[key], frame, stamps)
    window = run.get("tracked_window")
    if window:
        # Tracked over a window of frames (forward and backward): each frame's own inputs
        # must still be the ones recorded.
        try:
            window = [(int(f), str(i)) for f, i in window]
            tracking = str(settings["tracking"])
        except (KeyError, TypeError, ValueError):
            return None
        for f, recorded in window:
            if f not in capture.info.frames:
                return None
            own = [footage_stamp(capture, c, f) for c in capture.camera_names]
            if frame_inputs(cache[key], f, own) != recorded:
                return None
        return tracked_inputs(inputs, tracking, window)
    sources = run.get("tracked_from")
    if not sources:
        return inputs
    try:
        sources = [(int(f), str(i)) for f, i in sources]
        tracking = str(settings["tracking"])
    except (KeyError, TypeError, ValueError):
        return None
    for f, recorded in sources:
        # The results it was tracked from must still be the ones it used.
        try:
            source_run = load_frame_meta(frame_result_path(capture.root, f)).get("run") or {}
        except ClothcapError:
            return None
        if not isinstance(source_run, dict) or source_run.get("inputs") != recorded:
            return None
    return tracked_inputs(inputs, tracking, sources)


def frame_key(result) -> str:
    """Fingerprint of what meshing takes from a frame: its marker ids and points.

    Parameters
    ----------
    result : FrameResult or None (no result: ``"none"``)

    Returns
    -------
    str
    """
    if result is None:
        return "none"
    return fingerprint(np.asarray(result.marker_ids), np.asarray(result.points))


def mesh_settings(params, window_frames: int | None, margin_frames: int) -> str:
    """The settings part of the mesh file's fingerprint.

    Parameters
    ----------
    params : MeshParams
    window_frames, margin_frames : as ``clothcap.stages.mesh.mesh_capture``'s

    Returns
    -------
    str
    """
    return fingerprint("mesh", repr(params), window_frames, margin_frames)


def mesh_inputs(capture: Capture, keys: list[str], settings: str) -> str:
    """The mesh file's fingerprint: ``FRAMES.PATTERN.SETTINGS`` digests.

    A reader checks the first two (what the mesh derives from); the settings part (mesh
    parameters, windows) only decides whether ``mesh`` must rerun.

    Parameters
    ----------
    capture : Capture
    keys : every frame's ``frame_key``
    settings : ``mesh_settings`` (or "" for a reader)

    Returns
    -------
    str
    """
    g = capture.pattern.garment
    garment = (g.faces, g.rest_vertices, g.face_panel, g.seam_vertices, g.panel_period_m)
    return ".".join(
        (fingerprint("mesh-frames", keys), fingerprint("mesh-pattern", garment), settings)
    )


def stored_inputs(path: Path) -> str | None:
    """The ``inputs`` fingerprint stored in an .npz file.

    Parameters
    ----------
    path : the .npz file

    Returns
    -------
    str or None
        None when the file is missing, unreadable or records none.
    """
    try:
        with np.load(path, allow_pickle=False) as z:
            return str(z["inputs"]) if "inputs" in z.files else None
    except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile, zlib.error):
        return None


__all__ = [
    "acquire_inputs",
    "acquire_inputs_of",
    "default_acquire_settings",
    "detection_inputs",
    "footage_stamp",
    "frame_inputs",
    "tracked_inputs",
    "frame_key",
    "mesh_inputs",
    "mesh_settings",
    "result_inputs",
    "stored_inputs",
]
