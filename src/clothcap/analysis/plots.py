"""The report's plots: matplotlib figures rendered to SVG text (Agg canvas, no pyplot state).

Each function takes plain data and returns a complete SVG document as a string.
"""

from __future__ import annotations

import io
from collections.abc import Mapping, Sequence

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from clothcap.analysis.budget import information_budget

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


def plot_per_frame(per_frame: Mapping[str, np.ndarray], fps: float | None = None) -> str:
    """One panel per series against frame number (e.g. recovered percentage, hole fraction).

    per_frame : name -> (T,) float, one value per frame
    fps : frames per second; when given a second axis shows seconds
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
    axes[-1].set_xlabel("frame")
    if fps:
        top = axes[0].secondary_xaxis("top", functions=(lambda f: f / fps, lambda s: s * fps))
        top.set_xlabel("seconds")
    return _svg(fig)


def plot_detections_per_camera(per_camera: Mapping[str, float | np.ndarray]) -> str:
    """Bars of the mean detections per camera, whiskers from the fewest to the most.

    per_camera : camera name -> detections, a count or (T,) counts per frame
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

    reprojection_px : (n,) float, pixels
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

    budget_iterations : dicts with ``n_neighbours`` (N) and ``colour_bits`` (C), optionally
        ``strain_bits`` (S), ``ambiguity_bits`` (A, else what ``information_bits`` leaves
        out, else 0), ``information_bits`` (I, else ``(N + 1) C + S - A``) and ``label``;
        other keys (e.g. the rest of ``asdict(IterationStats)``) are ignored
    returns : dicts with label, n_neighbours, colour_bits, strain_bits, ambiguity_bits,
        information_bits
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

    budget_iterations : see :func:`budget_rows`
    bits_needed : log2 M, drawn as the line the total must stay above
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

    stage_seconds : stage name -> seconds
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
