"""What a rig calibration found and how well it fits: the result, its report, its plot.

``RigCalibration`` is what ``clothcap.camera.calibrate.calibrate_rig`` returns: the cameras,
the board poses and a ``CalibrationReport`` (reprojection RMS per camera and view, the views
flagged as bad, the spacing of triangulated corners against the board's square).
``write_report`` writes it as ``report.json``, ``report.txt`` and ``rig.png`` (matplotlib's
Agg canvas, no pyplot state).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from clothcap.camera.board import Board, BoardPoses
from clothcap.camera.bundle import project_board, view_rms
from clothcap.camera.model import CameraGroup
from clothcap.camera.observe import BoardObservations
from clothcap.camera.triangulate import triangulate_linear
from clothcap.io.atomic import atomic_path, write_text_atomic


@dataclass(frozen=True)
class CalibrationReport:
    """How well the rig fits its observations.

    Attributes
    ----------
    camera_names : tuple of str
        Camera names.
    views : tuple of str
        A label per view (frame number or image name).
    intrinsic_rms : (C,) float, pixels
        Each camera calibrated alone.
    camera_rms : (C,) float, pixels
        After the bundle adjustment.
    rms : float, pixels
        All observations after the bundle adjustment.
    view_rms : (C, V) float, pixels
        Per camera and view (NaN: board not seen).
    flagged : tuple of (str, str, float)
        (camera, view label, rms pixels) of the views that fit far worse than the rest.
    skipped : tuple of str
        Images in which no board was found.
    n_views : (C,) int
        Views in which each camera found the board.
    spacing_m : (mean, std) float, metres
        Spacing of neighbouring corners triangulated from the cameras.
    world : str
        How the world frame was chosen.
    square_m : float, metres
        Side of the board's squares; when > 0 the summary gives the corner spacing in squares.
    extra : dict
        Free-form further entries (empty unless a caller adds some; not in ``to_dict``).
    """

    camera_names: tuple[str, ...]
    views: tuple[str, ...]
    intrinsic_rms: np.ndarray
    camera_rms: np.ndarray
    rms: float
    view_rms: np.ndarray
    flagged: tuple[tuple[str, str, float], ...]
    skipped: tuple[str, ...]
    n_views: np.ndarray
    spacing_m: tuple[float, float]
    world: str
    square_m: float = 0.0
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        """The report as a JSON-ready dict (what ``report.json`` holds).

        Returns
        -------
        dict
            world, rms_px, cameras, spacing_m, square_m, flagged_views, skipped_images,
            view_rms_px.
        """
        cams = []
        for i, name in enumerate(self.camera_names):
            cams.append(
                {
                    "name": name,
                    "n_views": int(self.n_views[i]),
                    "intrinsic_rms_px": float(self.intrinsic_rms[i]),
                    "bundle_rms_px": float(self.camera_rms[i]),
                }
            )
        views = {
            cam: {
                self.views[v]: round(float(self.view_rms[c, v]), 4)
                for v in range(len(self.views))
                if np.isfinite(self.view_rms[c, v])
            }
            for c, cam in enumerate(self.camera_names)
        }
        return {
            "world": self.world,
            "rms_px": self.rms,
            "cameras": cams,
            "spacing_m": {"mean": self.spacing_m[0], "std": self.spacing_m[1]},
            "square_m": self.square_m,
            "flagged_views": [
                {"camera": c, "view": v, "rms_px": float(r)} for c, v, r in self.flagged
            ],
            "skipped_images": list(self.skipped),
            "view_rms_px": views,
        }

    def summary(self) -> str:
        """A few lines of text for people (what ``report.txt`` holds).

        Returns
        -------
        str
            Lines joined by newlines, without a final one.
        """
        lines = [
            f"world frame: {self.world}",
            f"bundle RMS {self.rms:.3f} px over {len(self.camera_names)} cameras",
        ]
        for i, name in enumerate(self.camera_names):
            lines.append(
                f"  {name}: {int(self.n_views[i])} views, alone {self.intrinsic_rms[i]:.3f} px, "
                f"in the rig {self.camera_rms[i]:.3f} px"
            )
        if np.isfinite(self.spacing_m[0]) and self.square_m > 0:
            lines.append(
                f"triangulated corner spacing {self.spacing_m[0] / self.square_m:.4f} "
                f"+- {self.spacing_m[1] / self.square_m:.4f} squares"
            )
        if self.flagged:
            lines.append(
                f"{len(self.flagged)} bad view(s), RMS far above the rest, left out of the fit:"
            )
            lines += [f"  {c} {v}: {r:.2f} px" for c, v, r in self.flagged]
        if self.skipped:
            lines.append(f"{len(self.skipped)} image(s) without a board were skipped")
        return "\n".join(lines)


@dataclass(frozen=True)
class RigCalibration:
    """The result: the rig, the board poses it was fitted to, and how well it fits.

    Attributes
    ----------
    cameras : CameraGroup
        The rig, in the world frame (metres).
    board_poses : BoardPoses
        Board to world, one per view (NaN where no camera saw it).
    report : CalibrationReport
        How well the rig fits.
    """

    cameras: CameraGroup
    board_poses: BoardPoses
    report: CalibrationReport


def corner_spacing(
    board: Board, observations: BoardObservations, cameras: CameraGroup
) -> np.ndarray:
    """Distances between neighbouring board corners triangulated from all cameras.

    Parameters
    ----------
    board : Board
    observations : BoardObservations
        Its cameras in the order of ``cameras``.
    cameras : CameraGroup
        The calibrated rig.

    Returns
    -------
    (k,) float ndarray
        Metres, one per pair of row or column neighbours both triangulated (seen by two
        cameras or more in a view).
    """
    obs = observations
    n = board.n_corners
    pixels = np.full((len(obs.views) * n, len(cameras), 2), np.nan)
    pixels[obs.view * n + obs.corner, obs.camera] = obs.pixels
    X = triangulate_linear(cameras, pixels)
    X = X.reshape(len(obs.views), *board.corner_grid[::-1], 3)
    d = np.concatenate(
        [
            np.linalg.norm(np.diff(X, axis=1), axis=-1).ravel(),
            np.linalg.norm(np.diff(X, axis=2), axis=-1).ravel(),
        ]
    )
    return d[np.isfinite(d)]


def calibration_report(
    board: Board,
    observations: BoardObservations,
    fit: BoardObservations,
    cameras: CameraGroup,
    poses: BoardPoses,
    intrinsic_rms: np.ndarray,
    flagged: np.ndarray,
    first_rms: np.ndarray,
    world: str,
) -> CalibrationReport:
    """How well a calibrated rig fits its board observations.

    Parameters
    ----------
    board : Board
    observations : BoardObservations
        Everything observed (C cameras, V views).
    fit : BoardObservations
        The observations the rig was fitted to (``observations`` without the flagged views).
    cameras : CameraGroup
        The calibrated rig, in the order of ``observations.camera_names``.
    poses : BoardPoses
        The fitted board poses, one per view (NaN where no pose was fitted).
    intrinsic_rms : (C,) float ndarray
        Reprojection RMS of each camera calibrated alone, pixels.
    flagged : (C, V) bool ndarray
        Views left out of the fit.
    first_rms : (C, V) float ndarray
        Per-view RMS of the first adjustment, pixels (reported for views left out by
        every camera).
    world : str
        How the world frame was chosen.

    Returns
    -------
    CalibrationReport
    """
    obs = observations
    intr = np.array(
        [
            [c.matrix[0, 0], c.matrix[1, 1], c.matrix[0, 2], c.matrix[1, 2], *c.full_distortions]
            for c in cameras
        ]
    )
    cam_r = np.stack([c.rotation for c in cameras])
    cam_t = np.stack([c.translation for c in cameras])
    # A view left out of the fit by every camera has no fitted board pose: its errors are those
    # of the first adjustment, which flagged it; the rest are the final fit's.
    ok = np.all(np.isfinite(poses.rotations), axis=1)
    sub = obs.subset(ok[obs.view])
    rms = view_rms(board, sub, intr, cam_r, cam_t, poses.rotations, poses.translations)
    rms = np.where(np.isnan(rms) & flagged, first_rms, rms)
    px = project_board(
        intr,
        cam_r,
        cam_t,
        poses.rotations,
        poses.translations,
        board.object_points[fit.corner],
        fit.camera,
        fit.view,
    )
    err2 = np.sum((px - fit.pixels) ** 2, axis=1)
    C = len(obs.camera_names)
    per_cam = np.bincount(fit.camera, weights=err2, minlength=C)
    n_cam = np.bincount(fit.camera, minlength=C)
    bad = np.argwhere(flagged)
    flagged_list = tuple((obs.camera_names[c], obs.views[v], float(rms[c, v])) for c, v in bad)
    d = corner_spacing(board, fit, cameras)
    spacing = (float(d.mean()), float(d.std())) if len(d) else (float("nan"), float("nan"))
    return CalibrationReport(
        camera_names=obs.camera_names,
        views=obs.views,
        intrinsic_rms=np.asarray(intrinsic_rms, dtype=np.float64),
        camera_rms=np.sqrt(per_cam / np.maximum(n_cam, 1)),
        rms=float(np.sqrt(err2.mean())),
        view_rms=rms,
        flagged=flagged_list,
        skipped=obs.skipped,
        n_views=fit.seen().sum(1),
        spacing_m=spacing,
        world=world,
        square_m=board.square_m,
    )


def plot_rig(calibration: RigCalibration, board: Board, path: str | os.PathLike) -> Path:
    """Draw the rig (camera frusta) and the board poses in 3D, saved as PNG.

    Parameters
    ----------
    calibration : RigCalibration
    board : Board
        The board it was calibrated with.
    path : str or os.PathLike
        The PNG file, written atomically.

    Returns
    -------
    Path
        ``path``.
    """
    cameras, poses = calibration.cameras, calibration.board_poses
    centres = np.stack([c.centre for c in cameras])
    ok = np.all(np.isfinite(poses.rotations), axis=1)
    corners = BoardPoses(poses.rotations[ok], poses.translations[ok]).corners(board)
    nx, ny = board.corner_grid
    outline = corners[:, [0, nx - 1, nx * ny - 1, nx * (ny - 1), 0]]
    extent = np.ptp(np.vstack([centres, corners.reshape(-1, 3)]), axis=0).max()
    depth = 0.12 * extent
    fig = Figure(figsize=(8, 7))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    for o in outline:
        ax.plot(*o.T, color="tab:orange", lw=0.8, alpha=0.7)
    for cam in cameras:
        w, h = cam.size
        px = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
        origin, dirs = cam.rays(px)
        z = dirs @ cam.R[2]  # depth along the optical axis
        far = origin + dirs * (depth / z)[:, None]
        for p in far:
            ax.plot(*np.stack([cam.centre, p]).T, color="tab:blue", lw=0.8)
        ax.plot(*np.vstack([far, far[:1]]).T, color="tab:blue", lw=1.2)
        ax.text(*cam.centre, f" {cam.name}", fontsize=8)
    pts = np.vstack([centres, corners.reshape(-1, 3)])
    mid, half = 0.5 * (pts.max(0) + pts.min(0)), 0.5 * np.ptp(pts, axis=0).max()
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    r = calibration.report
    ax.set_title(f"{len(cameras)} cameras, {int(ok.sum())} board poses, RMS {r.rms:.3f} px")
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    return path


def write_report(calibration: RigCalibration, board: Board, folder: str | os.PathLike) -> Path:
    """Write ``report.json``, ``report.txt`` and ``rig.png`` into ``folder``.

    Parameters
    ----------
    calibration : RigCalibration
    board : Board
        The board it was calibrated with.
    folder : str or os.PathLike
        Created if missing; each file is written atomically.

    Returns
    -------
    Path
        ``folder``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    r = calibration.report
    write_text_atomic(folder / "report.json", json.dumps(r.to_dict(), indent=1) + "\n")
    write_text_atomic(folder / "report.txt", r.summary() + "\n")
    plot_rig(calibration, board, folder / "rig.png")
    return folder
