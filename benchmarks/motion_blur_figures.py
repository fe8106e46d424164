"""Motion blur measured from the images against synthetic captures' truth (docs/reliability.md).

For every CAPTURE (``clothcap synth``): per camera and frame, the truth blur (the median,
over the markers visible there with 20+ pixels, of each marker's image motion over the
shutter: ``truth/markers.npz`` interpolated linearly across ``motion_blur`` of the frame, as
the studio renders it) and ``estimate_motion_blur`` of the footage image; then the mean and
mean absolute error, the worst, and how many images read as blurred (``BLURRED_PX``). Run:

    python benchmarks/motion_blur_figures.py CAP [CAP ...] [--table]
"""

from __future__ import annotations

import argparse
import time
import tomllib
from pathlib import Path

import numpy as np

from clothcap.detect.blur import BLURRED_PX, estimate_motion_blur
from clothcap.store.capture import open_capture


def truth_blur(root: Path) -> np.ndarray:
    """(T, cameras) the median image motion of the visible markers over the shutter (px)."""
    cap = open_capture(root, check_footage=False)
    synthetic = tomllib.loads((root / "capture.toml").read_text()).get("synthetic", {})
    shutter = float(synthetic.get("motion_blur", 0.0))
    centres = np.load(root / "truth" / "markers.npz")["marker_centres"]
    visible = np.load(root / "truth" / "visibility.npz")["visible_pixels"]
    n = len(centres)

    def at(t: float) -> np.ndarray:
        t = float(np.clip(t, 0, n - 1))
        i = min(int(np.floor(t)), max(n - 2, 0))
        a = t - i
        return centres[i] if n == 1 else (1 - a) * centres[i] + a * centres[i + 1]

    out = np.full((n, len(cap.cameras)), np.nan)
    for t in range(n):
        a, b = at(t - shutter / 2), at(t + shutter / 2)
        for ci, cam in enumerate(cap.cameras):
            sel = visible[t, ci] >= 20
            if sel.sum() >= 5:
                out[t, ci] = np.median(
                    np.linalg.norm(cam.project(b[sel]) - cam.project(a[sel]), axis=1)
                )
    return out


def figures(root: Path, table: bool = False) -> dict:
    """The row of one capture."""
    cap = open_capture(root, check_footage=False)
    truth = truth_blur(root)
    est = np.full_like(truth, np.nan)
    cpu = 0.0
    for i, frame in enumerate(cap.info.frames):
        for ci, name in enumerate(cap.camera_names):
            image = cap.read_frame(name, frame)
            t0 = time.process_time()
            est[i, ci] = estimate_motion_blur(image).length_px
            cpu += time.process_time() - t0
        if table:
            print(
                f"{frame:4d} "
                + "  ".join(f"{a:4.1f}/{b:4.1f}" for a, b in zip(truth[i], est[i], strict=True))
            )
    ok = np.isfinite(truth)
    err = (est - truth)[ok]
    big = ok & (truth >= BLURRED_PX)
    return {
        "capture": str(root),
        "images": int(ok.sum()),
        "truth_px": f"{np.nanmin(truth):.1f}-{np.nanmax(truth):.1f}",
        "mean_error_px": round(float(err.mean()), 2),
        "mean_abs_error_px": round(float(np.abs(err).mean()), 2),
        "worst_abs_error_px": round(float(np.abs(err).max()), 2),
        "truth_blurred_images": int(big.sum()),
        "read_blurred_images": int((est[ok] >= BLURRED_PX).sum()),
        "cpu_s_per_image": round(cpu / max(est.size, 1), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("captures", nargs="+", type=Path)
    parser.add_argument("--table", action="store_true", help="print truth/estimate per image")
    args = parser.parse_args()
    for root in args.captures:
        print(figures(root, args.table))


if __name__ == "__main__":
    main()
