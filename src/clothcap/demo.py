"""The demo (``clothcap demo``): a synthetic drop capture, ``clothcap run`` on it and its
ground-truth scores. A composition of the studio, the main job and the evaluation, so it
sits with the main job (``clothcap.workflow``) above them all; apart from it so that
``clothcap run`` does not import the studio.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path

from clothcap.analysis.evaluate import evaluate_acquisition
from clothcap.errors import ClothcapError
from clothcap.io.atomic import write_text_atomic
from clothcap.store.capture import open_capture
from clothcap.store.layout import evaluation_path
from clothcap.store.results import load_results
from clothcap.synth.defaults import DEMO_WORKERS
from clothcap.synth.scenes import make_scene
from clothcap.workflow import run_capture


def run_demo(
    out: str | os.PathLike, *, n_frames: int | None = None, workers: int = DEMO_WORKERS
) -> Iterator[str]:
    """The demo: synth drop, then ``run_capture`` and the ground-truth scores.

    Parameters
    ----------
    out : folder of the demo; the capture is ``OUT/drop`` (reused if it has ``n_frames``)
    n_frames : frames of the drop (the scene's default if None)
    workers : processes for rendering and acquisition

    Yields
    ------
    str
        Progress lines; the scores are written to ``OUT/drop/evaluation.json``.
    """
    out = Path(out)
    root = out / "drop"
    try:
        capture = open_capture(root)
        if n_frames is not None and capture.info.n_frames != n_frames:
            raise ClothcapError("different length")
        yield f"{root}: using the existing drop capture"
    except ClothcapError:
        make_scene("drop", root, n_frames=n_frames, workers=workers, force=True)
        capture = open_capture(root)
        yield f"{root}: synthetic drop capture, {capture.info.n_frames} frames"
    yield from run_capture(capture, workers=workers, progress=True)
    capture = open_capture(root)
    scores = evaluate_acquisition(capture, load_results(capture))
    write_text_atomic(evaluation_path(root), json.dumps(scores, indent=1))
    yield (
        f"{root / 'correspond'}: {scores['markers_recovered']:.0f} of {scores['markers_total']} "
        f"markers recovered per frame ({100 * scores['recovered_fraction_of_visible']:.1f}% of "
        f"the visible ones), {100 * scores['mislabeled_fraction']:.2f}% mislabelled, "
        f"RMSE {scores['rmse_mm']:.2f} mm"
    )
    yield f"{evaluation_path(root)}: all scores"


__all__ = ["run_demo"]
