"""The stages' defaults, in a module that imports nothing.

The stages take their defaults from here, and so do the command line's options: showing
them in ``clothcap X --help`` then imports no stage (nor SciPy, OpenCV, ...).
"""

from __future__ import annotations

__all__ = [
    "ACQUIRE_METHOD",
    "ACQUIRE_TRACKING",
    "ACQUIRE_WORKERS",
    "BASIS_MIN_OBSERVED",
    "BASIS_POSES",
    "BASIS_SEED",
    "BASIS_SELECTION",
    "MESH_MARGIN_FRAMES",
    "MESH_WINDOW_FRAMES",
    "SKELETON_OFFSET",
]

#: Default mesh windows: 48 frames (2 s at 24 fps) with 24 frames of examples either side.
MESH_WINDOW_FRAMES = 48
MESH_MARGIN_FRAMES = 24

#: Acquisition method of ``acquire_params`` (one of ``acquire.ACQUIRE_METHODS``).
ACQUIRE_METHOD = "extended"
#: ``--tracking`` when not given (``acquire.tracking_params``; with ``--method paper``
#: always per frame): ``auto`` carries identities from frame to frame on lossy footage (JPEG
#: images or video), where it pays most (the real-camera sleeve as JPEG q80: 0.770 -> 0.886
#: of the visible markers; the wide drop as JPEG 0.886 -> 0.964), and identifies every frame
#: on its own on lossless footage, where it pays little for its cost (the clean pants: +0.3
#: points for 2x the correspondence CPU and a quarter more mislabels; docs/reliability.md
#: "Tracking through time").
ACQUIRE_TRACKING = "auto"
#: Worker processes of ``acquire_capture`` and ``run_capture`` (1: in this process).
ACQUIRE_WORKERS = 1

#: ``capture_basis``: example poses picked, the fraction of a pose's vertices that must be
#: observed, how they are picked ("cover" or "kmedoids") and the k-medoids' seed.
BASIS_POSES = 27
BASIS_MIN_OBSERVED = 0.0
BASIS_SELECTION = "cover"
BASIS_SEED = 0
#: ``capture_skeleton``: the motion frame at the capture's first frame.
SKELETON_OFFSET = 0
