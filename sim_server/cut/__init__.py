"""The onboard autonomous MLI cut: planning (``era_common.cut``, shared with the console) and
execution here, onboard:

* ``quality``: the cut's quality from blade-tip samples (``CutQuality``);
* ``task``: the state machine that executes a plan (``CutTask``).

Frames and units: everything is in the world frame, which is the arm-base D-H frame 0, so the
kinematics' base frame is the world. Metres, m/s, radians, seconds. ``world_R_tool`` is the
orientation of the blade-tip frame n (blade along ``-x_n``, rotary disc axis along ``y_n``).

Planning (``plan_cut``) validates the request against the wire contract (both points on the
blanket, ``>= MIN_LENGTH_M`` apart, speed in [``MIN_SPEED_MPS``, ``MAX_SPEED_MPS``]), then searches
the blade's roll about the blanket normal (the blade points along ``-normal``, into the blanket): for
each roll it solves IK at the cut start and marches along the line with continuation, requiring every
joint ``>= LIMIT_MARGIN_RAD`` inside its limits and a well-conditioned Jacobian. The rolls are ranked
by their smallest joint-limit margin; the best one whose plunge, line, retract, abort-retract and
approach are clear of the spacecraft (MuJoCo clearance check) is the plan.

The approach keeps every joint-space (free) move away from the client's hull. Near the blanket
the blade moves only as Cartesian lines along the normal:

* ``depart``: when the arm starts with the blade pointing into the blanket close above it (e.g. at
  the stand-off where the previous cut ended), it first rises along ``+normal`` (blade orientation
  held) to the pre-stand-off height, as far as the joint limits allow;
* ``approach``: joint-space straight segments (the first clear of a few route shapes) to the
  *pre-stand-off* pose: the blade at ``PRE_STANDOFF_M`` above the start along the normal, or as high
  as the joint limits allow (pulling the blade back along the normal folds joint 4 towards its
  limit; typically 0.13-0.2 m is reachable), so the swing ends well clear of the hull;
* ``descend``: the blade comes in along ``-normal`` to the stand-off ``STANDOFF_M`` above the start.

Only when no route to the pre-stand-off is clear does the planner fall back to a joint-space route
straight to the stand-off.

Execution (``CutTask``), one ``step`` per physics tick:

=============  ==========  ================================================================
state          phase       motion
=============  ==========  ================================================================
``approach``   depart      (optional) blade tip along ``+normal`` away from the blanket
``approach``   approach    joint-space straight segments to the pre-stand-off pose
``approach``   descend     (optional) blade tip along ``-normal`` to the stand-off
``approach``   plunge      blade tip along ``-normal`` to the cut depth (blanket mid-plane)
``cutting``    cutting     blade tip along the line at the requested speed
``retract``    retract     along ``+normal`` to the stand-off above the end
``done``       done        holding
=============  ==========  ================================================================

``abort()`` during the plunge, cut or retract brakes and rises along the normal to the stand-off
height (state ``retract``, phase ``abort_retract``); during the approach (depart, joint path or
descend) it brakes to rest on the checked path (phase ``abort_stop``); then state ``aborted``,
holding. ``fail(reason)`` holds the current setpoint at once (state ``failed``).
"""

from sim_server.cut.quality import CutQuality
from sim_server.cut.task import CutTask

__all__ = ["CutQuality", "CutTask"]
