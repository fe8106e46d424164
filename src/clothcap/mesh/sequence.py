"""Mesh processing of a whole capture (paper section 5): meshing, hole filling, smoothing.

``process_sequence`` turns each frame's identified 3D markers into one mesh sequence with the
garment's static connectivity; ``clothcap mesh`` calls it on the acquisition's output.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.mesh.holes import FILL_NONE, fill_sequence
from clothcap.mesh.meshing import fully_recovered_vertices, vertices_from_centres_sequence
from clothcap.mesh.smooth import (
    flexibility_preserving_smooth,
    neighbourhoods,
    smoothing_window,
    unsmoothed_frames,
)
from clothcap.pattern.design import Pattern
from clothcap.progress import Progress, advance, start_phase

__all__ = ["MeshParams", "MeshSequence", "process_sequence", "smoothing_note"]


@dataclass(frozen=True)
class MeshParams:
    """Mesh-processing settings.

    Attributes
    ----------
    smoothness : float
        Meshing regulariser weight (``vertices_from_centres``).
    min_markers : int
        Recovered adjacent markers a vertex needs to count as observed.
    ring : int
        Rings of known vertices around a hole used as MeshIK constraints (paper: 2).
    n_examples : int
        Example frames per hole picked from the sequence (besides the rest pose).
    meshik_passes : int
        MeshIK passes over the sequence (the first replaces the linear fill, the next ones
        refine with the previous pass's fills as examples).
    smooth : bool
        Apply flexibility-preserving smoothing.
    neighbourhood_size : int
        Points in each vertex's rigid region (paper: about 25).
    sigma_frames : float, frames
        Temporal Gaussian width on rigid regions.
    rigidity_scale_m : float, metres per frame
        Non-rigid motion that halves the width.
    noise_floor_m : float or None, metres per frame
        None estimates it from the sequence.
    min_measured : float
        Fraction of a vertex's region measured in both frames that aligning the region, and
        measuring its non-rigid motion, needs; a region with fewer moves as the nearest that
        has enough (``flexibility_preserving_smooth``). 1: only wholly measured regions.
    min_smooth_frames : int or None
        Runs of valid frames shorter than this are left unsmoothed
        (``MeshSequence.unsmoothed_frames``); None: the Gaussian's whole window, ``2 ceil(3
        sigma_frames) + 1`` (11 frames); see ``flexibility_preserving_smooth``.

    Notes
    -----
    The smoothing defaults (1.5 frames, 1 mm per frame) were chosen on the studio's 48-frame
    drop (``clothcap evaluate``): rigid-region jitter 0.378 -> 0.156 mm per frame^2 with the
    most flexible quarter's error unchanged (1.042 -> 1.043 mm); the earlier 3 frames / 2 mm
    blurred it (1.042 -> 1.423 mm) and reduced jitter less (0.259). With the MeshIK fill's
    examples picked by the hole's observed fraction: 0.376 -> 0.153 and 0.805 -> 0.803 mm.
    With regions aligned on their fully recovered vertices only (fills and vertices missing
    markers moving as the nearest well-measured region): drop 0.376 -> 0.152 and
    0.805 -> 0.797 mm; sleeve 2.43 -> 0.56 and 4.27 -> 4.20 mm (seed 0, 48 frames).
    Aligned on wholly measured regions only (``min_measured`` 1, was 0.5; issue 14): the
    seed-1 and seed-2 sleeves 2.36 -> 0.54 and 2.01 -> 0.77 (were 0.95 and 1.17), the drop
    unchanged (its regions are all measured).
    """

    smoothness: float = 0.3
    min_markers: int = 3
    ring: int = 2
    n_examples: int = 8
    meshik_passes: int = 2
    smooth: bool = True
    neighbourhood_size: int = 25
    sigma_frames: float = 1.5
    rigidity_scale_m: float = 0.001
    noise_floor_m: float | None = None
    min_measured: float = 1.0
    min_smooth_frames: int | None = None

    @property
    def smooth_min_run(self) -> int:
        """The least run of valid frames that is smoothed, frames."""
        if self.min_smooth_frames is not None:
            return int(self.min_smooth_frames)
        return smoothing_window(self.sigma_frames)


@dataclass(frozen=True)
class MeshSequence:
    """A mesh sequence with the garment's static connectivity.

    Attributes
    ----------
    faces : (M, 3) int
        The garment's triangles (one per marker).
    vertices : (T, V, 3) float, metres
        NaN in skipped frames.
    observed : (T, V) bool
        Vertex placed from recovered markers.
    filled_by : (T, V) uint8
        ``FILL_NONE`` (observed, or skipped), ``FILL_LINEAR``, ``FILL_MESHIK``.
    skipped_frames : (S,) int
        Frames with no recovered marker and nothing to fill them from.
    unsmoothed_frames : (U,) int
        Frames left unsmoothed although smoothing was on: their run of valid frames is shorter
        than ``MeshParams.smooth_min_run`` (a short clip).
    """

    faces: np.ndarray
    vertices: np.ndarray
    observed: np.ndarray
    filled_by: np.ndarray
    skipped_frames: np.ndarray
    unsmoothed_frames: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    @property
    def n_frames(self) -> int:
        return int(self.vertices.shape[0])


def process_sequence(
    pattern: Pattern,
    marker_ids_per_frame: Sequence[np.ndarray],
    points_per_frame: Sequence[np.ndarray],
    *,
    params: MeshParams = MeshParams(),
    basis: np.ndarray | None = None,
    progress: Progress | None = None,
    frame_times: np.ndarray | None = None,
) -> MeshSequence:
    """Mesh, fill and smooth a capture's identified markers.

    Parameters
    ----------
    pattern : Pattern
        The garment (connectivity ``garment.faces``, ``rest_vertices``).
    marker_ids_per_frame : sequence of (r_t,) int
        T frames of identified marker ids.
    points_per_frame : sequence of (r_t, 3) float, metres
        T frames of their 3D centres.
    params : MeshParams
        Meshing, filling and smoothing settings.
    basis : (k, V, 3) float, metres, optional
        Complete example poses for hole filling (the paper's extreme poses); by default
        examples come from the sequence itself.
    progress : Progress, optional
        Told of each phase (``mesh: meshing``, the hole filling's, ``mesh: smoothing``;
        ``clothcap.progress``).
    frame_times : (T,) float, optional
        Distinct frame times for hole filling (``fill_sequence``).

    Returns
    -------
    MeshSequence
        The filled (and, per ``params``, smoothed) sequence.

    Raises
    ------
    ClothcapError
        When there are no frames, the ids and points have different frame counts, or a
        frame's input is malformed.
    """
    garment = pattern.garment
    if len(marker_ids_per_frame) != len(points_per_frame):
        raise ClothcapError(
            f"{len(marker_ids_per_frame)} frames of marker ids but {len(points_per_frame)} "
            "frames of points"
        )
    t_count = len(points_per_frame)
    if t_count == 0:
        raise ClothcapError("no frames to mesh")
    ids_per_frame, pts_per_frame = [], []
    for ids, pts in zip(marker_ids_per_frame, points_per_frame, strict=True):
        ids, pts = np.asarray(ids), np.asarray(pts, dtype=np.float64)
        if ids.size == 0:
            ids, pts = ids.astype(np.int64), pts.reshape(0, 3)
        ids_per_frame.append(ids)
        pts_per_frame.append(pts)
    start_phase(progress, t_count, "mesh: meshing")
    try:
        vertices, observed = vertices_from_centres_sequence(
            garment.faces,
            garment.rest_vertices,
            ids_per_frame,
            pts_per_frame,
            smoothness=params.smoothness,
            min_markers=params.min_markers,
        )
    except ValueError as exc:
        raise ClothcapError(str(exc)) from None
    advance(progress, t_count)
    filled, filled_by, skipped = fill_sequence(
        garment,
        vertices,
        observed,
        basis=basis,
        ring=params.ring,
        n_examples=params.n_examples,
        meshik_passes=params.meshik_passes,
        progress=progress,
        frame_times=frame_times,
    )
    unsmoothed = np.zeros(0, np.int64)
    if params.smooth:
        start_phase(progress, t_count, "mesh: smoothing")
        valid = np.isfinite(filled).all(axis=(1, 2))
        unsmoothed = unsmoothed_frames(valid, params.smooth_min_run)
        nbr = neighbourhoods(garment.faces, garment.rest_vertices, params.neighbourhood_size)
        filled = flexibility_preserving_smooth(
            filled,
            nbr,
            sigma_frames=params.sigma_frames,
            rigidity_scale_m=params.rigidity_scale_m,
            noise_floor_m=params.noise_floor_m,
            valid=valid,
            measured=fully_recovered_vertices(
                garment.faces, garment.n_vertices, ids_per_frame, pts_per_frame
            ),
            min_measured=params.min_measured,
            min_run_frames=params.smooth_min_run,
        )
        advance(progress, t_count)
    filled_by[observed] = FILL_NONE
    return MeshSequence(garment.faces.copy(), filled, observed, filled_by, skipped, unsmoothed)


def smoothing_note(
    sequence: MeshSequence, params: MeshParams = MeshParams(), first_frame: int = 0
) -> str | None:
    """What the mesh stage says about frames it left unsmoothed, or None if there are none.

    Parameters
    ----------
    sequence : MeshSequence
    params : MeshParams
        The settings it was made with.
    first_frame : int
        The capture's first frame number (``unsmoothed_frames`` are indices from 0).

    Returns
    -------
    str or None
        e.g. ``"smoothing skipped on 6 frame(s) (0-5): runs of fewer than 11 frames are too
        short to smooth without adding jitter"``.
    """
    frames = np.asarray(sequence.unsmoothed_frames, np.int64) + int(first_frame)
    if not len(frames):
        return None
    cuts = np.flatnonzero(np.diff(frames) != 1) + 1
    spans = [f"{r[0]}-{r[-1]}" if len(r) > 1 else f"{r[0]}" for r in np.split(frames, cuts)]
    return (
        f"smoothing skipped on {len(frames)} frame(s) ({', '.join(spans)}): runs of fewer "
        f"than {params.smooth_min_run} frames are too short to smooth without adding jitter"
    )
