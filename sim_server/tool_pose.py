"""``P/tc/tool_pose`` onboard: check the move against the arm as it is now, then make it.

* ``joint``: the goal (the sender's ``joints``, checked by forward kinematics, or IK from the arm's
  target: ``era_common.tool_move.solve_joint_move``) is reached through ``ArmSimulation.set_goal``,
  exactly as ``P/tc/joints``. Before that, the path the setpoint shaper will drive from the setpoint
  as it is now (``shaper_path``: the shaper itself, run on a copy; each joint on its own trapezoid,
  so not the straight joint-space segment) is checked for clearance from the client and the servicer.
* ``line``: from rest only (``moving`` says why not); the whole line is checked first
  (``era_common.tool_move.plan_line_move``), then ``ToolLineMotion`` drives it by resolved rate.

The checks take milliseconds to a tenth of a second, so they run off the physics thread (the cut
planner's thread, as a cut's planning): ``ToolPoseMoves.snapshot`` copies what they need of the arm
on the physics thread (``ArmNow``), ``plan`` checks against that copy anywhere, ``start`` starts the
checked move on the physics thread. Whatever fails raises ``Rejected`` with the reason; nothing has
changed then. World frame (= arm base D-H frame 0), m, m/s, rad, rad/s, s.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from era_common.collision import ClearanceChecker
from era_common.kinematics import rotation_error
from era_common.model import SceneModel
from era_common.rest import AT_REST_RADPS
from era_common.rotations import pose_matrix, slerp_matrix
from era_common.tool_move import JointMove, LineMove, ToolMoveInfeasible, plan_line_move, solve_joint_move
from era_common.tools import tool_length_m
from era_common.wire import Rejected, ToolPoseCommand
from sim_server.arm import ArmSimulation
from sim_server.control import LineMotion, TipMotion

#: The step (s) at which a copy of the setpoint shaper is run to find a joint path's corners; the
#: clearance is then checked along the straight joint-space pieces between them at the checker's own
#: 1.5 mrad step. 10 ms (5 physics ticks): a 20 s move costs ~40 ms on the physics thread, and the
#: pieces stay within ~1 mrad of the 2 ms path. Chosen here.
PATH_SIM_STEP_S = 0.01
#: The longest joint path simulated for its check (s); the slowest full-range move takes ~20 s.
MAX_PATH_S = 120.0


class ToolLineMotion(TipMotion):
    """The blade tip along a checked ``LineMove`` by resolved rate (``TipMotion``), the orientation
    turned about the line's one axis in step with the position (``slerp_matrix``), with its angular
    velocity fed forward.

    The path parameter ``s`` (0..1) follows ``LineMotion``'s half-cosine-ramped profile over a unit
    length at ``1 / cruise_s`` (so ``duration_s`` is the plan's, ``line_timing``).
    """

    def __init__(self, move: LineMove, q_start):
        super().__init__(move.world_p_start_m, move.world_R_start, q_start, tool_length_m=move.tool_length_m)
        self.move = move
        self._delta_m = move.world_p_end_m - move.world_p_start_m
        # world frame: R_end = exp(rotvec) R_start; the reference turns at rotvec * ds/dt
        self._rotvec = rotation_error(move.world_R_end, move.world_R_start)
        unit_line = np.zeros(3), np.array([1.0, 0.0, 0.0])  # s as a distance: 0..1 "m" at 1 / cruise_s
        self._profile = LineMotion(*unit_line, 1.0 / move.cruise_s, move.world_R_start, q_start)
        self.duration_s = self._profile.duration_s

    @property
    def progress(self) -> float:
        return min(1.0, self.elapsed_s / self.duration_s)

    def tip_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        s, s_dot = self._profile.path_distance(t_s)
        return self.p0_m + s * self._delta_m, s_dot * self._delta_m

    def orientation_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        s, s_dot = self._profile.path_distance(t_s)
        return slerp_matrix(self.move.world_R_start, self.move.world_R_end, s), s_dot * self._rotvec


@dataclass(frozen=True)
class ArmNow:
    """What the checks need of the arm, copied on the physics thread when the command came.

    ``goal_rad``: the joint target a joint path's IK is seeded from; ``q_target_rad``: the setpoint a
    line starts from; ``shaper``: a copy of the setpoint shaper, started as ``set_goal`` would start
    it (from the running motion's setpoint and rate, if one runs); ``moving``: why the arm is not at
    rest, or None; ``velocity_limit_radps``: the joints' rate limits; ``tool_in_hand``: whose tip the
    pose is of (``era_common.tools``; None: the flange's).
    """

    goal_rad: np.ndarray
    q_target_rad: np.ndarray
    shaper: object
    moving: str | None
    velocity_limit_radps: np.ndarray
    tool_in_hand: str | None = None


def shaper_path(now: ArmNow, q_goal, dt_s: float = PATH_SIM_STEP_S) -> np.ndarray:
    """The setpoints (k, 6) that ``sim.set_goal(q_goal)`` would drive from ``now``, every ``dt_s``, both
    ends included: the arm's own shaper run on a copy."""
    shaper = copy.deepcopy(now.shaper)
    shaper.goal = np.asarray(q_goal, dtype=float).copy()
    path = [shaper.position.copy()]
    for _ in range(round(MAX_PATH_S / dt_s)):
        path.append(shaper.step(dt_s)[0])
        if shaper.settled:
            break
    path.append(shaper.goal.copy())
    return np.array(path)


@dataclass(frozen=True)
class ToolPosePlan:
    """A checked ``tool_pose``: a joint goal or a line, ready to start."""

    cmd: ToolPoseCommand
    joint: JointMove | None = None
    line: LineMove | None = None


class ToolPoseMoves:
    """Checks and starts ``tool_pose`` moves on ``sim``: ``snapshot`` and ``start`` on the physics
    thread, ``plan`` on one other thread at a time (its clearance checker is its own)."""

    def __init__(self, scene: SceneModel, sim: ArmSimulation):
        self._sim = sim
        self._checker = ClearanceChecker(scene)

    def moving(self) -> str | None:
        """Why the arm is not at rest (a ``line`` needs rest), or None. On the physics thread."""
        sim = self._sim
        motion = sim.motion
        if motion is not None and not (getattr(motion, "done", False) or getattr(motion, "finished", False)):
            return "a motion is running"
        if motion is None and not sim.shaper.settled:
            return "the arm is moving to its joint target"
        rate = float(np.abs(sim.qdot).max())
        if rate > AT_REST_RADPS:
            return f"a joint turns at {rate:.2g} rad/s (at rest: below {AT_REST_RADPS:g})"
        return None

    def snapshot(self, moving_reason: str | None = None) -> ArmNow:
        """The arm as the checks see it, now (on the physics thread). ``moving_reason``: why the arm is
        not at rest, if the caller knows (a task running); default ``moving()``."""
        sim = self._sim
        shaper = copy.deepcopy(sim.shaper)
        if sim.motion is not None:
            shaper.reset(sim.q_target)
            shaper.velocity = np.asarray(sim.qdot_target, dtype=float).copy()
        return ArmNow(
            goal_rad=np.array(sim.goal, dtype=float),
            q_target_rad=np.array(sim.q_target, dtype=float),
            shaper=shaper,
            moving=self.moving() if moving_reason is None else moving_reason,
            velocity_limit_radps=np.array(sim.shaper.velocity_limit_radps, dtype=float),
            tool_in_hand=sim.tools.in_hand,
        )

    def plan(self, cmd: ToolPoseCommand, now: ArmNow) -> ToolPosePlan:
        """Check ``cmd`` against the arm as it was at ``now``; raise ``Rejected`` with the reason."""
        world_T_goal = pose_matrix(cmd.world_p_tool_m, cmd.world_q_tool_wxyz)
        length_m = tool_length_m(now.tool_in_hand)
        self._checker.tool_in_hand = now.tool_in_hand
        try:
            if cmd.path == "joint":
                move = solve_joint_move(world_T_goal, now.goal_rad, cmd.joints_rad, tool_length_m=length_m)
                self.check_joint_path(now, move.q_goal_rad)
                return ToolPosePlan(cmd, joint=move)
            if now.moving is not None:
                raise Rejected(f"a line starts from rest and the arm is moving: {now.moving}; stop or wait first")
            speed_radps = math.radians(cmd.line_angular_speed_dps)
            line = plan_line_move(
                world_T_goal,
                now.q_target_rad,
                cmd.speed_mps,
                speed_radps,
                now.velocity_limit_radps,
                self._checker,
                tool_length_m=length_m,
            )
            return ToolPosePlan(cmd, line=line)
        except ToolMoveInfeasible as exc:
            raise Rejected(str(exc)) from None

    def check_joint_path(self, now: ArmNow, q_goal: np.ndarray) -> None:
        """Raise ``ToolMoveInfeasible`` where the joint path the shaper drives from ``now`` to ``q_goal`` clashes."""
        path = shaper_path(now, q_goal)
        for k in range(len(path) - 1):
            hit = self._checker.first_clash_on_segment(path[k], path[k + 1])
            if hit is not None:
                fraction, clashes = hit
                raise ToolMoveInfeasible(
                    f"'position' and 'wxyz': the joint path collides at {(k + fraction) / (len(path) - 1):.0%} "
                    f"of its time: {clashes[0]}"
                )

    def start(self, plan: ToolPosePlan) -> str:
        """Start a checked move (on the physics thread); return the acceptance message. A line whose arm
        began to move while it was checked is rejected (``Rejected``)."""
        label = plan.cmd.label
        if plan.line is not None and (why := self.moving()) is not None:
            raise Rejected(f"a line starts from rest and the arm began to move while it was checked: {why}")
        if plan.joint is not None:
            self._sim.set_goal(plan.joint.q_goal_rad)
            source = {"joints": "the sender's joints", "near": "solved onboard", "restarts": "solved onboard, restarts"}
            q = np.round(plan.joint.q_goal_rad, 4).tolist()
            return f"{label} accepted: joint path to {q} rad ({source[plan.joint.solved_by]})"
        line = plan.line
        self._sim.start_motion(ToolLineMotion(line, self._sim.q_target))
        slowed = f", slowed by {line.limited_by}" if line.limited_by else ""
        return (
            f"{label} accepted: line of {line.length_m:.4f} m and {math.degrees(line.angle_rad):.2f}° in "
            f"{line.duration_s:.2f} s planned (at {line.speed_mps:.4f} m/s, "
            f"{math.degrees(line.angular_speed_radps):.2f}°/s{slowed})"
        )
