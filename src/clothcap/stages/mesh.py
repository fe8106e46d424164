"""The mesh stage: ``correspond/`` -> ``mesh/meshes.npz`` (via ``mesh/parts/``, one per window).

Every frame's acquisition result is meshed, hole-filled and smoothed
(``clothcap.mesh.windows.process_windows``) in windows whose parts are kept in the capture
(``clothcap.store.PartFolder``), so memory does not grow with the capture and an interrupted
run resumes.
"""

from __future__ import annotations

import contextlib

import numpy as np

from clothcap.correspond.framefile import load_frame_result
from clothcap.errors import ClothcapError
from clothcap.mesh import MeshParams, MeshSequence, load_mesh_sequence, save_mesh_sequence
from clothcap.mesh.windows import process_windows
from clothcap.progress import progress_bar
from clothcap.stages.defaults import MESH_MARGIN_FRAMES, MESH_WINDOW_FRAMES
from clothcap.store.capture import Capture
from clothcap.store.fingerprints import frame_key, mesh_inputs, mesh_settings, stored_inputs
from clothcap.store.layout import frame_result_path, mesh_parts_folder, mesh_path
from clothcap.store.lock import capture_lock, remove_stale_temporaries
from clothcap.store.parts import PartFolder
from clothcap.store.results import check_results_current


def mesh_capture(
    capture: Capture,
    *,
    params: MeshParams | None = None,
    window_frames: int | None = MESH_WINDOW_FRAMES,
    margin_frames: int = MESH_MARGIN_FRAMES,
    force: bool = False,
    progress: bool = True,
) -> MeshSequence:
    """Mesh, hole-fill and smooth the acquired frames into ``mesh/meshes.npz``.

    Every frame of the capture takes part; a frame without an acquisition result counts as
    a frame with no recovered markers (filled from the others). The work runs in windows of
    ``window_frames`` (``clothcap.mesh.windows``; None: the whole sequence at once) whose
    parts are kept in ``mesh/parts/``, so memory does not grow with the capture and an
    interrupted run resumes. Nothing is recomputed when the frames, the pattern and the
    settings are those the existing mesh file was made from (unless ``force``).

    Parameters
    ----------
    capture : Capture
        With acquisition results in ``correspond/``.
    params : MeshParams, optional
    window_frames : frames per window (None: the whole sequence at once)
    margin_frames : frames either side of a window whose markers give it examples
    force : recompute every part
    progress : show progress (``clothcap.progress.progress_bar``)

    Returns
    -------
    MeshSequence
        Also written to ``mesh/meshes.npz`` with its fingerprint.

    Raises
    ------
    ClothcapError
        When there are no acquisition results, or stale ones.
    """
    params = params or MeshParams()
    root = capture.root
    frames = list(capture.info.frames)
    with capture_lock(root):
        remove_stale_temporaries(root / "mesh")
        check_results_current(capture)
        keys, found = [], 0
        for f in frames:
            path = frame_result_path(root, f)
            result = load_frame_result(path) if path.exists() else None
            found += result is not None
            keys.append(frame_key(result))
        if not found:
            raise ClothcapError(
                f"{root / 'correspond'}: no acquisition results; run "
                f"'clothcap acquire {root}' first"
            )
        settings = mesh_settings(params, window_frames, margin_frames)
        seq_inputs = mesh_inputs(capture, keys, settings)
        out = mesh_path(root)
        if not force and stored_inputs(out) == seq_inputs:
            with contextlib.suppress(ClothcapError):
                return load_mesh_sequence(out)

        def load_frames(lo: int, hi: int):
            ids, pts = [], []
            for f in frames[lo:hi]:
                path = frame_result_path(root, f)
                if path.exists():
                    r = load_frame_result(path)
                    ids.append(r.marker_ids)
                    pts.append(r.points)
                else:
                    ids.append(np.zeros(0, np.int64))
                    pts.append(np.zeros((0, 3)))
            return ids, pts

        # one display, reset at each phase of the processing ("mesh: hole filling", ...)
        bar = progress_bar(None, "mesh", "window", enabled=progress)
        store = PartFolder(mesh_parts_folder(root), force=force)
        try:
            seq, _ = process_windows(
                capture.pattern,
                load_frames,
                keys,
                params=params,
                window_frames=window_frames,
                margin_frames=margin_frames,
                store=store,
                progress=bar,
            )
        finally:
            bar.close()
        save_mesh_sequence(seq, out, inputs=seq_inputs)
        store.prune()
    return seq


__all__ = ["MESH_MARGIN_FRAMES", "MESH_WINDOW_FRAMES", "mesh_capture"]
