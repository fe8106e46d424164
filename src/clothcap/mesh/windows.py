"""Mesh processing of a long capture in overlapping time windows, in bounded memory.

``process_sequence`` holds the whole sequence at once (smoothing alone needs a (T, n, 25, 3)
array), which does not fit for thousands of frames. ``process_windows`` runs the same
three steps window by window and stores each window's result as a *part*:

0. library: a few frames of the whole sequence that together observe every vertex
   ``n_examples`` times (greedy cover of the observed vertices, from the marker ids alone).
1. fill: each core window of ``window_frames`` frames is meshed and hole-filled
   (``process_sequence`` without smoothing) together with ``margin_frames`` frames either
   side and the library frames, so MeshIK finds its examples (paper 5.2) nearby and, for
   a region hidden throughout the window, in the library; the core is kept.
2. noise floor: the smoothing's noise floor (10th percentile of the non-rigid motion over
   the sequence, ``flexibility_preserving_smooth``) from the filled cores, exactly.
3. smooth: each core is smoothed with the filled frames of ``ceil(3 sigma) + 1`` frames
   either side, the reach of the temporal Gaussian and of the widths it uses, which gives
   the whole-sequence smoothing of the filled frames exactly (up to rounding); runs of
   valid frames too short to smooth are judged by their length in the whole sequence.

So only step 1 differs from the whole-sequence pass: examples come from the window, its
margins and the library instead of the whole sequence. With one window covering the
sequence the result is ``process_sequence``'s. Parts are stored under names and input
fingerprints in a ``PartStore``; a part already stored with the same inputs is not
recomputed, so an interrupted run resumes window by window.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from clothcap.errors import ClothcapError
from clothcap.io.fingerprint import fingerprint
from clothcap.mesh.meshing import fully_recovered_vertices
from clothcap.mesh.sequence import MeshParams, MeshSequence, process_sequence
from clothcap.mesh.smooth import (
    flexibility_preserving_smooth,
    neighbourhoods,
    non_rigidity,
    unsmoothed_frames,
)
from clothcap.pattern.design import Pattern
from clothcap.progress import Progress, advance, start_phase

__all__ = [
    "MemoryStore",
    "PartStore",
    "Window",
    "plan_windows",
    "process_windows",
    "smoothing_radius",
]


@dataclass(frozen=True)
class Window:
    """One window of frame indices (half-open ranges).

    Attributes
    ----------
    core : (a, b) int
        The frames this window produces.
    fill : (a, b) int
        Frames hole filling sees (core plus the example margin).
    smooth : (a, b) int
        Frames smoothing sees (core plus the Gaussian's reach).
    """

    core: tuple[int, int]
    fill: tuple[int, int]
    smooth: tuple[int, int]

    @property
    def name(self) -> str:
        return f"{self.core[0]:06d}-{self.core[1]:06d}"


class PartStore(Protocol):
    """Where window parts live: ``get`` returns the arrays stored under ``name`` if they were
    stored with ``inputs``, else None; ``put`` stores them."""

    def get(self, name: str, inputs: str) -> dict | None: ...

    def put(self, name: str, inputs: str, arrays: dict) -> None: ...


class MemoryStore:
    """A PartStore in a dict (tests, one-off runs)."""

    def __init__(self) -> None:
        self.parts: dict[str, tuple[str, dict]] = {}

    def get(self, name: str, inputs: str) -> dict | None:
        item = self.parts.get(name)
        return item[1] if item is not None and item[0] == inputs else None

    def put(self, name: str, inputs: str, arrays: dict) -> None:
        self.parts[name] = (inputs, arrays)


def smoothing_radius(params: MeshParams) -> int:
    """Frames either side that smoothing a frame depends on: ``ceil(3 sigma_frames) + 1``.

    The temporal Gaussian reaches ``ceil(3 sigma)`` frames, each gathered with the narrowest
    width on the way to it, and a frame's width comes from its motion to its previous and
    next frames: one frame more.

    Parameters
    ----------
    params : MeshParams
        Its ``sigma_frames`` is used.

    Returns
    -------
    int, frames
        The radius.
    """
    return int(math.ceil(3 * params.sigma_frames)) + 1


def plan_windows(
    n_frames: int, window_frames: int | None, margin_frames: int, smooth_radius: int
) -> list[Window]:
    """Cores of ``window_frames`` frames (one window if None) with their margins.

    Parameters
    ----------
    n_frames : int
        Frames in the sequence, >= 1.
    window_frames : int or None
        Frames per core window; None for one window.
    margin_frames : int
        Frames either side of a core that hole filling sees, >= 0.
    smooth_radius : int
        Frames either side of a core that smoothing sees (``smoothing_radius``).

    Returns
    -------
    list of Window
        The windows in frame order, ranges clipped to ``[0, n_frames)``.

    Raises
    ------
    ClothcapError
        When there are no frames, ``window_frames < 1`` or ``margin_frames < 0``.
    """
    if n_frames < 1:
        raise ClothcapError("no frames to mesh")
    size = n_frames if window_frames is None else int(window_frames)
    if size < 1 or margin_frames < 0:
        raise ClothcapError(
            f"mesh windows need at least 1 frame and a margin >= 0, got {window_frames} "
            f"and {margin_frames}"
        )
    out = []
    for a in range(0, n_frames, size):
        b = min(a + size, n_frames)
        out.append(
            Window(
                (a, b),
                (max(0, a - margin_frames), min(n_frames, b + margin_frames)),
                (max(0, a - smooth_radius), min(n_frames, b + smooth_radius)),
            )
        )
    return out


def _digest(*parts) -> str:
    """The parts' fingerprint, as stored parts record it (``clothcap.io.fingerprint``)."""
    return fingerprint(*parts, encoding="flat")


def process_windows(
    pattern: Pattern,
    load_frames: Callable[[int, int], tuple[list, list]],
    frame_keys: Sequence[str],
    *,
    params: MeshParams | None = None,
    window_frames: int | None = 48,
    margin_frames: int = 24,
    library_frames: int = 16,
    store: PartStore | None = None,
    progress: Progress | None = None,
) -> tuple[MeshSequence, str]:
    """Mesh, fill and smooth a sequence window by window (module docstring).

    Parameters
    ----------
    pattern : Pattern
        The garment.
    load_frames : callable
        ``load_frames(lo, hi)`` -> (marker ids, points) lists for frame indices lo .. hi - 1,
        as ``process_sequence`` takes them (ids (r,) int, points (r, 3) metres).
    frame_keys : sequence of str
        T fingerprints, one of each frame's data (a part is recomputed when the keys of the
        frames it depends on change).
    params : MeshParams, optional
        Defaults if None.
    window_frames : int or None
        Frames per core window; None for one window (``process_sequence``).
    margin_frames : int
        Frames either side of a core that hole filling takes examples from.
    library_frames : int
        Most frames of the example library (0: none).
    store : PartStore, optional
        Store for the parts (a MemoryStore if None).
    progress : Progress, optional
        Told of each window of each phase (``mesh: hole filling``, ``mesh: noise floor``,
        ``mesh: smoothing``; ``clothcap.progress``).

    Returns
    -------
    sequence : MeshSequence
        The whole sequence.
    fingerprint : str
        The fingerprint of everything it was made from.

    Raises
    ------
    ClothcapError
        When there are no frames, the window settings are invalid, or a stored part goes
        missing.
    """
    params = MeshParams() if params is None else params
    t_count = len(frame_keys)
    radius = smoothing_radius(params)
    windows = plan_windows(t_count, window_frames, margin_frames, radius)
    store = MemoryStore() if store is None else store
    g = pattern.garment
    base = _digest("mesh-windows-1", repr(params), g.faces, g.rest_vertices, g.face_uv)
    fill_params = replace(params, smooth=False)
    library = np.zeros(0, np.int64)
    if len(windows) > 1 and library_frames > 0:
        start_phase(progress, 1, "mesh: example library")
        library = _example_library(pattern, load_frames, windows, params, library_frames)
        advance(progress)

    fill_inputs = []
    start_phase(progress, len(windows), "mesh: hole filling")
    for w in windows:
        extra = library[(library < w.fill[0]) | (library >= w.fill[1])]
        keys = tuple(frame_keys[w.fill[0] : w.fill[1]]) + tuple(frame_keys[i] for i in extra)
        inputs = _digest(base, w, tuple(extra.tolist()), keys)
        fill_inputs.append(inputs)
        if store.get(f"fill-{w.name}", inputs) is None:
            ids, pts = load_frames(*w.fill)
            for i in extra:
                more = load_frames(int(i), int(i) + 1)
                ids.append(more[0][0])
                pts.append(more[1][0])
            times = np.r_[np.arange(*w.fill), extra].astype(np.float64)
            seq = process_sequence(pattern, ids, pts, params=fill_params, frame_times=times)
            a, b = w.core[0] - w.fill[0], w.core[1] - w.fill[0]
            skipped = seq.skipped_frames[(seq.skipped_frames >= a) & (seq.skipped_frames < b)]
            store.put(
                f"fill-{w.name}",
                inputs,
                {
                    "vertices": seq.vertices[a:b],
                    "observed": seq.observed[a:b],
                    "filled_by": seq.filled_by[a:b],
                    "skipped": skipped + w.fill[0],
                },
            )
        advance(progress)

    filled = _FilledFrames(windows, fill_inputs, store)
    if not params.smooth:
        parts = [store.get(f"fill-{w.name}", fill_inputs[k]) for k, w in enumerate(windows)]
        return _assemble(g.faces, parts, parts, t_count), _digest(base, fill_inputs)

    nbr = neighbourhoods(g.faces, g.rest_vertices, params.neighbourhood_size)
    # Runs of valid frames too short to smooth, by their length in the whole sequence (a
    # window sees a long run cut at its ends): left out of every window's smoothing.
    valid_all = np.ones(t_count, dtype=bool)
    for k, w in enumerate(windows):
        valid_all[np.asarray(store.get(f"fill-{w.name}", fill_inputs[k])["skipped"], int)] = False
    unsmoothed = unsmoothed_frames(valid_all, params.smooth_min_run)
    smoothable = valid_all.copy()
    smoothable[unsmoothed] = False
    floor = params.noise_floor_m
    if floor is None:
        floor = _noise_floor(windows, filled, nbr, progress, g, load_frames, params.min_measured)
    smooth_inputs = []
    start_phase(progress, len(windows), "mesh: smoothing")
    for w in windows:
        used = tuple(fill_inputs[j] for j in filled.overlapping(*w.smooth))
        inputs = _digest(base, w, float(floor), used)
        smooth_inputs.append(inputs)
        if store.get(f"smooth-{w.name}", inputs) is None:
            x, valid = filled.frames(*w.smooth)
            out = flexibility_preserving_smooth(
                x,
                nbr,
                sigma_frames=params.sigma_frames,
                rigidity_scale_m=params.rigidity_scale_m,
                noise_floor_m=floor,
                valid=valid & smoothable[w.smooth[0] : w.smooth[1]],
                measured=_fully_recovered(g, load_frames, *w.smooth),
                min_measured=params.min_measured,
                min_run_frames=2,  # the short runs are out already
            )
            a, b = w.core[0] - w.smooth[0], w.core[1] - w.smooth[0]
            store.put(f"smooth-{w.name}", inputs, {"vertices": out[a:b]})
        advance(progress)
    fills = [store.get(f"fill-{w.name}", fill_inputs[k]) for k, w in enumerate(windows)]
    smooth = [store.get(f"smooth-{w.name}", smooth_inputs[k]) for k, w in enumerate(windows)]
    seq = replace(_assemble(g.faces, fills, smooth, t_count), unsmoothed_frames=unsmoothed)
    return seq, _digest(base, smooth_inputs)


def _example_library(pattern, load_frames, windows, params: MeshParams, size: int):
    """Frames that together observe each vertex ``n_examples`` times, greedily (frame
    indices, increasing); a vertex counts as observed as in ``vertices_from_centres``."""
    g = pattern.garment
    n, faces = g.n_vertices, g.faces
    adjacent = np.bincount(faces.ravel(), minlength=n)
    need = np.minimum(params.min_markers, adjacent)
    masks = []
    for w in windows:
        for ids in load_frames(*w.core)[0]:
            recovered = np.bincount(faces[np.asarray(ids, np.int64)].ravel(), minlength=n)
            masks.append((recovered >= need) & (recovered > 0))
    masks = np.asarray(masks)
    cover = np.zeros(n, np.int64)
    chosen: list[int] = []
    for _ in range(min(size, len(masks))):
        gain = np.minimum(cover + masks, params.n_examples).sum(axis=1)
        gain -= np.minimum(cover, params.n_examples).sum()
        gain[chosen] = -1
        best = int(np.argmax(gain))
        if gain[best] <= 0:
            break
        chosen.append(best)
        cover += masks[best]
    return np.asarray(sorted(chosen), dtype=np.int64)


class _FilledFrames:
    """Filled frames of any range, read from the fill parts (the last few kept at hand)."""

    def __init__(self, windows: list[Window], inputs: list[str], store: PartStore) -> None:
        self.windows, self.inputs, self.store = windows, inputs, store
        self.cache: dict[int, dict] = {}

    def overlapping(self, lo: int, hi: int) -> list[int]:
        return [k for k, w in enumerate(self.windows) if w.core[0] < hi and w.core[1] > lo]

    def frames(self, lo: int, hi: int, key: str = "vertices") -> tuple[np.ndarray, np.ndarray]:
        """(hi - lo, n, 3) filled vertices (NaN in skipped frames) and (hi - lo,) valid; or
        another array of the fill parts (``key``, e.g. ``observed``) and its finite frames."""
        chunks = []
        for k in self.overlapping(lo, hi):
            if k not in self.cache:
                if len(self.cache) >= 3:
                    self.cache.pop(min(self.cache))
                part = self.store.get(f"fill-{self.windows[k].name}", self.inputs[k])
                if part is None:
                    raise ClothcapError(f"mesh part fill-{self.windows[k].name} went missing")
                self.cache[k] = part
            a, b = self.windows[k].core
            chunks.append(self.cache[k][key][max(lo, a) - a : min(hi, b) - a])
        x = np.concatenate(chunks)
        return x, np.isfinite(x).reshape(len(x), -1).all(axis=1)


def _fully_recovered(garment, load_frames, lo: int, hi: int) -> np.ndarray:
    """(hi - lo, n) bool, the smoothing's measured vertices (as ``process_sequence``'s)."""
    ids, pts = load_frames(lo, hi)
    return fully_recovered_vertices(garment.faces, garment.n_vertices, ids, pts)


def _noise_floor(
    windows,
    filled: _FilledFrames,
    nbr,
    progress: Progress | None,
    garment,
    load_frames,
    min_measured: float,
) -> float:
    """The whole sequence's smoothing noise floor from the filled cores.

    Non-rigid motion needs a frame's neighbours only, so each core's motion is computed with
    one frame either side, over runs of valid frames as the smoothing splits them.
    """
    pooled = []
    t_count = windows[-1].core[1]
    start_phase(progress, len(windows), "mesh: noise floor")
    for w in windows:
        lo, hi = max(0, w.core[0] - 1), min(t_count, w.core[1] + 1)
        x, valid = filled.frames(lo, hi)
        measured = _fully_recovered(garment, load_frames, lo, hi)
        edges = np.flatnonzero(np.diff(np.r_[0, valid.astype(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a < 2:
                continue
            motion = non_rigidity(x[a:b], nbr, measured[a:b], min_measured)
            # A core frame's run here has two frames or more exactly when its run in the
            # whole sequence has, and holds the same neighbours of it: the same motion.
            core = slice(max(a, w.core[0] - lo) - a, min(b, w.core[1] - lo) - a)
            pooled.append(motion[core].ravel())
        advance(progress)
    pooled = np.concatenate(pooled or [np.zeros(0)])
    pooled = pooled[np.isfinite(pooled)]  # regions too little measured to align
    return float(np.percentile(pooled, 10)) if pooled.size else 0.0


def _assemble(faces, fills: list[dict], smooth: list[dict], t_count: int) -> MeshSequence:
    vertices = np.concatenate([p["vertices"] for p in smooth])
    observed = np.concatenate([p["observed"] for p in fills]).astype(bool)
    filled_by = np.concatenate([p["filled_by"] for p in fills]).astype(np.uint8)
    skipped = np.concatenate([np.asarray(p["skipped"], np.int64) for p in fills])
    if len(vertices) != t_count:
        raise ClothcapError(f"mesh parts hold {len(vertices)} frames, expected {t_count}")
    return MeshSequence(np.asarray(faces).copy(), vertices, observed, filled_by, skipped)
