"""How the studio's cameras deliver footage as video: one H.264 file per camera.

``VideoWriter`` encodes a camera's frames, in order, with libx264 through PyAV (4:2:0
chroma, a constant target bitrate, a keyframe every second) into ``footage/CAM.mp4``,
written under a temporary name and renamed when complete (``clothcap.io.atomic``).
"""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path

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
