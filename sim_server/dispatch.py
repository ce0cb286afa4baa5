"""What each valid telecommand does to the arm: one executor per command class, a cut, a tool pose or a
tool change planned off the physics thread and answered when its planning ends, and the commands that
supersede that plan."""

from __future__ import annotations

import functools
import logging
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from era_common.cut import CutInfeasible, plan_cut
from era_common.model import SceneModel
from era_common.tool_change import ToolChangeInfeasible, plan_tool_change
from era_common.tools import CUT, TOOLS
from era_common.wire import (
    CutAbortCommand,
    CutStartCommand,
    JointsCommand,
    Rejected,
    StopCommand,
    ToolChangeCommand,
    ToolPoseCommand,
)
from era_common.wire.telecommands import Telecommand
from sim_server.answers import Answers
from sim_server.arm import ArmSimulation
from sim_server.cut import CutTask
from sim_server.task_slot import TaskSlot
from sim_server.tool_change import ToolChangeTask
from sim_server.tool_pose import ToolPoseMoves

log = logging.getLogger("era.sim")


@dataclass(frozen=True)
class PendingPlan:
    """A valid cut start, tool pose or tool change whose plan is being computed off the physics thread;
    ``q_from``: the setpoint it was planned from (a task must start from there)."""

    cmd: CutStartCommand | ToolPoseCommand | ToolChangeCommand
    future: Future
    q_from: np.ndarray | None = None


class CommandDispatcher:
    """Executes valid telecommands on the physics thread (``execute``, ``finish_pending``).

    Args:
        scene: the scene the cuts are planned in.
        sim: the arm the commands move.
        tasks: the slot the cut task runs in.
        answers: where a planned command's answer goes once its planning ends.
    """

    def __init__(self, scene: SceneModel, sim: ArmSimulation, tasks: TaskSlot, answers: Answers):
        self._scene = scene
        self._sim = sim
        self._tasks = tasks
        self._answers = answers
        self._planner = ThreadPoolExecutor(max_workers=1, thread_name_prefix="cut-planner")
        self._pending: PendingPlan | None = None
        self._tool_moves = ToolPoseMoves(scene, sim)

    def shutdown(self) -> None:
        """Cancel the planning in progress, if any; no cut is planned after this."""
        self._planner.shutdown(wait=False, cancel_futures=True)

    @functools.singledispatchmethod
    def execute(self, cmd: Telecommand) -> str | None:
        """Act on a valid telecommand; return the acceptance message (None: answered later) or raise ``Rejected``.

        One handler per command class, registered below; a parsed command no handler is registered
        for (a registry with more than this server handles) changes nothing and is rejected.
        """
        raise Rejected(f"unhandled telecommand {cmd.label} ({type(cmd).__name__}): this server does not handle it")

    @execute.register
    def _execute_joints(self, cmd: JointsCommand) -> str | None:
        self._supersede_pending(cmd)
        self._tasks.cancel("cancelled by tc/joints")
        self._sim.set_goal(cmd.position_rad)
        return f"tc/joints accepted: moving to {np.round(cmd.position_rad, 4).tolist()} rad"

    @execute.register
    def _execute_tool_pose(self, cmd: ToolPoseCommand) -> str | None:
        # Checked off the physics thread against a copy of the arm now (up to 0.1 s for a far joint
        # path), answered when done. It supersedes a plan pending now; a rejected one changes nothing
        # more (the running task runs on). A line needs the arm at rest: a running task moves it.
        self._supersede_pending(cmd)
        now = self._tool_moves.snapshot("a cut task is running" if self._tasks.running else None)
        self._pending = PendingPlan(cmd, self._planner.submit(self._tool_moves.plan, cmd, now))
        return None

    @execute.register
    def _execute_stop(self, cmd: StopCommand) -> str | None:
        self._supersede_pending(cmd)
        self._tasks.cancel("cancelled by tc/stop")
        self._sim.brake()
        return "tc/stop accepted: braking to a hold"

    @execute.register
    def _execute_cut_abort(self, cmd: CutAbortCommand) -> str | None:
        if self._supersede_pending(cmd):
            return "tc/cut abort accepted: the cut being planned was cancelled"
        if not self._tasks.running:
            raise Rejected("no cut is running (nor a tool change)")
        self._tasks.task.abort()
        if isinstance(self._tasks.task, ToolChangeTask):
            return "tc/cut abort accepted: the tool change backs out and holds"
        return "tc/cut abort accepted: retracting"

    def _check_no_task(self) -> None:
        """A task (a cut, a tool change) starts only when none runs and none is being planned."""
        task = self._tasks.task
        if self._tasks.running:
            kind = "a tool change" if isinstance(task, ToolChangeTask) else "a cut"
            raise Rejected(f"{kind} is already running (state {task.state}, {task.phase}); abort it first")
        if self._pending is not None and isinstance(self._pending.cmd, (CutStartCommand, ToolChangeCommand)):
            raise Rejected(f"another task is being planned ({self._pending.cmd.label})")

    @execute.register
    def _execute_tool_change(self, cmd: ToolChangeCommand) -> str | None:
        # Checked and planned off the physics thread (unknown tool, already in hand, a slot out of reach:
        # era_common.tool_change), from rest, answered when the planning ends.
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
    def _execute_cut_start(self, cmd: CutStartCommand) -> str | None:
        self._check_no_task()
        in_hand = self._sim.tools.in_hand
        cutters = [t.name for t in TOOLS if CUT in t.capabilities]
        if in_hand not in cutters:
            raise Rejected(f"the cut needs the {' or the '.join(cutters)}; in hand: {in_hand or 'none'}")
        self._supersede_pending(cmd)  # a tool pose being checked
        # Planning takes a few tenths of a second: off the physics thread, answered when done.
        q_now = self._sim.q
        future = self._planner.submit(
            plan_cut, cmd.start_m, cmd.end_m, cmd.speed_mps, scene=self._scene, q_current=q_now
        )
        self._pending = PendingPlan(cmd, future)
        return None

    def finish_pending(self) -> None:
        """On the physics thread: start the planned cut or tool pose, or reject it, once its planning is done."""
        pending = self._pending
        if pending is None or not pending.future.done():
            return
        self._pending = None
        if isinstance(pending.cmd, ToolPoseCommand):
            self._finish_tool_pose(pending)
        elif isinstance(pending.cmd, ToolChangeCommand):
            self._finish_tool_change(pending)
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
            task = CutTask(plan, sim=self._sim)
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
