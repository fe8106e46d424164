"""How the studio's cameras deliver footage as video: one H.264 file per camera.

``VideoWriter`` encodes a camera's frames, in order, with libx264 through PyAV (4:2:0
chroma, a constant target bitrate, a keyframe every second) into ``footage/CAM.mp4``,
written under a temporary name and renamed when complete (``clothcap.io.atomic``).
``redeliver`` writes a rendered capture's lossless footage again as JPEG or video.
"""

from __future__ import annotations

import dataclasses
import shutil
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.io.captureinfo import save_capture_info
from clothcap.io.footage import read_image
from clothcap.store.capture import open_capture
from clothcap.synth.render import encode_jpeg

#: The default bitrate of the real camera's video, bits per second (at 640x480, 24 fps).
DEFAULT_BITRATE = 3_000_000


class VideoWriter:
    """One camera's H.264 video, written frame by frame.

    Parameters
    ----------
    path : Path
        The video file (``.mp4``).
    size : (int, int)
        (width, height), pixels; both even (4:2:0).
    fps : float
        Frames per second.
    bitrate : int
        Target bits per second.
    """

    def __init__(self, path: Path, size: tuple[int, int], fps: float, bitrate: int) -> None:
        w, h = size
        if w % 2 or h % 2:
            raise ClothcapError(f"{path}: H.264 4:2:0 video needs even sizes, not {w}x{h}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._atomic = atomic_path(self.path)
        tmp = self._atomic.__enter__()
        self._container = av.open(str(tmp), mode="w", format="mp4")
        rate = Fraction(fps).limit_denominator(1001)
        self._stream = self._container.add_stream("libx264", rate=rate)
        self._stream.width, self._stream.height = w, h
        self._stream.pix_fmt = "yuv420p"
        self._stream.bit_rate = int(bitrate)
        keyint = max(1, round(float(fps)))
        self._stream.options = {"preset": "medium", "x264-params": f"keyint={keyint}"}
        self.n_frames = 0

    def write(self, rgb: np.ndarray) -> None:
        """Encode the next frame, (h, w, 3) uint8 RGB."""
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(rgb), format="rgb24")
        for packet in self._stream.encode(frame):
            self._container.mux(packet)
        self.n_frames += 1

    def close(self) -> None:
        """Flush the encoder and move the complete file into place."""
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._atomic.__exit__(None, None, None)

    def abort(self) -> None:
        """Drop the partial file."""
        try:
            self._container.close()
        except (OSError, av.FFmpegError):
            pass
        err = ClothcapError("video writing aborted")
        try:
            self._atomic.__exit__(ClothcapError, err, None)
        except ClothcapError:
            pass


def redeliver(
    src: Path,
    dst: Path,
    *,
    jpeg_quality: int | None = None,
    video_bitrate: int | None = None,
    flat_quality: int = 85,
) -> Path:
    """A synthetic capture's lossless footage delivered again, compressed, as a new capture.

    The images are the same sensor images (same noise), only encoded as the camera would
    have: JPEG 4:2:0 of ``jpeg_quality`` (flat shots too), or one H.264 video per camera of
    ``video_bitrate`` (flat shots as JPEG of ``flat_quality``). The same as rendering the
    scene again with ``--jpeg`` or ``--mp4``, without the render. Ground truth is copied.

    Parameters
    ----------
    src : Path
        A synthetic capture with PNG footage (``clothcap synth``).
    dst : Path
        The capture folder to write (must not exist).
    jpeg_quality : int, optional
        Deliver JPEG images of this quality.
    video_bitrate : int, optional
        Deliver H.264 video of this many bits per second.
    flat_quality : int
        JPEG quality of the flat shots with video delivery.

    Returns
    -------
    Path
        ``dst``.
    """
    if (jpeg_quality is None) == (video_bitrate is None):
        raise ClothcapError("redeliver as JPEG or as video: give exactly one of them")
    src, dst = Path(src), Path(dst)
    cap = open_capture(src)
    if cap.info.footage != "images" or "synthetic" not in cap.info.extra:
        raise ClothcapError(f"{src}: not a synthetic capture with image footage")
    if dst.exists():
        raise ClothcapError(f"{dst}: exists; redeliver writes a new capture folder")
    shutil.copytree(src / "truth", dst / "truth")
    for name in ("calibration.toml", "pattern.json"):
        shutil.copy2(src / name, dst / name)
    synthetic = dict(cap.info.extra["synthetic"])
    quality = jpeg_quality if jpeg_quality is not None else flat_quality
    for cam in cap.camera_names:
        for path in cap.flat_paths(cam):
            rel = path.relative_to(src / "flat").with_suffix(".jpg")
            _, data = encode_jpeg(read_image(path), quality)
            (dst / "flat" / rel).parent.mkdir(parents=True, exist_ok=True)
            with atomic_path(dst / "flat" / rel) as tmp:
                tmp.write_bytes(data)
        if video_bitrate is not None:
            size = cap.cameras[cam].size
            writer = VideoWriter(dst / "footage" / f"{cam}.mp4", size, cap.info.fps, video_bitrate)
            try:
                for frame in cap.info.frames:
                    writer.write(cap.read_frame(cam, frame))
            except BaseException:
                writer.abort()
                raise
            writer.close()
            continue
        for frame in cap.info.frames:
            _, data = encode_jpeg(cap.read_frame(cam, frame), jpeg_quality)
            with atomic_path(dst / "footage" / cam / f"{frame:06d}.jpg") as tmp:
                tmp.write_bytes(data)
    if video_bitrate is not None:
        synthetic["video_bitrate"] = int(video_bitrate)
    else:
        synthetic["jpeg_quality"] = int(jpeg_quality)
    info = dataclasses.replace(
        cap.info,
        footage="images" if video_bitrate is None else "video",
        extra={**cap.info.extra, "synthetic": synthetic},
    )
    save_capture_info(info, dst)
    return dst
