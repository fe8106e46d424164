"""The benchmarks' synthetic captures, made once under a cache folder and measured."""

from __future__ import annotations

import resource
from pathlib import Path

from clothcap.stages.measure import measure_capture
from clothcap.store.capture import Capture, open_capture
from clothcap.synth.scenes import make_scene

#: The mesh benchmark's scenes: the paper's drop, a sheet at the pants' scale (about 3000
#: markers, 8 cameras at 640x480; paper section 6.1) and the pants scene itself. The sheet's
#: 1.6 cm markers are under 10 px across when the whole sheet is in view, so few are recovered
#: there: the pants scene is the one that times a working 3000-marker capture.
MESH_SCENES = {
    "drop": dict(scene="drop", marker_edge_m=None, n_cameras=None),
    "pants_scale_sheet": dict(scene="drop", marker_edge_m=0.016, n_cameras=8),
    "pants": dict(scene="pants", marker_edge_m=None, n_cameras=None),
}
#: The acquisition benchmark's scenes: the mesh benchmark's and ``real``, the pants filmed by
#: the studio's real camera (``make_scene(..., camera="real")``: soft and indirect light, a
#: Bayer sensor, gain and white balance, lens distortion, print on fabric; docs/studio.md)
#: with a 1/250 s shutter, 8 cameras at 640x480 as PNG: issue 16's speed target, under 1 s
#: per frame on one core.
ACQUIRE_SCENES = {
    **MESH_SCENES,
    "real": dict(
        scene="pants", marker_edge_m=None, n_cameras=None, camera="real", shutter_s=1 / 250
    ),
}


def peak_rss_mb() -> float:
    """This process's peak resident memory so far.

    Returns
    -------
    float
        Megabytes.
    """
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def prepare_scene(name: str, cache: Path, n_frames: int, workers: int = 2) -> Capture:
    """The benchmark capture ``name`` (made once, cached), measured, opened.

    Parameters
    ----------
    name : a key of ``ACQUIRE_SCENES`` (``MESH_SCENES``'s are among them)
    cache : folder of the cached captures (``CACHE/NAME-N_FRAMES``; the pants simulation in
        ``CACHE/pants-sim``)
    n_frames : frames of the capture
    workers : rendering processes

    Returns
    -------
    Capture
    """
    spec = ACQUIRE_SCENES[name]
    root = cache / f"{name}-{n_frames}"
    try:
        capture = open_capture(root)
    except Exception:  # noqa: BLE001 - anything wrong with the cache: rebuild it
        make_scene(
            spec["scene"],
            root,
            n_frames=n_frames,
            n_cameras=spec["n_cameras"],
            marker_edge_m=spec["marker_edge_m"],
            camera=spec.get("camera", "clean"),
            shutter_s=spec.get("shutter_s"),
            # the pants rows share one simulation (the clean and the real camera film it)
            sim_cache=cache / "pants-sim" if spec["scene"] == "pants" else None,
            workers=workers,
            force=True,
            progress=False,
        )
        capture = open_capture(root)
    if capture.pattern.colour_sigma is None:
        measure_capture(capture)
        capture = open_capture(root)
    return capture


__all__ = ["ACQUIRE_SCENES", "MESH_SCENES", "peak_rss_mb", "prepare_scene"]
