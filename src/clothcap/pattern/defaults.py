"""The pattern defaults, in a module that imports nothing.

``new_pattern`` and ``clothcap pattern new --help`` read them here.
"""

from __future__ import annotations

__all__ = ["MIN_NEIGHBOUR_DISTANCE", "PATTERN_SEED"]

#: ``new_pattern``: the colour seed, and the least colour distance between neighbours.
PATTERN_SEED = 0
MIN_NEIGHBOUR_DISTANCE = 0.4
