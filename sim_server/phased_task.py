"""What every phased onboard task shares: the ``Motion`` step, the end states, progress, telemetry, events.

A phased task (the tool change, the fold) runs one motion at a time (a joint route, a tool line, an arc)
and switches phase when it is done (``_advance``, the subclass's table). ``state`` is the running state
(``RUNNING``, e.g. ``changing``) while it runs, then ``done``, ``aborted`` or ``failed``. While no motion
runs (a dwell, a grasp) the arm holds the last setpoint, ``_q_hold``. ``cancel`` (another command took the
arm over) and ``fail`` (a safety stop) end at once and hold; ``_let_go`` is what a subclass must undo
first (the fold lets go of its flap).

Joint angles rad, time s. Runs on the physics thread only.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from era_common.kinematics import N_JOINTS
from era_common.wire import TaskStatus
from sim_server.motions import JointPathMotion

DONE, ABORTED, FAILED = "done", "aborted", "failed"
#: The states that end a task.
FINISHED = (DONE, ABORTED, FAILED)


class PhasedTask:
    """The base of a phased task on ``sim`` (``ArmSimulation``): a ``Motion`` for ``start_motion``, and
    what ``TaskSlot`` holds (``finished``, ``abort``, ``cancel``, ``fail``, ``telemetry``, ``event_for``).

    A subclass sets ``TASK`` (``P/tm/task`` ``task``), ``RUNNING`` (its running state), ``EVENT`` (the
    prefix of its event codes: ``<EVENT>_started``, ``_done``, ``_aborted``, ``_failed``), a ``plan`` with
    ``duration_s``, and implements ``_advance`` (called every tick after the motion's step),
    ``_started_message`` and ``abort``.
    """

    TASK: ClassVar[str]
    RUNNING: ClassVar[str]
    EVENT: ClassVar[str]

    def __init__(self, plan, sim, phase: str, message: str = ""):
        self.plan, self.sim = plan, sim
        self.state, self.phase, self.message = self.RUNNING, phase, message
        self.elapsed_s = 0.0
        self._phase_start_s = 0.0
        self._q_hold = np.asarray(sim.q_target, float).copy()
        self._aborting = False
        self._motion = None

    # -- Motion protocol ------------------------------------------------------------------
    def step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        if self.finished:
            return self._q_hold.copy(), np.zeros(N_JOINTS)
        self.elapsed_s += dt_s
        if self._motion is not None:
            q, qdot = self._motion.step(dt_s)
            self._q_hold = q
        else:
            q, qdot = self._q_hold.copy(), np.zeros(N_JOINTS)
        self._advance()
        if self.finished or self._motion is None:
            return self._q_hold.copy(), np.zeros(N_JOINTS)
        return q, qdot

    # -- commands ---------------------------------------------------------------------------
    def abort(self) -> bool:
        """Bring the task to a safe hold (``aborted`` when there); False if already finished or aborting."""
        raise NotImplementedError

    def cancel(self, reason: str) -> None:
        """End at once (another command took the arm over): let go of what the task holds, hold."""
        if not self.finished:
            self._let_go()
            self._end(ABORTED, reason)

    def fail(self, reason: str) -> None:
        """End at once (a safety stop): let go of what the task holds, hold."""
        if not self.finished:
            self._let_go()
            self._end(FAILED, reason)

    # -- status -----------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.state in FINISHED

    @property
    def progress(self) -> float:
        return 1.0 if self.state == DONE else min(1.0, self.elapsed_s / max(self.plan.duration_s, 1e-9))

    def telemetry(self) -> TaskStatus:
        """``P/tm/task`` (the server sets ``seq`` and ``stamp``)."""
        return TaskStatus(
            task=self.TASK,
            state=self.state,
            progress=float(self.progress),
            cut_length_m=0.0,
            deviation_rms_m=0.0,
            deviation_max_m=0.0,
            message=self.message,
            phase=self.phase,
            duration_s=float(self.elapsed_s),
            planned_duration_s=float(self.plan.duration_s),
        )

    def event_for(self, state: str) -> tuple[str, str, str] | None:
        """The event (level, code, message) a change of ``state`` sends (``TaskSlot.report``)."""
        label = self.EVENT.replace("_", " ")
        return {
            self.RUNNING: ("info", f"{self.EVENT}_started", self._started_message()),
            DONE: ("info", f"{self.EVENT}_done", f"{label} done: {self.message}"),
            ABORTED: ("warning", f"{self.EVENT}_aborted", self.message),
            FAILED: ("error", f"{self.EVENT}_failed", self.message),
        }.get(state)

    # -- for subclasses -----------------------------------------------------------------------
    def _advance(self) -> None:
        raise NotImplementedError

    def _started_message(self) -> str:
        raise NotImplementedError

    def _let_go(self) -> None:
        """What ``cancel`` and ``fail`` undo before they hold (nothing by default)."""

    def _enter(self, phase: str, message: str) -> None:
        self.phase, self.message, self._phase_start_s = phase, message, self.elapsed_s

    def _end(self, state: str, message: str) -> None:
        self.state, self.phase, self.message = state, state, message
        self._motion = None

    def _joint_path(self, waypoints) -> JointPathMotion:
        """A joint route through ``waypoints`` from where the setpoint is now (its first point replaced)."""
        points = [np.asarray(w, float) for w in waypoints]
        points[0] = self._q_hold.copy()
        shaper = self.sim.shaper
        return JointPathMotion(points, shaper.velocity_limit_radps, shaper.accel_limit_radps2)
