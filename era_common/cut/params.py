"""Every tunable number of the autonomous cut, with its unit and origin, and the task's states and phases.

Units: m, m/s, rad, s. Heights "above the mid-plane" are along the blanket normal. Where a number
says "chosen here" no outside source exists: it is this project's choice, and the cut benchmark
(``benchmarks/README.md``, "Cut") records what the planner and the task achieve with these values.
The clearances the planner requires are ``era_common.collision.CUTTER_CLEARANCE_M`` and
``LINK_CLEARANCE_M``; the joint speed and acceleration limits that time the approach are
``sim_server.arm.DEFAULT_VELOCITY_LIMIT_RADPS`` and ``DEFAULT_ACCEL_LIMIT_RADPS2``.
"""

from __future__ import annotations

import enum

import numpy as np

from era_common.kinematics import UNDAMPED_SIGMA_MIN
from era_common.tip_speed import MAX_SPEED_MPS as TIP_MAX_SPEED_MPS
from era_common.tip_speed import MIN_SPEED_MPS as TIP_MIN_SPEED_MPS

# -- the request (wire contract, docs/protocol.md) ---------------------------------------------
#: Cut speed range (m/s): the arm's Cartesian tip-speed range (``era_common.tip_speed`` says why).
MAX_SPEED_MPS = TIP_MAX_SPEED_MPS
MIN_SPEED_MPS = TIP_MIN_SPEED_MPS
#: Shortest accepted cut (m), in the blanket plane. Chosen here.
MIN_LENGTH_M = 0.05

# -- the motion near the blanket -----------------------------------------------------------------
#: Cut depth: the blade tip's n-coordinate (m) relative to the blanket mid-plane.
CUT_DEPTH_N_M = 0.0
#: Stand-off height (m) above the blanket mid-plane, along the normal. Chosen here.
STANDOFF_M = 0.10
#: Blade-tip speeds (m/s) of the plunge to cut depth and of the retract. Chosen here.
PLUNGE_SPEED_MPS = 0.02
RETRACT_SPEED_MPS = 0.05
#: Highest pre-stand-off (m above the mid-plane, along the normal) the joint-space approach aims at;
#: lower when the joint limits stop the blade earlier on its way out along the normal. Chosen here:
#: the higher the swing ends, the clearer of the client's hull.
PRE_STANDOFF_M = 0.35
#: A descent (or departure) shorter than this (m) is not worth its own Cartesian move. Chosen here.
MIN_NORMAL_MOVE_M = 0.02
#: Blade-tip speed (m/s) of the departure and the descent along the normal (well clear of the hull).
#: Chosen here.
NORMAL_MOVE_SPEED_MPS = 0.05
#: Marching step (m) along the normal for the departure and the descent. Chosen here.
NORMAL_STEP_M = 0.01
#: The departure applies when the blade points into the blanket within this angle of ``-normal``
#: and the tip is above the blanket (its outline inflated by ``DEPART_ZONE_M`` sideways), below the
#: pre-stand-off. Chosen here.
DEPART_MAX_TILT_RAD = np.radians(20.0)
DEPART_ZONE_M = 0.3

# -- planning ----------------------------------------------------------------------------------
#: Joints must stay this far (rad) inside their limits everywhere on the plan. Chosen here.
LIMIT_MARGIN_RAD = 0.02
#: Smallest accepted singular value of the Jacobian: the resolved-rate motion is undamped above it.
MIN_SIGMA = UNDAMPED_SIGMA_MIN
#: Iteration cap of a warm-started IK solve (converged ones take < 10); of a cold start (the default
#: of ``inverse_kinematics``).
WARM_IK_ITERS = 60
COLD_IK_ITERS = 200
#: When nothing continues from the current configuration: cold starts at about this many rolls, each
#: with this many random restarts. Chosen here.
COLD_START_ROLLS = 6
COLD_IK_RESTARTS = 6
#: Distinct IK branches kept per roll; two solutions are distinct when a joint differs by more than
#: ``BRANCH_TOL_RAD``; a neighbouring roll's solution seeds a new branch when it is more than
#: ``NEW_BRANCH_SEED_RAD`` from every branch found already. Chosen here.
MAX_BRANCHES = 2
BRANCH_TOL_RAD = 0.05
NEW_BRANCH_SEED_RAD = 0.5
#: Blade rolls about the normal that are tried (evenly spaced over 2 pi). Chosen here; the roll is
#: left free because a disc plane along the line makes 7 of 20 random lines unreachable
#: (``benchmarks/README.md``, "Cut").
N_ROLLS = 24
#: Marching steps (m): coarse while ranking the rolls, fine when verifying the chosen one. Chosen here.
SCAN_STEP_M = 0.05
VERIFY_STEP_M = 0.01
#: Spacing (m) of the abort-retract checks along the line at stand-off height. Chosen here.
ABORT_CHECK_STEP_M = 0.04

# -- execution ---------------------------------------------------------------------------------
#: The plunge and the cut end when the tip is within ``SETTLE_TOL_M`` (m) of their end point, or
#: ``SETTLE_TIMEOUT_S`` (s) after their setpoint got there. Chosen here.
SETTLE_TOL_M = 0.5e-3
SETTLE_TIMEOUT_S = 3.0
#: The task fails at once if the arm's setpoint moved more than this (rad) since planning. Chosen here.
START_TOLERANCE_RAD = 0.02

# -- quality -----------------------------------------------------------------------------------
#: A sample counts towards the cut when the tip is in the material within this distance of the line (m).
#: Chosen here.
CUT_LATERAL_TOL_M = 0.005


class TaskState(enum.StrEnum):
    """The cut task's ``state`` on the wire (``P/tm/task``); ``idle`` is the server's when no task runs."""

    IDLE = "idle"
    APPROACH = "approach"
    CUTTING = "cutting"
    RETRACT = "retract"
    HELD = "held"
    DONE = "done"
    ABORTED = "aborted"
    FAILED = "failed"


#: The states in which a task has ended and holds.
FINISHED_STATES = (TaskState.DONE, TaskState.ABORTED, TaskState.FAILED)


class Phase(enum.StrEnum):
    """The cut task's ``phase`` on the wire: the motion under way (the table in ``sim_server.cut``)."""

    DEPART = "depart"
    APPROACH = "approach"
    DESCEND = "descend"
    PLUNGE = "plunge"
    CUTTING = "cutting"
    RETRACT = "retract"
    ABORT_STOP = "abort_stop"
    ABORT_RETRACT = "abort_retract"
    HOLD_BRAKE = "hold_brake"
    HELD = "held"
    DONE = "done"
    ABORTED = "aborted"
    FAILED = "failed"


#: A force anomaly holds the cut (state ``held``): the tip brakes to rest on the line at up to this
#: deceleration (m/s^2), or less where a joint would pass its acceleration limit
#: (``era_common.kinematics.DEFAULT_ACCEL_LIMIT_RADPS2``). Chosen here: 2 m/s^2 stops 0.1 m/s in 2.5 mm;
#: on 50 seeded lines the joint limits allowed 0.36 to 1.90 m/s^2 at the tip (2.6 to 14 mm at 0.1 m/s),
#: so the cap never bound there (benchmarks/README.md, bench_force.py (d)).
HOLD_BRAKE_MAX_MPS2 = 2.0

#: The phases a plan times (``CutPlan.durations_s``), in the order they run.
PLANNED_PHASES = (Phase.DEPART, Phase.APPROACH, Phase.DESCEND, Phase.PLUNGE, Phase.CUTTING, Phase.RETRACT)
