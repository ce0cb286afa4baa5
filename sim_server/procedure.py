"""The servicing procedure onboard (``P/tc/procedure``, ``P/tm/procedure``): steps run one after the other,
holding at gates and on anomalies until the ground answers.

**Checked whole before anything moves.** ``load`` (and ``start`` again, from where the arm is then)
plans every step off the physics thread from where the previous step leaves the arm: a cut with the
onboard planner (it ends at the stand-off above its end), a tool pose as ``P/tc/tool_pose`` checks it,
a joint move on the joint path the setpoint shaper drives (with the tool pose's clearances). The
answer names the first step that fails and why; a rejected load leaves the loaded procedure as it was.

**Run** (``tick``, on the physics thread): each step is planned again from the arm as it is when the
step begins, then runs as its command would alone (the cut as ``CutTask`` with its force monitor, in
the server's task slot; a move through the setpoint shaper or as a line). A step ends when its task is
done or the arm is at rest at its goal.

**Holds** (state ``held``, with a ``Hold``: id, reason, proposal, since, message): before a gated step
(reason ``gate``, proposal ``go``; gates: the sender's ``gate``, every ``wait``, and the ``autonomy``
level's: ``step`` before every step, ``contact`` before cuts, tool changes and folds); a cut's force
anomaly (the cut's own hold, its id and reason: answered here, not with ``P/tc/cut``); a step that
fails (``step_failed``: its plan, or its task failed, e.g. a safety stop; proposal ``skip``);
``P/tc/stop`` (``stop``: the step was cancelled; proposal ``go``, which runs it again). The answers,
each naming the hold: ``go`` (past a gate; on after a cut's hold; a failed or stopped step again, planned
from where the arm is), ``skip`` (leave the step out: a held cut retracts first), and ``abort`` (the
running step aborts as it would alone, the rest is dropped). ``P/sim/reset`` drops the procedure.

States: ``none``, ``loaded``, ``running``, ``held``, ``done``, ``aborted``, ``failed``; a finished
procedure stays loaded and ``start`` runs it again from its first step.
"""

from __future__ import annotations

import copy
import logging
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from era_common.cut import CutInfeasible, CutPlan, plan_cut
from era_common.flaps import Flap, find_flaps
from era_common.fold import FoldInfeasible, FoldPlan, plan_fold
from era_common.model import SceneModel
from era_common.tool_change import ToolChangeInfeasible, ToolChangePlan, plan_tool_change
from era_common.tool_move import ToolMoveInfeasible
from era_common.tools import CUT, GRASP, needs
from era_common.wire import (
    CutAbortCommand,
    CutResumeCommand,
    CutStartCommand,
    Hold,
    JointsCommand,
    ProcedureAbortCommand,
    ProcedureGoCommand,
    ProcedureLoadCommand,
    ProcedureSkipCommand,
    ProcedureStartCommand,
    ProcedureStatus,
    Rejected,
    StepStatus,
    ToolPoseCommand,
)
from era_common.wire.procedure import Step, gated, steps_of
from era_common.wire.telecommands import JointLimits, Telecommand
from sim_server.answers import Answers
from sim_server.arm import ArmSimulation
from sim_server.authority import CommandAuthority
from sim_server.cut import CutTask
from sim_server.downlink import Downlink
from sim_server.task_slot import TaskSlot
from sim_server.tool_change import ToolChangeTask
from sim_server.tool_pose import PATH_SIM_STEP_S, ArmNow, ToolPoseMoves, shaper_path

log = logging.getLogger("era.sim")

#: ``P/tm/procedure`` is sent on every change and at least this often (Hz).
PUBLISH_HZ = 1.0
#: A cut's hold proposes a cut's answer; inside a procedure it is answered with the procedure's: the cut's
#: abort (retract and hold) is a skip (retract, then the next step), its resume a go.
CUT_PROPOSALS = {"abort": "skip", "resume": "go"}
#: No heartbeat from the authority holder for this long (s) is a lost ground (``era-sim --lost-ground``).
#: Chosen here: five missed heartbeats of one a second; the link's delay does not count (the gap does).
LOST_GROUND_S = 5.0
#: A check or a step's plan that has not finished after this long (wall-clock s) is answered as failed:
#: every load and start gets its answer. A procedure of 32 steps plans in well under a minute here,
#: even on a loaded machine.
CHECK_TIMEOUT_S = 180.0
ACTIVE = ("running", "held")


@dataclass
class StepRun:
    """A step of the procedure as it runs: its state and times (sim time, s)."""

    step: Step
    gated: bool
    planned_s: float = 0.0
    state: str = "pending"
    started_s: float | None = None
    ended_s: float | None = None
    gate_passed: bool = False

    def status(self, now_s: float) -> StepStatus:
        actual = None
        if self.started_s is not None:
            actual = (self.ended_s if self.ended_s is not None else now_s) - self.started_s
        return StepStatus(
            kind=self.step.kind,
            what=self.step.describe(),
            state=self.state,
            gated=self.gated,
            planned_s=float(self.planned_s),
            actual_s=actual,
        )


def step_label(index: int, step: Step) -> str:
    return f"step {index} ({step.describe()})"


class ProcedureRunner:
    """The one procedure a server holds (or none): its commands, its run and its telemetry.

    Args:
        scene: the scene the steps are planned in.
        sim: the arm.
        tasks: the server's task slot (a cut step's task runs there).
        answers: where a command answered after its check goes.
        downlink: ``P/tm/procedure`` and the procedure's events.
        hold_ids: the server's one counter of hold ids (a cut's holds share it).
        new_cut_task: makes the ``CutTask`` of a cut step's plan (with the server's force monitor).
        authority: who holds command: a forced change holds the procedure until the new holder answers.
        new_fold_task: makes the ``FoldTask`` of a fold step's plan.
        cuts: the blanket's cuts (``BlanketCuts``): a fold step's flap may be freed by cuts made before the load.
        lost_ground_s: a running procedure holds when the holder's heartbeat (``P/tc/heartbeat``) has not
            come for this long (wall-clock s, measured onboard: the gap between arrivals, whatever the delay).
    """

    def __init__(
        self,
        scene: SceneModel,
        sim: ArmSimulation,
        tasks: TaskSlot,
        answers: Answers,
        downlink: Downlink,
        hold_ids: Iterator[int],
        new_cut_task: Callable[[CutPlan], CutTask],
        authority: CommandAuthority | None = None,
        lost_ground_s: float = LOST_GROUND_S,
        new_fold_task: Callable[[FoldPlan], object] | None = None,
        cuts=None,
    ):
        self._scene, self._sim, self._tasks = scene, sim, tasks
        self._answers, self._downlink, self._hold_ids = answers, downlink, hold_ids
        self._new_cut_task = new_cut_task
        self._new_fold_task = new_fold_task
        self._cuts = cuts  # the blanket's cuts (``BlanketCuts``): the flaps a fold step may find
        self._authority = authority if authority is not None else CommandAuthority()
        self.lost_ground_s = float(lost_ground_s)
        self._holder_seen: str | None = None  # the authority holder the procedure last answered to
        self._heard_s = time.monotonic()  # when the holder's ground was last heard (a heartbeat, an answer)
        self._limits = JointLimits(scene.joint_lower_rad, scene.joint_upper_rad)
        self._planner = ThreadPoolExecutor(max_workers=1, thread_name_prefix="procedure-planner")
        self._moves = ToolPoseMoves(scene, sim)  # its own clearance checker, on the planner thread
        self._pending: tuple[str, Telecommand | None, Future] | None = None
        self._pending_since_s = 0.0  # time.monotonic() when the pending check or plan was submitted
        self.check_timeout_s = CHECK_TIMEOUT_S
        self._checking_from = None  # the arm a load being checked was checked from
        self._drop_loaded()
        self._last_sent_s = -np.inf

    def shutdown(self) -> None:
        self._planner.shutdown(wait=False, cancel_futures=True)

    # -- state -------------------------------------------------------------------------------
    def _drop_loaded(self) -> None:
        self.state, self.name, self.autonomy = "none", None, None
        self.runs: list[StepRun] = []
        self.index: int | None = None
        self.hold: Hold | None = None
        self.message = ""
        self._load: ProcedureLoadCommand | None = None
        self._checked_from = None  # (goal rad, tool in hand, why moving) the loaded procedure was checked from
        self._task: CutTask | None = None
        self._ending: str | None = None  # "skip" or "abort": the running step is being ended so
        self._waiting_after_step = False  # held by the ground's absence: the step runs on, the next waits
        self._changed = True

    @property
    def active(self) -> bool:
        """Running or held: the arm belongs to the procedure."""
        return self.state in ACTIVE

    def status(self) -> ProcedureStatus:
        now = float(self._sim.data.time)
        return ProcedureStatus(
            name=self.name,
            state=self.state,
            autonomy=self.autonomy,
            step=self.index,
            steps=[run.status(now) for run in self.runs],
            hold=self.hold,
            message=self.message,
        )

    def _event(self, level: str, code: str, message: str, **fields) -> None:
        self.message = message
        self._changed = True
        self._downlink.event(level, code, message, **fields)

    # -- what other commands may do while a procedure runs -------------------------------------
    def blocks(self, cmd: Telecommand) -> str | None:
        """Why ``cmd`` (not a procedure's, not a stop) may not act now, or None."""
        if not self.active:
            return None
        where = f"procedure '{self.name}' is {self.state} at step {self.index} of {len(self.runs)}"
        if isinstance(cmd, CutResumeCommand | CutAbortCommand) and self._task is not None:
            hold = f"hold {self.hold.hold}" if self.hold is not None else "its hold"
            what = "tool change" if isinstance(self._task, ToolChangeTask) else "cut"
            what = "fold" if self._task.telemetry().task == "fold" else what
            return f"the {what} is step {self.index} of procedure '{self.name}': answer {hold} with P/tc/procedure"
        if self.state == "running":
            return f"{where}: abort it, or move the arm while it is held"
        if isinstance(cmd, CutStartCommand):
            return f"{where}: answer its hold or abort it before another cut"
        return None  # held: the operator may move the arm; go plans the step again from there

    # -- commands (physics thread) ----------------------------------------------------------
    def load(self, cmd: ProcedureLoadCommand) -> str | None:
        if self.active:
            raise Rejected(f"procedure '{self.name}' is {self.state}: abort it before loading another")
        if self._pending is not None:
            raise Rejected("another procedure is being checked")
        steps = steps_of(cmd.steps_json, self._limits)
        now, in_hand = self._arm_now(), self._sim.tools.in_hand
        self._checking_from = (np.array(now.goal_rad, dtype=float), in_hand, now.moving)
        self._submit("load", cmd, self._planner.submit(self._check, steps, now, in_hand))
        return None

    def start(self, cmd: ProcedureStartCommand) -> str | None:
        if self._load is None:
            raise Rejected("no procedure is loaded: load one first")
        if self.active:
            raise Rejected(f"procedure '{self.name}' is {self.state} already")
        if self._pending is not None:
            raise Rejected("a procedure is being checked")
        if self._tasks.running:
            raise Rejected(f"a cut is running (state {self._tasks.task.state}): abort it first")
        steps, now, in_hand = tuple(run.step for run in self.runs), self._arm_now(), self._sim.tools.in_hand
        if self.state == "loaded" and self._unchanged_since_the_load(now, in_hand):
            self._started(cmd, [run.planned_s for run in self.runs])  # the load's check stands: no round again
            return None
        self._submit("start", cmd, self._planner.submit(self._check, steps, now, in_hand))
        return None

    def _unchanged_since_the_load(self, now: ArmNow, in_hand: str | None) -> bool:
        """The arm at rest where the load's check began, with the same tool: that check holds for a start."""
        if self._checked_from is None or now.moving is not None:
            return False
        q, tool, moving = self._checked_from
        return moving is None and tool == in_hand and float(np.max(np.abs(now.goal_rad - q))) <= 1e-9

    def go(self, cmd: ProcedureGoCommand) -> str:
        hold = self._answered(cmd.hold)
        run = self.runs[self.index]
        self._heard_from_the_holder()
        if hold.reason in ("force_high", "force_low") and self._task is not None:
            message = self._task.resume(hold.hold)  # Rejected while the arm still brakes: nothing changes
            self._set_running()
            return f"procedure go on hold {hold.hold}: {message}"
        if self._waiting_after_step and run.state in ("planning", "running"):
            self._set_running()  # the step under way goes on
            return f"procedure go on hold {hold.hold}: {step_label(self.index, run.step)} goes on"
        if hold.reason == "gate":
            run.gate_passed = True
        self._set_running()
        self._begin(self.index)
        return f"procedure go on hold {hold.hold}: {step_label(self.index, run.step)}"

    def skip(self, cmd: ProcedureSkipCommand) -> str:
        hold = self._answered(cmd.hold)
        index, run = self.index, self.runs[self.index]
        self._heard_from_the_holder()
        if self._task is not None and not self._task.finished:
            self._task.abort()  # a held cut retracts first; the step is skipped once it has
            self._ending = "skip"
            self._set_running()
            return f"procedure skip on hold {hold.hold}: retracting, then step {index + 1}"
        if run.state == "running":
            self._sim.brake()  # a move under way stops where it is
        self._cancel_pending("skipped")
        self._end_step("skipped")
        self._set_running()
        self._next()
        return f"procedure skip on hold {hold.hold}: {step_label(index, run.step)} skipped"

    def abort(self, cmd: ProcedureAbortCommand) -> str:
        if not self.active:
            raise Rejected(f"no procedure is running (state {self.state})")
        self._cancel_pending("aborted")
        if self._task is not None and not self._task.finished:
            self._task.abort()
            self._ending = "abort"
            self.hold = None
            self.state = "running"
            self._changed = True
            return f"procedure '{self.name}' aborting: step {self.index}'s cut retracts"
        if self.runs[self.index].state == "running":
            self._sim.brake()
        self._finish("aborted", f"procedure '{self.name}' aborted at step {self.index}")
        return f"procedure '{self.name}' aborted"

    def _answered(self, hold_id: int) -> Hold:
        """The current hold, when ``hold_id`` names it; ``Rejected`` otherwise."""
        if self.state != "held" or self.hold is None:
            raise Rejected(f"no hold is waiting (procedure {self.state}): hold {hold_id} is not current")
        if hold_id != self.hold.hold:
            raise Rejected(f"hold {hold_id} is not the current one: the procedure waits on hold {self.hold.hold}")
        return self.hold

    # -- hooks from the server ----------------------------------------------------------------
    def on_stop(self) -> None:
        """``P/tc/stop`` (before it cancels the task and brakes): the procedure holds, the step stopped."""
        if not self.active:
            return
        self._cancel_pending("stopped")
        self._task = None
        self._ending = None
        run = self.runs[self.index]
        if run.state in ("planning", "running"):
            run.state, run.ended_s = "held", float(self._sim.data.time)
        self._hold("stop", "go", f"stopped by tc/stop during {step_label(self.index, run.step)}: go runs it again")

    def on_heartbeat(self, operator: str | None) -> None:
        """A ``P/tc/heartbeat`` reached the arm: the holder's ground is there (others' do not count)."""
        if operator is not None and operator == self._authority.holder:
            self._heard_s = time.monotonic()

    def _heard_from_the_holder(self) -> None:
        """An answer (or a start) from the holder: heard now, and the holder the procedure answers to."""
        self._holder_seen = self._authority.holder
        self._heard_s = time.monotonic()

    def _watch_ground(self) -> None:
        """While running: a forced change of authority, or the holder's ground silent too long, holds it."""
        holder = self._authority.holder
        if holder != self._holder_seen:
            previous, self._holder_seen = self._holder_seen, holder
            self._heard_s = time.monotonic()
            if previous is not None and holder is not None:
                self._hold_in_step(
                    "authority", "go", f"command authority passed from '{previous}' to '{holder}': '{holder}' answers"
                )
                return
        if holder is not None and time.monotonic() - self._heard_s > self.lost_ground_s:
            silent = time.monotonic() - self._heard_s
            words = f"no heartbeat from '{holder}' for {silent:.1f} s: the ground is lost"
            self._hold_in_step("lost_ground", "go", words)

    def _hold_in_step(self, reason: str, proposal: str, message: str) -> None:
        """Hold where the procedure is: a running cut or move goes on to its end (a cut holds on its own
        anomalies), and the next step waits; go carries on."""
        self._hold(reason, proposal, message)
        self._waiting_after_step = True

    def on_safety_stop(self, message: str) -> None:
        """The safety monitor stopped the arm: the step fails and the procedure holds."""
        if self.active and self.runs[self.index].state in ("planning", "running"):
            self._cancel_pending("safety stop")
            self._fail_step(f"safety stop: {message}")

    def on_reset(self) -> None:
        """``P/sim/reset``: the procedure is dropped."""
        if self.state != "none" or self._pending is not None:
            name = self.name
            self._cancel_pending("the simulation was reset")
            self._drop_loaded()
            if name is not None:
                self._event("info", "procedure_dropped", f"procedure '{name}' dropped by the reset")

    # -- the run (physics thread, every loop) -----------------------------------------------
    def tick(self) -> None:
        self._finish_pending()
        if self.state == "running":
            self._watch_ground()
        if self.state == "running" or (self.state == "held" and self._waiting_after_step):
            self._watch_step()
        now = time.monotonic()
        if self._changed or now - self._last_sent_s >= 1.0 / PUBLISH_HZ:
            self._changed, self._last_sent_s = False, now
            self._downlink.send(self._downlink.keys.tm(ProcedureStatus.kind), self.status())

    def _set_running(self) -> None:
        self.state, self.hold, self._waiting_after_step = "running", None, False
        self._changed = True

    def _hold(self, reason: str, proposal: str, message: str, hold: Hold | None = None) -> None:
        if hold is None:
            hold_id = next(self._hold_ids)
            hold = Hold(hold=hold_id, reason=reason, message=message, proposal=proposal, since=time.time())
        self.state, self.hold, self._waiting_after_step = "held", hold, False
        words = f"procedure '{self.name}' held (hold {hold.hold}): {message}"
        self._event("warning", "procedure_hold", words, hold=hold)

    def _begin(self, index: int) -> None:
        """Start step ``index``: its gate, else its plan from the arm as it is now."""
        self.index = index
        run = self.runs[index]
        self._changed = True
        if run.gated and not run.gate_passed:
            run.state = "held"
            self._hold("gate", "go", f"gate before {step_label(index, run.step)}")
            return
        run.started_s, run.ended_s = float(self._sim.data.time), None
        step = run.step
        if step.kind == "wait":
            self._end_step("done")
            self._next()
            return
        run.state = "planning"
        cmd = step.command
        if isinstance(cmd, JointsCommand):
            run.state = "running"
            self._sim.set_goal(cmd.position_rad)
            return
        if isinstance(cmd, CutStartCommand):
            future = self._planner.submit(
                plan_cut, cmd.start_m, cmd.end_m, cmd.speed_mps, scene=self._scene, q_current=self._sim.q
            )
        elif step.kind == "tool_change":
            q_now = np.array(self._sim.q_target, dtype=float)
            future = self._planner.submit(self._plan_tool_change, step.fields["tool"], self._sim.tools.in_hand, q_now)
        elif step.kind == "fold":
            try:
                flap = self._flap_now(cmd)
            except ValueError as exc:
                self._fail_step(str(exc))
                return
            flaps, shaper = self._sim.flaps, self._sim.shaper
            future = self._planner.submit(
                plan_fold,
                self._scene,
                flap,
                cmd.angle_deg,
                self._sim.tools.in_hand,
                np.array(self._sim.q_target, dtype=float),
                shaper.velocity_limit_radps.copy(),
                shaper.accel_limit_radps2.copy(),
                float(np.degrees(flaps.angle_rad(flap.id))),
            )
        else:
            future = self._planner.submit(self._moves.plan, cmd, self._moves.snapshot())
        self._submit("step", None, future)

    def _flap_now(self, cmd) -> Flap:
        """The flap a fold step names, on the blanket now (ValueError: none)."""
        flaps = self._sim.flaps
        return flaps.flap(cmd.flap) if cmd.flap is not None else flaps.matching(cmd.edge)

    def _watch_step(self) -> None:
        run = self.runs[self.index]
        if run.state != "running":
            return
        task = self._task
        if task is not None:
            hold = getattr(task, "hold", None)  # a cut's force hold (a tool change has none)
            if task.state == "held" and hold is not None and self._ending is None:
                # The cut's own proposal in the procedure's answers: its abort (retract) is a skip here.
                proposal = CUT_PROPOSALS.get(hold.proposal, hold.proposal)
                self._hold(hold.reason, proposal, hold.message, hold=replace(hold, proposal=proposal))
            elif task.finished:
                ending, self._ending = self._ending, None
                if ending == "abort":
                    self._end_step("aborted")
                    self._finish("aborted", f"procedure '{self.name}' aborted at step {self.index}: {task.message}")
                elif ending == "skip" or task.state == "done":
                    self._task = None
                    self._end_step("skipped" if ending == "skip" else "done")
                    self._next()
                else:
                    self._fail_step(task.message)  # with the task still set: it says which hold this is
            return
        if self._moves.moving() is None:  # a move at rest: at its goal
            self._end_step("done")
            self._next()

    def _end_step(self, state: str) -> None:
        run = self.runs[self.index]
        run.state, run.ended_s = state, float(self._sim.data.time)
        self._changed = True
        self._downlink.event("info", "procedure_step", f"{step_label(self.index, run.step)} {state}")

    def _fail_step(self, reason: str) -> None:
        """The step failed: hold (``capture_failed`` for a tool change whose task failed, else
        ``step_failed``), proposing to skip it."""
        run = self.runs[self.index]
        run.state, run.ended_s = "failed", float(self._sim.data.time)
        why = "capture_failed" if isinstance(self._task, ToolChangeTask) else "step_failed"
        self._task = None
        self._hold(why, "skip", f"{step_label(self.index, run.step)} failed: {reason}")

    def _next(self) -> None:
        if self.index + 1 >= len(self.runs):
            self._finish("done", f"procedure '{self.name}' done: {len(self.runs)} steps")
        elif self.state == "held":  # held by the ground's absence: the next step waits for go
            self.index += 1
            self._changed = True
        else:
            self._begin(self.index + 1)

    def _finish(self, state: str, message: str) -> None:
        self.state, self.hold, self._task, self._ending = state, None, None, None
        level = "info" if state == "done" else "warning"
        self._event(level, f"procedure_{state}", message)

    # -- planning off the physics thread ------------------------------------------------------
    def _arm_now(self) -> ArmNow:
        return self._moves.snapshot()

    def _check(self, steps: tuple[Step, ...], now: ArmNow, in_hand: str | None) -> list[float]:
        """Every step planned from where the previous one leaves the arm (from rest at ``now``'s goal,
        ``in_hand`` the tool held then); returns each step's planned duration (s). ``Rejected`` naming
        the first step that fails."""
        q = np.array(now.goal_rad, dtype=float)
        planned = []
        blanket = self._scene.blanket
        cut_lines = [blanket.to_plane(line) for line in self._cuts_now()]  # the cuts so far and the steps'
        for index, step in enumerate(steps):
            label = step_label(index, step)
            at = _at_rest(now, q)
            cmd = step.command
            try:
                if step.kind == "cut":
                    missing = needs(CUT, "the cut", in_hand)
                    if missing is not None:
                        raise Rejected(missing)
                    plan = plan_cut(cmd.start_m, cmd.end_m, cmd.speed_mps, scene=self._scene, q_current=q)
                    planned.append(plan.duration_s)
                    q = np.array(plan.q_standoff_end, dtype=float)
                    cut_lines.append(np.array([blanket.to_plane(cmd.start_m), blanket.to_plane(cmd.end_m)]))
                elif isinstance(cmd, JointsCommand):
                    self._moves.check_joint_path(at, cmd.position_rad)
                    planned.append(len(shaper_path(at, cmd.position_rad)) * PATH_SIM_STEP_S)
                    q = np.array(cmd.position_rad, dtype=float)
                elif isinstance(cmd, ToolPoseCommand):
                    plan = self._moves.plan(cmd, at)
                    if plan.joint is not None:
                        planned.append(len(shaper_path(at, plan.joint.q_goal_rad)) * PATH_SIM_STEP_S)
                        q = np.array(plan.joint.q_goal_rad, dtype=float)
                    else:
                        planned.append(plan.line.duration_s)
                        q = np.array(plan.line.q_samples_rad[-1], dtype=float)
                elif step.kind == "wait":
                    planned.append(0.0)
                elif step.kind == "tool_change":
                    plan = self._plan_tool_change(step.fields["tool"], in_hand, q)
                    planned.append(plan.duration_s)  # it ends where it began
                    in_hand = plan.tool_to
                else:  # fold: the flap there is when the step comes (the cuts before it free it), as planned then
                    missing = needs(GRASP, "the fold", in_hand)
                    if missing is not None:
                        raise Rejected(missing)
                    flap, angle_deg = self._flap_at_step(cmd, cut_lines)
                    shaper = self._sim.shaper
                    plan = plan_fold(
                        self._scene,
                        flap,
                        cmd.angle_deg,
                        in_hand,
                        q,
                        shaper.velocity_limit_radps.copy(),
                        shaper.accel_limit_radps2.copy(),
                        angle_deg,
                    )
                    planned.append(plan.duration_s)
                    q = np.array(plan.retract.q_samples_rad[-1], dtype=float)
            except FoldInfeasible as exc:
                raise Rejected(f"{label}: fold infeasible: {exc}") from None
            except CutInfeasible as exc:
                raise Rejected(f"{label}: cut infeasible, {exc}") from None
            except ToolChangeInfeasible as exc:
                raise Rejected(f"{label}: tool change infeasible: {exc}") from None
            except (Rejected, ToolMoveInfeasible) as exc:
                raise Rejected(f"{label}: {exc}") from None
        return planned

    def _cuts_now(self) -> list[np.ndarray]:
        cuts = self._cuts
        return [] if cuts is None else cuts.polylines()

    def _flap_at_step(self, cmd, cut_lines: list) -> tuple[Flap, float]:
        """The flap a fold step will find (one on the blanket now, or one the cuts before it free) and its
        angle then (deg); ``Rejected`` when it names none."""
        flaps = self._sim.flaps
        try:
            flap = self._flap_now(cmd)
            return flap, float(np.degrees(flaps.angle_rad(flap.id)))
        except ValueError as exc:
            now = str(exc)
        if cmd.flap is not None:
            raise Rejected(f"{now}: a flap the procedure's cuts free is named by its free edge")
        blanket = self._scene.blanket
        for flap in find_flaps(cut_lines, blanket.size, first_id=len(flaps.formed)):
            if flap.matches_edge(cmd.edge):
                return flap, 0.0
        raise Rejected(f"{now}, and the cuts before this step free no flap with that free edge")

    def _plan_tool_change(self, tool: str, in_hand: str | None, q) -> ToolChangePlan:
        shaper = self._sim.shaper
        return plan_tool_change(
            self._scene, tool, in_hand, q, shaper.velocity_limit_radps.copy(), shaper.accel_limit_radps2.copy()
        )

    def _submit(self, what: str, cmd: Telecommand | None, future: Future) -> None:
        self._pending, self._pending_since_s = (what, cmd, future), time.monotonic()

    def _finish_pending(self) -> None:
        pending = self._pending
        if pending is None:
            return
        if not pending[2].done():
            waited_s = time.monotonic() - self._pending_since_s
            if waited_s > self.check_timeout_s:
                self._give_up_pending(waited_s)
            return
        self._pending = None
        what, cmd, future = pending
        try:
            result = future.result()
        except Rejected as exc:
            if what == "step":
                self._fail_step(str(exc))
            else:
                self._answers.rejected_command(cmd, str(exc))
            return
        except CutInfeasible as exc:  # a step's plan from where the arm is now
            self._fail_step(f"cut infeasible, {exc}")
            return
        except ToolChangeInfeasible as exc:
            self._fail_step(f"tool change infeasible: {exc}")
            return
        except FoldInfeasible as exc:
            self._fail_step(f"fold infeasible: {exc}")
            return
        except Exception as exc:  # a planner bug: rejected, nothing moves
            log.exception("procedure: the check failed")
            reason = f"internal error in the procedure check ({type(exc).__name__}), see the sim server log"
            if what == "step":
                self._fail_step(reason)
            else:
                self._answers.rejected_command(cmd, reason)
            return
        if what == "load":
            self._loaded(cmd, result)
        elif what == "start":
            self._started(cmd, result)
        else:
            self._start_step(result)

    def _loaded(self, cmd: ProcedureLoadCommand, planned: list[float]) -> None:
        self._drop_loaded()
        self._checked_from = self._checking_from
        steps = steps_of(cmd.steps_json, self._limits)
        self._load, self.name, self.autonomy, self.state = cmd, cmd.name, cmd.autonomy, "loaded"
        self.runs = [StepRun(step, gated(steps, cmd.autonomy, i), planned_s=planned[i]) for i, step in enumerate(steps)]
        gates = ", ".join(str(i) for i, run in enumerate(self.runs) if run.gated) or "none"
        summary = f"{len(steps)} steps, {sum(planned):.1f} s planned, gates before steps {gates}"
        self.message = f"procedure '{cmd.name}' loaded: {summary}"
        self._changed = True
        self._answers.accepted(cmd, f"tc/procedure load accepted: '{cmd.name}', {summary}")

    def _started(self, cmd: ProcedureStartCommand, planned: list[float]) -> None:
        if self.active or self._load is None or self._tasks.running:
            self._answers.rejected_command(cmd, "the arm became busy while the procedure was checked")
            return
        for run, seconds in zip(self.runs, planned, strict=True):
            run.planned_s, run.state, run.gate_passed = seconds, "pending", False
            run.started_s = run.ended_s = None
        self.state = "running"
        self._heard_from_the_holder()
        self._answers.accepted(cmd, f"tc/procedure start accepted: '{self.name}', {len(self.runs)} steps")
        self._event("info", "procedure_started", f"procedure '{self.name}' started")
        self._begin(0)

    def _start_step(self, plan) -> None:
        run = self.runs[self.index]
        if self.state != "running" or run.state != "planning":
            return  # stopped or aborted while it was planned
        try:
            if isinstance(plan, CutPlan | ToolChangePlan | FoldPlan):
                if isinstance(plan, ToolChangePlan) and plan.tool_from != self._sim.tools.in_hand:
                    raise Rejected("the tool in hand changed while the change was planned")
                if isinstance(plan, CutPlan):
                    task = self._new_cut_task(plan)
                elif isinstance(plan, FoldPlan):
                    task = self._new_fold_task(plan)
                else:
                    task = ToolChangeTask(plan, self._sim)
                self._sim.start_motion(task)
                self._tasks.start(task)
                self._task = task
            else:
                self._moves.start(plan)
        except Rejected as exc:
            self._fail_step(str(exc))
            return
        run.state = "running"
        self._changed = True

    def _give_up_pending(self, waited_s: float) -> None:
        """The pending check or plan ran past ``check_timeout_s``: answered as failed, nothing moves.

        Its thread cannot be stopped: it is left to finish into a future nobody reads, and what is
        submitted next waits behind it (the planner's clearance checker is not shared between
        threads), answered in its turn or given up in the same way."""
        what, cmd, future = self._pending
        self._pending = None
        future.cancel()
        reason = f"the {'plan' if what == 'step' else 'check'} took over {waited_s:.0f} s and was given up"
        log.error("procedure: %s", reason)
        if what == "step":
            self._fail_step(reason)
        else:
            self._answers.rejected_command(cmd, f"{reason}: nothing moved")

    def _cancel_pending(self, why: str) -> None:
        pending, self._pending = self._pending, None
        if pending is None:
            return
        _what, cmd, future = pending
        future.cancel()
        if cmd is not None:
            self._answers.rejected_command(cmd, f"the procedure was {why} before its check finished")


def _at_rest(now: ArmNow, q: np.ndarray) -> ArmNow:
    """``now`` with the arm at rest at ``q`` (where the previous step left it)."""
    shaper = copy.deepcopy(now.shaper)
    shaper.reset(q)
    return ArmNow(
        goal_rad=q.copy(),
        q_target_rad=q.copy(),
        shaper=shaper,
        moving=None,
        velocity_limit_radps=now.velocity_limit_radps,
    )
