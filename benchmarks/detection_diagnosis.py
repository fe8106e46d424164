"""Detection against a synthetic capture's ground truth: what detection hands correspondence.

    python benchmarks/detection_diagnosis.py CAP... [--frames 0,12] [--denoise-px N]
        [--luma-cells on|off] [--unmix-px S]

Per capture (``clothcap synth`` output: ``truth/ids/CAM/NNNNNN.png`` holds the marker id of
every pixel, plus one), over the given frames and every camera, with detections made as the
stages make them for this footage (``footage_detect_params``: denoised for JPEG footage;
``--denoise-px`` overrides the filter's diameter, 0: none; ``--luma-cells`` and ``--unmix-px``
the luma cells and the chroma unmixing, ``clothcap.detect.luma``) and the reference colours of
the capture's ``pattern.json``:

- the share of markers covering 8 or more pixels whose area holds a detection's centre,
  overall and by marker size (8-15, 15-25, 25-40, 40+ px);
- detections per view, and the share whose centre lies on a marker (the rest: background);
- the colour error (colour plane) of the detections on a marker against its reference
  colour, median and 90th percentile;
- image links per view, the share joining two markers that are neighbours on the cloth, and
  such right links per detection;
- the colour error of the mean over the interior of every true marker mask (pixels whose 3 x
  3 neighbourhood is all that marker; markers of 8+ px): what no detector averaging inside a
  marker can beat.

docs/reliability.md ("Small markers in compressed footage") quotes it on the wide real-camera
drop.
"""

from __future__ import annotations

import argparse

import cv2
import numpy as np

from clothcap.detect import DetectParams, detect_frame, prepare_image
from clothcap.detect.blobs import colour_plane
from clothcap.stages.acquire import footage_detect_params
from clothcap.store.capture import open_capture

SIZES = ((8, 15), (15, 25), (25, 40), (40, 10**9))


def _ids(root, cam: str, frame: int) -> np.ndarray:
    path = f"{root}/truth/ids/{cam}/{frame:06d}.png"
    return cv2.imread(path, cv2.IMREAD_UNCHANGED).astype(np.int64) - 1


def diagnose(
    root: str,
    frames: list[int],
    denoise_px: int | None = None,
    luma_cells: bool | None = None,
    unmix_px: float | None = None,
) -> dict:
    """The counts above for one capture.

    Parameters
    ----------
    root : str
        A synthetic capture with ``truth/ids`` and a measured ``pattern.json``.
    frames : list of int
        Frames to look at.
    denoise_px : int or None
        ``DetectParams.denoise_px`` (None: as the stages choose for the footage).
    luma_cells : bool or None
        ``DetectParams.luma_cells`` (None: as the stages choose).
    unmix_px : float or None
        ``DetectParams.unmix_sigma_px`` (None: as the stages choose).

    Returns
    -------
    dict
        The figures, by name.
    """
    cap = open_capture(root)
    ref, m = cap.pattern.reference_plane, cap.pattern.n_markers
    nb = cap.pattern.neighbours
    i = np.repeat(np.arange(m), nb.shape[1])
    j = nb.reshape(-1)
    lo, hi = np.minimum(i, j)[j >= 0].tolist(), np.maximum(i, j)[j >= 0].tolist()
    adjacent = set(zip(lo, hi, strict=True))
    chosen = DetectParams(denoise_px=denoise_px, luma_cells=luma_cells, unmix_sigma_px=unmix_px)
    params = footage_detect_params(cap, chosen)
    visible = found = n_det = on = links = right = views = 0
    by_size = np.zeros((len(SIZES), 2))
    errors, interior = [], []
    for f in frames:
        for cam in cap.camera_names:
            image, ids = cap.read_frame(cam, f), _ids(root, cam, f)
            count = np.bincount(ids[ids >= 0], minlength=m)
            det = detect_frame(image, params)
            c = np.rint(det.centres).astype(int)
            lab = ids[c[:, 1], c[:, 0]]
            hit = np.zeros(m, dtype=bool)
            hit[lab[lab >= 0]] = True
            views += 1
            visible += int((count >= 8).sum())
            found += int((hit & (count >= 8)).sum())
            for k, (lo, hi) in enumerate(SIZES):
                size = (count >= lo) & (count < hi)
                by_size[k] += (size.sum(), (hit & size).sum())
            n_det += len(lab)
            on += int((lab >= 0).sum())
            ok = lab >= 0
            errors.append(np.hypot(*(det.colours[ok] - ref[lab[ok]]).T))
            links += len(det.links)
            a, b = lab[det.links[:, 0]], lab[det.links[:, 1]]
            pairs = zip(np.minimum(a, b).tolist(), np.maximum(a, b).tolist(), strict=True)
            right += sum(1 for p in pairs if p[0] >= 0 and p in adjacent)
            x, y, _ = colour_plane(prepare_image(image, params))
            fid, square = ids.astype(np.float32), np.ones((3, 3))
            core = (cv2.erode(fid, square) == cv2.dilate(fid, square)) & (ids >= 0)
            n = np.bincount(ids[core], minlength=m)
            mx = np.bincount(ids[core], x[core], m) / np.maximum(n, 1)
            my = np.bincount(ids[core], y[core], m) / np.maximum(n, 1)
            keep = (count >= 8) & (n > 0)
            interior.append(np.hypot(mx[keep] - ref[keep, 0], my[keep] - ref[keep, 1]))
    e, t = np.concatenate(errors), np.concatenate(interior)
    return {
        "visible_8px_per_view": visible / views,
        "detected": found / max(visible, 1),
        "detected_by_size": {
            f"{lo}-{hi if hi < 10**9 else ''}": float(s[1] / max(s[0], 1))
            for (lo, hi), s in zip(SIZES, by_size, strict=True)
        },
        "detections_per_view": n_det / views,
        "on_a_marker": on / max(n_det, 1),
        "colour_error_median": float(np.median(e)),
        "colour_error_p90": float(np.percentile(e, 90)),
        "links_per_view": links / views,
        "links_right": right / max(links, 1),
        "right_links_per_detection": 2 * right / max(n_det, 1),
        "interior_colour_error_median": float(np.median(t)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("captures", nargs="+")
    ap.add_argument("--frames", default="0,12", help="comma-separated frame numbers")
    ap.add_argument("--denoise-px", type=int, default=None, help="the filter's diameter")
    ap.add_argument("--luma-cells", choices=("on", "off"), default=None, help="luma cells")
    ap.add_argument("--unmix-px", type=float, default=None, help="chroma unmixing blur, 0: off")
    args = ap.parse_args()
    frames = [int(f) for f in args.frames.split(",")]
    for root in args.captures:
        cells = None if args.luma_cells is None else args.luma_cells == "on"
        figures = diagnose(root, frames, args.denoise_px, cells, args.unmix_px)
        figures["detected_by_size"] = {
            k: round(v, 3) for k, v in figures["detected_by_size"].items()
        }
        print(root, {k: v if isinstance(v, dict) else round(v, 4) for k, v in figures.items()})


if __name__ == "__main__":
    main()
