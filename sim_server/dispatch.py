"""What each valid telecommand does to the arm: one executor per command class, a cut, a tool pose or a
tool change planned off the physics thread and answered when its planning ends, and the commands that
supersede that plan."""

from __future__ import annotations

import functools
import itertools
import logging
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from era_common.cut import CutInfeasible, CutPlan, plan_cut
from era_common.cut.force_band import ForceBandSettings
from era_common.fold import FoldInfeasible, plan_fold
from era_common.model import SceneModel
from era_common.tool_change import ToolChangeInfeasible, plan_tool_change
from era_common.tools import CUT, GRASP, needs, tool_spec
from era_common.wire import (
    CutAbortCommand,
    CutResumeCommand,
    CutStartCommand,
    FoldCommand,
    GrappleCommand,
    HeartbeatCommand,
    JointsCommand,
    ProcedureAbortCommand,
    ProcedureGoCommand,
    ProcedureLoadCommand,
    ProcedureSkipCommand,
    ProcedureStartCommand,
    Rejected,
    StopCommand,
    ToolChangeCommand,
    ToolPoseCommand,
)
from era_common.wire.telecommands import Telecommand
from sim_server.answers import Answers
from sim_server.arm import ArmSimulation
from sim_server.authority import CommandAuthority
from sim_server.cut import CutTask
from sim_server.cut_monitor import CutForceMonitor
from sim_server.downlink import Downlink
from sim_server.fold import FoldTask
from sim_server.procedure import LOST_GROUND_S, ProcedureRunner
from sim_server.task_slot import TaskSlot
from sim_server.tool_change import ToolChangeTask
from sim_server.tool_pose import ToolPoseMoves
from sim_server.wrist_sensor import WristSensor

log = logging.getLogger("era.sim")


@dataclass(frozen=True)
class PendingPlan:
    """A valid cut start, tool pose or tool change whose plan is being computed off the physics thread;
    ``q_from``: the setpoint it was planned from (a task must start from there)."""

    cmd: CutStartCommand | ToolPoseCommand | ToolChangeCommand | FoldCommand
    future: Future
    q_from: np.ndarray | None = None


def task_kind(task) -> str:
    """``a cut``, ``a tool change`` or ``a fold``: what a reason calls the task running."""
    if isinstance(task, ToolChangeTask):
        return "a tool change"
    return "a fold" if isinstance(task, FoldTask) else "a cut"


class CommandDispatcher:
    """Executes valid telecommands on the physics thread (``execute``, ``finish_pending``).

    Args:
        scene: the scene the cuts are planned in.
        sim: the arm the commands move.
        tasks: the slot the cut task runs in.
        answers: where a planned command's answer goes once its planning ends.
        downlink: the servicing procedure's telemetry and events (``procedure``, a ``ProcedureRunner``).
        wrist: the wrist sensor the cut's force monitor reads (None: no monitor).
        cut_monitor: the monitor's tuning (None: cuts are not monitored, nothing holds them).
        authority, lost_ground_s: the procedure's view of the ground (``ProcedureRunner``).
        cuts: the blanket's cuts (``BlanketCuts``), for a procedure's fold steps.

    Hold ids (``Hold.hold``) come from one counter for the server's run: a reset does not restart
    it, so an answer to a hold from before a reset names no current hold.
    """

    def __init__(
        self,
        scene: SceneModel,
        sim: ArmSimulation,
        tasks: TaskSlot,
        answers: Answers,
        downlink: Downlink,
        wrist: WristSensor | None = None,
        cut_monitor: ForceBandSettings | None = None,
        authority: CommandAuthority | None = None,
        lost_ground_s: float = LOST_GROUND_S,
        cuts=None,
    ):
        self._scene = scene
        self._sim = sim
        self._tasks = tasks
        self._answers = answers
        self._planner = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cut-planner")
        self._pending: PendingPlan | None = None
        self._tool_moves = ToolPoseMoves(scene, sim)
        self._wrist = wrist
        self._cut_monitor = cut_monitor if wrist is not None else None
        self._hold_ids = itertools.count(1)
        #: The servicing procedure: while one runs, the commands that would move the arm are its.
        self.procedure = ProcedureRunner(
            scene,
            sim,
            tasks,
            answers,
            downlink,
            self._hold_ids,
            self.new_cut_task,
            authority,
            lost_ground_s,
            new_fold_task=self.new_fold_task,
            cuts=cuts,
        )

    def shutdown(self) -> None:
        """Cancel the planning in progress, if any; no cut is planned after this."""
        self._planner.shutdown(wait=False, cancel_futures=True)
        self.procedure.shutdown()

    def new_cut_task(self, plan: CutPlan) -> CutTask:
        """The task of a planned cut, with the force monitor when the sensor and the monitor are on."""
        monitor = None
        if self._cut_monitor is not None:
            monitor = CutForceMonitor(self._scene, self._wrist, plan, self._cut_monitor)
        return CutTask(plan, sim=self._sim, monitor=monitor, hold_ids=self._hold_ids)

    def _free(self, cmd: Telecommand) -> None:
        """``Rejected`` when a running procedure holds the arm against ``cmd``."""
        reason = self.procedure.blocks(cmd)
        if reason is not None:
            raise Rejected(reason)

    @functools.singledispatchmethod
    def execute(self, cmd: Telecommand) -> str | None:
        """Act on a valid telecommand; return the acceptance message (None: answered later) or raise ``Rejected``.

        One handler per command class, registered below; a parsed command no handler is registered
        for (a registry with more than this server handles) changes nothing and is rejected.
        """
        raise Rejected(f"unhandled telecommand {cmd.label} ({type(cmd).__name__}): this server does not handle it")

    @execute.register
    def _execute_joints(self, cmd: JointsCommand) -> str | None:
        self._free(cmd)
        self._supersede_pending(cmd)
        self._tasks.cancel("cancelled by tc/joints")
        self._sim.set_goal(cmd.position_rad)
        return f"tc/joints accepted: moving to {np.round(cmd.position_rad, 4).tolist()} rad"

    @execute.register
    def _execute_tool_pose(self, cmd: ToolPoseCommand) -> str | None:
        self._free(cmd)
        # Checked off the physics thread against a copy of the arm now (up to 0.1 s for a far joint
        # path), answered when done. It supersedes a plan pending now; a rejected one changes nothing
        # more (the running task runs on). A line needs the arm at rest: a running task moves it.
        self._supersede_pending(cmd)
        now = self._tool_moves.snapshot("a cut task is running" if self._tasks.running else None)
        self._pending = PendingPlan(cmd, self._planner.submit(self._tool_moves.plan, cmd, now))
        return None

    @execute.register
    def _execute_stop(self, cmd: StopCommand) -> str | None:
        self.procedure.on_stop()
        self._supersede_pending(cmd)
        self._tasks.cancel("cancelled by tc/stop")
        self._sim.brake()
        if self._sim.holder is None:
            return "tc/stop accepted: braking to a hold"
        self._sim.holder.brake()  # P/tc/stop stops every arm (a holder holding the client stays on its brakes)
        return "tc/stop accepted: braking to a hold (every arm: era and holder)"

    @execute.register
    def _execute_grapple(self, cmd: GrappleCommand) -> str | None:
        holder = "" if self._sim.holder is None else f" on {self._sim.holder.name}'s keys (P/arm/holder/tc/grapple)"
        raise Rejected(f"the era arm has no grapple: the grapple is the holder's{holder}")

    @execute.register
    def _execute_cut_abort(self, cmd: CutAbortCommand) -> str | None:
        self._free(cmd)
        if self._supersede_pending(cmd):
            return "tc/cut abort accepted: the cut being planned was cancelled"
        if not self._tasks.running:
            raise Rejected("no cut is running (nor a tool change, nor a fold)")
        self._tasks.task.abort()
        if isinstance(self._tasks.task, ToolChangeTask):
            return "tc/cut abort accepted: the tool change backs out and holds"
        if isinstance(self._tasks.task, FoldTask):
            return "tc/cut abort accepted: the fold lets go of the flap, backs out and holds"
        return "tc/cut abort accepted: retracting"

    def _check_no_task(self) -> None:
        """A task (a cut, a tool change) starts only when none runs and none is being planned."""
        task = self._tasks.task
        if self._tasks.running:
            kind = task_kind(task)
            raise Rejected(f"{kind} is already running (state {task.state}, {task.phase}); abort it first")
        if self._pending is not None and isinstance(
            self._pending.cmd, (CutStartCommand, ToolChangeCommand, FoldCommand)
        ):
            raise Rejected(f"another task is being planned ({self._pending.cmd.label})")

    @execute.register
    def _execute_tool_change(self, cmd: ToolChangeCommand) -> str | None:
        # Checked and planned off the physics thread (unknown tool, already in hand, a slot out of reach:
        # era_common.tool_change), from rest, answered when the planning ends.
        self._free(cmd)
        self._check_no_task()
        moving = self._tool_moves.moving()
        if moving is not None:
            raise Rejected(f"a tool change starts from rest and the arm is moving: {moving}; stop or wait first")
        self._supersede_pending(cmd)  # a tool pose being checked
        sim = self._sim
        q_now = np.array(sim.q_target, dtype=float)
        future = self._planner.submit(
            plan_tool_change,
            self._scene,
            cmd.tool,
            sim.tools.in_hand,
            q_now,
            sim.shaper.velocity_limit_radps.copy(),
            sim.shaper.accel_limit_radps2.copy(),
        )
        self._pending = PendingPlan(cmd, future, q_now)
        return None

    @execute.register
    def _execute_fold(self, cmd: FoldCommand) -> str | None:
        # Checked here (the tool, the flap, a task, the arm at rest), then planned off the physics thread
        # (the edge's reach, the arc to the angle: era_common.fold), answered when the planning ends.
        self._free(cmd)
        sim = self._sim
        missing = needs(GRASP, "the fold", sim.tools.in_hand)
        if missing is not None:
            raise Rejected(missing)
        try:
            flap = sim.flaps.flap(cmd.flap) if cmd.flap is not None else sim.flaps.matching(cmd.edge)
        except ValueError as exc:
            raise Rejected(str(exc)) from None
        self._check_no_task()
        moving = self._tool_moves.moving()
        if moving is not None:
            raise Rejected(f"a fold starts from rest and the arm is moving: {moving}; stop or wait first")
        self._supersede_pending(cmd)  # a tool pose being checked
        q_now = np.array(sim.q_target, dtype=float)
        future = self._planner.submit(
            plan_fold,
            self._scene,
            flap,
            cmd.angle_deg,
            sim.tools.in_hand,
            q_now,
            sim.shaper.velocity_limit_radps.copy(),
            sim.shaper.accel_limit_radps2.copy(),
            float(np.degrees(sim.flaps.angle_rad(flap.id))),
        )
        self._pending = PendingPlan(cmd, future, q_now)
        return None

    def new_fold_task(self, plan) -> FoldTask:
        """The task of a planned fold (the tool in hand's tip tracked)."""
        return FoldTask(plan, self._sim, self._sim.flaps, tool_spec(self._sim.tools.in_hand).length_m)

    @execute.register
    def _execute_cut_resume(self, cmd: CutResumeCommand) -> str | None:
        self._free(cmd)
        if not self._tasks.running or isinstance(self._tasks.task, ToolChangeTask | FoldTask):
            raise Rejected(f"no cut is running: hold {cmd.hold} is not current")
        return f"tc/cut resume accepted: {self._tasks.task.resume(cmd.hold)}"

    @execute.register
    def _execute_cut_start(self, cmd: CutStartCommand) -> str | None:
        self._free(cmd)
        self._check_no_task()
        missing = needs(CUT, "the cut", self._sim.tools.in_hand)
        if missing is not None:
            raise Rejected(missing)
        self._supersede_pending(cmd)  # a tool pose being checked
        # Planning takes a few tenths of a second: off the physics thread, answered when done.
        q_now = self._sim.q
        future = self._planner.submit(
            plan_cut,
            cmd.start_m,
            cmd.end_m,
            cmd.speed_mps,
            scene=self._scene,
            q_current=q_now,
            blanket=self._sim.blanket_now(),  # where the client holds it now
        )
        self._pending = PendingPlan(cmd, future)
        return None

    @execute.register
    def _execute_heartbeat(self, cmd: HeartbeatCommand) -> str | None:
        self.procedure.on_heartbeat(cmd.operator)
        return "tc/heartbeat"

    @execute.register
    def _execute_procedure_load(self, cmd: ProcedureLoadCommand) -> str | None:
        return self.procedure.load(cmd)

    @execute.register
    def _execute_procedure_start(self, cmd: ProcedureStartCommand) -> str | None:
        if self._pending is not None:
            raise Rejected(f"a {self._pending.cmd.label} is being planned: wait for its answer")
        return self.procedure.start(cmd)

    @execute.register
    def _execute_procedure_go(self, cmd: ProcedureGoCommand) -> str | None:
        return f"tc/procedure go accepted: {self.procedure.go(cmd)}"

    @execute.register
    def _execute_procedure_skip(self, cmd: ProcedureSkipCommand) -> str | None:
        return f"tc/procedure skip accepted: {self.procedure.skip(cmd)}"

    @execute.register
    def _execute_procedure_abort(self, cmd: ProcedureAbortCommand) -> str | None:
        return f"tc/procedure abort accepted: {self.procedure.abort(cmd)}"

    def finish_pending(self) -> None:
        """On the physics thread: start the planned cut or tool pose, or reject it, once its planning is done;
        then one step of the servicing procedure."""
        self.procedure.tick()
        pending = self._pending
        if pending is None or not pending.future.done():
            return
        self._pending = None
        if isinstance(pending.cmd, ToolPoseCommand):
            self._finish_tool_pose(pending)
        elif isinstance(pending.cmd, ToolChangeCommand):
            self._finish_tool_change(pending)
        elif isinstance(pending.cmd, FoldCommand):
            self._finish_fold(pending)
        else:
            self._finish_cut(pending)

    def _finish_tool_change(self, pending: PendingPlan) -> None:
        cmd = pending.cmd
        try:
            plan = pending.future.result()
        except ToolChangeInfeasible as exc:
            self._answers.rejected_command(cmd, f"tool change infeasible: {exc}")
            return
        except Exception as exc:  # a planner bug: rejected, the arm holds what it was doing
            log.exception("%s: the tool change planner failed", cmd.label)
            self._answers.rejected_command(cmd, f"internal error in the tool change planner ({type(exc).__name__})")
            return
        if self._tasks.running or self._sim.tools.in_hand != plan.tool_from:
            self._answers.rejected_command(cmd, "the arm changed while the tool change was planned; send it again")
            return
        moved = float(np.max(np.abs(self._sim.q_target - pending.q_from)))
        if moved > 1e-6 or self._tool_moves.moving() is not None:
            reason = f"the arm moved {moved:.3g} rad while the change was planned; send it again"
            self._answers.rejected_command(cmd, reason)
            return
        task = ToolChangeTask(plan, self._sim)
        self._sim.start_motion(task)
        self._tasks.start(task)
        legs = ", then ".join(f"{leg.action} the {leg.tool}" for leg in plan.legs)
        self._answers.accepted(cmd, f"{cmd.label} accepted: {legs}, {plan.duration_s:.0f} s planned")

    def _finish_fold(self, pending: PendingPlan) -> None:
        cmd = pending.cmd
        try:
            plan = pending.future.result()
        except FoldInfeasible as exc:
            self._answers.rejected_command(cmd, f"fold infeasible: {exc}")
            return
        except Exception as exc:  # a planner bug: rejected, the arm holds what it was doing
            log.exception("%s: the fold planner failed", cmd.label)
            self._answers.rejected_command(cmd, f"internal error in the fold planner ({type(exc).__name__})")
            return
        moved = float(np.max(np.abs(self._sim.q_target - pending.q_from)))
        if self._tasks.running or moved > 1e-6 or self._tool_moves.moving() is not None:
            self._answers.rejected_command(cmd, "the arm moved while the fold was planned; send it again")
            return
        task = self.new_fold_task(plan)
        self._sim.start_motion(task)
        self._tasks.start(task)
        self._answers.accepted(
            cmd, f"{cmd.label} accepted: flap {plan.flap.id} to {plan.angle_to_deg:g}°, {plan.duration_s:.0f} s planned"
        )

    def _finish_tool_pose(self, pending: PendingPlan) -> None:
        cmd = pending.cmd
        try:
            plan = pending.future.result()
            self._tasks.cancel("cancelled by tc/tool_pose")
            message = self._tool_moves.start(plan)
        except Rejected as exc:
            self._answers.rejected_command(cmd, str(exc))
            return
        except Exception as exc:  # a checker bug: this move is rejected, the arm holds what it was doing
            log.exception("%s: the tool pose check failed", cmd.label)
            self._answers.rejected_command(cmd, f"internal error in the tool pose check ({type(exc).__name__})")
            return
        self._answers.accepted(cmd, message)

    def _finish_cut(self, pending: PendingPlan) -> None:
        cmd = pending.cmd
        try:
            plan = pending.future.result()
            task = self.new_cut_task(plan)
        except CutInfeasible as exc:
            self._answers.rejected_command(cmd, f"cut infeasible, {exc}")
            return
        except Exception as exc:  # a planner bug: this cut is rejected, the arm holds what it was doing
            log.exception("%s: the cut planner failed", cmd.label)
            reason = f"internal error in the cut planner ({type(exc).__name__}), see the sim server log"
            self._answers.rejected_command(cmd, reason)
            return
        self._sim.start_motion(task)
        self._tasks.start(task)
        self._answers.accepted(cmd, f"{cmd.label} accepted: {plan.length_m:.3f} m at {plan.speed_mps:.3f} m/s")

    def _supersede_pending(self, cmd: Telecommand) -> bool:
        """A command that supersedes the cut or tool pose being planned rejects it, if any; True if there was one."""
        return self.drop_pending(f"superseded by {cmd.label} before its planning finished")

    def drop_pending(self, reason: str) -> bool:
        """Reject the cut or tool pose being planned, if any (its answer says ``reason``); True if there was one."""
        pending, self._pending = self._pending, None
        if pending is None:
            return False
        pending.future.cancel()
        self._answers.rejected_command(pending.cmd, reason)
        return True
