"""Tools (issue 24): the registry and the model, the tool offset in the kinematics, the tool interface's
capture envelope on the real MuJoCo arm, the change planner's checks, tracking with each tool, and the
onboard tool change through a real sim server on Zenoh (loopback) stepped faster than real time: a
change and back then a cut, every bad input rejected with nothing moving, an abort, a stop and a reset
in mid-change."""

from __future__ import annotations

import json
import math
import time

import mujoco
import numpy as np
import pytest

from era_common.kinematics import (
    CUTTER_LENGTH_M,
    DEFAULT_ACCEL_LIMIT_RADPS2,
    DEFAULT_VELOCITY_LIMIT_RADPS,
    forward_kinematics,
    jacobian,
)
from era_common.tool_change import INSERT_DEPTH_M, ToolChangeInfeasible, plan_tool_change
from era_common.tools import CAPTURE_TOL_DEG, CAPTURE_TOL_M, TOOL_BOX, TOOLS, ToolBox, tool_spec
from era_common.wire import BadSample, ToolMisalignment, ToolState, encode, read_sample
from sim_server.arm import ArmSimulation
from sim_server.tool_interface import CaptureRefused, ToolMisalign
from tests.tool_cases import Q_WORK, lateral_deviation_m, q_at_slot, tip_line
from tests.tool_cases import wrist_forces as step
from tests.tool_wire import CHANGE_TIMEOUT_S, answer, at_rest, change_ends, fast_server, wait_tool

#: Its wire tests wait on the clock, but bound no time a loaded machine misses: beside the clock group.
pytestmark = [pytest.mark.beside_clock]


def mount_error(sim: ArmSimulation, tool: str, site: int) -> tuple[float, float]:
    """(m, deg) between ``tool``'s mount frame and ``site``'s frame, as simulated."""
    ids = sim.scene.tools[tool]
    d = float(np.linalg.norm(sim.data.site_xpos[ids.mount_site] - sim.data.site_xpos[site]))
    r = sim.data.site_xmat[ids.mount_site].reshape(3, 3).T @ sim.data.site_xmat[site].reshape(3, 3)
    return d, math.degrees(math.acos(min(1.0, (np.trace(r) - 1) / 2)))


# -- the registry, the model and the kinematics ----------------------------------------------------


@pytest.mark.unit
def test_every_tool_is_a_free_body_of_the_registry_s_mass_with_its_tip_welds_and_slot(scene):
    m = scene.model
    assert len(TOOLS) >= 3 and len({t.slot for t in TOOLS}) == len(TOOLS)
    for tool in TOOLS:
        ids = scene.tools[tool.name]
        assert m.body_parentid[ids.body] == 0 and m.jnt_type[m.body_jntadr[ids.body]] == mujoco.mjtJoint.mjJNT_FREE
        assert m.body_mass[ids.body] == pytest.approx(tool.mass_kg)
        assert np.all(m.body_inertia[ids.body] > 0)
        np.testing.assert_allclose(m.site_pos[ids.tip_site], [-tool.length_m, 0, 0], atol=1e-12)
        np.testing.assert_allclose(m.site_quat[ids.tip_site], [1, 0, 0, 0], atol=1e-12)
        assert m.eq_type[ids.hold_eq] == m.eq_type[ids.stow_eq] == mujoco.mjtEq.mjEQ_WELD
        assert (m.eq_obj1id[ids.hold_eq], m.eq_obj2id[ids.hold_eq]) == (scene.wrist_site, ids.mount_site)
        assert (m.eq_obj1id[ids.stow_eq], m.eq_obj2id[ids.stow_eq]) == (ids.slot_site, ids.mount_site)
        # The model file has every tool stowed, at rest in its slot's frame: a state that holds as it is.
        assert (m.eq_active0[ids.hold_eq], m.eq_active0[ids.stow_eq]) == (0, 1)
    inspector = scene.tools["inspector"]
    assert mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "inspector_cam") >= 0
    assert m.cam_bodyid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "inspector_cam")] == inspector.body


@pytest.mark.unit
def test_the_kinematics_reach_the_tip_of_the_tool_in_hand_and_the_cutter_s_is_today_s(scene):
    rng = np.random.default_rng(24)
    data = mujoco.MjData(scene.model)
    for q in rng.uniform(-1.4, 1.4, size=(20, 6)):
        # The default is the cutter, to the bit: nothing that worked before changes its numbers.
        assert np.array_equal(forward_kinematics(q), forward_kinematics(q, CUTTER_LENGTH_M))
        for tool in TOOLS:
            scene.set_joint_positions(data, q, tool.name)
            mujoco.mj_kinematics(scene.model, data)
            tip = scene.tools[tool.name].tip_site
            world_T_tip = forward_kinematics(q, tool.length_m)
            np.testing.assert_allclose(data.site_xpos[tip], world_T_tip[:3, 3], atol=1e-9)
            np.testing.assert_allclose(data.site_xmat[tip].reshape(3, 3), world_T_tip[:3, :3], atol=1e-9)
        flange = forward_kinematics(q, 0.0)
        np.testing.assert_allclose(data.site_xpos[scene.wrist_site], flange[:3, 3], atol=1e-9)
        # The Jacobian of another tip: the flange's moved by the lever (v_tip = v + w x r).
        j_tool, j_flange = jacobian(q, 0.30), jacobian(q, 0.0)
        lever = forward_kinematics(q, 0.30)[:3, 3] - flange[:3, 3]
        np.testing.assert_allclose(j_tool[:3], j_flange[:3] - np.cross(lever, j_flange[3:].T).T, atol=1e-9)
    with pytest.raises(ValueError, match=r"tool_length_m must be within 0\.\.1 m"):
        forward_kinematics(np.zeros(6), -0.1)


# -- the tool interface: the capture envelope ------------------------------------------------------


@pytest.mark.unit
def test_a_capture_inside_the_envelope_pulls_the_tool_home_and_the_wrist_sensor_sees_it(scene):
    misalign = ToolMisalign(0.003, math.radians(1.0), seed=3)  # inside 5 mm and 2 degrees
    sim = ArmSimulation(scene, tool_misalign=misalign, blanket_material=None)
    sim.reset(q_at_slot("gripper"))
    sim.tools.reset(None)  # the flange empty, over the gripper's slot
    before = sim.tools.version
    rest = max(step(sim, 0.5)[-10:])
    found = sim.tools.capture("gripper")
    assert found.within and found.position_m == pytest.approx(0.003, abs=0.5e-3)
    assert found.angle_deg == pytest.approx(1.0, abs=0.2)
    assert sim.tools.in_hand == "gripper" and sim.tools.slots["slot2"] is None and sim.tools.version > before
    pull = step(sim, 1.0)
    # The weld pulled the 0.8 kg tool 3 mm onto the flange; the wrist sensor read that pull, and then its weight.
    assert mount_error(sim, "gripper", scene.wrist_site)[0] < 1e-4
    weight = tool_spec("gripper").mass_kg * 2.5
    assert max(pull) > 1.5 * weight > rest
    assert np.mean(pull[-50:]) == pytest.approx(weight, rel=0.05)
    # Stowed again into the slot it came from: the same misalignment, the other way.
    stowed = sim.tools.stow()
    assert stowed.within and sim.tools.in_hand is None
    step(sim, 0.5)
    assert mount_error(sim, "gripper", scene.tools["gripper"].slot_site)[0] < 1e-4


@pytest.mark.unit
def test_a_capture_outside_the_envelope_is_refused_and_nothing_snaps(scene):
    sim = ArmSimulation(scene, tool_misalign=ToolMisalign(0.008, 0.0, seed=3), blanket_material=None)
    sim.reset(q_at_slot("gripper"))
    sim.tools.reset(None)
    step(sim, 0.2)
    in_slot = sim.data.xpos[scene.tools["gripper"].body].copy()
    with pytest.raises(CaptureRefused, match=r"capture of the gripper refused: [78]\.\d mm and 0\.0\d° off") as refused:
        sim.tools.capture("gripper")
    assert not refused.value.misalignment.within and sim.tools.last == refused.value.misalignment
    assert sim.tools.in_hand is None and sim.tools.slots["slot2"] == "gripper"
    ids = scene.tools["gripper"]
    assert (sim.data.eq_active[ids.hold_eq], sim.data.eq_active[ids.stow_eq]) == (0, 1)
    step(sim, 1.0)
    np.testing.assert_allclose(sim.data.xpos[ids.body], in_slot, atol=1e-6)  # safe in its slot
    # The cutter in hand, its slot 8 mm off: its stow is refused too, and it stays on the flange.
    sim.reset(q_at_slot("cutter"))
    with pytest.raises(CaptureRefused, match="stow of the cutter refused"):
        sim.tools.stow()
    step(sim, 0.5)
    assert sim.tools.in_hand == "cutter" and mount_error(sim, "cutter", scene.wrist_site)[0] < 1e-4
    assert CAPTURE_TOL_M == 0.005 and CAPTURE_TOL_DEG == 2.0  # the envelope the docs state


@pytest.mark.unit
def test_the_misalign_flag_reaches_the_config_and_bad_values_are_one_line_naming_the_flag(capsys):
    from sim_server.cli import build_parser, config_from_args, main

    assert config_from_args(build_parser().parse_args([])).tool_misalign is None
    config = config_from_args(build_parser().parse_args(["--tool-misalign", "3,1.5,7"]))
    assert config.tool_misalign == ToolMisalign(0.003, math.radians(1.5), 7)
    for bad, says in (
        ("3", "--tool-misalign: expected MM,DEG[,SEED], got '3'"),
        ("3,x", "--tool-misalign: expected numbers MM,DEG[,SEED], got '3,x'"),
        ("-1,0", "--tool-misalign: MM must be within 0..50, got -1"),
        ("60,0", "--tool-misalign: MM must be within 0..50, got 60"),
        ("1,nan", "--tool-misalign: DEG must be within 0..20, got nan"),
        ("1,25", "--tool-misalign: DEG must be within 0..20, got 25"),
        ("1,1,-2", "--tool-misalign: SEED must be within 0..4294967295, got -2"),
    ):
        assert main([f"--tool-misalign={bad}"]) == 2
        assert capsys.readouterr().err.strip().splitlines() == [f"era-sim: {says}"]


@pytest.mark.unit
def test_the_tool_state_is_a_wire_message_the_recorder_records_with_its_schema():
    from recorder.channels import ChannelLayout

    state = ToolState(
        in_hand=None,
        slots={"slot1": "cutter", "slot2": "gripper", "slot3": "inspector"},
        misalignment=ToolMisalignment(tool="gripper", action="capture", position_m=0.008, angle_deg=0.1, within=False),
    )
    assert read_sample("tool", encode(state)) == state
    with pytest.raises(BadSample, match=r"'slots.slot1' must be a tool name or null"):
        read_sample("tool", b'{"seq": 0, "stamp": 0, "in_hand": null, "slots": {"slot1": 5}, "misalignment": null}')
    channel = ChannelLayout("era").telemetry("tool")
    assert channel.topic == "era/tm/tool" and json.loads(channel.schema_data)["title"] == "P/tm/tool"


@pytest.mark.unit
def test_the_planner_refuses_an_unknown_tool_the_one_in_hand_and_a_slot_out_of_reach(scene):
    args = (DEFAULT_VELOCITY_LIMIT_RADPS, DEFAULT_ACCEL_LIMIT_RADPS2)
    with pytest.raises(ToolChangeInfeasible, match=r"^unknown tool 'hammer'; valid: cutter, gripper, inspector$"):
        plan_tool_change(scene, "hammer", "cutter", np.zeros(6), *args)
    with pytest.raises(ToolChangeInfeasible, match=r"^the cutter is in hand already$"):
        plan_tool_change(scene, "cutter", "cutter", np.zeros(6), *args)
    far = ToolBox(
        TOOL_BOX.center_m, TOOL_BOX.half_extent_m, {s: (7.0, 0.0, 0.2) for s in TOOL_BOX.slot_positions_m}, 0.0
    )
    with pytest.raises(ToolChangeInfeasible, match=r"^the cutter's slot1 is unreachable: 'position' is out of reach"):
        plan_tool_change(scene, "gripper", "cutter", np.zeros(6), *args, box=far)


@pytest.mark.slow
def test_each_tool_s_tip_tracks_a_straight_line_as_the_cutter_s_does(scene):
    """Tracking per tool: with each tool in hand, a 0.088 m ``tool_pose`` line of its tip at 0.05 m/s."""
    deviations = {}
    for tool in TOOLS:
        _, start, goal, tips = tip_line(scene, tool.name, 0.05)
        assert np.allclose(start[:3, 3], forward_kinematics(Q_WORK, tool.length_m)[:3, 3], atol=1e-3)
        deviations[tool.name] = lateral_deviation_m(tips, start[:3, 3], goal)
        assert np.linalg.norm(tips[-1] - goal) < 0.5e-3
    print("line deviation per tool (mm):", {k: round(v * 1e3, 4) for k, v in deviations.items()})
    assert max(deviations.values()) < 0.5e-3
    assert deviations["gripper"] < 10 * max(deviations["cutter"], 5e-5)  # 0.8 kg against 19 g: about as good


# -- on the wire, a real sim server stepped faster than real time -----------------------------------


@pytest.mark.realtime
def test_a_change_and_back_then_the_cut_is_still_accurate_and_bad_commands_move_nothing(scene):
    with fast_server(scene) as (server, arm):
        info = arm.info()
        assert [t["name"] for t in info["tools"]] == ["cutter", "gripper", "inspector"]
        assert info["tool_in_hand"] == "cutter" and info["tools"][1]["capabilities"] == ["grasp"]
        assert arm.latest("tool")["slots"] == {"slot1": None, "slot2": "gripper", "slot3": "inspector"}
        target = arm.state()["target"]
        for tool, says in (
            ("hammer", "unknown tool 'hammer'; valid: cutter, gripper, inspector"),
            ("cutter", "the cutter is in hand already"),
        ):
            reply = answer(arm, arm.change_tool(tool))
            assert reply["code"] == "rejected" and says in reply["message"], reply
        assert arm.state()["target"] == target and server.task is None  # nothing moved, no task

        t0 = time.monotonic()
        reply = answer(arm, arm.change_tool("gripper"))
        assert reply["code"] == "accepted" and "stow the cutter, then take the gripper" in reply["message"]
        arm.wait_for(lambda c: c.latest("task")["task"] == "tool_change", timeout=10)
        for seq, says in (
            (arm.change_tool("inspector"), "a tool change is already running"),
            (arm.start_cut(*_line(scene)), "a tool change is already running"),
        ):
            reply = answer(arm, seq)
            assert reply["code"] == "rejected" and says in reply["message"], reply
        assert arm.latest("task")["state"] == "changing"  # the change runs on, untouched
        task = change_ends(arm)
        wall_s = time.monotonic() - t0
        assert task["state"] == "done" and task["phase"] == "done", task
        tool = wait_tool(arm, lambda t: t["in_hand"] == "gripper")
        assert tool["slots"] == {"slot1": "cutter", "slot2": None, "slot3": "inspector"}
        assert tool["misalignment"]["action"] == "capture" and tool["misalignment"]["within"]
        assert arm.info()["tool_in_hand"] == "gripper"
        # The tip telemetered is the gripper's: its length beyond the flange, by the D-H chain.
        state = arm.state()
        np.testing.assert_allclose(
            state["tool"]["position"], forward_kinematics(state["position"], 0.30)[:3, 3], atol=1e-3
        )
        reply = answer(arm, arm.start_cut(*_line(scene)))
        assert reply["code"] == "rejected" and "the cut needs the cutter; in hand: gripper" in reply["message"]
        start, end = _line(scene)  # nor does a procedure's cut: its check follows the tool in hand
        reply = answer(arm, arm.load_procedure("one cut", [{"kind": "cut", "start": start, "end": end}]))
        assert reply["code"] == "rejected" and "the cut needs the cutter; in hand: gripper" in reply["message"]
        print(
            f"change to the gripper: {task['duration_s']:.1f} s onboard ({task['planned_duration_s']:.1f} s "
            f"planned), {wall_s:.1f} s wall"
        )

        at_rest(arm)  # a change starts from rest; the last one's arm can still settle (a loaded machine)
        reply = answer(arm, arm.change_tool("cutter"))
        assert reply["code"] == "accepted", reply
        assert change_ends(arm, answered=reply)["state"] == "done"
        wait_tool(arm, lambda t: t["in_hand"] == "cutter" and all(t["slots"][s] for s in ("slot2", "slot3")))
        at_rest(arm)
        reply = answer(arm, arm.start_cut(*_line(scene)))
        assert reply["code"] == "accepted", reply
        arm.wait_for(lambda c: c.latest("task")["task"] == "cut" and c.latest("task")["state"] == "done", timeout=60)
        cut = arm.latest("task")
        deviation_mm = cut["deviation_max_m"] * 1e3
        print(f"cut after two changes: completion {cut['completion']:.3f}, deviation max {deviation_mm:.3f} mm")
        assert cut["completion"] >= 0.99 and cut["deviation_max_m"] <= 2e-3


def _line(scene) -> tuple[list[float], list[float]]:
    """A 0.3 m cut line across the blanket's centre (world, m)."""
    b = scene.blanket
    return b.from_plane([-0.15, 0.05, 0.0]).tolist(), b.from_plane([0.15, -0.05, 0.0]).tolist()


@pytest.mark.realtime
def test_an_abort_a_stop_and_a_reset_in_mid_change_leave_a_known_state(scene):
    with fast_server(scene) as (server, arm):
        # An abort while inserting the cutter: the flange backs out along the slot's axis and holds.
        assert answer(arm, arm.change_tool("inspector"))["code"] == "accepted"
        arm.wait_for(lambda c: (c.latest("task") or {}).get("phase") == "insert", timeout=CHANGE_TIMEOUT_S)
        assert answer(arm, arm.abort_cut())["code"] == "accepted"
        task = change_ends(arm)
        assert task["state"] == "aborted" and "holding" in task["message"], task
        at_rest(arm)
        flange = forward_kinematics(arm.state()["position"], 0.0)[:3, 3]
        pre = TOOL_BOX.world_T_slot("slot1")[:3, 3] + [0, 0, INSERT_DEPTH_M]
        np.testing.assert_allclose(flange, pre, atol=2e-3)  # backed out to the pre-insert height
        assert arm.latest("tool")["in_hand"] == "cutter"  # not released: still in hand

        # A stop with the flange empty (the cutter stowed, the inspector not yet taken): it brakes and
        # holds, every tool in its slot, and the ground is told.
        assert answer(arm, arm.change_tool("inspector"))["code"] == "accepted"
        wait_tool(arm, lambda t: t["in_hand"] is None, timeout=CHANGE_TIMEOUT_S)
        assert answer(arm, arm.stop())["code"] == "accepted"
        task = change_ends(arm)
        assert task["state"] == "aborted" and "cancelled by tc/stop" in task["message"], task
        at_rest(arm)
        tool = arm.latest("tool")
        assert tool["in_hand"] is None and all(tool["slots"].values()), tool
        reply = answer(arm, arm.start_cut(*_line(scene)))
        assert "the cut needs the cutter; in hand: none" in reply["message"]

        # A reset in mid-change, the inspector just taken from an empty flange: every tool back in its slot,
        # the cutter in hand, no task.
        assert answer(arm, arm.change_tool("inspector"))["code"] == "accepted"
        wait_tool(arm, lambda t: t["in_hand"] == "inspector", timeout=CHANGE_TIMEOUT_S)
        assert arm.latest("task")["state"] == "changing"
        count = len(arm.events())
        arm.reset()
        arm.wait_for_event("reset", after=count, timeout=10)
        tool = wait_tool(arm, lambda t: t["in_hand"] == "cutter")
        assert tool["slots"] == {"slot1": None, "slot2": "gripper", "slot3": "inspector"}
        assert tool["misalignment"] is None and server.task is None
        sim = server.sim
        for t in TOOLS:
            site = scene.wrist_site if t.name == "cutter" else scene.tools[t.name].slot_site
            assert mount_error(sim, t.name, site)[0] < 1e-4
