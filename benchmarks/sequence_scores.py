"""Every frame of processed synthetic captures scored against the ground truth, one line each.

For every CAPTURE (acquired): recovered of visible over the sequence, the median frame and the
worst (and it over the median), mislabelled (of the recovered points) with the counts of the
first and the last quarter of the frames, as docs/reliability.md's tracking tables give
them (``clothcap.analysis.evaluate.score_frame``, as ``clothcap evaluate``). Run:

    python benchmarks/sequence_scores.py CAP [CAP ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from clothcap.analysis.evaluate import load_truth, score_frame, visible_markers
from clothcap.store.capture import open_capture
from clothcap.store.results import load_results


def sequence_scores(root: Path) -> str:
    """The line of one capture."""
    cap = open_capture(root, check_footage=False)
    results = load_results(cap)
    truth = load_truth(cap)
    visible = visible_markers(truth["visible_fraction"])
    index = {int(f): i for i, f in enumerate(truth["frames"])}
    rows = []
    for frame, res in sorted(results.items()):
        t = index[frame]
        s = score_frame(res, truth["marker_centres"][t], visible[t])
        rows.append(
            (
                s["visible_recovered"] / max(s["visible"], 1),
                s["mislabeled"],
                s["recovered"],
                s["visible_recovered"],
                s["visible"],
            )
        )
    a = np.array(rows, dtype=float)
    q = max(1, len(a) // 4)
    median = float(np.median(a[:, 0]))
    worst = float(a[:, 0].min())
    return (
        f"{root}: frames {len(a)} of visible {a[:, 3].sum() / a[:, 4].sum():.4f} "
        f"median {median:.4f} worst {worst:.4f} ({worst / median:.3f}) "
        f"mislabelled {100 * a[:, 1].sum() / a[:, 2].sum():.3f}% ({int(a[:, 1].sum())}; "
        f"Q1 {int(a[:q, 1].sum())} / Q4 {int(a[-q:, 1].sum())})"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("captures", nargs="+", type=Path)
    for root in parser.parse_args().captures:
        print(sequence_scores(root))


if __name__ == "__main__":
    main()
