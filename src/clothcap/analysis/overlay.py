"""Camera images with the detected markers, their links and identities drawn on (OpenCV)."""

from __future__ import annotations

import cv2
import numpy as np

IDENTIFIED_RGB = (40, 200, 70)
UNIDENTIFIED_RGB = (235, 40, 200)
LINK_RGB = (255, 220, 0)
_SHIFT = 4  # sub-pixel bits for cv2 drawing
_CIRCLE = np.stack(
    [
        np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)),
        np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False)),
    ],
    axis=1,
)


def _fixed(xy: np.ndarray) -> np.ndarray:
    return np.round(xy * (1 << _SHIFT)).astype(np.int32)


def draw_overlay(
    image: np.ndarray,
    pixels: np.ndarray,
    links: np.ndarray | None = None,
    identities: np.ndarray | None = None,
    *,
    scale: int = 2,
    radius_px: float = 3.0,
    show_ids: bool = True,
) -> np.ndarray:
    """Draw markers, links and identities on a camera image, enlarged ``scale`` times.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) uint8
        RGB or grey camera image.
    pixels : (n, 2) float, pixels
        Marker centres, in pixels of ``image``.
    links : (k, 2) int, optional
        Pairs of indices into ``pixels`` (marker-graph edges).
    identities : (n,) int, optional
        Marker identity, or -1 when unidentified.
    scale : int
        Output enlargement, so ids stay legible.
    radius_px : float, pixels
        Marker circle radius, in pixels of ``image``.
    show_ids : bool
        Write each identified marker's id.

    Returns
    -------
    (H * scale, W * scale, 3) uint8
        RGB; identified markers green with their id, unidentified magenta, links yellow.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise ValueError("image must be (H, W, 3) or (H, W) uint8")
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
    n = len(pts)
    ids = np.full(n, -1, np.int64) if identities is None else np.asarray(identities).ravel()
    if ids.shape != (n,):
        raise ValueError(f"identities must have shape ({n},), got {ids.shape}")
    edges = np.zeros((0, 2), np.int64) if links is None else np.asarray(links, np.int64)
    if edges.size and (
        edges.ndim != 2 or edges.shape[1] != 2 or edges.min() < 0 or edges.max() >= n
    ):
        raise ValueError(f"links must be (k, 2) indices into the {n} pixels")
    scale = int(scale)
    if scale < 1:
        raise ValueError("scale must be >= 1")

    h, w = img.shape[:2]
    out = np.ascontiguousarray(
        cv2.resize(
            img,
            (w * scale, h * scale),
            interpolation=cv2.INTER_AREA if scale == 1 else cv2.INTER_LINEAR,
        )
    )
    # Pixel centres: source pixel p covers [p - 0.5, p + 0.5]; enlarged, its centre is at
    # (p + 0.5) * scale - 0.5.
    centres = (pts + 0.5) * scale - 0.5
    thick = scale
    if len(edges):
        segs = _fixed(centres[edges.reshape(-1, 2)].reshape(-1, 2, 2))
        cv2.polylines(out, list(segs), False, LINK_RGB, thick, cv2.LINE_AA, _SHIFT)
    rings = centres[:, None, :] + radius_px * scale * _CIRCLE[None]
    known = ids >= 0
    for mask, rgb in ((known, IDENTIFIED_RGB), (~known, UNIDENTIFIED_RGB)):
        if mask.any():
            cv2.polylines(out, list(_fixed(rings[mask])), True, rgb, thick, cv2.LINE_AA, _SHIFT)
    if show_ids and known.any():
        font_scale = 0.32 * scale
        org = np.round(centres[known] + [radius_px * scale + 1, -radius_px * scale]).astype(int)
        # OpenCV has no batched text call: one putText per identified marker (dark outline
        # first so the id reads on any background).
        for (x, y), label in zip(org.tolist(), ids[known].tolist(), strict=True):
            cv2.putText(
                out,
                str(label),
                (x, y),
                cv2.FONT_HERSHEY_SIMPLEX,
                font_scale,
                (0, 0, 0),
                thick + 2,
                cv2.LINE_AA,
            )
            cv2.putText(
                out,
                str(label),
                (x, y),
                cv2.FONT_HERSHEY_SIMPLEX,
                font_scale,
                (255, 255, 255),
                thick,
                cv2.LINE_AA,
            )
    return out


def overlay_png(
    image: np.ndarray,
    pixels: np.ndarray,
    links: np.ndarray | None = None,
    identities: np.ndarray | None = None,
    *,
    scale: int = 2,
    radius_px: float = 3.0,
    show_ids: bool = True,
) -> bytes:
    """:func:`draw_overlay` encoded as PNG bytes (for ``build_report(overlays=...)``).

    Parameters
    ----------
    image, pixels, links, identities, scale, radius_px, show_ids
        As in :func:`draw_overlay`.

    Returns
    -------
    bytes
        The PNG file.
    """
    rgb = draw_overlay(
        image, pixels, links, identities, scale=scale, radius_px=radius_px, show_ids=show_ids
    )
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("OpenCV could not encode the overlay as PNG")
    return buf.tobytes()
