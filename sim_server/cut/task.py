"""The cut task: the state machine that executes a ``CutPlan``, one ``step`` per physics tick.

States and phases: the table in ``sim_server.cut``. World frame, m, m/s, rad, s.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Iterator

import numpy as np

from era_common.cut.force_band import ForceAnomaly
from era_common.cut.params import (
    FINISHED_STATES,
    HOLD_BRAKE_MAX_MPS2,
    NORMAL_MOVE_SPEED_MPS,
    PLANNED_PHASES,
    SETTLE_TIMEOUT_S,
    SETTLE_TOL_M,
    START_TOLERANCE_RAD,
    Phase,
    TaskState,
)
from era_common.cut.planning import CutPlan
from era_common.kinematics import (
    DEFAULT_ACCEL_LIMIT_RADPS2,
    DEFAULT_VELOCITY_LIMIT_RADPS,
    N_JOINTS,
    forward_kinematics_and_jacobian,
)
from era_common.wire import Hold, Rejected, TaskStatus
from sim_server.control import LineMotion
from sim_server.cut.quality import CutQuality
from sim_server.motions import BrakeMotion, JointPathMotion, RetractMotion

#: What the arm proposes for each anomaly: a hard point must not be cut, and no material under the
#: blade is a depth the plan did not expect: both retract (the ground may know better and resume).
PROPOSALS = {"force_high": "abort", "force_low": "abort"}


def hold_brake_mps2(q_rad, direction, accel_limit_radps2) -> float:
    """The deceleration (m/s^2) that brakes the tip along ``direction`` (unit, base frame) at ``q_rad``
    without any joint passing its acceleration limit, at most ``HOLD_BRAKE_MAX_MPS2``."""
    jac = forward_kinematics_and_jacobian(q_rad)[1]
    qdd_per_mps2 = np.abs(np.linalg.pinv(jac) @ np.r_[direction, 0.0, 0.0, 0.0])
    with np.errstate(divide="ignore"):
        allowed = np.min(np.where(qdd_per_mps2 > 0, np.asarray(accel_limit_radps2) / qdd_per_mps2, np.inf))
    return float(min(HOLD_BRAKE_MAX_MPS2, allowed))


class CutTask:
    """Executes a ``CutPlan``: a ``Motion`` for ``ArmSimulation.start_motion``.

    Quality: with ``sim`` given, every ``step`` reads the blade tip (``tool_tip`` site) from ``sim.data``
    (the pose MuJoCo computed in the previous tick, one tick stale) **in the blanket's own frame**: where
    it is on the blanket (``ArmSimulation.tip_in_blanket``), put in the world where the plan's blanket
    (``plan.blanket``, the blanket where it was when the cut was planned) has that point. So the
    deviation is the cut's on the blanket: when the client satellite moves under the cut, it counts.
    Without ``sim``, call ``observe(p_tip_world)`` once per tick yourself (the plan's frame).

    ``progress`` (0..1) is the planned time of the phases passed plus the time spent in the current
    one (capped at its plan), over the plan's total; 1 when done.

    The plunge and the cut end when the tip is within ``SETTLE_TOL_M`` of their end point (or
    ``SETTLE_TIMEOUT_S`` after their setpoint got there); the task fails at once if the setpoint
    moved more than ``START_TOLERANCE_RAD`` since planning.

    Force holds: with ``monitor`` (``sim_server.cut_monitor.CutForceMonitor``) every tick of the
    cutting phase is checked; an anomaly holds the task (state ``held``): the tip brakes to rest on
    the line (phase ``hold_brake``, ``hold_brake_mps2``), then holds (phase ``held``) until
    ``resume(hold_id)`` goes on along the rest of the line or ``abort()`` retracts. ``hold`` is the
    ``Hold`` waited on.

    Args:
        plan: the plan (from ``plan_cut``).
        sim: the simulation (``ArmSimulation``) this task drives; gives the tip, the start setpoint and
            the joint velocity/acceleration limits of the approach (without it: the arm's defaults).
        monitor: the cutting force's anomaly detector (None: no holds).
        hold_ids: where hold ids come from (the server's one counter; default: a new one from 1).
    """

    def __init__(self, plan: CutPlan, sim=None, monitor=None, hold_ids: Iterator[int] | None = None):
        self.plan = plan
        self.sim = sim
        default_v = sim.shaper.velocity_limit_radps if sim is not None else DEFAULT_VELOCITY_LIMIT_RADPS
        default_a = sim.shaper.accel_limit_radps2 if sim is not None else DEFAULT_ACCEL_LIMIT_RADPS2
        self.velocity_limit_radps = np.asarray(default_v)
        self.accel_limit_radps2 = np.asarray(default_a)
        self.quality = CutQuality(plan.start_m, plan.end_m, plan.blanket)
        self.state = TaskState.APPROACH
        if plan.depart_m > 0:
            self.phase, self.message = Phase.DEPART, "departing from the blanket along the normal"
        else:
            self.phase, self.message = Phase.APPROACH, "approaching the pre-stand-off above the start"
        self._started = False
        self.elapsed_s = 0.0
        self.phase_durations_s: dict[Phase, float] = {}
        self._phase_start_s = 0.0
        self._settle_since_s: float | None = None
        self._motion = None
        self._q_hold = np.asarray(plan.q_from, float).copy()
        self._qdot_last = np.zeros(N_JOINTS)
        self._tip_m: np.ndarray | None = None
        self._aborting = False
        self._progress_frozen: float | None = None
        self._tip_site = sim.scene.tool_site if sim is not None else None
        #: Rest coordinates (``era_common.client``) -> the world frame of the plan's blanket (4x4).
        self._plan_T_rest = (
            None if sim is None else plan.blanket.world_T_plane() @ np.linalg.inv(sim.scene.blanket.world_T_plane())
        )
        self.monitor = monitor
        self._hold_ids = hold_ids if hold_ids is not None else itertools.count(1)
        self.hold: Hold | None = None
        self.anomaly: ForceAnomaly | None = None
        self.holds: list[Hold] = []  # every hold of this cut, answered or not
        self._cut_offset_s = 0.0  # cutting time before the last resume, for ``progress``

    # -- Motion protocol ------------------------------------------------------------------
    def step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One tick: observe the tip (with ``sim``), advance the phase; return (q, qdot) setpoints."""
        if self.sim is not None:
            T = self._plan_T_rest
            self.observe(T[:3, :3] @ self.sim.tip_in_blanket() + T[:3, 3])
        if not self._started and not self.finished:
            self._begin_approach()
        if self.monitor is not None and self.phase in (Phase.HOLD_BRAKE, Phase.HELD):
            self.monitor.force_n = self.monitor.cutting_force_n()  # what the blade feels while it holds
        if self.finished or self._motion is None:
            if self.phase == Phase.HELD:
                self.elapsed_s += dt_s
            return self._q_hold.copy(), np.zeros(N_JOINTS)
        self.elapsed_s += dt_s
        if self.monitor is not None and self.phase == Phase.CUTTING and self._tip_m is not None:
            anomaly = self.monitor.check(self._tip_m, dt_s)
            if anomaly is not None:
                self._hold_for(anomaly)
        q, qdot = self._motion.step(dt_s)
        self._q_hold, self._qdot_last = q, qdot
        self._advance_phase()
        if self.finished:
            return self._q_hold.copy(), np.zeros(N_JOINTS)
        return q, qdot

    def observe(self, p_tip_world) -> None:
        """Record the actual blade tip (world, m) for the quality figures."""
        self._tip_m = np.array(p_tip_world, dtype=float)
        self.quality.add(self._tip_m, cutting=self.phase == Phase.CUTTING)

    # -- commands -------------------------------------------------------------------------
    def abort(self) -> bool:
        """Stop and retract to the stand-off height, then hold (state ``aborted``).

        Returns:
            False when the task had already finished (nothing to abort).
        """
        if self.finished or self._aborting:
            return False
        self._aborting = True
        self._progress_frozen = self.progress
        if self.phase in (Phase.HOLD_BRAKE, Phase.HELD):
            self.hold, self.anomaly = None, None
            self._start_abort_retract()
        elif not self._started or self._motion is None:
            self._enter(Phase.ABORTED, TaskState.ABORTED, "aborted before the approach began")
            self._motion = None
        elif self.phase == Phase.APPROACH and isinstance(self._motion, JointPathMotion):
            self._motion.stop()
            self._enter(Phase.ABORT_STOP, TaskState.APPROACH, "aborting: braking on the approach path")
        elif self.phase in (Phase.DEPART, Phase.DESCEND):
            self._start_brake()
        elif self.phase == Phase.RETRACT:
            self.message = "aborting: retracting to the stand-off"
        else:
            self._start_abort_retract()
        return True

    def resume(self, hold_id: int) -> str:
        """Go on along the rest of the line after the hold ``hold_id`` (the ground's answer); returns
        what happens. Raises ``Rejected`` with the reason when no hold with that id is waiting."""
        hold = self.hold
        if hold is None:
            raise Rejected(f"no hold is waiting (the cut is {self.state}); hold {hold_id} is not current")
        if hold_id != hold.hold:
            raise Rejected(f"hold {hold_id} is not the current one: the cut waits on hold {hold.hold}")
        if self.phase != Phase.HELD:
            raise Rejected(f"hold {hold_id}: the arm is still braking; resume once it holds")
        base_T_tool = forward_kinematics_and_jacobian(self._q_hold)[0]
        p_now = base_T_tool[:3, 3]
        self.monitor.band.accept(self.anomaly)
        self.monitor.restart()
        self.hold, self.anomaly = None, None
        self._progress_frozen = None
        self._enter(Phase.CUTTING, TaskState.CUTTING, f"resumed after hold {hold_id}: cutting on to the end")
        # ``progress`` counts the cutting time already spent as done.
        self._phase_start_s -= self._cut_offset_s
        self._motion = self._line(p_now, self.plan.end_m, self.plan.speed_mps)
        return f"hold {hold_id} resumed: cutting the last {np.linalg.norm(self.plan.end_m - p_now):.3f} m"

    def fail(self, reason: str) -> None:
        """Hold the current setpoint at once (state ``failed``, ``message`` = ``reason``)."""
        self._end_now(TaskState.FAILED, reason)

    def cancel(self, reason: str) -> None:
        """End at once because another command took the arm over (state ``aborted``); no retract."""
        if not self.finished:
            self._end_now(TaskState.ABORTED, reason)

    def _hold_for(self, anomaly: ForceAnomaly) -> None:
        """Hold on a force anomaly: brake the tip to rest on the line, then wait for the ground."""
        sensor = self.monitor.sensor
        hold = Hold(
            hold=next(self._hold_ids),
            reason=anomaly.reason,
            message=f"{anomaly.describe()}; proposing {PROPOSALS[anomaly.reason]}",
            proposal=PROPOSALS[anomaly.reason],
            since=time.time(),
            along_m=float(anomaly.along_m),
            force_n=float(anomaly.force_n),
            expected_n=float(anomaly.expected_n),
            band_n=(float(max(0.0, anomaly.low_n)), float(anomaly.high_n)),
            wrench=sensor.reading(),
        )
        self.hold, self.anomaly = hold, anomaly
        self.holds.append(hold)
        self._cut_offset_s = self.elapsed_s - self._phase_start_s
        self._progress_frozen = self.progress
        q = self._q_hold
        base_T_tool, jac = forward_kinematics_and_jacobian(q)
        v0 = jac[:3] @ self._qdot_last
        brake = hold_brake_mps2(q, self.plan.direction, self.accel_limit_radps2)
        self._enter(Phase.HOLD_BRAKE, TaskState.HELD, self._held_message("braking to rest on the line"))
        self._motion = BrakeMotion(base_T_tool[:3, 3], v0, self.plan.world_R_tool, q, brake_mps2=brake)

    def _held_message(self, doing: str) -> str:
        hold = self.hold
        what = "above" if hold.reason == "force_high" else "below"
        where = f"{hold.along_m * 1e3:.0f} mm"
        return f"hold {hold.hold}: cutting force {hold.force_n:.2f} N {what} its band at {where}; {doing}"

    def _end_now(self, state: TaskState, reason: str) -> None:
        self.hold, self.anomaly = None, None
        if self._progress_frozen is None:
            self._progress_frozen = self.progress
        self._enter(Phase(state), state, reason)
        self._motion = None

    # -- status ---------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.state in FINISHED_STATES

    @property
    def progress(self) -> float:
        if self.state == TaskState.DONE:
            return 1.0
        if self._progress_frozen is not None:
            return self._progress_frozen
        planned = self.plan.durations_s
        total = sum(planned.values())
        passed = 0.0
        for name in PLANNED_PHASES:
            if name == self.phase:
                passed += min(self.elapsed_s - self._phase_start_s, planned[name])
                break
            passed += planned[name]
        return float(min(1.0, passed / total)) if total > 0 else 0.0

    def telemetry(self) -> TaskStatus:
        """The ``P/tm/task`` message (the server sets ``seq`` and ``stamp``; m, s)."""
        q = self.quality
        return TaskStatus(
            task="cut",
            state=str(self.state),
            progress=float(self.progress),
            cut_length_m=float(q.cut_length_m),
            deviation_rms_m=float(q.deviation_rms_m),
            deviation_max_m=float(q.deviation_max_m),
            message=self.message,
            phase=str(self.phase),
            completion=float(q.completion),
            line_length_m=float(q.length_m),
            depth_error_max_m=float(q.depth_error_max_m),
            duration_s=float(self.elapsed_s),
            planned_duration_s=float(self.plan.duration_s),
            hold=self.hold,
            **self._force_fields(),
        )

    def _force_fields(self) -> dict:
        """The cutting force and its band, while the monitor checks them."""
        if self.monitor is None or self.phase not in (Phase.CUTTING, Phase.HOLD_BRAKE, Phase.HELD):
            return {}
        band = self.monitor.band
        return {
            "cut_force_n": float(self.monitor.force_n),
            "cut_force_expected_n": float(band.expected_n),
            "cut_force_band_n": (float(max(0.0, band.low_n)), float(band.high_n)),
        }

    def result(self) -> dict:
        """Summary for the ``cut_done`` / ``cut_aborted`` / ``cut_failed`` event (m, s)."""
        q = self.quality
        durations = dict(self.phase_durations_s)
        if not self.finished and self.phase in PLANNED_PHASES:
            durations[self.phase] = self.elapsed_s - self._phase_start_s
        cutting_s = durations.get(Phase.CUTTING, 0.0)
        planned_cutting_s = self.plan.durations_s[Phase.CUTTING]
        return {
            "task": "cut",
            "state": self.state,
            "message": self.message,
            "start": self.plan.start_m.tolist(),
            "end": self.plan.end_m.tolist(),
            "speed": self.plan.speed_mps,
            "line_length_m": q.length_m,
            "cut_length_m": q.cut_length_m,
            "completion": q.completion,
            "deviation_rms_m": q.deviation_rms_m,
            "deviation_max_m": q.deviation_max_m,
            "depth_error_rms_m": q.depth_error_rms_m,
            "depth_error_max_m": q.depth_error_max_m,
            "duration_s": self.elapsed_s,
            "planned_duration_s": self.plan.duration_s,
            "phase_durations_s": durations,
            "planned_phase_durations_s": dict(self.plan.durations_s),
            "cutting_duration_s": cutting_s,
            "planned_cutting_duration_s": planned_cutting_s,
            "cutting_duration_ratio": cutting_s / planned_cutting_s if planned_cutting_s > 0 else None,
            "holds": [h.hold for h in self.holds],
        }

    # -- internals ------------------------------------------------------------------------
    def _enter(self, phase: Phase, state: TaskState, message: str) -> None:
        if self.phase in PLANNED_PHASES:
            self.phase_durations_s[self.phase] = self.elapsed_s - self._phase_start_s
        self.phase, self.state, self.message = phase, state, message
        self._phase_start_s = self.elapsed_s
        self._settle_since_s = None

    def _begin_approach(self) -> None:
        self._started = True
        plan = self.plan
        q_now = np.asarray(plan.q_from, float).copy()
        if self.sim is not None:
            q_now = np.asarray(self.sim.q_target, float).copy()
            moved = float(np.max(np.abs(q_now - plan.q_from)))
            if moved > START_TOLERANCE_RAD:
                self._q_hold = q_now
                self.fail(f"the arm's setpoint moved {moved:.3f} rad since the cut was planned; plan again")
                return
        self._q_hold = q_now
        if plan.depart_m > 0:
            base_T_tool = forward_kinematics_and_jacobian(q_now)[0]
            p0 = base_T_tool[:3, 3]
            self._motion = LineMotion(
                p0, p0 + plan.depart_m * plan.normal, NORMAL_MOVE_SPEED_MPS, base_T_tool[:3, :3], q_now
            )
        else:
            self._begin_joint_path()

    def _begin_joint_path(self) -> None:
        waypoints = [np.asarray(w, float) for w in self.plan.approach_waypoints]
        waypoints[0] = self._q_hold.copy()  # where the setpoint is (within the start tolerance of the plan)
        self._motion = JointPathMotion(waypoints, self.velocity_limit_radps, self.accel_limit_radps2)

    def _line(self, a_m, b_m, speed_mps) -> LineMotion:
        return LineMotion(a_m, b_m, speed_mps, self.plan.world_R_tool, self._q_hold)

    def _settled_at(self, target_m: np.ndarray) -> bool:
        """True once the tip is within tolerance of ``target_m`` (or the settle timeout passed)."""
        if self._settle_since_s is None:
            self._settle_since_s = self.elapsed_s
        if self._tip_m is None or np.linalg.norm(self._tip_m - target_m) <= SETTLE_TOL_M:
            return True
        return self.elapsed_s - self._settle_since_s >= SETTLE_TIMEOUT_S

    def _advance_phase(self) -> None:
        plan, motion = self.plan, self._motion
        if not motion.done:
            return
        if self.phase == Phase.DEPART:
            self._enter(Phase.APPROACH, TaskState.APPROACH, "approaching the pre-stand-off above the start")
            self._begin_joint_path()
        elif self.phase == Phase.APPROACH and plan.pre_standoff_m > plan.standoff_m + 1e-9:
            self._enter(Phase.DESCEND, TaskState.APPROACH, "descending along the normal to the stand-off")
            self._motion = self._line(plan.pre_standoff_start_m, plan.standoff_start_m, NORMAL_MOVE_SPEED_MPS)
        elif self.phase in (Phase.APPROACH, Phase.DESCEND):
            self._enter(Phase.PLUNGE, TaskState.APPROACH, "plunging to the cut depth")
            self._motion = self._line(plan.standoff_start_m, plan.start_m, plan.plunge_speed_mps)
        elif self.phase == Phase.PLUNGE and self._settled_at(plan.start_m):
            self._enter(Phase.CUTTING, TaskState.CUTTING, f"cutting {plan.length_m:.3f} m at {plan.speed_mps:.3f} m/s")
            self._motion = self._line(plan.start_m, plan.end_m, plan.speed_mps)
        elif self.phase == Phase.CUTTING and self._settled_at(plan.end_m):
            self._enter(Phase.RETRACT, TaskState.RETRACT, "retracting to the stand-off above the end")
            self._motion = self._line(plan.end_m, plan.standoff_end_m, plan.retract_speed_mps)
        elif self.phase == Phase.RETRACT:
            if self._aborting:
                self._finish_abort()
            else:
                q = self.quality
                # µm under a millimetre, as the console's deviation plot (0.01 mm reads 10 µm).
                most = q.deviation_max_m
                shown = f"{most * 1e6:.0f} µm" if most < 1e-3 else f"{most * 1e3:.2f} mm"
                message = f"{q.completion:.1%} of the {q.length_m:.3f} m line cut, deviation max {shown}"
                self._enter(Phase.DONE, TaskState.DONE, message)
                self._motion = None
        elif self.phase in (Phase.ABORT_STOP, Phase.ABORT_RETRACT):
            self._finish_abort()
        elif self.phase == Phase.HOLD_BRAKE:
            self._enter(Phase.HELD, TaskState.HELD, self._held_message("waiting for resume or abort"))
            self._motion = None

    def _start_brake(self) -> None:
        """Abort a Cartesian approach move (depart, descend): brake the tip to rest on its line."""
        q = self._q_hold
        base_T_tool, jac = forward_kinematics_and_jacobian(q)
        self._enter(Phase.ABORT_STOP, TaskState.APPROACH, "aborting: braking on the approach path")
        self._motion = BrakeMotion(base_T_tool[:3, 3], jac[:3] @ self._qdot_last, self._motion.base_R_tool, q)

    def _start_abort_retract(self) -> None:
        q = self._q_hold
        base_T_tool, jac = forward_kinematics_and_jacobian(q)
        p0 = base_T_tool[:3, 3]
        v0 = jac[:3] @ self._qdot_last
        height = float((p0 - self.plan.blanket.center) @ self.plan.normal)
        rise = max(self.plan.standoff_m - height, 1e-6)
        self._enter(Phase.ABORT_RETRACT, TaskState.RETRACT, "aborting: retracting along the normal to the stand-off")
        self._motion = RetractMotion(
            p0, v0, self.plan.normal, rise, self.plan.retract_speed_mps, self.plan.world_R_tool, q
        )

    def _finish_abort(self) -> None:
        q = self.quality
        self._enter(
            Phase.ABORTED,
            TaskState.ABORTED,
            f"aborted after cutting {q.cut_length_m:.3f} of {q.length_m:.3f} m; holding",
        )
        self._motion = None
