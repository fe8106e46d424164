"""The measure stage: ``flat/CAM.png`` -> ``pattern.json`` (reference colours, colour sigma)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from clothcap.correspond.iterate import correspond_frame
from clothcap.correspond.reference import ReferenceMeasurement, measure_reference_colours
from clothcap.detect import DetectParams, detect_frame
from clothcap.errors import ClothcapError
from clothcap.pattern.patternfile import save_pattern
from clothcap.stages.acquire import footage_detect_params
from clothcap.store.capture import Capture
from clothcap.store.lock import capture_lock


@dataclass(frozen=True)
class Measurement:
    """What ``measure_capture`` found.

    Attributes
    ----------
    reference : ReferenceMeasurement
        From the flat images (reference colours, flat sigma).
    sigma : float, colour-plane units
        The colour-model sigma written to the pattern.
    sigma_flat : float, colour-plane units
        Sigma of the flat images alone (camera noise only).
    frame_sigmas : tuple of float
        The sigmas of the matches of the bootstrap frames whose correspondence worked (their
        median, at least ``sigma_flat``, is the frames' estimate).
    checked : tuple of (float, int)
        The candidate sigmas checked on the bootstrap frames (the frames' estimate and the
        flat sigma times ``FLAT_MARGINS``, and times ``UNCONFIRMED_MARGINS`` when no frame's
        correspondence worked) and the markers each identified there; the written
        sigma is the estimate unless it identified clearly fewer (``_checked_sigma``; empty:
        no bootstrap frame).
    """

    reference: ReferenceMeasurement
    sigma: float
    sigma_flat: float
    frame_sigmas: tuple[float, ...]
    checked: tuple[tuple[float, int], ...] = ()


#: Multiples of the flat shots' sigma checked on the bootstrap frames beside the frames' own
#: estimate (``_checked_sigma``).
FLAT_MARGINS = (1.5, 2.0, 3.0)
#: The frames' estimate is kept when it identifies at least this share of the most any
#: candidate identified; else the smallest candidate that does. A wider gate identifies a
#: little more, wrongly too: on the wide real-camera drop as H.264 the flat sigma times 2
#: and 3 identified 7081 and 7506 bootstrap observations, and recovered 0.966 and 0.955 of
#: visible markers, 0.67% and 0.76% mislabelled (8 frames).
CHECK_SHARE = 0.9
#: A candidate at most ``NARROW_RATIO`` times the chosen sigma that identifies at least
#: ``NARROW_SHARE`` of the most any candidate identified is used instead: frames whose colour
#: errors spread that much wider than what identifies nearly as many have heavy tails
#: (shading, inter-reflection), and the wide gate costs speed (candidates grow with sigma
#: squared) and identities. Real camera, PNG, 24 frames (docs/studio.md): the pants' frames
#: gave 0.038 and 1.5 x the flat sigma, 0.0176, identified 0.992 of the most bootstrap
#: observations: it recovered 0.875 of visible markers instead of 0.845 (worst frame 0.84
#: instead of 0.76), mislabelled 0.23% both, at 0.79 of the acquisition's CPU; the sleeve's
#: gave 0.0342 and 0.0172 identified 0.971: 0.9359 instead of 0.9323. The estimates of the
#: real camera are 1.9-2.2 x that candidate, the clean studio's at most 1.31 x (drop, sleeve,
#: pants, the tests' sheet: unchanged), hence 1 / 1.5.
NARROW_RATIO = 2 / 3
NARROW_SHARE = 0.97
#: Multiples of the flat shots' sigma also checked when no bootstrap frame's correspondence
#: worked: the flat sigma is then unconfirmed, and compressed flat shots of small markers
#: inflate it (JPEG's half-resolution chroma smears their colours), so that it gates badly.
#: Real-camera pants as JPEG q80 (flat shots q85, 40 px markers): flat sigma 0.0426 and no
#: bootstrap frame worked; acquired per frame at 0.06 / 0.0426 / 0.03 the 24 frames
#: recovered 0.002 / 0.145 / 0.513 of visible markers, 77% / 4.6% / 1.4% mislabelled.
UNCONFIRMED_MARGINS = (1 / 3, 1 / 2, 2 / 3)


def measure_capture(capture: Capture, *, bootstrap_frames: int = 3) -> Measurement:
    """Measure the pattern's reference colours and the colour model's sigma.

    Reference colours come from ``flat/`` images (the printed cloth laid flat, seen by the
    capture cameras). The flat images only show camera noise; the worn cloth adds shading,
    inter-reflection and tilt, so sigma is then estimated from the matches of a few
    capture frames, corresponded with a generous sigma (the paper's "variance computed
    empirically for each recording set-up"). Updates ``pattern.json`` atomically, holding
    the capture lock (so it never rewrites the pattern under a running stage).

    Parameters
    ----------
    capture : Capture
        With ``flat/`` images.
    bootstrap_frames : int
        Capture frames (spread over the capture) whose matches estimate sigma; 0: the
        flat images' sigma alone.

    Returns
    -------
    Measurement
    """
    with capture_lock(capture.root):
        return _measure(capture, bootstrap_frames)


def _measure(capture: Capture, bootstrap_frames: int) -> Measurement:
    # Images prepared (white balance, denoising) as acquisition prepares this footage's.
    params = footage_detect_params(capture, DetectParams())
    cams, images = [], []
    for cam in capture.cameras:
        for img in capture.read_flat(cam.name):
            cams.append(cam)
            images.append(img)
    if not images:
        raise ClothcapError(
            f"{capture.root / 'flat'}: no images of the flat cloth (flat/CAM.png): photograph "
            "the printed cloth laid flat with the capture cameras first"
        )
    try:
        ref = measure_reference_colours(capture.pattern, cams, images, params=params)
    except ClothcapError as exc:
        raise ClothcapError(f"{capture.root / 'flat'}: {exc}") from None
    pattern = capture.pattern.with_reference(ref.reference_plane, ref.sigma)
    frames = list(capture.info.frames)
    if bootstrap_frames > 0 and frames:
        picks = sorted({frames[int(i)] for i in np.linspace(0, len(frames) - 1, bootstrap_frames)})
    else:
        picks = []
    generous = max(4.0 * ref.sigma, 0.03)
    sigmas, shares, detected_frames = [], [], []
    for frame in picks:
        markers = []
        for cam in capture.cameras:
            try:
                markers.append(detect_frame(capture.read_frame(cam.name, frame), params))
            except ClothcapError:
                markers.append(None)
        detected_frames.append((frame, markers))
        res = correspond_frame(pattern, capture.cameras, markers, sigma=generous, frame=frame)
        # The colour errors of the reconstructed (strain- and reprojection-checked) matches.
        d = [
            np.hypot(*(det.colours[lab >= 0] - ref.reference_plane[lab[lab >= 0]]).T)
            for det, lab in zip(markers, res.labels, strict=True)
            if det is not None
        ]
        d = np.concatenate(d) if d else np.zeros(0)
        # Matches whose median colour error is beyond twice the generous sigma are not the
        # Gaussian model's (its median is 1.18 sigma) but a correspondence that failed: on
        # JPEG flat shots (flat sigma 0.027, generous 0.11) a frame reconstructed 11 of 858
        # markers at a median error of 0.41, and a sigma of 0.26 was written that then
        # recovered nothing. Such a frame is skipped.
        if len(d) >= 20 and np.median(d) <= 2.0 * generous:
            # The plain maximum-likelihood sigma of the Gaussian model, sqrt(E[d^2] / 2): it
            # covers the heavy tail of shaded and foreshortened markers, where a core-only
            # (truncated) estimate would gate them out. On the studio's sleeve: 0.91 -> 0.94
            # of visible markers recovered, no mislabels either way.
            sigmas.append(float(np.sqrt(np.mean(d**2) / 2.0)))
            detected = sum(len(det.colours) for det in markers if det is not None)
            shares.append(len(d) / max(detected, 1))
    sigmas = _consistent(sigmas, shares) if sigmas else []
    sigma = max(float(np.median(sigmas)), ref.sigma) if sigmas else ref.sigma
    checked: tuple[tuple[float, int], ...] = ()
    if detected_frames:
        sigma, checked = _checked_sigma(
            pattern, capture, detected_frames, sigma, ref.sigma, confirmed=bool(sigmas)
        )
    save_pattern(pattern.with_reference(ref.reference_plane, sigma), capture.root / "pattern.json")
    return Measurement(ref, sigma, ref.sigma, tuple(sigmas), checked)


def _checked_sigma(
    pattern,
    capture: Capture,
    detected_frames,
    estimate: float,
    flat: float,
    *,
    confirmed: bool = True,
):
    """The sigma the bootstrap frames confirm: the frames' estimate, or a flat sigma with a
    margin where the estimate identifies clearly fewer markers; and (sigma, identified) per
    candidate.

    The frames' estimate fails where every bootstrap frame half fails: on the real-camera
    drop at the wide framing (median marker 23 px) as H.264, the bootstrap matches gave sigma
    0.0914, at which the three bootstrap frames identify 46 marker observations and
    acquisition recovers nothing; twice the flat shots' 0.0180 identifies 7081 there. Every
    candidate is tried on the same detections. The estimate stays when it identifies at
    least ``CHECK_SHARE`` of the most any candidate identified (where it works, nothing
    changes: on the clean drop every candidate identifies within 1.1% of the others); else
    the smallest candidate that does. Then a candidate of at most 2/3 that sigma which
    identifies nearly as many (``NARROW_RATIO``, ``NARROW_SHARE``) replaces it. Unless
    ``confirmed`` (some bootstrap frame's correspondence worked), narrower multiples of the
    flat sigma are candidates too (``UNCONFIRMED_MARGINS``).
    """
    margins = FLAT_MARGINS if confirmed else (*UNCONFIRMED_MARGINS, *FLAT_MARGINS)
    candidates = sorted({float(estimate), *(float(m * flat) for m in margins)})
    counts = []
    for s in candidates:
        n = 0
        for frame, markers in detected_frames:
            res = correspond_frame(pattern, capture.cameras, markers, sigma=s, frame=frame)
            n += int(sum(np.count_nonzero(lab >= 0) for lab in res.labels))
        counts.append(n)
    best = max(counts)
    checked = tuple(zip(candidates, counts, strict=True))
    if counts[candidates.index(float(estimate))] >= CHECK_SHARE * best:
        chosen = float(estimate)
    else:
        chosen = next(s for s, n in checked if n >= CHECK_SHARE * best)
    narrow = [s for s, n in checked if s <= NARROW_RATIO * chosen and n >= NARROW_SHARE * best]
    return (narrow[0] if narrow else chosen), checked


def _consistent(sigmas: list[float], shares: list[float]) -> list[float]:
    """The bootstrap frames' sigmas that come from a correspondence that worked.

    ``shares`` are the fractions of each frame's detected markers that its correspondence
    labelled. A frame whose correspondence mostly failed still reconstructs a few dozen
    markers, many of them mislabelled, and their colour errors are not the model's. On the
    real-camera drop as JPEG q80 (65 px markers) frame 0 labelled 4386 of its detections
    (sigma 0.046), frames 11 and 23 only 199 and 505 (sigma 0.090 and 0.091); their median,
    0.090, then recovered 0.35% of visible markers where 0.046 recovers 0.99. Kept: the frames
    that labelled at least half the share of the best one (relative, so that spurious blobs in
    a real scene lower every frame's share alike).
    """
    best = max(shares)
    return [s for s, f in zip(sigmas, shares, strict=True) if f >= 0.5 * best]


__all__ = [
    "CHECK_SHARE",
    "FLAT_MARGINS",
    "NARROW_RATIO",
    "NARROW_SHARE",
    "UNCONFIRMED_MARGINS",
    "Measurement",
    "measure_capture",
]
