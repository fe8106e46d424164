"""The retargeting defaults, in a module that imports nothing.

``clothcap.retarget.retarget`` and the command line's ``--pose-prior`` read them here, so that
``clothcap X --help`` shows them without importing SciPy.
"""

from __future__ import annotations

__all__ = ["POSE_PRIOR"]

#: Default weight of the pose-space prior (``Retargeter``), relative to the mesh's area.
POSE_PRIOR = 0.03
