"""The tool change task: the state machine that executes a ``ToolChangePlan``, one ``step`` per physics tick.

The phases are ``era_common.tool_change``'s table; ``state`` is ``changing`` while it runs, then
``done``, ``aborted`` or ``failed``. At the end of each insertion the tool interface
(``sim_server.tool_interface``) stows or captures: inside the capture envelope the welds switch and
the arm dwells while the weld pulls the tool home; outside it nothing changes, the flange backs out
along the slot's axis and the task fails with the measured misalignment (the tool stays where its
weld holds it: in hand, or in its slot). ``abort`` (``P/tc/cut`` abort) brakes on a joint route or
backs the flange out along the slot's axis, then holds (``aborted``); ``cancel`` and ``fail`` hold at once.

World frame, m, m/s, rad, s. Runs on the physics thread only.
"""

from __future__ import annotations

import math

import numpy as np

from era_common.kinematics import forward_kinematics, forward_kinematics_and_jacobian
from era_common.tool_change import (
    ALIGN_SPEED_MPS,
    ALIGN_TIMEOUT_S,
    ALIGN_TOL_M,
    ALIGN_TOL_RAD,
    DWELL_S,
    RETRACT_SPEED_MPS,
    ToolChangeLeg,
    ToolChangePlan,
)
from sim_server.control import LineMotion
from sim_server.motions import JointPathMotion
from sim_server.phased_task import ABORTED, DONE, FAILED, PhasedTask
from sim_server.tool_interface import CaptureRefused, describe
from sim_server.tool_pose import ToolLineMotion

#: The running state on the wire (``P/tm/task`` ``state``); the end states are ``PhasedTask``'s.
CHANGING = "changing"


class ToolChangeTask(PhasedTask):
    """Executes a ``ToolChangePlan`` on ``sim`` (``ArmSimulation``): a ``PhasedTask`` of legs (stow, take)
    and the return."""

    TASK, RUNNING, EVENT = "tool_change", CHANGING, "tool_change"

    def __init__(self, plan: ToolChangePlan, sim):
        super().__init__(plan, sim, "approach")
        self._leg_index = -1
        self._refused: str | None = None
        self._verb = "changing tools"
        self._next_leg()

    def abort(self) -> bool:
        """Brake on a joint route, or back the flange out along the slot's axis; then hold (``aborted``)."""
        if self.finished or self._aborting:
            return False
        self._aborting = True
        if isinstance(self._motion, JointPathMotion):
            self._motion.stop()
            self._enter("abort_stop", "aborting: braking on the route")
        else:
            self._back_out("abort_retract", "aborting: backing out along the slot's axis")
        return True

    def _started_message(self) -> str:
        return f"tool change started: {self.plan.tool_from or 'none'} -> {self.plan.tool_to}"

    # -- internals --------------------------------------------------------------------------
    @property
    def _leg(self) -> ToolChangeLeg | None:
        legs = self.plan.legs
        return legs[self._leg_index] if 0 <= self._leg_index < len(legs) else None

    def _next_leg(self) -> None:
        self._leg_index += 1
        leg = self._leg
        if leg is None:
            self._enter("return", f"returning with the {self.plan.tool_to}")
            self._motion = self._joint_path(self.plan.return_waypoints)
            return
        verb = "stowing" if leg.action == "stow" else "taking"
        self._verb = f"{verb} the {leg.tool} ({leg.slot})"
        self._enter("approach", f"{self._verb}: approach")
        self._motion = self._joint_path(leg.approach_waypoints)

    def _flange_error(self, world_T_goal: np.ndarray) -> tuple[float, float]:
        """How far the flange (site ``wrist_ft``) really is from ``world_T_goal`` (m, rad)."""
        data, site = self.sim.data, self.sim.scene.wrist_site
        distance = float(np.linalg.norm(data.site_xpos[site] - world_T_goal[:3, 3]))
        r = world_T_goal[:3, :3].T @ data.site_xmat[site].reshape(3, 3)
        return distance, math.acos(min(1.0, max(-1.0, (float(np.trace(r)) - 1.0) / 2.0)))

    def _flange_speed(self) -> float:
        """The flange's speed (m/s), from the joints' rates."""
        jac = forward_kinematics_and_jacobian(self.sim.q, tool_length_m=0.0)[1]
        return float(np.linalg.norm(jac[:3] @ self.sim.qdot))

    def _advance(self) -> None:
        phase, motion, leg = self.phase, self._motion, self._leg
        in_phase_s = self.elapsed_s - self._phase_start_s
        if motion is not None and not motion.done:
            return
        if phase in ("abort_stop", "abort_retract"):
            self._end(ABORTED, f"aborted while {self._verb}; holding")
        elif phase == "approach":
            self._motion = None
            self._enter("align", f"{self._verb}: aligning above the slot")
        elif phase == "align":
            distance, angle = self._flange_error(leg.world_T_pre)
            settled = distance <= ALIGN_TOL_M and angle <= ALIGN_TOL_RAD and self._flange_speed() <= ALIGN_SPEED_MPS
            if settled or in_phase_s >= ALIGN_TIMEOUT_S:
                self._enter("insert", f"{self._verb}: inserting")
                self._motion = ToolLineMotion(leg.insert, self._q_hold)
        elif phase == "insert":
            self._motion = None
            self._interface(leg)
        elif phase in ("release", "capture"):
            if in_phase_s >= DWELL_S:
                self._enter("retract", f"{self._verb}: retracting")
                self._motion = ToolLineMotion(leg.retract, self._q_hold)
        elif phase == "retract":
            if self._refused is not None:
                self._end(FAILED, self._refused)
            else:
                self._next_leg()
        elif phase == "return":
            self._end(DONE, f"the {self.plan.tool_to} in hand ({self._misalignment_text()})")

    def _interface(self, leg: ToolChangeLeg) -> None:
        tools = self.sim.tools
        try:
            found = tools.stow() if leg.action == "stow" else tools.capture(leg.tool)
        except CaptureRefused as exc:
            self._refused = f"{exc}; backed out, the {leg.tool} {'in hand' if leg.action == 'stow' else 'in its slot'}"
            self._enter("retract", f"{self._verb}: refused, {describe(exc.misalignment)}; backing out")
            self._motion = ToolLineMotion(leg.retract, self._q_hold)
            return
        phase = "release" if leg.action == "stow" else "capture"
        self._enter(phase, f"{self._verb}: {phase}d, {describe(found)}")

    def _misalignment_text(self) -> str:
        last = self.sim.tools.last
        return "no capture" if last is None else f"captured {describe(last)}"

    def _back_out(self, phase: str, message: str) -> None:
        """The flange straight up the slot's axis to the pre-insert height, from where its setpoint is."""
        leg = self._leg
        if leg is None:  # on the way back: nothing to back out of
            self._motion = None
            self._end(ABORTED, "aborted on the way back; holding")
            return
        world_T_pre = leg.world_T_pre
        world_T_now = forward_kinematics(self._q_hold, tool_length_m=0.0)
        height = float((world_T_pre[:3, 3] - world_T_now[:3, 3]) @ world_T_pre[:3, 0])
        self._enter(phase, message)
        if height <= 1e-4:
            self._motion = None
            self._end(ABORTED, f"aborted while {self._verb}; holding")
            return
        start = world_T_now[:3, 3]
        self._motion = LineMotion(
            start,
            start + height * world_T_pre[:3, 0],
            RETRACT_SPEED_MPS,
            world_T_now[:3, :3],
            self._q_hold,
            tool_length_m=0.0,
        )
