"""clothcap: capture and animate occluded cloth from multi-camera video.

Implements *Capturing and Animating Occluded Cloth* (White, Crane, Forsyth, SIGGRAPH 2007).
The subpackages mirror the pipeline: ``pattern`` -> ``camera`` -> ``synth`` (studio) ->
``detect`` -> ``correspond`` -> ``reconstruct`` -> ``mesh`` -> ``retarget``; ``io`` holds the
on-disk capture format and ``analysis`` the evaluation against ground truth.
"""

from clothcap.errors import ClothcapError

__version__ = "0.1.0"
__all__ = ["ClothcapError", "__version__"]
