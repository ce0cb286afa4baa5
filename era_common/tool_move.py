"""Checking a ``P/tc/tool_pose`` move before anything moves: the joint solution of a joint path, and the
whole of a straight line (its IK continuation, joint limits, conditioning, clearance and timing).

Onboard (``sim_server.tool_pose``) these decide whether a ``tool_pose`` is accepted; a ground program
may run the same checks to preview one (this module is shared for that reason, as ``era_common.cut``).
World frame = the arm base D-H frame 0; m, m/s, rad, rad/s, s. ``world_T_tool`` is frame n
(``era_common.kinematics``): the tip of the tool in hand, ``tool_length_m`` beyond the flange (default
the cutter's blade tip, the blade along ``-x_n``; 0: the flange itself, as a tool change moves it).

A failed check raises ``ToolMoveInfeasible`` whose message names the field it is about (``position``,
``wxyz``, ``joints``) and, on a line, where along it the check failed (the fraction of the line).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from era_common.collision import ClearanceChecker
from era_common.cut.params import LIMIT_MARGIN_RAD, MIN_SIGMA
from era_common.kinematics import (
    CUTTER_LENGTH_M,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    MAX_REACH_M,
    IkResult,
    UnreachableError,
    forward_kinematics,
    forward_kinematics_and_jacobian,
    inverse_kinematics,
    solve_ik_near,
)
from era_common.rotations import rotation_angle, slerp_matrix
from era_common.trajectory import line_timing

#: How close the sender's ``joints`` must put the blade tip to the pose (m, rad), by forward kinematics.
#: Chosen here: the console's IK reaches 1e-6; this leaves room for a sender's rounding, not for a
#: different pose (the alignment task needs 1 mm and 1 degree).
JOINTS_POSITION_TOL_M = 1e-3
JOINTS_ROTATION_TOL_RAD = math.radians(0.1)
#: Spacing of the checked samples along a line: at most this much translation (m) and this much
#: rotation (rad) between two: the cut planner's verification step (10 mm); 1 degree chosen here. A line
#: costs ~1 ms per sample on the physics thread (0.1 s per metre).
LINE_STEP_M = 0.01
LINE_STEP_RAD = math.radians(1.0)
#: A line keeps every joint's rate within this share of its velocity limit (the rest is the
#: resolved-rate loop's room to correct); a line the joints cannot follow at ``speed`` is slowed. Chosen here.
LINE_JOINT_SPEED_SHARE = 0.8
#: Random restarts of the IK fallback of a joint path. Chosen here, fewer than ``inverse_kinematics``'s
#: 24: the check runs on the physics thread, and a pose no start reaches costs ~10 ms per start.
JOINT_IK_RESTARTS = 6


class ToolMoveInfeasible(ValueError):  # noqa: N818 - the outcome, as ``CutInfeasible``
    """A tool move that cannot be made; ``str(exc)`` is the reason (naming the field, and on a line where)."""


@dataclass(frozen=True)
class JointMove:
    """A checked joint-path goal: ``q_goal_rad`` and where it came from (``joints``: the sender's;
    ``near``: solved continuous with the seed; ``restarts``: solved from random starts)."""

    q_goal_rad: np.ndarray
    solved_by: Literal["joints", "near", "restarts"]


@dataclass(frozen=True)
class LineMove:
    """A checked straight line of the blade tip, orientation turned about one fixed axis (slerp).

    The path parameter ``s`` runs 0..1 along ``line_timing(1, 1 / cruise_s)``: a cruise of ``cruise_s``
    and a half-cosine ramp at each end, ``duration_s`` in all; the tip is at ``p0 + s (p1 - p0)`` and
    the orientation at ``slerp_matrix(R0, R1, s)``. ``q_samples_rad`` are the checked IK solutions at
    ``s = k / (len - 1)``; ``speed_mps``/``angular_speed_radps`` the cruise rates the timing gives
    (at most those asked for; lower when a joint's velocity limit sets the time: ``limited_by``).
    """

    world_p_start_m: np.ndarray
    world_R_start: np.ndarray
    world_p_end_m: np.ndarray
    world_R_end: np.ndarray
    length_m: float
    angle_rad: float
    cruise_s: float
    ramp_s: float
    duration_s: float
    speed_mps: float
    angular_speed_radps: float
    limited_by: str | None
    q_samples_rad: tuple[np.ndarray, ...]
    tool_length_m: float = CUTTER_LENGTH_M


def pose_miss(world_T_goal: np.ndarray, q_rad, tool_length_m: float = CUTTER_LENGTH_M) -> tuple[float, float]:
    """(position miss (m), rotation miss (rad)) of ``q_rad``'s tool tip from ``world_T_goal``."""
    world_T_tool = forward_kinematics(q_rad, tool_length_m)
    miss_m = float(np.linalg.norm(world_T_goal[:3, 3] - world_T_tool[:3, 3]))
    return miss_m, rotation_angle(world_T_goal[:3, :3], world_T_tool[:3, :3])


def _miss_text(miss_m: float, miss_rad: float) -> str:
    return f"{miss_m * 1e3:.3g} mm and {math.degrees(miss_rad):.3g}° off"


def _check_in_reach(world_T_goal: np.ndarray) -> None:
    distance_m = float(np.linalg.norm(world_T_goal[:3, 3]))
    if distance_m > MAX_REACH_M:
        raise ToolMoveInfeasible(
            f"'position' is out of reach: {distance_m:.3f} m from the arm base, the reach is {MAX_REACH_M:.3f} m"
        )


def _ik_failure(found: IkResult) -> str:
    """Why an IK solve fell short: its residual, and the joints a limit stops."""
    limits = "".join(f"; joint{i + 1} stops at its limit" for i in found.at_limit)
    return f"the closest solution is {_miss_text(found.position_error_m, found.rotation_error_rad)}{limits}"


def solve_joint_move(
    world_T_goal: np.ndarray, q_seed_rad, joints_rad=None, tool_length_m: float = CUTTER_LENGTH_M
) -> JointMove:
    """The joint goal of a joint path to ``world_T_goal`` (frame n ``tool_length_m`` beyond the flange).

    With ``joints_rad`` (the sender's solution, within the limits already): checked by forward
    kinematics to ``JOINTS_POSITION_TOL_M`` and ``JOINTS_ROTATION_TOL_RAD`` and used as it is. Without:
    ``solve_ik_near`` from ``q_seed_rad`` (the solution continuous with where the arm is going); when
    that falls short (a pose far from the seed's, on another branch), ``inverse_kinematics`` from the
    seed and then ``JOINT_IK_RESTARTS`` random starts, whichever branch it finds: a joint path need not
    be continuous with the seed, it is checked for clearance all the way.

    Raises:
        ToolMoveInfeasible: ``joints`` that miss the pose; a pose out of reach.
    """
    world_T_goal = np.asarray(world_T_goal, dtype=float)
    if joints_rad is not None:
        q = np.asarray(joints_rad, dtype=float)
        miss_m, miss_rad = pose_miss(world_T_goal, q, tool_length_m)
        if miss_m > JOINTS_POSITION_TOL_M or miss_rad > JOINTS_ROTATION_TOL_RAD:
            raise ToolMoveInfeasible(
                f"'joints' do not reach the pose: {_miss_text(miss_m, miss_rad)} (tolerance "
                f"{JOINTS_POSITION_TOL_M * 1e3:g} mm and {math.degrees(JOINTS_ROTATION_TOL_RAD):g}°)"
            )
        return JointMove(q.copy(), "joints")
    _check_in_reach(world_T_goal)
    near = solve_ik_near(world_T_goal, q_seed_rad, tool_length_m=tool_length_m)
    if near.reached:
        return JointMove(near.q_rad, "near")
    try:
        q = inverse_kinematics(world_T_goal, q0=q_seed_rad, restarts=JOINT_IK_RESTARTS, tool_length_m=tool_length_m)
    except UnreachableError:
        raise ToolMoveInfeasible(
            f"'position' and 'wxyz' are out of reach within the joint limits: {_ik_failure(near)}"
        ) from None
    return JointMove(q, "restarts")


def _limit_margin(q: np.ndarray) -> tuple[float, int]:
    margins = np.minimum(q - JOINT_LOWER_RAD, JOINT_UPPER_RAD - q)
    joint = int(np.argmin(margins))
    return float(margins[joint]), joint


def plan_line_move(
    world_T_goal: np.ndarray,
    q_start_rad,
    speed_mps: float,
    angular_speed_radps: float,
    velocity_limit_radps,
    checker: ClearanceChecker | None = None,
    tool_length_m: float = CUTTER_LENGTH_M,
) -> LineMove:
    """Check the straight line from ``q_start_rad``'s tool tip (frame n, ``tool_length_m`` beyond the
    flange; default the blade tip) to ``world_T_goal`` and time it.

    Samples at most ``LINE_STEP_M`` and ``LINE_STEP_RAD`` apart are solved by ``solve_ik_near``, each
    seeded with the one before (the continuation the resolved-rate motion follows); every one must
    be reached, keep each joint ``LIMIT_MARGIN_RAD`` inside its limits, keep the Jacobian's smallest
    singular value at ``MIN_SIGMA`` or more (the motion is undamped there) and, with ``checker``,
    keep the arm's clearances from the client and the servicer (``ClearanceChecker``'s defaults).

    Timing: the cruise lasts the longest of the translation at ``speed_mps``, the rotation at
    ``angular_speed_radps`` and what keeps every joint within ``LINE_JOINT_SPEED_SHARE`` of its
    velocity limit (``velocity_limit_radps``) between the samples; ``line_timing`` adds the ramps.

    Raises:
        ToolMoveInfeasible: the first check that fails, with the fraction of the line where.
    """
    world_T_goal = np.asarray(world_T_goal, dtype=float)
    _check_in_reach(world_T_goal)
    q_start = np.asarray(q_start_rad, dtype=float)
    world_T_start = forward_kinematics(q_start, tool_length_m)
    p0, R0 = world_T_start[:3, 3], world_T_start[:3, :3]
    p1, R1 = world_T_goal[:3, 3], world_T_goal[:3, :3]
    length_m = float(np.linalg.norm(p1 - p0))
    angle_rad = rotation_angle(R1, R0)
    n = max(1, math.ceil(length_m / LINE_STEP_M), math.ceil(angle_rad / LINE_STEP_RAD))
    samples, q = [q_start], q_start
    for k in range(1, n + 1):
        s = k / n
        where = f"at {s:.0%} of the line"
        world_T_s = np.eye(4)
        world_T_s[:3, :3], world_T_s[:3, 3] = slerp_matrix(R0, R1, s), p0 + s * (p1 - p0)
        found = solve_ik_near(world_T_s, q, tool_length_m=tool_length_m)
        if not found.reached:
            raise ToolMoveInfeasible(f"'position' and 'wxyz': the line leaves the reach {where}: {_ik_failure(found)}")
        q = found.q_rad
        margin, joint = _limit_margin(q)
        if margin < LIMIT_MARGIN_RAD:
            raise ToolMoveInfeasible(
                f"'position' and 'wxyz': the line takes joint{joint + 1} to {q[joint]:+.3f} rad {where}, "
                f"within {LIMIT_MARGIN_RAD} rad of its limit"
            )
        sigma = float(np.linalg.svd(forward_kinematics_and_jacobian(q, tool_length_m)[1], compute_uv=False)[-1])
        if sigma < MIN_SIGMA:
            raise ToolMoveInfeasible(
                f"'position' and 'wxyz': the line passes near a singularity {where} "
                f"(smallest singular value {sigma:.3f} < {MIN_SIGMA})"
            )
        if checker is not None:
            clashes = checker.clashes(q)
            if clashes:
                raise ToolMoveInfeasible(f"'position' and 'wxyz': the line collides {where}: {clashes[0]}")
        samples.append(q)
    # Joint rates per unit of s between samples: the cruise must be long enough for the slowest joint.
    rates = np.abs(np.diff(np.array(samples), axis=0)) * n  # (n, 6): dq/ds
    limits = LINE_JOINT_SPEED_SHARE * np.asarray(velocity_limit_radps, dtype=float)
    needed_s = rates.max(axis=0) / limits
    joint = int(np.argmax(needed_s))
    candidates = {
        "speed": length_m / speed_mps,
        "angular_speed_dps": angle_rad / angular_speed_radps,
        f"joint{joint + 1}'s velocity limit": float(needed_s[joint]),
    }
    limiter = max(candidates, key=candidates.get)
    cruise_s = max(candidates[limiter], 1e-3)
    ramp_s, duration_s = line_timing(1.0, 1.0 / cruise_s)
    return LineMove(
        world_p_start_m=p0.copy(),
        world_R_start=R0.copy(),
        world_p_end_m=p1.copy(),
        world_R_end=R1.copy(),
        length_m=length_m,
        angle_rad=angle_rad,
        cruise_s=cruise_s,
        ramp_s=ramp_s,
        duration_s=duration_s,
        speed_mps=length_m / cruise_s,
        angular_speed_radps=angle_rad / cruise_s,
        limited_by=limiter if limiter.startswith("joint") else None,
        q_samples_rad=tuple(samples),
        tool_length_m=tool_length_m,
    )
