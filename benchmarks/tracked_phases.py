"""Where the tracked acquisition's correspondence time goes (issue 17): CPU seconds of each
phase of ``clothcap acquire --tracking on`` on a run of frames of an acquired capture.

    python benchmarks/tracked_phases.py CAPTURE [--first 20] [--frames 6] [--step 1]
        [--profile OUT]

The frames are one chunk as the stage runs it (``clothcap.stages.acquire``): the first solved
on its own, every later one tracked from the two before it (``solve_frame``: the tracking
labels, the correspondence from them, the frame's own solve where tracking failed), then the
backward pass from the last frame (``backward_step``: the tracking labels from the frames
after, and the second solve where they gain). Detections are read from ``CAPTURE/detect``
(made by an earlier ``clothcap acquire``; not timed, ``clothcap bench acquire`` times them);
the images guided detection looks at are read and prepared as the stage does. Prints one
JSON object: CPU seconds per phase and the counts of fallbacks and second solves;
``--profile`` also writes a cProfile of the run.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import time
from pathlib import Path

import cv2

from clothcap.correspond.iterate import CorrespondParams
from clothcap.correspond.strain import rest_distances
from clothcap.correspond.tracking import TrackParams
from clothcap.detect import DetectParams, detections_path, load_detections, prepare_image
from clothcap.stages import acquire as stage
from clothcap.store.capture import open_capture


class _PhaseClock:
    """Wraps the stage's ``track_labels`` and ``correspond_frame`` to add their CPU seconds
    to the phase running."""

    def __init__(self) -> None:
        self.phase = "first frame alone"
        self.cpu: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._track, self._correspond = stage.track_labels, stage.correspond_frame

    def _add(self, name: str, fn, *args, **kwargs):
        c0 = time.process_time()
        out = fn(*args, **kwargs)
        self.cpu[name] = self.cpu.get(name, 0.0) + time.process_time() - c0
        self.calls[name] = self.calls.get(name, 0) + 1
        return out

    def track_labels(self, *args, **kwargs):
        return self._add(f"{self.phase}: tracking labels", self._track, *args, **kwargs)

    def correspond_frame(self, *args, **kwargs):
        if self.phase == "forward" and kwargs.get("tracked") is None:
            name = "forward: own solve after a failed tracking"
        elif self.phase == "forward":
            name = "forward: correspondence from the tracked labels"
        elif self.phase == "backward":
            name = "backward: second solve"
        else:
            name = self.phase
        return self._add(name, self._correspond, *args, **kwargs)

    def __enter__(self):
        stage.track_labels, stage.correspond_frame = self.track_labels, self.correspond_frame
        return self

    def __exit__(self, *exc) -> None:
        stage.track_labels, stage.correspond_frame = self._track, self._correspond


def _chunk(capture, inputs, frames, params, rest, tracking, clock) -> tuple[int, int]:
    """The stage's chunk on ``frames``: (frames whose tracking failed, frames solved again)."""
    sigma = capture.pattern.colour_sigma
    forward, failed = [], 0
    for k, frame in enumerate(frames):
        clock.phase = "forward" if forward else "first frame alone"
        previous = [(r.marker_ids, r.points) for r in forward[-2:][::-1]]
        res, fail = stage.solve_frame(
            capture.pattern,
            capture.cameras,
            *inputs[k],
            sigma=sigma,
            params=params,
            rest=rest,
            frame=frame,
            tracking=tracking if previous else None,
            previous=previous or None,
        )
        forward.append(res)
        failed += fail
    clock.phase = "backward"
    final, resolved = list(forward), 0
    for k in range(len(frames) - 2, -1, -1):
        final[k], again = stage.backward_step(
            capture.pattern,
            capture.cameras,
            *inputs[k],
            forward[k],
            [(r.marker_ids, r.points) for r in final[k + 1 : k + 3]],
            sigma=sigma,
            params=params,
            rest=rest,
            tracking=tracking,
        )
        resolved += again
    return failed, resolved


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("capture", type=Path)
    ap.add_argument("--first", type=int, default=20, help="index of the first frame")
    ap.add_argument("--frames", type=int, default=6, help="frames in the chunk")
    ap.add_argument("--step", type=int, default=1, help="every STEP-th frame (2: 12 fps)")
    ap.add_argument("--profile", type=Path, help="write a cProfile of the run here")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    capture = open_capture(args.capture, check_footage=False)
    frames = list(capture.info.frames)[args.first :: args.step][: args.frames]
    params, tracking = CorrespondParams(), TrackParams()
    rest = rest_distances(
        capture.pattern, params.strain_radius_edges * capture.pattern.garment.marker_edge_m
    )
    detect = stage.footage_detect_params(capture, DetectParams())
    inputs = []
    for frame in frames:
        markers = [
            load_detections(detections_path(capture.root, c, frame)) for c in capture.camera_names
        ]
        images = None
        if params.guided is not None:
            images = [
                prepare_image(capture.read_frame(c, frame), detect) for c in capture.camera_names
            ]
        inputs.append((markers, images))
    profiler = cProfile.Profile() if args.profile else None
    with _PhaseClock() as clock:
        c0 = time.process_time()
        if profiler:
            profiler.enable()
        failed, resolved = _chunk(capture, inputs, frames, params, rest, tracking, clock)
        if profiler:
            profiler.disable()
            profiler.dump_stats(args.profile)
        total = time.process_time() - c0
    out = {
        "capture": str(args.capture),
        "frames": [frames[0], frames[-1], args.step],
        "correspondence_cpu_s_per_frame": round(total / len(frames), 3),
        "phases_cpu_s": {k: round(v, 3) for k, v in clock.cpu.items()},
        "phase_calls": clock.calls,
        "tracking_failed_frames": failed,
        "backward_resolved_frames": resolved,
    }
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
