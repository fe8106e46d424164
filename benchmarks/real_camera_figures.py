"""Acquisition figures of processed synthetic captures, one row each (docs/studio.md).

For every CAPTURE already run (``clothcap run CAPTURE``): recovered of visible, mislabelled,
RMSE (``clothcap evaluate``'s definitions), the worst frame's recovered-of-visible over the
sequence median, the colour model's sigma (pattern.json, from ``pattern measure``) and the
median visible marker's pixel count (truth/visibility.npz). Run:

    python benchmarks/real_camera_figures.py CAP [CAP ...]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from clothcap.analysis.evaluate import (
    evaluate_acquisition,
    load_truth,
    score_frame,
    visible_markers,
)
from clothcap.store.capture import open_capture
from clothcap.store.results import load_results


def figures(root: Path) -> dict:
    """The row of one processed capture."""
    cap = open_capture(root, check_footage=False)
    results = load_results(cap)
    scores = evaluate_acquisition(cap, results)
    truth = load_truth(cap)
    visible = visible_markers(truth["visible_fraction"])
    index = {int(f): i for i, f in enumerate(truth["frames"])}
    per_frame = []
    for frame, res in sorted(results.items()):
        s = score_frame(res, truth["marker_centres"][index[frame]], visible[index[frame]])
        per_frame.append(s["visible_recovered"] / max(s["visible"], 1))
    with np.load(root / "truth" / "visibility.npz") as f:
        pixels = f["visible_pixels"]
    synthetic = cap.info.extra.get("synthetic", {})
    return {
        "capture": str(root),
        "camera": synthetic.get("camera", "clean"),
        "delivery": "mp4"
        if cap.info.footage == "video"
        else (f"jpeg q{synthetic['jpeg_quality']}" if synthetic.get("jpeg_quality") else "png"),
        "frames": len(results),
        "median_visible_marker_px": float(np.median(pixels[pixels > 0])),
        "recovered_of_visible": round(scores["recovered_fraction_of_visible"], 4),
        "mislabelled": round(scores["mislabeled_fraction"], 4),
        "rmse_mm": round(scores["rmse_mm"], 2),
        "worst_frame_over_median": round(min(per_frame) / max(np.median(per_frame), 1e-9), 3),
        "worst_frame": round(min(per_frame), 4),
        "colour_sigma": cap.pattern.colour_sigma,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("captures", type=Path, nargs="+")
    for root in parser.parse_args().captures:
        print(json.dumps(figures(root)))


if __name__ == "__main__":
    main()
