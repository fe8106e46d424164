"""Correspondence: identify image markers with pattern markers (paper sections 3.1, 4, 4.1).

Colour model and affinities, strain constraints, the information budget, and the N = 3..0
loop that alternates matching, 3D reconstruction and pruning for one frame; its result and
the file that stores it.
"""

from clothcap.correspond.affinity import (
    affinities,
    match_threshold,
    neighbour_factors,
    unique_matches,
)
from clothcap.correspond.colour_model import (
    ColourCandidates,
    colour_affinity,
    colour_bits,
    colour_candidates,
    estimate_sigma,
)
from clothcap.correspond.framefile import load_frame_result, save_frame_result
from clothcap.correspond.guided import GuidedMarkers, GuidedParams, blend_affinity, guided_markers
from clothcap.correspond.iterate import CorrespondParams, correspond_frame
from clothcap.correspond.results import FrameBudget, FrameResult, IterationStats
from clothcap.correspond.strain import (
    RestDistances,
    back_facing,
    exclude_candidates,
    marker_normals,
    occluded,
    predicted_centres,
    ray_distance,
    rest_distances,
    strain_prune,
    surviving_fraction,
)

__all__ = [
    "ColourCandidates",
    "CorrespondParams",
    "FrameBudget",
    "FrameResult",
    "GuidedMarkers",
    "GuidedParams",
    "IterationStats",
    "RestDistances",
    "affinities",
    "back_facing",
    "blend_affinity",
    "colour_affinity",
    "colour_bits",
    "colour_candidates",
    "correspond_frame",
    "estimate_sigma",
    "exclude_candidates",
    "guided_markers",
    "load_frame_result",
    "marker_normals",
    "match_threshold",
    "neighbour_factors",
    "occluded",
    "predicted_centres",
    "ray_distance",
    "rest_distances",
    "save_frame_result",
    "strain_prune",
    "surviving_fraction",
    "unique_matches",
]
