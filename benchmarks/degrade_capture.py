"""Degrade a clean studio capture the way a real rig would: per-camera gain and white balance,
then JPEG (4:2:0) images or one H.264 video per camera.

    python benchmarks/degrade_capture.py SRC OUT [--delivery jpeg|mp4|png] [--quality 80]
        [--bitrate 3M] [--gain 0.07] [--white 0.03] [--seed 0]

Every camera gets one gain in ``1 +- gain`` and per-channel white-balance factors in
``1 +- white`` (uniform, seeded), applied in linear light to its footage and its flat shots
alike; the gains are written to ``OUT/degraded.json``. Ground truth and calibration are
copied unchanged, so ``clothcap evaluate`` scores the degraded capture. Until
``clothcap synth --camera real`` exists this is how the acquisition measurements of
docs/reliability.md ("Real cameras") are made.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
from pathlib import Path

import cv2
import imageio_ffmpeg
import numpy as np

from clothcap.io.captureinfo import load_capture_info
from clothcap.pattern.colour import linear_to_srgb, srgb_to_linear


def camera_response(image_rgb: np.ndarray, factors: np.ndarray) -> np.ndarray:
    """An sRGB uint8 image with its linear light scaled per channel by ``factors`` (3,)."""
    linear = srgb_to_linear(image_rgb / 255.0) * factors
    return np.rint(linear_to_srgb(linear) * 255).astype(np.uint8)


def _write(path: Path, image_rgb: np.ndarray, quality: int) -> None:
    bgr = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
    if path.suffix == ".jpg":
        params = [cv2.IMWRITE_JPEG_QUALITY, quality]
        params += [cv2.IMWRITE_JPEG_SAMPLING_FACTOR, cv2.IMWRITE_JPEG_SAMPLING_FACTOR_420]
        cv2.imwrite(str(path), bgr, params)
    else:
        cv2.imwrite(str(path), bgr)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("src", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--delivery", choices=("jpeg", "mp4", "png"), default="jpeg")
    ap.add_argument("--quality", type=int, default=80)
    ap.add_argument("--bitrate", default="3M")
    ap.add_argument("--gain", type=float, default=0.07)
    ap.add_argument("--white", type=float, default=0.03)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    info = load_capture_info(args.src)
    if info.footage != "images":
        raise SystemExit(f"{args.src}: needs image footage")
    rng = np.random.default_rng(args.seed)
    factors = {
        c: (1 + rng.uniform(-args.gain, args.gain)) * (1 + rng.uniform(-args.white, args.white, 3))
        for c in info.camera_names
    }
    if args.out.exists():
        shutil.rmtree(args.out)
    shutil.copytree(args.src, args.out, ignore=shutil.ignore_patterns("footage", "flat"))
    ext = ".jpg" if args.delivery == "jpeg" else ".png"
    for path in sorted((args.src / "flat").rglob("*.png")):
        out = (args.out / "flat" / path.relative_to(args.src / "flat")).with_suffix(ext)
        out.parent.mkdir(parents=True, exist_ok=True)
        cam = path.stem if path.parent.name == "flat" else path.parent.name
        image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        _write(out, camera_response(image, factors[cam]), args.quality)
    for cam in info.camera_names:
        frames = sorted((args.src / "footage" / cam).iterdir())
        if args.delivery == "mp4":
            with tempfile.TemporaryDirectory() as tmp:
                for k, path in enumerate(frames):
                    image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
                    _write(Path(tmp) / f"{k:06d}.png", camera_response(image, factors[cam]), 0)
                video = args.out / "footage" / f"{cam}.mp4"
                video.parent.mkdir(parents=True, exist_ok=True)
                cmd = [imageio_ffmpeg.get_ffmpeg_exe(), "-loglevel", "error", "-y"]
                cmd += ["-framerate", str(info.fps), "-i", f"{tmp}/%06d.png", "-c:v", "libx264"]
                cmd += ["-pix_fmt", "yuv420p", "-b:v", args.bitrate, str(video)]
                subprocess.run(cmd, check=True)
            continue
        folder = args.out / "footage" / cam
        folder.mkdir(parents=True)
        for path in frames:
            image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
            out = (folder / path.name).with_suffix(ext)
            _write(out, camera_response(image, factors[cam]), args.quality)
    if args.delivery == "mp4":
        toml = (args.out / "capture.toml").read_text()
        toml = toml.replace('footage = "images"', 'footage = "video"')
        (args.out / "capture.toml").write_text(toml)
    record = {"delivery": args.delivery, "quality": args.quality, "bitrate": args.bitrate}
    record["factors"] = {c: [round(float(v), 5) for v in f] for c, f in factors.items()}
    (args.out / "degraded.json").write_text(json.dumps(record, indent=1) + "\n")
    print(f"{args.out}: {args.delivery}, factors {record['factors']}")


if __name__ == "__main__":
    main()
