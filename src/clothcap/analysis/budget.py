"""Facade: removed by the import sweep; import from clothcap.correspond.budget instead."""

from clothcap.correspond.budget import (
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
