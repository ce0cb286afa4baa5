"""The fold task: the state machine that executes a ``FoldPlan``, one ``step`` per physics tick.

The phases are ``era_common.fold``'s table; ``state`` is ``folding`` while it runs, then ``done``,
``aborted`` or ``failed``. ``grasp`` pins the blanket tool's tip to the flap's free edge
(``sim_server.flaps``), so the flap turns with the arm along the arc; ``release`` locks the flap where it
is. ``abort`` (``P/tc/cut`` abort) brakes on the approach, or lets go of the flap and backs the tip out
along the tool's axis, then holds (``aborted``); ``cancel`` and ``fail`` let go and hold at once. A flap
is never left in the jaws of an arm that holds.

World frame, m, m/s, rad, s. Runs on the physics thread only.
"""

from __future__ import annotations

import math

import numpy as np

from era_common.fold import DWELL_S, GRASP_STANDOFF_M, GRIP_TURN_SHARE, RETRACT_SPEED_MPS, FoldArc, FoldPlan
from era_common.kinematics import forward_kinematics
from sim_server.control import LineMotion, TipMotion
from sim_server.motions import JointPathMotion
from sim_server.phased_task import ABORTED, DONE, PhasedTask
from sim_server.tool_pose import ToolLineMotion

#: The running state on the wire (``P/tm/task`` ``state``); the end states are ``PhasedTask``'s.
FOLDING = "folding"


class FoldArcMotion(TipMotion):
    """The tip along a checked ``FoldArc`` by resolved rate: on the flap's edge as it turns about the hinge,
    the tool turned about the hinge by ``GRIP_TURN_SHARE`` of the flap's turn, both fed forward."""

    def __init__(self, arc: FoldArc, q_start, tool_length_m: float):
        super().__init__(
            arc.tip(arc.angle_from_rad), arc.tool_R(arc.angle_from_rad), q_start, tool_length_m=tool_length_m
        )
        self.arc = arc
        self._span = arc.angle_to_rad - arc.angle_from_rad
        unit_line = np.zeros(3), np.array([1.0, 0.0, 0.0])
        self._profile = LineMotion(*unit_line, 1.0 / arc.cruise_s, arc.tool_R(arc.angle_from_rad), q_start)
        self.duration_s = self._profile.duration_s

    def _angle(self, t_s: float) -> tuple[float, float]:
        s, s_dot = self._profile.path_distance(t_s)
        return self.arc.angle_from_rad + s * self._span, s_dot * self._span

    def tip_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        angle, rate = self._angle(t_s)
        p = self.arc.tip(angle)
        return p, rate * np.cross(self.arc.hinge_axis, p - self.arc.world_p_hinge_m)

    def orientation_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        angle, rate = self._angle(t_s)
        return self.arc.tool_R(angle), GRIP_TURN_SHARE * rate * self.arc.hinge_axis


class FoldTask(PhasedTask):
    """Executes a ``FoldPlan`` on ``sim`` (``ArmSimulation``) with ``flaps`` (``BlanketFlaps``): a
    ``PhasedTask`` whose ``cancel`` and ``fail`` let go of the flap first."""

    TASK, RUNNING, EVENT = "fold", FOLDING, "fold"

    def __init__(self, plan: FoldPlan, sim, flaps, tool_length_m: float):
        super().__init__(plan, sim, "approach", f"folding flap {plan.flap.id}: approach")
        self.flaps = flaps
        self.tool_length_m = tool_length_m
        self._motion = self._joint_path(plan.approach_waypoints)

    def abort(self) -> bool:
        """Brake on the approach; else let go of the flap and back the tip out along the tool's axis; hold."""
        if self.finished or self._aborting:
            return False
        self._aborting = True
        if isinstance(self._motion, JointPathMotion):
            self._motion.stop()
            self._enter("abort_stop", "aborting: braking on the approach")
        else:
            self.flaps.release()
            self._enter("abort_retract", f"aborting: flap {self.plan.flap.id} let go, backing out")
            self._motion = self._back_out()
        return True

    def _let_go(self) -> None:
        self.flaps.release()

    def _started_message(self) -> str:
        return f"fold started: flap {self.plan.flap.id} to {self.plan.angle_to_deg:g}°"

    def _back_out(self) -> LineMotion:
        """The tip straight back along the tool's axis by the stand-off, from where its setpoint is."""
        world_T = forward_kinematics(self._q_hold, tool_length_m=self.tool_length_m)
        start = world_T[:3, 3]
        return LineMotion(
            start,
            start + GRASP_STANDOFF_M * world_T[:3, 0],
            RETRACT_SPEED_MPS,
            world_T[:3, :3],
            self._q_hold,
            tool_length_m=self.tool_length_m,
        )

    def _angle_deg(self) -> float:
        return math.degrees(self.flaps.angle_rad(self.plan.flap.id))

    def _advance(self) -> None:
        phase, motion, plan = self.phase, self._motion, self.plan
        in_phase_s = self.elapsed_s - self._phase_start_s
        flap = plan.flap.id
        if motion is not None and not motion.done:
            return
        if phase in ("abort_stop", "abort_retract"):
            self._end(ABORTED, f"aborted; flap {flap} at {self._angle_deg():.1f}°, holding")
        elif phase == "approach":
            self._enter("descend", f"folding flap {flap}: onto its free edge")
            self._motion = ToolLineMotion(plan.descend, self._q_hold)
        elif phase == "descend":
            self.flaps.grasp(flap)
            self._motion = None
            self._enter("grasp", f"folding flap {flap}: grasped its free edge")
        elif phase == "grasp":
            if in_phase_s >= DWELL_S:
                self._enter("fold", f"folding flap {flap} to {plan.angle_to_deg:g}°")
                self._motion = FoldArcMotion(plan.arc, self._q_hold, self.tool_length_m)
        elif phase == "fold":
            self.flaps.release()
            self._motion = None
            self._enter("release", f"folding flap {flap}: released at {self._angle_deg():.1f}°")
        elif phase == "release":
            if in_phase_s >= DWELL_S:
                self._enter("retract", f"folding flap {flap}: retracting")
                self._motion = ToolLineMotion(plan.retract, self._q_hold)
        elif phase == "retract":
            self._end(DONE, f"flap {flap} at {self._angle_deg():.1f}° (asked {plan.angle_to_deg:g}°)")
