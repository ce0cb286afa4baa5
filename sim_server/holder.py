"""The second arm onboard (``era_common.arms.HOLDER``): its joint control, its brakes and its grapple.

Its joints are under the same control as the first arm's (``sim_server.control``): the seed's PID gains, the
setpoint shaper at the same velocity and acceleration limits, and gravity and Coriolis fed forward
(``qfrc_bias``, from MuJoCo); no wrench feed-forward (it has no wrist sensor) and no encoder offset.

**The grapple** (``capture``, ``release``): a weld from the probe's tip site to the client's fixture site
(``era_common.arm_mount``), switched on only inside the envelope (``GrappleSpec.envelope_m``,
``envelope_deg``: the distance of the two frames' origins and the angle between them, as the tool
interface's, ``sim_server.tool_interface.frame_misalignment``); outside nothing changes and
``GrappleRefused`` says by how much. **While it holds, the arm holds on its brakes**: one joint equality per
joint locks it at the angle it had at the capture, and its motors are off (a real arm holds a payload on
its brakes). The seed's soft PID alone gives a tip stiffness of some hundreds of N/m against the latch's
1e6 N/m: held by the PID, the client would move as if free (``era_common/assets/README.md``, *The second
arm*). A release lets go (weld and brakes off) and the PID takes over where the arm stands.

Used on the physics thread only. World frame, m, rad (deg where a name says so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from era_common.arm_model import ArmIds
from era_common.kinematics import DEFAULT_ACCEL_LIMIT_RADPS2, DEFAULT_VELOCITY_LIMIT_RADPS
from era_common.wire import GrappleMisalignmentState, GrappleState
from sim_server.control import JointPid, PidGains, SetpointShaper
from sim_server.tool_interface import frame_misalignment


@dataclass(frozen=True)
class GrappleMisalignment:
    """How far the probe's tip frame is from the fixture's: ``position_m`` (m) and ``angle_deg`` (deg), and
    whether that is ``within`` the envelope."""

    position_m: float
    angle_deg: float
    within: bool

    def describe(self) -> str:
        return f"{self.position_m * 1e3:.1f} mm and {self.angle_deg:.2f}° off"

    def to_wire(self) -> GrappleMisalignmentState:
        """As ``P/arm/<arm>/tm/grapple`` carries it."""
        return GrappleMisalignmentState(position_m=self.position_m, angle_deg=self.angle_deg, within=self.within)


class GrappleRefused(Exception):  # noqa: N818 - the outcome, as ``CaptureRefused``
    """A capture outside the envelope, or a release that may not happen now: nothing moved."""


class HolderArm:
    """The second arm's state in the simulation's ``data``: setpoint, PID, brakes, grapple.

    Args:
        ids: its ids in the model (``SceneModel.arms["holder"]``).
        model, data: the simulation's.
        gains: its PID gains (default the seed's, as the first arm's).
    """

    def __init__(self, ids: ArmIds, model: mujoco.MjModel, data: mujoco.MjData, gains: PidGains | None = None):
        if ids.grapple is None:
            raise ValueError(f"arm {ids.name!r} has no grapple end-effector")
        self.ids, self.model, self.data = ids, model, data
        self.name = ids.name
        self.grapple = ids.spec.grapple
        self.home_rad = np.asarray(ids.spec.home_rad, float)
        self.pid = JointPid(ids.torque_limit_nm, gains or PidGains())
        self.shaper = SetpointShaper(DEFAULT_VELOCITY_LIMIT_RADPS.copy(), DEFAULT_ACCEL_LIMIT_RADPS2.copy())
        self.q_target, self.qdot_target = self.home_rad.copy(), np.zeros(len(self.home_rad))
        #: True while the grapple weld holds the fixture (and the brakes the joints).
        self.holding = False
        #: The last capture's or refusal's misalignment (None since the reset).
        self.last: GrappleMisalignment | None = None
        #: Counts every grapple change (a capture, a release, a refusal, a reset).
        self.version = 0
        #: A motion driving the setpoint instead of the shaper (``step(dt) -> (q, qdot)``: the grapple's straight
        #: approach, ``sim_server.grapple_approach``); None: the shaper.
        self.motion = None
        #: Counts every command that takes the setpoint over (a goal, a motion, a brake, a hold, a reset): a task
        #: that drives the holder sees it was interrupted.
        self.commands = 0

    # -- state -----------------------------------------------------------------------------------
    def reset(self) -> None:
        """At home at rest, the grapple released and the brakes off (after ``mj_resetData``; before ``mj_forward``)."""
        ids = self.ids
        self.data.qpos[ids.qpos_index] = self.home_rad
        self.data.qvel[ids.dof_index] = 0.0
        self._set_grapple(False)
        self.pid.reset()
        self.shaper.reset(self.home_rad)
        self.q_target, self.qdot_target = self.home_rad.copy(), np.zeros(len(self.home_rad))
        self.last = None
        self.version += 1
        self.motion = None
        self.commands += 1

    @property
    def q(self) -> np.ndarray:
        return self.data.qpos[self.ids.qpos_index].copy()

    @property
    def qdot(self) -> np.ndarray:
        return self.data.qvel[self.ids.dof_index].copy()

    @property
    def effort(self) -> np.ndarray:
        """Its joints' torques (N·m): the motors' while free; while it holds, its brakes' (each brake's constraint
        force, as MuJoCo solved it last: a joint equality's row acts on its joint alone)."""
        if not self.holding:
            return self.data.ctrl[self.ids.actuator_index].copy()
        d = self.data
        rows = np.flatnonzero(d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        torque = {int(d.efc_id[r]): float(d.efc_force[r]) for r in rows}
        return np.array([torque.get(int(eq), 0.0) for eq in self.ids.brake_eqs])

    @property
    def goal(self) -> np.ndarray:
        """Where the arm is going (its telemetry's ``target``), as the first arm's (``ArmSimulation.goal``): the
        shaper's goal, or the active motion's setpoint."""
        return self.q_target.copy() if self.motion is not None else self.shaper.goal.copy()

    @property
    def moving(self) -> bool:
        """A motion runs, or the shaper's setpoint is not at rest at its goal."""
        return self.motion is not None or not self.shaper.settled

    def at_rest(self, tol_rad: float = 1e-4, tol_radps: float = 1e-4) -> bool:
        """Its setpoint stands (no motion, the shaper at its goal) and the joints have settled on it: within
        ``tol_rad`` of it and slower than ``tol_radps`` (the seed's soft PID takes a few seconds after a move)."""
        if self.moving:
            return False
        return float(np.max(np.abs(self.q - self.q_target))) < tol_rad and float(np.max(np.abs(self.qdot))) < tol_radps

    def world_T_tip(self) -> np.ndarray:
        """The probe tip's frame (D-H frame n of the holder) in the world (4x4), as MuJoCo computed it last."""
        site = self.ids.grapple.tip_site
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[site].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[site]
        return T

    # -- commands --------------------------------------------------------------------------------
    def set_goal(self, q_goal) -> None:
        """New joint goal through the setpoint shaper. ``GrappleRefused`` while it holds (its brakes are on)."""
        if self.holding:
            raise GrappleRefused("the holder holds the client on its brakes: release the grapple first")
        self._end_motion()
        self.commands += 1
        self.shaper.goal = np.asarray(q_goal, dtype=float).copy()

    def start_motion(self, motion) -> None:
        """Drive the setpoint by ``motion`` (from where the setpoint is) until it is done, then hold there."""
        self.commands += 1
        self.motion = motion

    def _end_motion(self) -> None:
        """A running motion hands the setpoint back to the shaper where it stands (moving as it moves)."""
        if self.motion is not None:
            self.shaper.reset(self.q_target)
            self.shaper.velocity = self.qdot_target.copy()
            self.motion = None

    def brake(self) -> None:
        """Stop smoothly (``P/tc/stop``): brake the setpoint at the acceleration limits and hold where it stops.
        Holding the client, it stays on its brakes."""
        self.commands += 1
        if not self.holding:
            self._end_motion()
            self.shaper.decelerate(self.q_target, self.qdot_target)

    def hold(self) -> None:
        """Stop dead (a safety stop): the setpoint freezes where it is now."""
        self.commands += 1
        if not self.holding:
            self.motion = None
            self.shaper.hold(self.q_target)

    def misalignment(self) -> GrappleMisalignment:
        """The probe tip's frame against the fixture's now, and whether inside the envelope."""
        g = self.ids.grapple
        distance_m, angle_rad = frame_misalignment(self.data, g.tip_site, g.fixture_site)
        angle_deg = math.degrees(angle_rad)
        within = distance_m <= self.grapple.envelope_m and angle_deg <= self.grapple.envelope_deg
        return GrappleMisalignment(distance_m, angle_deg, within)

    def telemetry(self, approach: str | None = None) -> GrappleState:
        """``P/arm/<arm>/tm/grapple`` now: holding or free, the probe tip against the fixture (``misalignment``), the
        last capture's outcome (``last``) and ``approach``, the onboard approach's phase while it runs (else None)."""
        return GrappleState(
            holding=self.holding,
            misalignment=self.misalignment().to_wire(),
            last=None if self.last is None else self.last.to_wire(),
            approach=approach,
        )

    def capture(self) -> GrappleMisalignment:
        """Grapple the fixture: inside the envelope, the weld on and the brakes on at the joints' angles now;
        else ``GrappleRefused`` (the distance and angle in its reason) and nothing changes."""
        if self.holding:
            raise GrappleRefused("the holder holds the fixture already")
        found = self.last = self.misalignment()
        self.version += 1
        if not found.within:
            g = self.grapple
            raise GrappleRefused(
                f"the probe is {found.describe()} the fixture: outside the envelope "
                f"({g.envelope_m * 1e3:g} mm, {g.envelope_deg:g}°)"
            )
        # A joint equality holds qpos - qpos0 at polycoef[0] (MuJoCo's joint coordinate from its reference).
        angles = self.data.qpos[self.ids.qpos_index] - self.model.qpos0[self.ids.qpos_index]
        for eq, q in zip(self.ids.brake_eqs, angles, strict=True):
            self.model.eq_data[eq, :5] = (q, 0.0, 0.0, 0.0, 0.0)
        self._lock_weld_here()
        self._set_grapple(True)
        return found

    def _lock_weld_here(self) -> None:
        """The weld's data at the probe's pose relative to the client now (MuJoCo's weld data: anchor 3,
        ``relpose`` position 3 and ``wxyz`` 4, torque scale 1): the anchor at the client body's origin, ``relpose``
        the client body's pose in the probe body's frame; the weld's violation is then 0 (tested)."""
        g, d = self.ids.grapple, self.data
        R1 = d.xmat[g.probe_body].reshape(3, 3)
        rel_p = R1.T @ (d.xpos[g.fixture_body] - d.xpos[g.probe_body])
        inv1, rel_q = np.zeros(4), np.zeros(4)
        mujoco.mju_negQuat(inv1, d.xquat[g.probe_body])
        mujoco.mju_mulQuat(rel_q, inv1, d.xquat[g.fixture_body])
        self.model.eq_data[g.weld_eq, 0:3] = 0.0
        self.model.eq_data[g.weld_eq, 3:6] = rel_p
        self.model.eq_data[g.weld_eq, 6:10] = rel_q
        self.model.eq_data[g.weld_eq, 10] = 1.0

    def release(self) -> None:
        """Let go: weld and brakes off; the PID holds the arm where it stands. ``GrappleRefused`` when not holding."""
        if not self.holding:
            raise GrappleRefused("the holder holds nothing to release")
        self._set_grapple(False)
        self.version += 1
        q = self.q
        self.pid.reset()
        self.shaper.reset(q)
        self.q_target, self.qdot_target = q, np.zeros(len(q))

    def _set_grapple(self, on: bool) -> None:
        self.data.eq_active[self.ids.grapple.weld_eq] = on
        self.data.eq_active[self.ids.brake_eqs] = on
        self.holding = on

    # -- stepping --------------------------------------------------------------------------------
    def apply(self, dt_s: float) -> None:
        """Its motor torques for this tick (before ``mj_step``): PID on the shaped setpoint plus gravity and
        Coriolis; none while it holds (the brakes do)."""
        ids = self.ids
        if self.holding:
            self.data.ctrl[ids.actuator_index] = 0.0
            return
        if self.motion is not None:
            self.q_target, self.qdot_target = self.motion.step(dt_s)
            if self.motion.done:  # held where it ended, by the shaper
                self.motion = None
                self.shaper.reset(self.q_target)
        elif not self.shaper.settled:  # at its goal at rest the setpoint stands: the shaper's step is skipped (~20 µs)
            self.q_target, self.qdot_target = self.shaper.step(dt_s)
        feedforward = self.data.qfrc_bias[ids.dof_index]
        tau = self.pid.compute(self.q, self.qdot, self.q_target, self.qdot_target, dt_s, feedforward)
        self.data.ctrl[ids.actuator_index] = tau
