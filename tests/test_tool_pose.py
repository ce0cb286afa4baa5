"""``P/tc/tool_pose`` onboard: the checks (``era_common.tool_move``), the resolved-rate line
(``sim_server.tool_pose``) on the real MuJoCo arm stepped as fast as it goes, and the command through
a real sim server on Zenoh (loopback): joint path, given joints, line, rejections, a cut cancelled,
command authority from both sides."""

from __future__ import annotations

import math
import re
import time

import numpy as np
import pytest

from era_client import TeleopClient
from era_common.collision import ClearanceChecker
from era_common.cut.planning import blade_rotation, plan_cut
from era_common.kinematics import DEFAULT_VELOCITY_LIMIT_RADPS, forward_kinematics
from era_common.link_settings import LinkSettings
from era_common.model import Blanket
from era_common.rotations import axis_angle_matrix, matrix_to_wxyz, pose_matrix, rotation_angle
from era_common.tool_move import ToolMoveInfeasible, plan_line_move, pose_miss, solve_joint_move
from era_common.wire import ToolPoseCommand
from era_common.zenoh_session import ZenohOptions
from sim_server.arm import ArmSimulation
from sim_server.tool_pose import ToolLineMotion, ToolPoseMoves
from tests.helpers import answer, client_for, running_server

#: Its wire tests wait on the clock, but bound no time a loaded machine misses: beside the clock group.
pytestmark = [pytest.mark.beside_clock]

#: A working pose clear of the spacecraft and of singularities (home, straight up, is singular).
Q_WORK = np.array([0.2, 0.3, -0.5, 0.4, 0.2, 0.1])
ONE_DEG = math.radians(1.0)


def offset_pose(q, dp_m, axis, angle_deg) -> np.ndarray:
    """``world_T_tool`` of ``q`` moved by ``dp_m`` and turned ``angle_deg`` about ``axis`` at the tip (world)."""
    T = forward_kinematics(q)
    T[:3, 3] += np.asarray(dp_m, float)
    T[:3, :3] = axis_angle_matrix(axis, math.radians(angle_deg)) @ T[:3, :3]
    return T


def line_deviation_m(points: np.ndarray, a_m: np.ndarray, b_m: np.ndarray) -> float:
    """The largest distance (m) of ``points`` (k, 3) from the straight line through a and b."""
    d = (b_m - a_m) / np.linalg.norm(b_m - a_m)
    rel = points - a_m
    return float(np.linalg.norm(rel - np.outer(rel @ d, d), axis=1).max())


# -- the checks and the motion, in process -------------------------------------------------------
@pytest.mark.unit
def test_a_line_keeps_the_tip_on_the_line_and_ends_at_the_pose(scene):
    sim = ArmSimulation(scene)
    sim.reset(Q_WORK)
    goal = offset_pose(Q_WORK, [0.06, -0.05, 0.04], [0.3, 1.0, 0.2], 4.0)
    cmd = ToolPoseCommand(
        world_p_tool_m=goal[:3, 3], world_q_tool_wxyz=tuple(matrix_to_wxyz(goal[:3, :3])), path="line", speed_mps=0.05
    )
    moves = ToolPoseMoves(scene, sim)
    plan = moves.plan(cmd, moves.snapshot())
    line = plan.line
    assert line.length_m == pytest.approx(0.0877, abs=1e-3) and math.degrees(line.angle_rad) == pytest.approx(4.0)
    # The rotation (4 deg at the default 2 deg/s) takes longer than the translation (at 0.05 m/s): it sets the time.
    assert line.cruise_s == pytest.approx(2.0) and line.duration_s == pytest.approx(3.0)
    assert "line of 0.0877 m and 4.00° in 3.00 s planned" in moves.start(plan)
    motion = sim.motion
    assert isinstance(motion, ToolLineMotion)
    tips, ticks_done = [], None
    for tick in range(round((line.duration_s + 1.0) / sim.dt_s)):
        sim.step()
        tips.append(sim.world_T_tool()[:3, 3].copy())
        if ticks_done is None and motion.done:
            ticks_done = tick + 1
    deviation_m = line_deviation_m(np.array(tips), line.world_p_start_m, line.world_p_end_m)
    miss_m, miss_rad = pose_miss(goal, sim.q)
    tip = sim.world_T_tool()
    end_m = np.linalg.norm(tip[:3, 3] - goal[:3, 3])
    print(f"line: max deviation {deviation_m * 1e3:.4f} mm, end {end_m * 1e3:.4f} mm")
    assert deviation_m < 0.1e-3  # measured 0.003 mm
    assert np.linalg.norm(tip[:3, 3] - goal[:3, 3]) < 1e-3 and rotation_angle(tip[:3, :3], goal[:3, :3]) < ONE_DEG
    assert miss_m < 1e-3 and miss_rad < ONE_DEG
    assert ticks_done * sim.dt_s == pytest.approx(line.duration_s, abs=2 * sim.dt_s)


@pytest.mark.unit
def test_a_line_too_fast_for_a_joint_is_slowed_and_says_so():
    goal = offset_pose(Q_WORK, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 5.0)  # a turn about the tip: the wrist joints
    fast = plan_line_move(goal, Q_WORK, 0.1, math.radians(5.0), DEFAULT_VELOCITY_LIMIT_RADPS * 0.05)
    assert fast.limited_by is not None and fast.limited_by.startswith("joint")
    assert fast.cruise_s > 1.0 and math.degrees(fast.angular_speed_radps) < 5.0
    rates = np.abs(np.diff(np.array(fast.q_samples_rad), axis=0)) * (len(fast.q_samples_rad) - 1) / fast.cruise_s
    assert (rates <= 0.8 * DEFAULT_VELOCITY_LIMIT_RADPS * 0.05 + 1e-9).all()


@pytest.mark.unit
def test_a_line_out_of_reach_into_a_limit_or_through_the_client_is_refused_saying_where(scene):
    checker = ClearanceChecker(scene)
    with pytest.raises(ToolMoveInfeasible, match=r"'position' is out of reach: 6\.\d+ m from the arm base"):
        plan_line_move(pose_matrix([6.0, 0, 0], [1, 0, 0, 0]), Q_WORK, 0.05, 0.03, DEFAULT_VELOCITY_LIMIT_RADPS)
    with pytest.raises(ToolMoveInfeasible, match=r"the line (leaves the reach|takes joint\d) .*at \d+% of the line"):
        far = offset_pose(Q_WORK, [1.5, 1.5, -2.5], [0, 0, 1], 0.0)
        plan_line_move(far, Q_WORK, 0.05, 0.03, DEFAULT_VELOCITY_LIMIT_RADPS, checker)
    # The blade square to the blanket at the cut planner's stand-off (10 cm out), then a line 20 cm in:
    # through the blanket into the client's hull.
    plan = plan_cut(scene.blanket.from_plane([-0.1, 0, 0]), scene.blanket.from_plane([0.1, 0, 0]), scene=scene)
    into = np.eye(4)
    into[:3, :3], into[:3, 3] = plan.world_R_tool, plan.start_m - 0.1 * plan.normal
    with pytest.raises(ToolMoveInfeasible, match=r"the line collides at (\d+)% of the line: .* of client") as info:
        plan_line_move(into, plan.q_standoff_start, 0.05, 0.03, DEFAULT_VELOCITY_LIMIT_RADPS, checker)
    assert 40 <= int(re.search(r"at (\d+)%", str(info.value)).group(1)) <= 60  # the hull is 3 mm below the mid-plane


@pytest.mark.unit
def test_joint_moves_use_the_senders_joints_when_they_reach_the_pose_and_refuse_them_otherwise():
    q_given = Q_WORK + np.array([0.05, -0.02, 0.03, 0.0, -0.04, 0.1])
    goal = forward_kinematics(q_given)
    used = solve_joint_move(goal, Q_WORK, q_given)
    assert used.solved_by == "joints" and np.array_equal(used.q_goal_rad, q_given)
    with pytest.raises(ToolMoveInfeasible, match=r"'joints' do not reach the pose: \d.* mm and .*° off"):
        solve_joint_move(goal, Q_WORK, q_given + np.array([0, 0, 0, 0, 0, 0.01]))  # 0.57 deg: beyond 0.1 deg
    solved = solve_joint_move(goal, Q_WORK)  # no joints: solved near the seed, on its branch
    assert solved.solved_by == "near" and np.abs(solved.q_goal_rad - q_given).max() < 1e-4
    with pytest.raises(ToolMoveInfeasible, match="'position' and 'wxyz' are out of reach within the joint limits"):
        solve_joint_move(pose_matrix([0.0, 0.0, 0.2], [0, 1, 0, 0]), Q_WORK)  # inside the base


# -- through a real sim server -------------------------------------------------------------------
def settled(client: TeleopClient, timeout_s: float = 30) -> dict:
    """The first state taken from now on at rest on its target (every joint rate below 1e-4 rad/s, within
    1e-4 rad): with the zero-delay link, every command answered before the call shows in it."""
    since_s = time.time()
    client.wait_for(
        lambda c: c.state()["stamp"] > since_s
        and np.abs(c.state()["velocity"]).max() < 1e-4
        and np.abs(np.subtract(c.state()["position"], c.state()["target"])).max() < 1e-4,
        timeout=timeout_s,
    )
    return client.state()


def line_arrived(client: TeleopClient, goal: np.ndarray, timeout_s: float = 30) -> dict:
    """After a line is accepted: the tip within 1 mm of ``goal`` (4x4, world), then ``settled``. Not
    ``settled`` alone: the line's ramp starts from rest, and its first ticks are at rest on their target."""
    client.wait_for(
        lambda c: np.linalg.norm(np.subtract(c.state()["tool"]["position"], goal[:3, 3])) < 1e-3, timeout=timeout_s
    )
    return settled(client)


def tool_pose(state: dict) -> np.ndarray:
    return pose_matrix(state["tool"]["position"], state["tool"]["wxyz"])


def wxyz(T) -> list[float]:
    return matrix_to_wxyz(T[:3, :3]).tolist()


@pytest.fixture(scope="module")
def sim(scene):
    """A sim server (zero-delay link, no cameras), its endpoint and a client; the arm at ``Q_WORK``."""
    with (
        running_server(LinkSettings(0.0, 0.0), scene=scene, cameras=False) as (server, endpoint),
        client_for(endpoint) as client,
    ):
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        assert answer(client, client.move_joints(Q_WORK))["code"] == "accepted"
        settled(client)
        yield server, endpoint, client


@pytest.mark.realtime
def test_a_joint_path_reaches_the_pose_and_given_joints_are_used_as_they_are(sim):
    _server, _endpoint, client = sim
    goal = offset_pose(settled(client)["target"], [0.03, 0.02, -0.02], [0, 0, 1], 2.0)
    event = answer(client, client.move_tool(goal[:3, 3], wxyz(goal)))
    assert event["code"] == "accepted" and "joint path to [" in event["message"]
    assert "solved onboard" in event["message"]
    tip = tool_pose(settled(client))
    assert np.linalg.norm(tip[:3, 3] - goal[:3, 3]) < 1e-3 and rotation_angle(tip[:3, :3], goal[:3, :3]) < ONE_DEG
    q_given = np.add(client.state()["target"], [-0.02, 0.01, 0.0, 0.02, 0.0, -0.03])
    given = forward_kinematics(q_given)
    event = answer(client, client.move_tool(given[:3, 3], wxyz(given), joints=q_given))
    assert event["code"] == "accepted" and "the sender's joints" in event["message"]
    client.wait_for(lambda c: c.state()["target"] == q_given.tolist(), timeout=5)  # exactly those joints
    settled(client)


@pytest.mark.realtime
def test_a_line_follows_the_straight_line_in_the_answered_time(sim):
    _server, _endpoint, client = sim
    start = tool_pose(settled(client))
    goal = offset_pose(client.state()["target"], [0.0, 0.05, -0.03], [1.0, 0.0, 0.0], 2.0)
    states: list[dict] = []
    listener = lambda kind, body: states.append(body) if kind == "joint_states" else None  # noqa: E731
    client.add_listener(listener)
    try:
        event = answer(client, client.move_tool(goal[:3, 3], wxyz(goal), path="line", speed=0.04, angular_speed_dps=2))
        assert event["code"] == "accepted", event
        planned_s = float(re.search(r"in ([\d.]+) s planned", event["message"]).group(1))
        line_arrived(client, goal, timeout_s=planned_s + 10)
    finally:
        client.remove_listener(listener)
    tips = np.array([s["tool"]["position"] for s in states])
    times = np.array([s["sim_time"] for s in states])
    deviation_m = line_deviation_m(tips, start[:3, 3], goal[:3, 3])
    moved = np.linalg.norm(tips - start[:3, 3], axis=1) > 0.1e-3
    arrived = np.linalg.norm(tips - goal[:3, 3], axis=1) < 0.1e-3
    took_s = times[np.argmax(arrived)] - times[np.argmax(moved)]
    tip = tool_pose(client.state())
    print(f"line via the server: max deviation {deviation_m * 1e3:.4f} mm, {took_s:.2f} s for {planned_s} s planned")
    assert deviation_m < 0.2e-3
    assert np.linalg.norm(tip[:3, 3] - goal[:3, 3]) < 1e-3 and rotation_angle(tip[:3, :3], goal[:3, :3]) < ONE_DEG
    assert took_s == pytest.approx(planned_s, abs=0.5)  # the ramps: 0.1 mm is reached late and left early


@pytest.mark.realtime
def test_a_line_while_the_arm_moves_and_poses_out_of_reach_or_inside_the_client_are_rejected(sim, scene):
    _server, _endpoint, client = sim
    here = tool_pose(settled(client))
    q_goal = np.add(client.state()["target"], [0.05, 0, 0, 0, 0, 0])
    client.move_joints(q_goal)
    event = answer(client, client.move_tool(here[:3, 3], wxyz(here), path="line", speed=0.05))
    assert event["code"] == "rejected" and "a line starts from rest and the arm is moving" in event["message"], event
    client.wait_for(lambda c: c.state()["stamp"] > event["stamp"], timeout=10)
    assert client.state()["target"] == q_goal.tolist()  # the joint move goes on, untouched
    target = settled(client)["target"]
    blanket = Blanket.from_json(client.info()["blanket"])
    inside = pose_matrix(blanket.from_plane([0, 0, -0.05]), matrix_to_wxyz(blade_rotation(blanket, 0.0)))
    for pose, path, speed, reason in (
        (pose_matrix([6.0, 0, 0], [1, 0, 0, 0]), "joint", None, "'position' is out of reach: 6.000 m"),
        (pose_matrix([6.0, 0, 0], [1, 0, 0, 0]), "line", 0.05, "'position' is out of reach"),
        (inside, "joint", None, "the joint path collides at"),
    ):
        event = answer(client, client.move_tool(pose[:3, 3], wxyz(pose), path=path, speed=speed))
        assert event["code"] == "rejected" and reason in event["message"], event
    client.wait_for(lambda c: c.state()["stamp"] > event["stamp"], timeout=10)
    assert client.state()["target"] == target and np.abs(client.state()["velocity"]).max() < 1e-4  # nothing moved


@pytest.mark.realtime
def test_a_tool_pose_cancels_a_running_cut(sim):
    _server, _endpoint, client = sim
    here = tool_pose(settled(client))
    blanket = Blanket.from_json(client.info()["blanket"])
    seq = client.start_cut(blanket.from_plane([-0.15, 0.0, 0.0]), blanket.from_plane([0.15, 0.0, 0.0]))
    assert answer(client, seq)["code"] == "accepted"
    client.wait_for(lambda c: c.task()["state"] == "approach" and np.abs(c.state()["velocity"]).max() > 1e-3, 10)
    event = answer(client, client.move_tool(here[:3, 3], wxyz(here)))
    assert event["code"] == "accepted", event
    client.wait_for(lambda c: c.task()["state"] == "aborted", timeout=10)
    assert "cancelled by tc/tool_pose" in client.task()["message"]
    tip = tool_pose(settled(client))
    assert np.linalg.norm(tip[:3, 3] - here[:3, 3]) < 1e-3  # back where it was


@pytest.mark.realtime
def test_only_the_authority_holder_moves_the_tool(sim):
    _server, endpoint, client = sim
    here = tool_pose(settled(client))
    options = ZenohOptions(mode="peer", connect=[endpoint])
    with TeleopClient(options, operator="alice") as alice, TeleopClient(options, operator="bob") as bob:
        for c in (alice, bob):
            c.wait_for(lambda c: c.state() is not None, timeout=20)
        assert alice.claim_authority()["granted"]
        try:
            target = settled(client)["target"]
            for path, speed in (("joint", None), ("line", 0.05)):
                event = answer(bob, bob.move_tool(here[:3, 3], wxyz(here), path=path, speed=speed))
                assert event["code"] == "rejected", event
                assert "command authority is held by 'alice', not 'bob'" in event["message"]
            assert client.state()["target"] == target
            goal = offset_pose(target, [0.0, 0.0, 0.01], [0, 0, 1], 0.0)
            event = answer(alice, alice.move_tool(goal[:3, 3], wxyz(goal), path="line", speed=0.05))
            assert event["code"] == "accepted" and "(sent by 'alice')" in event["message"], event
            tip = tool_pose(line_arrived(client, goal))
            assert np.linalg.norm(tip[:3, 3] - goal[:3, 3]) < 1e-3
        finally:
            alice.release_authority()
