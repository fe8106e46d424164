"""The calibration defaults, in a module that imports nothing.

``calibrate_rig``, ``read_board_footage`` and ``clothcap calibrate --help`` read them here.
"""

from __future__ import annotations

__all__ = ["BOARD_FOOTAGE_STEP", "CALIBRATION_MIN_VIEWS", "CALIBRATION_WORLD"]

#: ``calibrate_rig``: where the world frame is put ("floor": the board in the first view
#: lies on the floor)
#: and the least number of views a camera must see the board in.
CALIBRATION_WORLD = "floor"
CALIBRATION_MIN_VIEWS = 4
#: ``read_board_footage``: read every ``step``-th frame.
BOARD_FOOTAGE_STEP = 1
