"""The capture report: one self-contained HTML file (no server, no network at view time).

Sections (each omitted when its data is absent): the summary table of paper section 6.1 and
figure 3 with ground-truth errors, the cameras, per-frame plots, detections per camera, the
reprojection-error histogram, the information budget per iteration (figure 6), time per
stage, camera images with detections drawn on, and a three.js viewer of the mesh sequence
wearing the printed pattern as its texture. The first screen shows a picture beside the
summary: the viewer, or the camera images when there is no mesh. three.js (vendored in
``viewer/``, see ``viewer/VERSION``), the texture and every image are inlined.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from clothcap.analysis import plots
from clothcap.camera.model import CameraGroup
from clothcap.correspond.budget import bits_needed as _bits_needed
from clothcap.correspond.budget import markers_per_megapixel, recovered_percentage
from clothcap.io.atomic import write_text_atomic

MESH_BYTES_LIMIT = 12_000_000
"""Most bytes of mesh data (vertices, flags, faces) embedded; longer sequences lose frames."""
FLOAT32_BYTES_LIMIT = 4_000_000
"""Vertex data up to this size embeds as float32; larger is quantised to int16 per axis."""
TEXTURE_DPI = 20.0
"""Resolution of the printed pattern the report's viewer wears: a 2 cm marker edge is 16 px."""
TEXTURE_PIXELS_LIMIT = 500_000
"""Most pixels of the embedded texture (PNG, lossless), several times what the viewer shows
of it: the sheet's print at TEXTURE_DPI is 0.28 MP (160 kB); larger prints, such as the
pants' (1.3 MP), are scaled down, the UVs (fractions of the image) unchanged."""
VIEW_DIR = (1.0, -1.6, 0.9)
"""Default direction from the cloth towards the viewer's camera, world (z up)."""
VIEW_TILT_DEG = 30.0
"""The first view looks this far off the cloth's normal, leaning towards VIEW_DIR."""
FLAG_LEGEND = (
    (0, "not reconstructed", (0.62, 0.62, 0.62)),
    (1, "observed", (0.16, 0.45, 0.85)),
    (2, "linear fill", (0.96, 0.62, 0.10)),
    (3, "MeshIK fill", (0.82, 0.18, 0.20)),
)
"""Vertex flag, its meaning, and its colour (sRGB in [0, 1]) in the viewer."""

# (summary key, row label, format) in the order of the paper's section 6.1 table.
_SUMMARY_ROWS = (
    ("cameras", "# cameras", "{:.0f}"),
    ("resolution", "resolution", None),
    ("total_markers", "total markers", "{:.0f}"),
    ("recovered", "recovered", "{:.1f}"),
    ("percentage", "percentage", "{:.0f}%"),
    ("bits_needed", "bits needed", "{:.1f}"),
    ("colour_bits", "colour bits", "{:.1f}"),
    ("strain_bits", "strain bits", "{:.1f}"),
    ("markers_per_megapixel", "markers per megapixel", "{:.0f}"),
)


def build_report(
    out_html: str | Path,
    *,
    title: str,
    summary: Mapping | None = None,
    per_frame: Mapping[str, np.ndarray] | None = None,
    per_camera: Mapping | None = None,
    reprojection_px: np.ndarray | None = None,
    budget_iterations: Sequence[Mapping] | None = None,
    stage_seconds: Mapping[str, float] | None = None,
    overlays: Sequence[tuple[str, bytes]] | None = None,
    mesh: Mapping | None = None,
    cameras: CameraGroup | None = None,
    motion_blur: Mapping | None = None,
    runs: Mapping | None = None,
) -> Path:
    """Write the capture report as one self-contained HTML file, atomically.

    Parameters
    ----------
    out_html : str or Path
        Path of the .html to write.
    title : str
        Report title (non-empty).
    summary : mapping, optional
        Section 6.1 quantities: ``cameras``, ``resolution`` ((w, h) or str),
        ``total_markers``, ``recovered`` (mean per frame), ``percentage``, ``bits_needed``,
        ``colour_bits``, ``strain_bits``, ``markers_per_megapixel`` (percentage, bits needed,
        cameras, resolution and markers per megapixel are derived when missing and the data
        allows), ``ground_truth`` (name with unit -> error), ``fps`` (for the per-frame time
        axis when there is no mesh), any other key -> extra row.
    per_frame : mapping of str to (T,) float, optional
        Series name -> values per frame (e.g. recovered percentage, hole fraction).
    per_camera : mapping, optional
        Camera name -> detections, a count or (T,) counts per frame.
    reprojection_px : (n,) float, pixels, optional
        Reprojection errors.
    budget_iterations : sequence of mapping, optional
        Per iteration, dicts with ``n_neighbours``, ``colour_bits`` and optionally
        ``strain_bits``, ``ambiguity_bits``, ``information_bits``, ``label`` (see
        analysis.plots.budget_rows).
    stage_seconds : mapping of str to float, seconds, optional
        Stage name -> seconds.
    overlays : sequence of (str, bytes), optional
        (caption, PNG bytes) camera images with detections (see analysis.overlay).
    mesh : mapping, optional
        ``vertices`` (T, V, 3) float metres (z up), ``faces`` (F, 3) int, ``flags`` (T, V)
        uint8 (see FLAG_LEGEND), ``fps`` float; embedded as float32 up to
        FLOAT32_BYTES_LIMIT, else int16, and every k-th frame only beyond MESH_BYTES_LIMIT
        (noted in the report); optionally ``texture`` (h, w, 3) uint8 sRGB (row 0 the top)
        with ``face_uvs`` (F, 3, 2) per face corner, v up
        (``clothcap.pattern.texture.pattern_texture``): the viewer then shows the print on the
        cloth (embedded as PNG of at most TEXTURE_PIXELS_LIMIT pixels).
    cameras : CameraGroup, optional
        The rig; drawn as frusta in the viewer and listed in a table.
    motion_blur : mapping, optional
        ``frames`` (T,) int, ``blur_px`` camera -> (T,) median blur in pixels (NaN: not
        measured), ``blurred_px`` the threshold of a blurred image, ``warnings`` list of str
        (``clothcap.detect.blur.blur_warnings``): a plot over the frames and the warnings.
    runs : mapping, optional
        Runs of the same footage compared frame by frame (``clothcap report --compare``):
        ``frames`` (T,) int and ``series`` run label -> series name -> (T,) float (NaN: no
        result there), the first run this report's; a plot with one line per run and a table
        of each run's mean, worst frame and worst over median.

    Returns
    -------
    Path
        The written path.
    """
    if not isinstance(title, str) or not title.strip():
        raise ValueError("title must be a non-empty string")
    summary = dict(summary or {})
    viewer = _viewer_data(mesh, cameras) if mesh is not None else None
    gallery = _overlays_html(overlays) if overlays else None
    sections: list[tuple[str, str, str]] = []  # (id, heading, body html)

    if summary or cameras is not None:
        sections.append(("summary", "Summary", _summary_html(summary, cameras)))
    if cameras is not None and len(cameras):
        sections.append(("cameras", "Cameras", _cameras_html(cameras)))
    fps = float(mesh["fps"]) if mesh is not None and "fps" in mesh else summary.get("fps")
    if per_frame:
        lengths = {k: np.asarray(v).size for k, v in per_frame.items()}
        body = _figure(
            plots.plot_per_frame(per_frame, fps=fps),
            "Per frame: "
            + ", ".join(
                f"{k.replace('_', ' ')} (mean {np.nanmean(np.asarray(per_frame[k], float)):.3g})"
                for k in per_frame
            )
            + f"; {max(lengths.values())} frames.",
        )
        sections.append(("per-frame", "Per frame", body))
    if per_camera:
        body = _figure(
            plots.plot_detections_per_camera(per_camera),
            "Detected markers per camera: bar the mean per frame, whiskers the fewest and most.",
        )
        sections.append(("per-camera", "Detections per camera", body))
    if runs and runs.get("series"):
        sections.append(("runs", "Runs compared", _runs_html(runs, fps)))
    if motion_blur and motion_blur.get("blur_px"):
        warnings = motion_blur.get("warnings") or []
        body = _figure(
            plots.plot_motion_blur(
                motion_blur["frames"], motion_blur["blur_px"], motion_blur["blurred_px"]
            ),
            "Motion blur per camera and frame, measured from the images (median over the "
            f"cloth; dashed: {motion_blur['blurred_px']:g} px, from which a frame counts as "
            "blurred).",
        )
        body += "".join(f"<p>{html.escape(w)}</p>" for w in warnings) or (
            "<p>No camera is blurred.</p>"
        )
        sections.append(("motion-blur", "Motion blur", body))
    if reprojection_px is not None and np.size(reprojection_px):
        err = np.asarray(reprojection_px, np.float64).ravel()
        err = err[np.isfinite(err)]
        caption = (
            f"{len(err)} observations; median {np.median(err):.3f} px, "
            f"RMS {np.sqrt(np.mean(err**2)):.3f} px, max {err.max():.3f} px."
        )
        body = _figure(plots.plot_reprojection_histogram(err), caption)
        sections.append(("reprojection", "Reprojection error", body))
    if budget_iterations:
        needed = summary.get("bits_needed")
        if needed is None and summary.get("total_markers"):
            needed = _bits_needed(int(summary["total_markers"]))
        body = _budget_table(budget_iterations, needed) + _figure(
            plots.plot_information_budget(budget_iterations, needed),
            "Information budget I = (N + 1) C + S - A per iteration (paper figure 6); the "
            "dashed line is log2 M, the bits that identify one of M markers.",
        )
        sections.append(("budget", "Information budget", body))
    if stage_seconds:
        body = _figure(plots.plot_stage_seconds(stage_seconds), "Wall-clock time per stage.")
        sections.append(("stages", "Time per stage", body))
    if gallery is not None:
        sections.append(("overlays", "Camera images", gallery))
    scripts = ""
    if viewer is not None:
        sections.append(("viewer", "3D viewer", _viewer_html(viewer)))
        scripts = _viewer_scripts(viewer)

    page = _page(title, _lead_first(sections), scripts)
    return write_text_atomic(out_html, page)


# --------------------------------------------------------------------------- sections


def _lead_first(sections: list[tuple[str, str, str]]) -> list[tuple[str, str, str]]:
    """The sections with the picture (the viewer, else the camera images) moved to the front,
    so the first screen shows it; beside the summary when there is one (see ``_page``)."""
    ids = [sid for sid, _, _ in sections]
    picture = next((p for p in ("viewer", "overlays") if p in ids), None)
    if picture is None:
        return sections
    lead = [s for s in sections if s[0] == picture] + [s for s in sections if s[0] == "summary"]
    return lead + [s for s in sections if s[0] not in (picture, "summary")]


def _fmt(value, fmt: str | None) -> str:
    if isinstance(value, str):
        return html.escape(value)
    if isinstance(value, tuple | list | np.ndarray) and len(value) == 2:
        return f"{int(value[0])}x{int(value[1])}"
    if isinstance(value, bool | np.bool_):
        return str(bool(value))
    if fmt is None:
        fmt = "{:.0f}" if float(value).is_integer() else "{:.4g}"
    return fmt.format(float(value))


def _summary_html(summary: dict, cameras: CameraGroup | None) -> str:
    s = dict(summary)
    if cameras is not None and len(cameras):
        s.setdefault("cameras", len(cameras))
        sizes = sorted({c.size for c in cameras})
        s.setdefault(
            "resolution", sizes[0] if len(sizes) == 1 else ", ".join(f"{w}x{h}" for w, h in sizes)
        )
    total, rec = s.get("total_markers"), s.get("recovered")
    if total and rec is not None:
        s.setdefault("percentage", recovered_percentage(float(rec), int(total)))
    if total:
        s.setdefault("bits_needed", _bits_needed(int(total)))
    if rec is not None and cameras is not None and len(cameras):
        s.setdefault(
            "markers_per_megapixel", markers_per_megapixel(float(rec), [c.size for c in cameras])
        )
    gt = s.pop("ground_truth", None) or {}
    s.pop("fps", None)

    rows = []
    for key, label, fmt in _SUMMARY_ROWS:
        if key in s and s[key] is not None:
            rows.append((label, _fmt(s.pop(key), fmt)))
    rows += [(k.replace("_", " "), _fmt(v, None)) for k, v in s.items() if v is not None]
    out = _table(("quantity", "value"), rows, id_="summary-table")
    if gt:
        out += "<h3>Ground-truth errors</h3>" + _table(
            ("quantity", "value"),
            [(k, _fmt(v, "{:.4g}")) for k, v in gt.items()],
            id_="ground-truth-table",
        )
    return out


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], id_: str = "") -> str:
    """Rows of already-escaped cells; the first column is a label, the rest numbers."""
    head = "".join(f"<th>{html.escape(h)}</th>" for h in header)
    body = "".join(
        "<tr><th>"
        + html.escape(str(r[0]))
        + "</th>"
        + "".join(f'<td class="num">{c}</td>' for c in r[1:])
        + "</tr>"
        for r in rows
    )
    ident = f' id="{id_}"' if id_ else ""
    return f"<table{ident}><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _runs_html(runs: Mapping, fps: float | None) -> str:
    """The "Runs compared" section: each run's curves over the frames and their figures."""
    series = runs["series"]
    rows = []
    for label, by_name in series.items():
        for name, values in by_name.items():
            v = np.asarray(values, dtype=np.float64)
            ok = v[np.isfinite(v)]
            if len(ok) == 0:
                rows.append([label, html.escape(_label(name)), "-", "-", "-", "0"])
                continue
            median = float(np.median(ok))
            ratio = f"{ok.min() / median:.3f}" if median > 0 else "-"
            rows.append(
                [
                    label,
                    html.escape(_label(name)),
                    f"{ok.mean():.2f}",
                    f"{ok.min():.2f}",
                    ratio,
                    str(len(ok)),
                ]
            )
    table = _table(["run", "series", "mean", "worst frame", "worst / median", "frames"], rows)
    figure = _figure(
        plots.plot_runs(runs["frames"], series, fps=fps),
        "Per frame, each run of this footage (the first this capture's): where a sequence was "
        "hard, and for whom.",
    )
    return table + figure


def _label(key: str) -> str:
    return key.replace("_", " ")


def _cameras_html(cameras: CameraGroup) -> str:
    rows = []
    for c in cameras:
        centre = ", ".join(f"{v:.3f}" for v in np.round(c.centre, 3) + 0.0)
        rows.append(
            (
                c.name,
                f"{c.size[0]}x{c.size[1]}",
                f"{c.matrix[0, 0]:.1f}",
                f"{c.matrix[1, 1]:.1f}",
                f"({centre})",
            )
        )
    return _table(("camera", "size (px)", "fx (px)", "fy (px)", "centre (m)"), rows)


def _budget_table(budget_iterations: Sequence[Mapping], needed: float | None) -> str:
    rows = plots.budget_rows(budget_iterations)
    lines = [
        ("Colour (C)", "colour_bits", "{:.1f}"),
        ("Neighbours (N)", "n_neighbours", "{:d}"),
        ("Strain (S)", "strain_bits", "{:.1f}"),
        ("Ambiguities (A)", "ambiguity_bits", "{:.1f}"),
        ("Total bits (I)", "information_bits", "{:.1f}"),
    ]
    table = _table(
        [""] + [r["label"] for r in rows],
        [[name] + [fmt.format(r[key]) for r in rows] for name, key, fmt in lines],
        id_="budget-table",
    )
    if needed is not None:
        table += f'<p class="note">Bits needed (log2 M): {needed:.1f}</p>'
    return table


def _data_uri(mime: str, data: bytes) -> str:
    return f"data:{mime};base64," + base64.b64encode(data).decode("ascii")


def _figure(svg: str, caption: str) -> str:
    uri = _data_uri("image/svg+xml", svg.encode("utf-8"))
    return (
        f'<figure><img class="zoom" src="{uri}" alt="{html.escape(caption)}">'
        f"<figcaption>{html.escape(caption)}</figcaption></figure>"
    )


def _image_mime(data: bytes) -> str:
    """PNG or JPEG, by the file's signature."""
    return "image/jpeg" if data[:3] == b"\xff\xd8\xff" else "image/png"


def _overlays_html(overlays: Sequence[tuple[str, bytes]]) -> str:
    figs = []
    for i, item in enumerate(overlays):
        if len(item) != 2 or not isinstance(item[1], bytes | bytearray):
            raise ValueError(f"overlays[{i}] must be (caption, PNG or JPEG bytes)")
        caption, png = item
        if bytes(png[:8]) != b"\x89PNG\r\n\x1a\n" and bytes(png[:3]) != b"\xff\xd8\xff":
            raise ValueError(f"overlays[{i}] ({caption!r}) is not PNG or JPEG data")
        figs.append(
            f'<figure><img class="zoom" src="{_data_uri(_image_mime(bytes(png)), bytes(png))}" '
            f'alt="{html.escape(caption)}"><figcaption>{html.escape(caption)}</figcaption></figure>'
        )
    legend = (
        '<p class="note">Identified markers green with their identity, unidentified magenta, '
        "links yellow. Click an image to enlarge it.</p>"
    )
    return legend + '<div class="gallery">' + "".join(figs) + "</div>"


# --------------------------------------------------------------------------- viewer


def _b64(array: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def _frusta(cameras: CameraGroup, centre: np.ndarray) -> np.ndarray:
    """(n_cameras * 22, 3) float32 line-segment end points, metres: apex-to-corner edges,
    the image rectangle and an 'up' triangle over its top edge, a quarter of the way to
    ``centre``."""
    segs = []
    for cam in cameras:
        w, h = cam.size
        corners_px = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]])
        c, dirs = cam.rays(corners_px)
        axis = cam.R[2]
        depth = 0.25 * max(float(np.linalg.norm(centre - cam.centre)), 1e-3)
        corners = cam.centre + dirs * (depth / (dirs @ axis))[:, None]
        p0, p1 = corners[0], corners[1]
        a, b = p0 + 0.25 * (p1 - p0), p0 + 0.75 * (p1 - p0)
        apex = 0.5 * (p0 + p1) - cam.R[1] * 0.3 * np.linalg.norm(p1 - p0)
        ring = np.roll(corners, -1, axis=0)
        lines = [
            np.stack([np.broadcast_to(c[0], (4, 3)), corners], 1),
            np.stack([corners, ring], 1),
        ]
        lines.append(np.array([[a, apex], [apex, b], [b, a]]))
        segs.append(np.concatenate(lines).reshape(-1, 3))
    return np.concatenate(segs).astype(np.float32)


def _texture_png(image: np.ndarray) -> bytes:
    """The texture as PNG, scaled down to at most TEXTURE_PIXELS_LIMIT pixels."""
    h, w = image.shape[:2]
    if h * w > TEXTURE_PIXELS_LIMIT:
        k = math.sqrt(TEXTURE_PIXELS_LIMIT / (h * w))
        size = (max(1, int(w * k)), max(1, int(h * k)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    ok, png = cv2.imencode(
        ".png", np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 9]
    )
    if not ok:
        raise ValueError("the mesh texture could not be encoded as PNG")
    return png.tobytes()


def _texture_data(mesh: Mapping, n_faces: int) -> dict:
    """``texture`` (PNG data URI) and ``uvs_b64`` ((3F, 2) float32 per face corner, v up)."""
    image = np.asarray(mesh["texture"])
    uvs = np.asarray(mesh["face_uvs"], dtype=np.float64)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8 or 0 in image.shape:
        raise ValueError(f"mesh texture must be (h, w, 3) uint8, got {image.shape} {image.dtype}")
    if uvs.shape != (n_faces, 3, 2):
        raise ValueError(f"mesh face_uvs must be ({n_faces}, 3, 2), got {uvs.shape}")
    if not np.all(np.isfinite(uvs)):
        raise ValueError("mesh face_uvs must be finite")
    return {
        "texture": _data_uri("image/png", _texture_png(image)),
        "uvs_b64": _b64(uvs.astype("<f4")),
    }


def _view_direction(verts: np.ndarray) -> np.ndarray:
    """Unit direction, world, from the cloth to the first view's camera: VIEW_TILT_DEG off the
    cloth's mean normal (the least principal axis of its shape, frame by frame) towards
    VIEW_DIR, on VIEW_DIR's side, so the cloth faces the viewer whichever way it hangs."""
    d0 = np.asarray(VIEW_DIR, np.float64) / np.linalg.norm(VIEW_DIR)
    frames = verts[:: max(1, len(verts) // 16)].astype(np.float64)
    centred = frames - frames.mean(axis=1, keepdims=True)
    cov = np.einsum("tvi,tvj->ij", centred, centred)
    evals, evecs = np.linalg.eigh(cov)
    if not evals[1] > 1e-9 * max(evals[2], 1e-30):
        return d0  # a point or a line: no plane to face
    normal = evecs[:, 0] * (1.0 if evecs[:, 0] @ d0 >= 0 else -1.0)
    side = d0 - (d0 @ normal) * normal
    if np.linalg.norm(side) < 1e-6:
        return normal
    tilt = np.deg2rad(VIEW_TILT_DEG)
    return normal * np.cos(tilt) + side / np.linalg.norm(side) * np.sin(tilt)


def _viewer_data(mesh: Mapping, cameras: CameraGroup | None) -> dict:
    for key in ("vertices", "faces", "flags"):
        if key not in mesh:
            raise ValueError(f"mesh needs '{key}'")
    verts = np.asarray(mesh["vertices"], dtype=np.float32)
    faces = np.asarray(mesh["faces"])
    flags = np.asarray(mesh["flags"])
    fps = float(mesh.get("fps", 30.0))
    if verts.ndim != 3 or verts.shape[2] != 3 or verts.shape[0] < 1:
        raise ValueError(f"mesh vertices must be (T, V, 3), got {verts.shape}")
    t, v = verts.shape[:2]
    if faces.ndim != 2 or faces.shape[1] != 3 or faces.min() < 0 or faces.max() >= v:
        raise ValueError(f"mesh faces must be (F, 3) indices into {v} vertices")
    if flags.shape != (t, v):
        raise ValueError(f"mesh flags must be ({t}, {v}), got {flags.shape}")
    if not np.all(np.isfinite(verts)):
        raise ValueError("mesh vertices must be finite (fill holes before reporting)")
    if not fps > 0:
        raise ValueError("mesh fps must be positive")
    if ("texture" in mesh) != ("face_uvs" in mesh):
        raise ValueError("mesh needs both 'texture' and 'face_uvs', or neither")
    textured = _texture_data(mesh, len(faces)) if "texture" in mesh else {}

    float32 = t * v * 12 <= FLOAT32_BYTES_LIMIT
    per_frame_bytes = v * (12 if float32 else 6) + v
    room = MESH_BYTES_LIMIT - faces.size * 4 - faces.size * 8 * bool(textured)
    if room < per_frame_bytes:
        raise ValueError(f"one frame of this mesh exceeds the report's {MESH_BYTES_LIMIT} B limit")
    stride = max(1, math.ceil(t * per_frame_bytes / room))
    keep = np.arange(0, t, stride)
    sub = verts[keep]

    lo, hi = verts.reshape(-1, 3).min(0), verts.reshape(-1, 3).max(0)
    if float32:
        vertices = {"dtype": "float32", "b64": _b64(sub.astype("<f4"))}
    else:
        # int16 per axis over the sequence's bounding box: error under extent / 131070.
        scale = np.maximum(hi - lo, 1e-9).astype(np.float64) / 65535.0
        q = np.round((sub - lo) / scale) - 32768.0
        vertices = {
            "dtype": "int16",
            "b64": _b64(np.clip(q, -32768, 32767).astype("<i2")),
            "offset": (lo + 32768.0 * scale).tolist(),
            "scale": scale.tolist(),
        }
    centre = 0.5 * (lo + hi).astype(np.float64)
    mesh_radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3)
    scene_radius = mesh_radius
    data = {
        "n_frames": len(keep),
        "n_frames_total": t,
        "n_vertices": v,
        "stride": stride,
        "fps": fps,
        "frame_indices": keep.tolist(),
        "vertices": vertices,
        "faces_b64": _b64(faces.astype("<u4")),
        "flags_b64": _b64(np.clip(flags[keep], 0, 255).astype(np.uint8)),
        "palette": [list(rgb) for _, _, rgb in FLAG_LEGEND],
        "cameras": [],
        **textured,
    }
    if cameras is not None and len(cameras):
        data["frusta_b64"] = _b64(_frusta(cameras, centre).astype("<f4"))
        data["cameras"] = cameras.names
        far = max(float(np.linalg.norm(c.centre - centre)) for c in cameras)
        scene_radius = max(scene_radius, far * 1.1)
    cell = 10 ** math.floor(math.log10(scene_radius))
    half = math.ceil(scene_radius / cell)
    data["bounds"] = {
        "centre": centre.tolist(),
        # The first view fits the cloth's box over all frames (lo, hi), not the whole rig.
        "lo": lo.astype(np.float64).tolist(),
        "hi": hi.astype(np.float64).tolist(),
        "radius": mesh_radius,
        "scene_radius": scene_radius,
        "floor_z": float(lo[2]),
        "grid_size": 2 * half * cell,
        "grid_divisions": 2 * half,
        "view_dir": _view_direction(verts).tolist(),
    }
    return data


def _viewer_html(data: dict) -> str:
    legend = "".join(
        f'<span><i style="background: rgb({r * 255:.0f},{g * 255:.0f},{b * 255:.0f})"></i>'
        f"{html.escape(name)}</span>"
        for _, name, (r, g, b) in FLAG_LEGEND
    )
    note = ""
    if data["stride"] > 1:
        note = (
            f'<p class="note" id="viewer-subsampled">The sequence has {data["n_frames_total"]} '
            f"frames; the report embeds one frame in {data['stride']} ({data['n_frames']} "
            "frames) to "
            f"keep the mesh data under {MESH_BYTES_LIMIT / 1e6:.0f} MB.</p>"
        )
    cams = f", {len(data['cameras'])} camera frusta" if data["cameras"] else ""
    textured = "texture" in data
    options = ""
    if textured:
        options += (
            '<label>colour <select id="viewer-colour"><option value="print" selected>printed '
            'pattern</option><option value="flags">reconstruction</option></select></label>'
        )
    if data["cameras"]:
        options += '<label><input id="viewer-frusta" type="checkbox" checked> cameras</label>'
    options += '<button id="viewer-fit" type="button">Frame the cloth</button>'
    shown = "coloured by the printed pattern" if textured else "coloured by reconstruction flag"
    return (
        '<div id="viewer"><canvas id="viewer-canvas" tabindex="0"></canvas>'
        '<div class="controls"><button id="viewer-play" type="button">Play</button>'
        f'<input id="viewer-timeline" type="range" min="0" max="{data["n_frames"] - 1}" '
        'value="0" step="1"><span id="viewer-frame">frame 0</span></div>'
        f'<div class="controls options">{options}</div>'
        f'<div class="legend" id="viewer-legend"{" hidden" if textured else ""}>{legend}</div>'
        f'</div><p class="note">{data["n_vertices"]} vertices, {data["n_frames_total"]} frames '
        f"at {data['fps']:g} fps{cams}; {shown}. Drag to orbit, wheel to zoom, right-drag to "
        f"pan.</p>{note}"
    )


def _asset(name: str) -> str:
    return resources.files("clothcap.analysis").joinpath("viewer", name).read_text("utf-8")


def _module_as_script(source: str, global_name: str, imports_three: bool) -> str:
    """An ES module as a classic script that sets ``window[global_name]`` to its exports.

    Browsers block ``import`` of file:// modules, so the report inlines three.js instead: the
    module body runs in a function, ``import {a, b} from 'three'`` becomes a destructuring
    of ``window.THREE`` and the final ``export {x as y}`` becomes the returned object.
    """
    if imports_three:
        m = re.search(r"import\s*\{([^}]*)\}\s*from\s*['\"]three['\"]\s*;?", source)
        if m is None:
            raise RuntimeError(f"{global_name}: no import from 'three' found")
        names = [n.strip().replace(" as ", ": ") for n in m.group(1).split(",") if n.strip()]
        source = (
            source[: m.start()]
            + "const {"
            + ", ".join(names)
            + "} = window.THREE;"
            + source[m.end() :]
        )
    exports = list(re.finditer(r"export\s*\{([^}]*)\}\s*;?\s*$", source))
    if len(exports) != 1 or re.search(r"^\s*(import|export)\b", source[: exports[0].start()], re.M):
        raise RuntimeError(f"{global_name}: expected one trailing export statement")
    pairs = []
    for item in exports[0].group(1).split(","):
        local, _, public = item.strip().partition(" as ")
        pairs.append(f"{json.dumps(public.strip() or local.strip())}: {local.strip()}")
    body = source[: exports[0].start()] + "return {" + ", ".join(pairs) + "};"
    if "</script" in body.lower():
        raise RuntimeError(f"{global_name}: source contains '</script'")
    return f'window.{global_name} = (function () {{ "use strict";\n{body}\n}})();'


def _viewer_scripts(data: dict) -> str:
    three = _module_as_script(_asset("three.module.min.js"), "THREE", imports_three=False)
    orbit = _module_as_script(_asset("OrbitControls.js"), "_ClothcapOrbit", imports_three=True)
    orbit += "\nwindow.ClothcapOrbitControls = window._ClothcapOrbit.OrbitControls;"
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    return (
        f'<script id="viewer-data" type="application/json">{payload}</script>\n'
        f"<script>\n{three}\n</script>\n<script>\n{orbit}\n</script>\n"
        f"<script>\n{_asset('viewer.js')}\n</script>\n"
    )


# --------------------------------------------------------------------------- page

_LIGHTBOX_JS = """
(function () {
  const box = document.getElementById("lightbox");
  const big = box.querySelector("img");
  document.querySelectorAll("img.zoom").forEach((img) => img.addEventListener("click", () => {
    big.src = img.src; big.alt = img.alt; box.classList.add("open");
  }));
  box.addEventListener("click", () => box.classList.remove("open"));
  document.addEventListener("keydown", (e) => {
    if (e.key === "Escape") box.classList.remove("open");
  });
})();
"""


def _page(title: str, sections: list[tuple[str, str, str]], scripts: str) -> str:
    """The page; a leading picture section (viewer or camera images) followed by the summary
    share the first screen side by side (``div.lead``)."""
    nav = " ".join(f'<a href="#section-{sid}">{html.escape(head)}</a>' for sid, head, _ in sections)
    blocks = [
        f'<section id="section-{sid}"><h2>{html.escape(head)}</h2>\n{content}\n</section>'
        for sid, head, content in sections
    ]
    ids = [sid for sid, _, _ in sections]
    if ids[:1] in (["viewer"], ["overlays"]) and ids[1:2] == ["summary"]:
        blocks[:2] = ['<div class="lead">\n' + "\n".join(blocks[:2]) + "\n</div>"]
    body = "\n".join(blocks)
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"<title>{html.escape(title)}</title>\n<style>\n{_asset('report.css')}</style>\n</head>\n"
        f"<body>\n<h1>{html.escape(title)}</h1>\n"
        f'<p class="meta">clothcap capture report, written {stamp}.</p>\n<nav>{nav}</nav>\n'
        f'{body}\n<div id="lightbox"><img alt=""></div>\n'
        f"<script>{_LIGHTBOX_JS}</script>\n{scripts}</body>\n</html>\n"
    )
