"""The result of corresponding one frame: its points, labels, iterations and budget.

``FrameResult`` is what ``clothcap.correspond.iterate.correspond_frame`` returns and what
``clothcap.correspond.framefile`` stores as ``correspond/NNNNNN.npz``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class IterationStats:
    """What one iteration of the loop did.

    Attributes
    ----------
    n_neighbours : int
        N.
    threshold : float
        ``threshold_base ** (N + 1)``.
    candidates : int
        Candidate pairs above the threshold before the strain test.
    strain_excluded : int
        Of those, pairs the ray-distance test excluded.
    facing_excluded : int
        Of the rest, pairs whose eye ray would see the marker's unprinted back.
    matched : int
        Image markers newly labelled.
    pruned_reprojection : int
        Labels dropped because their view reprojected too far.
    pruned_strain : int
        3D points discarded by strain pruning.
    pruned_visibility : int
        Labels dropped because their view would see the marker's back or a known marker in front
        hides it.
    reconstructed : int
        3D points after the iteration.
    labelled : int
        Labelled image markers after the iteration (all cameras).
    strain_bits : float, bits
        S: ``-log2`` of the fraction of identities strain leaves (0 before any point is
        known).
    information_bits : float, bits
        I = (N + 1) C + S - A.
    proximity : bool
        True for the proximity pass (candidates from predicted 3D positions).
    guided : int
        Image markers added by guided detection (all cameras).
    tracked : bool
        True for the tracking pass (identities carried from the previous frames,
        ``clothcap.correspond.tracking``), before the schedule.
    """

    n_neighbours: int
    threshold: float
    candidates: int
    strain_excluded: int
    facing_excluded: int
    matched: int
    pruned_reprojection: int
    pruned_strain: int
    pruned_visibility: int
    reconstructed: int
    labelled: int
    strain_bits: float
    information_bits: float
    proximity: bool = False
    guided: int = 0
    tracked: bool = False


@dataclass(frozen=True)
class FrameBudget:
    """The information budget of a frame, as the paper measures it (section 6.1 table).

    Attributes
    ----------
    n_markers : int
        M.
    bits_needed : float, bits
        log2 M.
    sigma : float, colour-plane units
        The colour model's sigma the frame was matched with.
    sigma_measured : float, colour-plane units
        Sigma estimated from this frame's final matches (NaN if too few).
    colour_bits : float, bits
        C under the Gaussian model with ``sigma_measured`` (``sigma`` if NaN).
    strain_bits : float, bits
        S of the last iteration.
    recovered : int
        Reconstructed markers.
    recovered_fraction : float
        recovered / M.
    """

    n_markers: int
    bits_needed: float
    sigma: float
    sigma_measured: float
    colour_bits: float
    strain_bits: float
    recovered: int
    recovered_fraction: float


@dataclass(frozen=True)
class FrameResult:
    """Correspondence and reconstruction of one frame.

    Attributes
    ----------
    frame : int
        Absolute frame number (-1 if not given).
    camera_names : tuple of str
        The C cameras' names.
    marker_ids : (r,) int
        Identities of the recovered markers, increasing.
    points : (r, 3) float, metres
        Their reconstructed centres.
    reprojection_px : (r,) float, pixels
        Mean over the point's views.
    observations : (r, C) int
        The image marker of each view used, -1 where unused.
    labels : tuple of C arrays (n_c + g_c,) int
        Identity of every image marker (-1 none): the n_c detected, then the g_c found by guided
        detection; only labels of reconstructed markers are kept.
    iterations : tuple of IterationStats
        What each iteration of the loop did.
    budget : FrameBudget or None
        The frame's information budget, when measured.
    guided : tuple of C arrays (g_c, 2) float, pixels
        Centres of the image markers guided detection added (image markers n_c, n_c + 1, ... of
        ``labels`` and ``observations``); empty tuple when it did not run.
    """

    frame: int
    camera_names: tuple[str, ...]
    marker_ids: np.ndarray
    points: np.ndarray
    reprojection_px: np.ndarray
    observations: np.ndarray
    labels: tuple[np.ndarray, ...]
    iterations: tuple[IterationStats, ...] = field(default_factory=tuple)
    budget: FrameBudget | None = None
    guided: tuple[np.ndarray, ...] = field(default_factory=tuple)
