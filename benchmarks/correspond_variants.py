"""Correspondence variants on an acquired synthetic capture's saved detections.

Recovered of visible, mislabelled and the worst frame (``clothcap evaluate``'s definitions)
for each variant of ``CorrespondParams``, on the detections ``clothcap acquire`` saved
(``detect/``), so only correspondence reruns; ``--sigma`` replaces pattern.json's colour
sigma. Used for docs/studio.md's sleeve figures. Run:

    python benchmarks/correspond_variants.py CAP 0,3,12 \\
        'wide=CorrespondParams(guided=GuidedParams(max_offset=0.15))' [--sigma 0.028]
"""

from __future__ import annotations

import argparse
import time

from clothcap.analysis.evaluate import load_truth, score_frame, visible_markers
from clothcap.correspond.guided import GuidedParams
from clothcap.correspond.iterate import CorrespondParams, correspond_frame
from clothcap.correspond.strain import rest_distances
from clothcap.detect import DetectParams, load_detections, prepare_image
from clothcap.stages.acquire import footage_detect_params
from clothcap.store.capture import open_capture
from clothcap.store.layout import detections_path


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("capture")
    parser.add_argument("frames", help="comma-separated frame numbers")
    parser.add_argument("variants", nargs="*", help="NAME=CorrespondParams(...)")
    parser.add_argument("--sigma", type=float, default=None)
    args = parser.parse_args()
    names = {"CorrespondParams": CorrespondParams, "GuidedParams": GuidedParams}
    variants = {"base": CorrespondParams()}
    for spec in args.variants:
        name, expr = spec.split("=", 1)
        variants[name] = eval(expr, names)  # noqa: S307 - a benchmark's own command line
    cap = open_capture(args.capture, check_footage=False)
    sigma = args.sigma or cap.pattern.colour_sigma
    truth = load_truth(cap)
    visible = visible_markers(truth["visible_fraction"])
    index = {int(f): i for i, f in enumerate(truth["frames"])}
    prepare = footage_detect_params(cap, DetectParams())
    frames = [int(f) for f in args.frames.split(",")]
    data = {}
    for f in frames:
        markers = [load_detections(detections_path(cap.root, c, f)) for c in cap.camera_names]
        images = [prepare_image(cap.read_frame(c, f), prepare) for c in cap.camera_names]
        data[f] = (markers, images)
    edge = cap.pattern.garment.marker_edge_m
    for name, params in variants.items():
        rest = rest_distances(cap.pattern, params.strain_radius_edges * edge)
        total = dict(visible=0, visible_recovered=0, mislabeled=0, recovered=0)
        per_frame = []
        c0 = time.process_time()
        for f in frames:
            markers, images = data[f]
            res = correspond_frame(
                cap.pattern,
                cap.cameras,
                markers,
                sigma=sigma,
                params=params,
                rest=rest,
                frame=f,
                images=images,
            )
            s = score_frame(res, truth["marker_centres"][index[f]], visible[index[f]])
            for k in total:
                total[k] += s[k]
            per_frame.append(s["visible_recovered"] / max(s["visible"], 1))
        cpu = (time.process_time() - c0) / len(frames)
        print(
            f"{name}: sigma {sigma:.4f}, recovered of visible "
            f"{total['visible_recovered'] / max(total['visible'], 1):.4f}, mislabelled "
            f"{total['mislabeled'] / max(total['recovered'], 1):.4%}, worst frame "
            f"{min(per_frame):.4f}, {cpu:.2f} CPU s per frame"
        )


if __name__ == "__main__":
    main()
