"""The blade-tip speed range of the arm's Cartesian moves (m/s): the autonomous cut's and a ``tool_pose``
line's. Here, not in ``era_common.cut.params``, so the wire layer reads it without importing the cut
planner (and MuJoCo with it): a ground client that only sends commands stays light.

At most the ERA's maximum tip speed (seed Table 2.1, ``era_common.kinematics.MAX_TIP_SPEED_MPS``); at
least what cuts the blanket's diagonal (1.17 m) in 4 minutes, so a typo like 1e-9 cannot hold the arm at
the blanket for years.
"""

from __future__ import annotations

from era_common.kinematics import MAX_TIP_SPEED_MPS

MAX_SPEED_MPS = MAX_TIP_SPEED_MPS
MIN_SPEED_MPS = 0.005
