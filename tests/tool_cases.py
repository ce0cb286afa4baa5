"""Poses and measures shared by the tool tests and the tool benchmark (``benchmarks/bench_tools.py``)."""

from __future__ import annotations

import numpy as np

from era_common.tool_move import solve_joint_move
from era_common.tools import TOOL_BOX, tool_spec

#: A flange configuration near the tool box (the reach study of era_common/tools.py): the IK seed of the slots.
Q_NEAR_BOX = np.array([1.05, -0.79, -0.94, -0.99, -1.2, -0.79])
#: A working pose clear of the spacecraft and of singularities (tests/test_tool_pose.py's).
Q_WORK = np.array([0.2, 0.3, -0.5, 0.4, 0.2, 0.1])


def q_at_slot(tool: str) -> np.ndarray:
    """Joints that put the flange on ``tool``'s nominal slot frame (IK, ``tool_length_m`` 0)."""
    return solve_joint_move(TOOL_BOX.world_T_slot(tool_spec(tool).slot), Q_NEAR_BOX, tool_length_m=0.0).q_goal_rad


def wrist_forces(sim, seconds: float) -> list[float]:
    """Step ``sim`` (an ``ArmSimulation``) for ``seconds``; the wrist sensor's force norm (N) of every tick."""
    force = []
    for _ in range(round(seconds / sim.dt_s)):
        sim.step()
        force.append(float(np.linalg.norm(sim.scene.wrist_wrench(sim.data)[0])))
    return force


def lateral_deviation_m(points, start_m, end_m) -> float:
    """The largest distance (m) of ``points`` (k, 3) from the straight line through ``start_m`` and ``end_m``."""
    start_m = np.asarray(start_m, float)
    d = (np.asarray(end_m, float) - start_m) / np.linalg.norm(np.asarray(end_m, float) - start_m)
    rel = np.asarray(points, float) - start_m
    return float(np.linalg.norm(rel - np.outer(rel @ d, d), axis=1).max())


#: The tracking line of a tool's tip: from its tip at ``Q_WORK``, this far (m, world): 0.088 m, clear of
#: the joint limits and of singularities (tests/test_tool_pose.py's line).
LINE_OFFSET_M = (0.06, -0.05, 0.04)


def tip_line(scene, tool: str, speed_mps: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """With ``tool`` in hand at ``Q_WORK``, a ``P/tc/tool_pose`` line of its tip by ``LINE_OFFSET_M`` at
    ``speed_mps`` (checked and run by the server's ``ToolPoseMoves`` on an ``ArmSimulation``, 1 s past its
    end). Returns (the encoders' joints at the end, the tip's start (4x4), its goal (m), its path (k, 3))."""
    from era_common.rotations import matrix_to_wxyz
    from era_common.wire import ToolPoseCommand
    from sim_server.arm import ArmSimulation
    from sim_server.tool_pose import ToolPoseMoves

    sim = ArmSimulation(scene, blanket_material=None)
    sim.reset(Q_WORK)
    sim.tools.reset(tool)
    wrist_forces(sim, 0.5)
    start = sim.world_T_tool()
    goal = start[:3, 3] + np.asarray(LINE_OFFSET_M)
    wxyz = tuple(matrix_to_wxyz(start[:3, :3]))
    cmd = ToolPoseCommand(world_p_tool_m=goal, world_q_tool_wxyz=wxyz, path="line", speed_mps=speed_mps)
    moves = ToolPoseMoves(scene, sim)
    moves.start(moves.plan(cmd, moves.snapshot()))
    tips = []
    for _ in range(round((sim.motion.duration_s + 1.0) / sim.dt_s)):
        sim.step()
        tips.append(sim.world_T_tool()[:3, 3].copy())
    return sim.q, start, goal, np.array(tips)
