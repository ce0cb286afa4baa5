"""The holder's onboard grapple: approach the client's fixture by itself and capture it (``P/arm/holder/tc/grapple``
``approach``).

Three phases, stepped on the physics thread (``GrappleApproach.tick``, every tick while it runs):

1. ``pregrasp``: a joint move (the holder's setpoint shaper) to the IK solution of the **pre-grasp**: the probe's
   tip ``PREGRASP_STANDOFF_M`` out from the fixture along the fixture's x (out of the client), with the
   fixture's orientation;
2. ``approach``: once the joints have settled there (``HolderArm.at_rest``: the seed's soft PID takes a few
   seconds), the probe tip on a straight line in to the fixture at ``APPROACH_SPEED_MPS``, its orientation
   held (``sim_server.control.LineMotion`` in the holder's base frame, resolved rate);
3. ``capture``: once settled there, ``HolderArm.capture`` (inside the envelope, as a commanded capture).

The fixture is taken where it is when the approach is planned (the client moves a little on its latch). The
answer comes at once (the plan, or why not: no IK within the limits); the end is an event: ``grappled``
(info) or ``grapple_failed`` (error, with the reason: the capture refused, a stop). A stop
(``P/tc/stop``, ``P/arm/holder/tc/stop``), a safety stop, a reset or new holder joint targets end it.

World frame, m, rad; the holder's base frame where a name says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from era_common.kinematics import UnreachableError, inverse_kinematics
from sim_server.control import LineMotion
from sim_server.holder import GrappleRefused, HolderArm

#: The pre-grasp: the probe's tip this far out from the fixture along its x (m). Chosen: a probe's length, clear
#: of the fixture's guides, near enough that the straight approach is short.
PREGRASP_STANDOFF_M = 0.15
#: The straight approach's speed (m/s): slow, as a grapple's final approach is (10 mm/s: the 150 mm in 15 s).
APPROACH_SPEED_MPS = 0.01


class ApproachInfeasible(Exception):  # noqa: N818 - the outcome, as ``CutInfeasible``
    """No pre-grasp or grasp the holder reaches within its joint limits: nothing moved."""


@dataclass
class ApproachPlan:
    """The joints of the pre-grasp and the grasp, and the straight line between their tips (world frame)."""

    q_pregrasp: np.ndarray
    q_grasp: np.ndarray
    world_T_pregrasp: np.ndarray
    world_T_grasp: np.ndarray


def plan_approach(holder: HolderArm) -> ApproachPlan:
    """The approach to the fixture where it is now (``ApproachInfeasible`` when the holder cannot reach it)."""
    d, g = holder.data, holder.ids.grapple
    world_T_fixture = np.eye(4)
    world_T_fixture[:3, :3] = d.site_xmat[g.fixture_site].reshape(3, 3)
    world_T_fixture[:3, 3] = d.site_xpos[g.fixture_site]
    world_T_pre = world_T_fixture.copy()
    world_T_pre[:3, 3] += PREGRASP_STANDOFF_M * world_T_fixture[:3, 0]
    W, length = holder.ids.world_T_base, holder.grapple.length_m
    try:
        seed = holder.grapple.grasp_seed_rad  # the grasp's branch (era_common.arms)
        q_grasp = inverse_kinematics(world_T_fixture, q0=seed, tool_length_m=length, world_T_base=W)
        q_pre = inverse_kinematics(world_T_pre, q0=q_grasp, tool_length_m=length, world_T_base=W)
    except UnreachableError as exc:
        raise ApproachInfeasible(f"the holder cannot reach the fixture: {exc}") from None
    return ApproachPlan(q_pre, q_grasp, world_T_pre, world_T_fixture)


class GrappleApproach:
    """One approach of the fixture, from planning to capture (the module docstring)."""

    def __init__(self, holder: HolderArm, plan: ApproachPlan):
        self.holder, self.plan = holder, plan
        self.phase = "pregrasp"
        #: None while it runs; then the outcome's message, ``failed`` True when it did not capture.
        self.result: str | None = None
        self.failed = False
        holder.set_goal(plan.q_pregrasp)
        self._commands = holder.commands  # another command after this one ends the approach

    @property
    def running(self) -> bool:
        return self.result is None

    def tick(self) -> None:
        """One physics tick's look at where it is (after the step)."""
        holder = self.holder
        if holder.commands != self._commands:
            self.end(f"stopped during its {self.phase}: the holder was commanded (a stop, new joints, a reset)", True)
            return
        if self.phase == "pregrasp" and holder.at_rest():
            W_inv = np.linalg.inv(holder.ids.world_T_base)
            start = (W_inv @ self.plan.world_T_pregrasp)[:3, 3]
            end = (W_inv @ self.plan.world_T_grasp)[:3]
            line = LineMotion(
                start, end[:, 3], APPROACH_SPEED_MPS, end[:, :3], holder.q_target, tool_length_m=holder.grapple.length_m
            )
            holder.start_motion(line)
            self._commands = holder.commands
            self.phase = "approach"
        elif self.phase == "approach" and holder.at_rest():
            self.phase = "capture"
            try:
                found = holder.capture()
            except GrappleRefused as exc:
                self.end(f"the capture at the end of the approach was refused: {exc}", failed=True)
                return
            self.end(f"grappled the fixture ({found.describe()}): holding the client on the brakes")

    def end(self, message: str, failed: bool = False) -> None:
        self.result, self.failed = message, failed
