"""The report's plots: matplotlib figures rendered to SVG text (Agg canvas, no pyplot state).

Each function takes plain data and returns a complete SVG document as a string.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection, PolyCollection
from matplotlib.figure import Figure

from clothcap.correspond.budget import information_budget

_RC = {"svg.fonttype": "none", "svg.hashsalt": "clothcap", "font.size": 9.0}
_BLUE, _GREEN, _RED, _GREY = "#2e6fbd", "#3a9a4a", "#c8423b", "#555555"


def _svg(fig: Figure) -> str:
    FigureCanvasAgg(fig)
    buf = io.StringIO()
    with matplotlib.rc_context(_RC):
        fig.savefig(buf, format="svg", bbox_inches="tight", metadata={"Date": None})
    return buf.getvalue()


def _figure(width_in: float, height_in: float, nrows: int = 1) -> tuple[Figure, list]:
    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(width_in, height_in), layout="constrained")
        axes = fig.subplots(nrows, 1, sharex=True, squeeze=False)[:, 0]
    return fig, list(axes)


def _label(key: str) -> str:
    return key.replace("_", " ")


def _frame_axes(axes: list, fps: float | None) -> None:
    """Frame numbers along the bottom panel; seconds along the top one when ``fps`` is known."""
    axes[-1].set_xlabel("frame")
    if fps:
        top = axes[0].secondary_xaxis("top", functions=(lambda f: f / fps, lambda s: s * fps))
        top.set_xlabel("seconds")


def plot_per_frame(per_frame: Mapping[str, np.ndarray], fps: float | None = None) -> str:
    """One panel per series against frame number (e.g. recovered percentage, hole fraction).

    Parameters
    ----------
    per_frame : mapping of str to (T,) float
        Series name -> one value per frame (non-empty).
    fps : float, frames per second, optional
        When given a second axis shows seconds.

    Returns
    -------
    str
        The figure as SVG text.
    """
    if not per_frame:
        raise ValueError("per_frame is empty")
    series = {k: np.asarray(v, dtype=np.float64).ravel() for k, v in per_frame.items()}
    fig, axes = _figure(7.5, 1.0 + 1.4 * len(series), nrows=len(series))
    for ax, (name, values) in zip(axes, series.items(), strict=True):
        ax.plot(np.arange(len(values)), values, color=_BLUE, lw=1.2)
        ax.set_ylabel(_label(name))
        ax.grid(alpha=0.3)
        if np.isfinite(values).any():
            ax.axhline(np.nanmean(values), color=_GREY, lw=0.8, ls="--")
    _frame_axes(axes, fps)
    return _svg(fig)


def plot_runs(
    frames: Sequence[int], runs: Mapping[str, Mapping[str, np.ndarray]], fps: float | None = None
) -> str:
    """Several runs' per-frame series on shared panels, one line per run (e.g. tracked and
    per-frame identification of the same footage).

    Parameters
    ----------
    frames : sequence of int
        The frame numbers (x axis), T of them.
    runs : mapping of str to mapping of str to (T,) float
        Run label -> series name -> one value per frame (NaN: the run has no such frame);
        every run has the same series names (at least one run and one series).
    fps : float, frames per second, optional
        When given a second axis shows seconds.

    Returns
    -------
    str
        The figure as SVG text.
    """
    if not runs:
        raise ValueError("runs is empty")
    names = list(next(iter(runs.values())))
    if not names or any(list(r) != names for r in runs.values()):
        raise ValueError("every run must have the same, non-empty, series")
    x = np.asarray(frames, dtype=np.float64)
    colours = (_BLUE, _RED, _GREEN, _GREY)
    fig, axes = _figure(7.5, 1.2 + 1.6 * len(names), nrows=len(names))
    for ax, name in zip(axes, names, strict=True):
        for k, (label, series) in enumerate(runs.items()):
            values = np.asarray(series[name], dtype=np.float64).ravel()
            if values.shape != x.shape:
                raise ValueError(f"run {label!r}: {name} has {values.size} values, not {x.size}")
            ax.plot(x, values, color=colours[k % len(colours)], lw=1.2, label=label)
        ax.set_ylabel(_label(name))
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower left", fontsize=8, frameon=False)
    _frame_axes(axes, fps)
    return _svg(fig)


def plot_motion_blur(
    frames: Sequence[int], blur_px: Mapping[str, np.ndarray], blurred_px: float
) -> str:
    """Each camera's motion blur over the frames, the threshold of a blurred image dashed.

    Parameters
    ----------
    frames : sequence of int
        The frame numbers (x axis).
    blur_px : mapping of str to (T,) float, pixels
        Camera name -> median blur per frame (NaN: not measured); non-empty.
    blurred_px : float, pixels
        The blur from which an image counts as blurred.

    Returns
    -------
    str
        The figure as SVG text.
    """
    if not blur_px:
        raise ValueError("blur_px is empty")
    fig, (ax,) = _figure(7.5, 2.6)
    x = np.asarray(frames)
    for name, values in blur_px.items():
        ax.plot(x, np.asarray(values, dtype=np.float64), lw=1.2, marker=".", label=name)
    ax.axhline(blurred_px, color=_RED, lw=0.8, ls="--")
    ax.set_xlabel("frame")
    ax.set_ylabel("motion blur, px (median)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(ncol=min(len(blur_px), 6), fontsize=7, loc="upper right")
    return _svg(fig)


def plot_detections_per_camera(per_camera: Mapping[str, float | np.ndarray]) -> str:
    """Bars of the mean detections per camera, whiskers from the fewest to the most.

    Parameters
    ----------
    per_camera : mapping of str to float or (T,) float
        Camera name -> detections, a count or counts per frame (non-empty).

    Returns
    -------
    str
        The figure as SVG text.
    """
    if not per_camera:
        raise ValueError("per_camera is empty")
    names = list(per_camera)
    values = [np.asarray(per_camera[n], dtype=np.float64).ravel() for n in names]
    mean = np.array([v.mean() for v in values])
    low = mean - np.array([v.min() for v in values])
    high = np.array([v.max() for v in values]) - mean
    fig, (ax,) = _figure(max(4.0, 0.45 * len(names) + 2.0), 2.8)
    x = np.arange(len(names))
    ax.bar(x, mean, color=_BLUE, yerr=np.stack([low, high]), capsize=3, ecolor=_GREY)
    ax.set_xticks(x, names, rotation=45 if len(names) > 8 else 0, ha="right")
    ax.set_ylabel("detections per frame")
    ax.grid(axis="y", alpha=0.3)
    return _svg(fig)


def plot_reprojection_histogram(reprojection_px: np.ndarray, bins: int = 60) -> str:
    """Histogram of reprojection errors with the median and 95th percentile marked.

    Parameters
    ----------
    reprojection_px : (n,) float, pixels
        The errors (non-finite ones are left out; some must be finite).
    bins : int
        Histogram bins.

    Returns
    -------
    str
        The figure as SVG text.
    """
    err = np.asarray(reprojection_px, dtype=np.float64).ravel()
    err = err[np.isfinite(err)]
    if len(err) == 0:
        raise ValueError("reprojection_px has no finite values")
    med, p95 = np.percentile(err, [50, 95])
    fig, (ax,) = _figure(6.0, 2.8)
    ax.hist(err, bins=bins, range=(0.0, max(float(err.max()), 1e-6)), color=_BLUE)
    ax.axvline(med, color=_GREEN, lw=1.2, label=f"median {med:.2f} px")
    ax.axvline(p95, color=_RED, lw=1.2, ls="--", label=f"95th percentile {p95:.2f} px")
    ax.set_xlabel("reprojection error (pixels)")
    ax.set_ylabel("observations")
    ax.legend(frameon=False)
    return _svg(fig)


def budget_rows(budget_iterations: Sequence[Mapping]) -> list[dict]:
    """The figure 6 quantities of each correspondence iteration, filled in.

    Parameters
    ----------
    budget_iterations : sequence of mapping
        Dicts with ``n_neighbours`` (N) and ``colour_bits`` (C), optionally ``strain_bits``
        (S), ``ambiguity_bits`` (A, else what ``information_bits`` leaves out, else 0),
        ``information_bits`` (I, else ``(N + 1) C + S - A``) and ``label``; other keys (e.g.
        the rest of ``asdict(IterationStats)``) are ignored.

    Returns
    -------
    list of dict
        Per iteration: label, n_neighbours, colour_bits, strain_bits, ambiguity_bits,
        information_bits.
    """
    rows = []
    for i, it in enumerate(budget_iterations):
        if "n_neighbours" not in it or "colour_bits" not in it:
            raise ValueError(f"budget iteration {i} needs n_neighbours and colour_bits")
        n = int(it["n_neighbours"])
        c = float(it["colour_bits"])
        s = float(it.get("strain_bits", 0.0))
        total = it.get("information_bits")
        if "ambiguity_bits" in it:
            a = float(it["ambiguity_bits"])
        else:  # A is what the given total leaves out (e.g. from correspond's IterationStats)
            a = 0.0 if total is None else information_budget(n, c, s) - float(total)
        total = information_budget(n, c, s, a) if total is None else float(total)
        label = str(it.get("label", f"iteration {i + 1}"))
        rows.append(
            {
                "label": label,
                "n_neighbours": n,
                "colour_bits": c,
                "strain_bits": s,
                "ambiguity_bits": a,
                "information_bits": total,
            }
        )
    return rows


def plot_information_budget(
    budget_iterations: Sequence[Mapping], bits_needed: float | None = None
) -> str:
    """Bits per iteration (paper figure 6): colour (N+1)C and strain S up, ambiguity A down.

    Parameters
    ----------
    budget_iterations : sequence of mapping
        See :func:`budget_rows` (non-empty).
    bits_needed : float, bits, optional
        log2 M, drawn as the line the total must stay above.

    Returns
    -------
    str
        The figure as SVG text.
    """
    rows = budget_rows(budget_iterations)
    if not rows:
        raise ValueError("budget_iterations is empty")
    colour = np.array([(r["n_neighbours"] + 1) * r["colour_bits"] for r in rows])
    strain = np.array([r["strain_bits"] for r in rows])
    ambiguity = np.array([r["ambiguity_bits"] for r in rows])
    total = np.array([r["information_bits"] for r in rows])
    x = np.arange(len(rows))
    fig, (ax,) = _figure(max(4.5, 1.1 * len(rows) + 2.5), 3.2)
    ax.bar(x, colour, 0.6, color=_BLUE, label="colour (N+1) C")
    ax.bar(x, strain, 0.6, bottom=colour, color=_GREEN, label="strain S")
    ax.bar(x, -ambiguity, 0.6, color=_RED, label="ambiguity -A")
    ax.plot(x, total, "kD", ms=5, label="total I")
    for xi, ti, top in zip(x, total, colour + strain, strict=True):
        ax.annotate(
            f"I = {ti:.1f}", (xi, top), textcoords="offset points", xytext=(0, 4), ha="center"
        )
    if bits_needed is not None:
        ax.axhline(bits_needed, color="k", ls="--", lw=1.0, label=f"bits needed {bits_needed:.1f}")
    ax.axhline(0.0, color=_GREY, lw=0.6)
    ax.set_xticks(x, [f"{r['label']}\nN={r['n_neighbours']}" for r in rows])
    ax.set_ylabel("bits")
    ax.set_ylim(top=max(float(np.max(colour + strain)), float(bits_needed or 0.0)) * 1.12)
    ax.legend(frameon=False, fontsize=8, ncol=3, loc="lower center", bbox_to_anchor=(0.5, 1.0))
    return _svg(fig)


def plot_stage_seconds(stage_seconds: Mapping[str, float]) -> str:
    """Horizontal bars of the wall-clock time spent in each stage.

    Parameters
    ----------
    stage_seconds : mapping of str to float, seconds
        Stage name -> seconds, finite and >= 0 (non-empty).

    Returns
    -------
    str
        The figure as SVG text.
    """
    if not stage_seconds:
        raise ValueError("stage_seconds is empty")
    names = list(stage_seconds)
    secs = np.array([float(stage_seconds[n]) for n in names])
    if np.any(secs < 0) or not np.all(np.isfinite(secs)):
        raise ValueError("stage_seconds must be finite and >= 0")
    fig, (ax,) = _figure(6.0, 0.9 + 0.35 * len(names))
    y = np.arange(len(names))[::-1]
    ax.barh(y, secs, color=_BLUE)
    ax.set_yticks(y, names)
    for yi, s in zip(y, secs, strict=True):
        ax.annotate(f" {s:.1f} s", (s, yi), va="center", fontsize=8)
    ax.set_xlim(right=max(float(secs.max()), 1e-9) * 1.18)
    ax.set_xlabel(f"seconds (total {secs.sum():.1f} s)")
    return _svg(fig)


def plot_basis_poses(
    meshes: np.ndarray,
    faces: np.ndarray,
    joints: np.ndarray,
    joint_parents: Sequence[int] | np.ndarray,
    frames: Sequence[int] | np.ndarray,
    face_groups: np.ndarray | None = None,
    columns: int = 9,
) -> bytes:
    """A contact sheet of basis poses with their skeletons (the paper's figure 12), as PNG.

    Every pose is seen from the same three-quarter view (the typical pose's principal axes:
    the longest one up) and at the same scale, the triangles shaded by their normals and drawn
    back to front.

    Parameters
    ----------
    meshes : (k, V, 3) float, metres
        Each pose in its skeleton's root frame.
    faces : (M, 3) int
        The triangles.
    joints : (k, J, 3) float, metres
        Joint positions, root frame.
    joint_parents : (J,) int
        Parent of each joint, -1 for the root.
    frames : (k,) int
        The capture frame of each pose (the panels' titles).
    face_groups : (M,) int, optional
        E.g. the pattern panel of each triangle (one colour each).
    columns : int
        Panels per row.

    Returns
    -------
    bytes
        The PNG file.

    See Also
    --------
    clothcap.retarget.basis.select_basis
    """
    meshes = np.asarray(meshes, dtype=np.float64)
    faces = np.asarray(faces)
    joints = np.asarray(joints, dtype=np.float64)
    parents = np.asarray(joint_parents)
    k = len(meshes)
    if meshes.ndim != 3 or meshes.shape[2] != 3 or k == 0 or not np.isfinite(meshes).all():
        raise ValueError(f"meshes must be finite (k, V, 3) with k > 0, got {meshes.shape}")
    if joints.shape[:1] != (k,) or joints.shape[2:] != (3,) or len(frames) != k:
        raise ValueError("joints must be (k, J, 3) and frames (k,), one per mesh")
    groups = np.zeros(len(faces), np.int64) if face_groups is None else np.asarray(face_groups)
    # A three-quarter view: the typical pose's longest axis up, turned 35 degrees about it.
    centred = meshes[0] - meshes[0].mean(axis=0)
    axes = np.linalg.svd(centred, full_matrices=False)[2]  # rows: principal axes
    up, side, depth = axes[0], axes[1], axes[2]
    if up @ (joints[0, np.flatnonzero(parents >= 0)].mean(axis=0) - joints[0, 0]) > 0:
        up = -up  # the legs hang down from the root
    turn = np.radians(35.0)
    right = np.cos(turn) * side + np.sin(turn) * depth
    toward = -np.sin(turn) * side + np.cos(turn) * depth
    light = toward + 0.5 * up
    light /= np.linalg.norm(light)
    palette = np.array([[0.30, 0.50, 0.80], [0.30, 0.65, 0.40], [0.75, 0.60, 0.35], [0.6] * 3])
    base = palette[groups % len(palette)]
    project = np.stack([right, up], axis=1)  # (3, 2)
    lo = np.min([m @ project for m in meshes], axis=(0, 1))
    hi = np.max([m @ project for m in meshes], axis=(0, 1))
    pad = 0.05 * float(np.max(hi - lo))
    rows = int(np.ceil(k / columns))
    cols = min(columns, k)
    aspect = (hi[1] - lo[1] + 2 * pad) / (hi[0] - lo[0] + 2 * pad)
    with matplotlib.rc_context(_RC):
        fig = Figure(figsize=(1.4 * cols, rows * (1.4 * aspect + 0.15)))
        grid = fig.subplots(rows, cols, squeeze=False)
        for ax in grid.ravel():
            ax.set_axis_off()
        for i in range(k):
            ax = grid.ravel()[i]
            tri = meshes[i][faces]  # (M, 3, 3)
            normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
            shade = 0.35 + 0.65 * np.abs(normal @ light)
            order = np.argsort(tri.mean(axis=1) @ toward)  # far first (toward the viewer last)
            colours = np.clip(base[order] * shade[order, None], 0, 1)
            ax.add_collection(  # edges in the face colour close the hairlines between faces
                PolyCollection(
                    (tri @ project)[order], facecolors=colours, edgecolors=colours, linewidths=0.3
                )
            )
            bones = [
                (joints[i, p] @ project, joints[i, j] @ project)
                for j, p in enumerate(parents)
                if p >= 0
            ]
            ax.add_collection(LineCollection(bones, colors="#222222", linewidths=0.8))
            ax.plot(*(joints[i] @ project).T, "o", color="#c8423b", ms=1.5)
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad)
            ax.set_aspect("equal")
            ax.set_title(f"frame {int(frames[i])}", fontsize=7, pad=1)
        fig.subplots_adjust(left=0.01, right=0.99, bottom=0.01, top=0.97, wspace=0.02, hspace=0.1)
        FigureCanvasAgg(fig)
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    return buf.getvalue()
