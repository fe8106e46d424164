"""Analysis: the information budget and capture-efficiency measures (paper 3.1, 6.1, app. B)."""

from clothcap.analysis.budget import (
    bits_needed,
    discrete_colour_bits,
    information_budget,
    markers_per_megapixel,
    megapixels,
    recovered_percentage,
    strain_bits,
    structural_ambiguity_bits,
)

__all__ = [
    "bits_needed",
    "discrete_colour_bits",
    "information_budget",
    "markers_per_megapixel",
    "megapixels",
    "recovered_percentage",
    "strain_bits",
    "structural_ambiguity_bits",
]
