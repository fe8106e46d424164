"""What each imperfection of a real rig costs: the ablation table of docs/studio.md.

Renders a short drop clip (frames 2-7 of the 48-frame drop, the sheet falling onto the cup
and folding over it; 6 cameras at 640x480, seed 0; the rig frames the whole clip) once per
row and palette, cached under ``CACHE/renders/``, then scores every row: ``clothcap
pattern measure``, ``clothcap acquire`` (ours, the default method) and ``clothcap acquire
--method paper``, each scored as ``clothcap evaluate`` scores it
(``real_camera_figures.figures``). The rows:

- ``clean``: the clean studio (``--camera clean``);
- each imperfection alone: the real camera with only ``light``, ``sensor``,
  ``colour_response``, ``fabric`` or ``lens`` on (``--camera real --imperfections X``;
  with none on it renders the clean studio's images exactly), the clean camera with a 1/60 s
  shutter (motion blur), the clean render delivered as JPEG q80 and H.264 3 Mbit/s
  (``redeliver``), the clean camera at ``--distance-scale 1.7`` (small markers), also as
  JPEG q80 and H.264;
- all together (1/250 s shutter) as PNG, JPEG q80 and H.264, and at the wide framing
  (``--distance-scale 1.7``) as PNG, JPEG q80 and H.264.

Each with the ``uniform`` and the ``camera`` palette. Renders run in this process, one at a
time, one worker (run the script under ``nice``); a cached render is reused (delete its
folder to render it again), scoring is re-run on every call (in ``CACHE/score/``, footage
linked, not copied), so the table can be regenerated after acquisition changes:

    nice -n 10 python benchmarks/real_camera_ablation.py CACHE [--rows a,b] [--palettes p]
    python benchmarks/real_camera_ablation.py CACHE --table   # the table of the saved scores
        [--older-than 2026-12-22T07:53:10]   # mark rows scored before a code change

Scores are appended to ``CACHE/scores.jsonl`` (the latest line per row, palette and method
counts); the markdown table is printed at the end.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import time
from pathlib import Path

from real_camera_figures import figures

from clothcap.synth.delivery import redeliver
from clothcap.synth.scenes import make_scene
from clothcap.synth.sensor import RealImperfections

#: The clip: frames 2-7 of the drop's 48 (markers move 20-50 mm per frame, up to 100 px).
FRAMES = range(2, 8)
SEED = 0
PALETTES = ("uniform", "camera")
WIDE = 1.7

#: Rendered captures: name -> make_scene keywords.
RENDERS = {
    "clean": {},
    "light": {"camera": "real", "imperfections": RealImperfections.only(["light"])},
    "sensor": {"camera": "real", "imperfections": RealImperfections.only(["sensor"])},
    "colour": {"camera": "real", "imperfections": RealImperfections.only(["colour_response"])},
    "fabric": {"camera": "real", "imperfections": RealImperfections.only(["fabric"])},
    "lens": {"camera": "real", "imperfections": RealImperfections.only(["lens"])},
    "blur60": {"shutter_s": 1 / 60},
    "small": {"distance_scale": WIDE},
    "all": {"camera": "real", "shutter_s": 1 / 250},
    "all_wide": {"camera": "real", "shutter_s": 1 / 250, "distance_scale": WIDE},
}

#: Table rows: (name, label, render, delivery); delivery ``png``, ``jpeg`` (q80) or ``mp4``
#: (3 Mbit/s), the compressed ones redelivered from the render's PNG footage.
ROWS = (
    ("clean", "clean studio", "clean", "png"),
    ("light", "light (soft, indirect)", "light", "png"),
    ("sensor", "sensor (Bayer, noise, 0.5 px blur)", "sensor", "png"),
    ("colour", "exposure, gain, white balance", "colour", "png"),
    ("fabric", "print on fabric", "fabric", "png"),
    ("lens", "lens distortion", "lens", "png"),
    ("blur60", "motion blur (1/60 s shutter)", "blur60", "png"),
    ("jpeg", "JPEG q80", "clean", "jpeg"),
    ("mp4", "H.264 3 Mbit/s", "clean", "mp4"),
    ("small", "small markers (distance x1.7)", "small", "png"),
    ("small_jpeg", "small markers, JPEG q80", "small", "jpeg"),
    ("small_mp4", "small markers, H.264 3 Mbit/s", "small", "mp4"),
    ("all", "all, 1/250 s, PNG", "all", "png"),
    ("all_jpeg", "all, 1/250 s, JPEG q80", "all", "jpeg"),
    ("all_mp4", "all, 1/250 s, H.264 3 Mbit/s", "all", "mp4"),
    ("all_wide", "all, wide, PNG", "all_wide", "png"),
    ("all_wide_jpeg", "all, wide, JPEG q80", "all_wide", "jpeg"),
    ("all_wide_mp4", "all, wide, H.264 3 Mbit/s", "all_wide", "mp4"),
)
METHODS = ("extended", "paper")
#: Inputs of a capture, linked from the render into a scoring folder (the rest is copied).
_LINKED = ("footage", "flat", "truth")
_COPIED = ("capture.toml", "calibration.toml", "pattern.json")


def _child_cpu() -> float:
    """CPU seconds of the finished child processes so far."""
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def render(cache: Path, name: str, palette: str) -> Path:
    """The cached render ``name`` with ``palette`` (rendered when missing).

    Parameters
    ----------
    cache : Path
        The cache folder.
    name : str
        A key of ``RENDERS``.
    palette : str
        ``uniform`` or ``camera``.

    Returns
    -------
    Path
        The capture folder (PNG footage).
    """
    out = cache / "renders" / f"{name}-{palette}"
    if (out / "truth" / "visibility.npz").exists():
        return out
    tmp = out.with_name(out.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    start = time.process_time()
    make_scene(
        "drop",
        tmp,
        seed=SEED,
        palette=palette,
        render_frames=FRAMES,
        workers=1,
        progress=False,
        **RENDERS[name],
    )
    tmp.rename(out)
    print(f"rendered {out}: {time.process_time() - start:.0f} CPU s", file=sys.stderr)
    return out


def delivered(cache: Path, name: str, palette: str, delivery: str) -> Path:
    """The render ``name`` delivered as ``delivery`` (``png``: the render itself).

    Parameters
    ----------
    cache : Path
    name, palette : str
    delivery : str
        ``png``, ``jpeg`` (q80) or ``mp4`` (3 Mbit/s).

    Returns
    -------
    Path
    """
    src = render(cache, name, palette)
    if delivery == "png":
        return src
    out = cache / "renders" / f"{name}-{palette}-{delivery}"
    if not (out / "capture.toml").exists():
        tmp = out.with_name(out.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        if delivery == "jpeg":
            redeliver(src, tmp, jpeg_quality=80)
        else:
            redeliver(src, tmp, video_bitrate=3_000_000)
        tmp.rename(out)
    return out


def _clothcap(*args: str) -> None:
    """Run ``clothcap ARGS`` with this interpreter (stderr kept for failures)."""
    cmd = [sys.executable, "-m", "clothcap.cli", *args]
    done = subprocess.run(cmd, capture_output=True, text=True, env=os.environ)
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-1:] or ["(no message)"]
        raise RuntimeError(f"{' '.join(args)}: exit {done.returncode}: {tail[0]}")


def score(cache: Path, row: tuple, palette: str) -> list[dict]:
    """Measure, acquire (ours, then the paper's) and score one row.

    Parameters
    ----------
    cache : Path
    row : tuple
        An entry of ``ROWS``.
    palette : str

    Returns
    -------
    list of dict
        One record per method (``real_camera_figures.figures`` plus row, palette, method and
        the CPU seconds of measure and acquire), or one with ``error`` when a stage fails.
    """
    key, _, name, delivery = row
    src = delivered(cache, name, palette, delivery)
    cap = cache / "score" / f"{key}-{palette}"
    shutil.rmtree(cap, ignore_errors=True)
    cap.mkdir(parents=True)
    for sub in _LINKED:
        if (src / sub).exists():
            (cap / sub).symlink_to((src / sub).resolve(), target_is_directory=True)
    for sub in _COPIED:
        shutil.copy2(src / sub, cap / sub)
    base = {"row": key, "palette": palette, "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
    cpu = _child_cpu()
    try:
        _clothcap("pattern", "measure", str(cap))
    except RuntimeError as exc:
        return [{**base, "method": m, "error": str(exc)} for m in METHODS]
    measure_cpu = _child_cpu() - cpu
    records = []
    for method in METHODS:
        cpu = _child_cpu()
        try:
            _clothcap("acquire", str(cap), "--method", method, "--force")
            record = figures(cap)
        except RuntimeError as exc:
            records.append({**base, "method": method, "error": str(exc)})
            continue
        record.update(base, method=method, measure_cpu_s=round(measure_cpu, 1))
        record["acquire_cpu_s"] = round(_child_cpu() - cpu, 1)
        records.append(record)
    return records


def _latest(cache: Path) -> dict:
    """(row, palette, method) -> the latest saved record."""
    out = {}
    path = cache / "scores.jsonl"
    if path.exists():
        for line in path.read_text().splitlines():
            rec = json.loads(line)
            out[rec["row"], rec["palette"], rec["method"]] = rec
    return out


def _cells(rec: dict | None) -> list[str]:
    if rec is None:
        return ["-"] * 4
    if "error" in rec:
        return [f"failed: {rec['error']}", "", "", ""]
    recovered = rec["recovered_of_visible"]
    return [
        f"{recovered:.4f}",
        f"{100 * rec['mislabelled']:.2f}%",
        f"{rec['rmse_mm']:.2f}" if recovered > 0 else "-",
        f"{rec['worst_frame_over_median']:.2f}" if recovered > 0 else "-",
    ]


def table(cache: Path, palettes=PALETTES, older_than: str | None = None) -> str:
    """The markdown table of the saved scores, one block of rows per palette.

    Parameters
    ----------
    cache : Path
    palettes : sequence of str
    older_than : str, optional
        ISO time: rows scored before it are marked with a dagger.

    Returns
    -------
    str
    """
    saved = _latest(cache)
    head = (
        "| palette | imperfection | median marker px | colour sigma | ours: recovered of "
        "visible | mislabelled | RMSE mm | worst / median | paper: recovered of visible | "
        "mislabelled | RMSE mm | worst / median |"
    )
    lines = [head, "|" + "---|" * 12]
    for palette in palettes:
        for key, label, _, _ in ROWS:
            ours = saved.get((key, palette, "extended"))
            paper = saved.get((key, palette, "paper"))
            if ours is None and paper is None:
                continue
            any_rec = ours if ours is not None and "error" not in ours else paper
            px = sigma = "-"
            if any_rec is not None and "error" not in any_rec:
                px = f"{any_rec['median_visible_marker_px']:.0f}"
                sigma = f"{any_rec['colour_sigma']:.4f}" if any_rec["colour_sigma"] else "-"
            times = [r["time"] for r in (ours, paper) if r is not None]
            if older_than is not None and min(times) < older_than:
                label += " †"
            cells = [palette, label, px, sigma, *_cells(ours), *_cells(paper)]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("cache", type=Path, help="folder of the renders and scores")
    parser.add_argument("--rows", default=None, help="comma-separated row names, in order [all]")
    parser.add_argument("--palettes", default=",".join(PALETTES))
    parser.add_argument("--render-only", action="store_true", help="render, do not score")
    parser.add_argument("--table", action="store_true", help="print the saved scores' table")
    parser.add_argument("--older-than", default=None, help="--table: mark rows scored before")
    args = parser.parse_args()
    palettes = [p for p in args.palettes.split(",") if p]
    if args.table:
        print(table(args.cache, palettes, args.older_than))
        return
    by_key = {r[0]: r for r in ROWS}
    wanted = list(by_key) if args.rows is None else args.rows.split(",")
    if not set(wanted) <= set(by_key):
        parser.error(f"unknown rows; choose from {', '.join(by_key)}")
    rows = [by_key[k] for k in wanted]  # in the order given
    args.cache.mkdir(parents=True, exist_ok=True)
    for palette in palettes:
        for row in rows:
            if args.render_only:
                delivered(args.cache, row[2], palette, row[3])
                continue
            for rec in score(args.cache, row, palette):
                with open(args.cache / "scores.jsonl", "a") as f:
                    f.write(json.dumps(rec) + "\n")
                print(json.dumps(rec), file=sys.stderr)
    if not args.render_only:
        print(table(args.cache, palettes))


if __name__ == "__main__":
    main()
