"""Planning the autonomous MLI cut: the request's checks, the parameters and the route planner.

The sim server plans every cut it is sent with ``plan_cut`` and executes the plan onboard
(``sim_server.cut.CutTask``); the console runs the same planner to preview a line's feasibility.

* ``params``: every tunable number (unit, origin) and the task's states and phases (``TaskState``,
  ``Phase``);
* ``request``: validating a cut request (points on the blanket, length, speed; ``CutInfeasible``);
* ``planning``: route planning (roll scan, march, verification, approach routes; ``CutPlan``,
  ``plan_cut``).

Frames and units: the world frame (= arm-base D-H frame 0); m, m/s, rad, s.
"""

from era_common.cut.params import STANDOFF_M, Phase, TaskState
from era_common.cut.planning import CutPlan, plan_cut
from era_common.cut.request import CutInfeasible

__all__ = ["STANDOFF_M", "CutInfeasible", "CutPlan", "Phase", "TaskState", "plan_cut"]
