"""The frame result file, ``correspond/NNNNNN.npz`` (documented in docs/formats.md).

One ``.npz`` per frame: the arrays of a ``FrameResult`` (``marker_ids``, ``points_m``,
``reprojection_px``, ``observations``, the per-camera ``labels`` concatenated with their
``labels_offsets``, optionally ``guided_px`` / ``guided_offsets``) and a JSON ``meta`` entry
(format, version, frame, camera names, iteration statistics, budget, the stage runner's
``run`` record). Written atomically.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import asdict
from pathlib import Path

import numpy as np

from clothcap.correspond.results import FrameBudget, FrameResult, IterationStats
from clothcap.errors import ClothcapError
from clothcap.io.atomic import atomic_path
from clothcap.io.npzfile import read_npz

FORMAT = "clothcap.correspond"
VERSION = 1


def save_frame_result(
    result: FrameResult, path: str | os.PathLike, *, run: dict | None = None
) -> Path:
    """Write a FrameResult as one ``.npz`` (arrays plus a JSON ``meta`` entry), atomically.

    Parameters
    ----------
    result : FrameResult
    path : str or os.PathLike
        An ``.npz`` file (``correspond/NNNNNN.npz`` in a capture).
    run : dict or None
        JSON-ready, stored as ``meta["run"]`` (the stage runner's input fingerprint, problems
        and timing; read back with ``load_frame_meta``).

    Returns
    -------
    Path
        ``path``. ClothcapError if it does not end in ``.npz``.
    """
    path = Path(path)
    if path.suffix != ".npz":
        raise ClothcapError(f"{path}: a frame result is an .npz file")
    offsets = np.concatenate([[0], np.cumsum([len(lab) for lab in result.labels])])
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "frame": result.frame,
        "camera_names": list(result.camera_names),
        "iterations": [_iteration_record(s) for s in result.iterations],
        "budget": None if result.budget is None else asdict(result.budget),
    }
    if run is not None:
        meta["run"] = run
    guided = {}
    if result.guided:
        guided = {
            "guided_px": np.concatenate(result.guided).astype(np.float64).reshape(-1, 2),
            "guided_offsets": np.concatenate(
                [[0], np.cumsum([len(g) for g in result.guided])]
            ).astype(np.int64),
        }
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            marker_ids=np.asarray(result.marker_ids, dtype=np.int64),
            points_m=np.asarray(result.points, dtype=np.float64),
            reprojection_px=np.asarray(result.reprojection_px, dtype=np.float64),
            observations=np.asarray(result.observations, dtype=np.int64),
            labels=np.concatenate(result.labels).astype(np.int64)
            if result.labels
            else np.zeros(0, np.int64),
            labels_offsets=offsets.astype(np.int64),
            meta=np.array(json.dumps(meta, allow_nan=True)),
            **guided,
        )
    return path


def _iteration_record(stats: IterationStats) -> dict:
    """An iteration's JSON record; ``tracked`` only on the tracking pass (so a per-frame
    result is written as before tracking existed)."""
    out = asdict(stats)
    if not out["tracked"]:
        del out["tracked"]
    return out


def load_frame_result(path: str | os.PathLike) -> FrameResult:
    """Read a FrameResult written by ``save_frame_result``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` file.

    Returns
    -------
    FrameResult
        ClothcapError naming the file if it is missing, unreadable or malformed.
    """
    path = Path(path)
    data = read_npz(path, ".npz frame result")
    need = (
        "marker_ids",
        "points_m",
        "reprojection_px",
        "observations",
        "labels",
        "labels_offsets",
        "meta",
    )
    missing = [k for k in need if k not in data]
    if missing:
        raise ClothcapError(f"{path}: frame result lacks {', '.join(missing)}")
    try:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != FORMAT:
            raise ValueError(f"format is {meta.get('format')!r}, expected {FORMAT!r}")
        names = tuple(str(n) for n in meta["camera_names"])
        ids = data["marker_ids"].astype(np.int64)
        r, n_cam = len(ids), len(names)
        pts, rep, obs = data["points_m"], data["reprojection_px"], data["observations"]
        off = data["labels_offsets"].astype(np.int64)
        if pts.shape != (r, 3) or rep.shape != (r,) or obs.shape != (r, n_cam):
            raise ValueError(
                f"{r} markers but points {pts.shape}, reprojection {rep.shape}, "
                f"observations {obs.shape} for {n_cam} cameras"
            )
        if (
            off.shape != (n_cam + 1,)
            or off[0] != 0
            or off[-1] != len(data["labels"])
            or np.any(np.diff(off) < 0)
        ):
            raise ValueError("labels_offsets do not split labels into one run per camera")
        labels = tuple(data["labels"][off[c] : off[c + 1]].astype(np.int64) for c in range(n_cam))
        iterations = tuple(IterationStats(**s) for s in meta["iterations"])
        budget = None if meta.get("budget") is None else FrameBudget(**meta["budget"])
        guided = ()
        if "guided_px" in data:
            g_px, g_off = data["guided_px"], data["guided_offsets"].astype(np.int64)
            if (
                g_off.shape != (n_cam + 1,)
                or g_off[0] != 0
                or g_off[-1] != len(g_px)
                or np.any(np.diff(g_off) < 0)
                or g_px.shape[1:] != (2,)
            ):
                raise ValueError("guided_offsets do not split guided_px into one run per camera")
            guided = tuple(g_px[g_off[c] : g_off[c + 1]].astype(np.float64) for c in range(n_cam))
    except (KeyError, TypeError, AttributeError, ValueError, json.JSONDecodeError) as exc:
        raise ClothcapError(f"{path}: malformed frame result ({exc})") from None
    return FrameResult(
        frame=int(meta.get("frame", -1)),
        camera_names=names,
        marker_ids=ids,
        points=pts.astype(np.float64),
        reprojection_px=rep.astype(np.float64),
        observations=obs.astype(np.int64),
        labels=labels,
        iterations=iterations,
        budget=budget,
        guided=guided,
    )


def load_frame_meta(path: str | os.PathLike) -> dict:
    """The JSON ``meta`` entry of a frame result alone (cheap: the arrays are not read).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.npz`` file.

    Returns
    -------
    dict
        ``format``, ``version``, ``frame``, ``camera_names``, ``iterations``, ``budget`` and
        ``run`` when written. ClothcapError naming the file if it is missing or unreadable.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            return json.loads(str(z["meta"]))
    except FileNotFoundError:
        raise ClothcapError(f"{path}: frame result not found") from None
    except (
        OSError,
        ValueError,
        KeyError,
        EOFError,
        zipfile.BadZipFile,
        zlib.error,
        json.JSONDecodeError,
    ) as exc:
        raise ClothcapError(f"{path}: not a readable .npz frame result ({exc})") from None
