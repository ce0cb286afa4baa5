"""The console and the tools (issue 24): the change plan's keyframes for the ghost, the ghost carrying a
previewed tool, the tool box's words; then a real sim and a real ConsoleApp in this process: Change tool
previewed on the ghost and sent, its progress shown, and once the gripper is in hand the cuts refused
with the reason and the Tool tab's jogs and handle at the gripper's tip. In Chromium: the panel mid-preview."""

from __future__ import annotations

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest
import viser

from console import text
from console.app import ConsoleApp
from console.scene import IN_HAND, ConsoleScene
from era_common.kinematics import (
    DEFAULT_ACCEL_LIMIT_RADPS2,
    DEFAULT_VELOCITY_LIMIT_RADPS,
    forward_kinematics,
)
from era_common.link_settings import LinkSettings
from era_common.rotations import rotation_angle
from era_common.tool_change import DWELL_S, plan_tool_change
from era_common.tools import TOOL_BOX, tool_spec
from tests.browser import chromium_page, click_until, require_chromium, show_tab, wait_enabled
from tests.helpers import PLANNED_ANSWER_TIMEOUT_S, client_for, eventually, running_server
from tests.test_fold import _steps as _fold_steps
from tests.tool_cases import Q_WORK
from tests.tool_wire import answer, fast_server

#: The sim runs faster than real time here: a change is about 32 s of sim time.
FAST = 8.0
#: Where the browser test leaves its screenshot, to look at.
SHOTS = os.environ.get("ERA_SCREENSHOT_DIR", "/tmp")


# -- pure pieces ---------------------------------------------------------------------------------


@pytest.mark.unit
def test_the_change_s_keyframes_run_its_legs_in_time_with_the_tool_each_phase_carries(scene):
    q0 = scene.home_qpos
    plan = plan_tool_change(scene, "gripper", "cutter", q0, DEFAULT_VELOCITY_LIMIT_RADPS, DEFAULT_ACCEL_LIMIT_RADPS2)
    frames = plan.keyframes()
    times = np.array([f[0] for f in frames])
    assert np.all(np.diff(times) >= 0) and times[0] == 0.0
    assert times[-1] == pytest.approx(plan.duration_s, abs=1e-9)
    np.testing.assert_allclose(frames[-1][2], q0, atol=1e-9)  # back where it started
    phases = [f[1] for f in frames]
    order = [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    legs = ["approach", "insert", "release", "retract", "approach", "insert", "capture", "retract", "return"]
    assert order == ["start", *legs]
    # The cutter is carried until it is released, nothing until the capture, the gripper after it.
    tools = [f[3] for f in frames]
    release, capture = phases.index("release"), phases.index("capture")
    assert set(tools[:release]) == {"cutter"} and set(tools[release:capture]) == {None}
    assert set(tools[capture:]) == {"gripper"}
    assert times[capture] - times[capture - 1] == pytest.approx(DWELL_S)  # the dwell, the arm still
    np.testing.assert_array_equal(frames[capture][2], frames[capture - 1][2])
    # The insertion ends with the flange on the slot's frame.
    world_T_flange = forward_kinematics(frames[capture - 1][2], tool_length_m=0.0)
    np.testing.assert_allclose(world_T_flange[:3, 3], TOOL_BOX.slot_positions_m["slot2"], atol=1e-4)


@pytest.mark.unit
def test_a_preview_puts_its_tool_on_the_ghost_only_and_in_hand_gives_the_arm_s_back(scene):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        s = ConsoleScene(server, scene)
        assert s.ghost_tool == "cutter" and s.ghost_handles["cutter"].visible
        s.set_ghost_tool("gripper")
        assert s.ghost_tool == "gripper" and s.tool_in_hand == "cutter"
        assert s.ghost_handles["gripper"].visible and not s.ghost_handles["cutter"].visible
        s.set_ghost_tool(None)  # between a stow and a capture: an empty flange
        assert not any(s.ghost_handles[t].visible for t in ("cutter", "gripper", "inspector"))
        s.set_ghost_tool(IN_HAND)
        s.set_tool_in_hand("inspector")
        assert s.ghost_tool == "inspector" and s.ghost_handles["inspector"].visible
    finally:
        server.stop()


@pytest.mark.unit
def test_the_tool_box_reads_what_is_in_hand_and_in_each_slot():
    tools = [
        {"name": "cutter", "label": "MLI cutter", "slot": "slot1", "capabilities": ("cut",)},
        {"name": "gripper", "label": "blanket tool", "slot": "slot2", "capabilities": ("grasp",)},
    ]
    body = {
        "in_hand": "gripper",
        "slots": {"slot1": "cutter", "slot2": None},
        "misalignment": {
            "tool": "gripper",
            "action": "capture",
            "position_m": 0.0012,
            "angle_deg": 0.31,
            "within": True,
        },
    }
    words = text.tool_box_html(body, tools)
    assert "In hand: <b>blanket tool</b> (gripper) · grasp" in words
    assert "empty: the gripper is in hand" in words and "<b>MLI cutter</b> (cutter) · cut" in words
    assert "Last capture of the gripper: 1.2 mm, 0.31°, inside the envelope" in words
    assert "No tool telemetry yet" in text.tool_box_html(None, tools)
    hostile = text.tool_box_html({"in_hand": "<b>x</b>", "slots": {"<i>": "<s>"}}, tools)
    assert "<b>x</b>" not in hostile and "&lt;i&gt;" in hostile


# -- on a real sim -------------------------------------------------------------------------------


@pytest.mark.realtime
def test_a_change_previewed_then_sent_from_the_panel_leaves_the_gripper_and_the_cuts_refused(scene):
    with (
        running_server(LinkSettings(0.05, 0.05), scene=scene, cameras=False, speed=FAST) as (_server, ep),
        client_for(ep) as client,
        client_for(ep) as other,
    ):
        app = ConsoleApp(client, port=0, scene_model=scene)
        try:
            tools = app.tools
            eventually(lambda: app.ctx.telemetry_live and client.latest("tool") is not None, 30, "telemetry")
            # Another operator's command: Change tool says who holds it, until it is released.
            assert other.claim_authority()["granted"]
            held = f"{other.operator} holds command: claim it in the Authority tab"
            eventually(lambda: tools.change_block() == held, 10, "Change tool blocked by the other's authority")
            other.release_authority()
            eventually(lambda: tools.change_block() is None, 10, "Change tool free again")
            tools.choose("cutter")
            eventually(lambda: tools.change_block() == "the cutter is in hand already", 5, "the cutter refused")
            eventually(
                lambda: tools.change_button.disabled and "in hand already" in tools.change_note.content, 5, "shown"
            )
            tools.choose("gripper")
            eventually(lambda: not tools.change_button.disabled, 5, "Change tool enabled")
            # The preview: the ghost's flange empties after the release and carries the gripper after the capture.
            seen = set()
            tools.preview()
            eventually(lambda: app.ctx.previewing, 20, "the preview playing")
            eventually(lambda: seen.add(app.scene.ghost_tool) or {"cutter", None, "gripper"} <= seen, 30, "each tool")
            eventually(lambda: not app.ctx.previewing, 30, "the preview over")
            assert app.scene.ghost_tool == "cutter" and "stow the cutter (slot1), then take the gripper" in tools._note
            assert client.task() is None or client.task().get("task") != "tool_change"  # nothing was sent
            assert tools.change() is not None
            eventually(
                lambda: (client.task() or {}).get("task") == "tool_change",
                PLANNED_ANSWER_TIMEOUT_S,
                "the change running (answered, and run, once planned)",
            )
            eventually(lambda: "a tool change is running" in (tools.change_block() or ""), 5, "Change tool blocked")
            eventually(lambda: "Tool change:" in tools.progress_status.content, 5, "its progress shown")
            assert app.operate.start_block().startswith("a tool change is running")
            eventually(lambda: (client.latest("tool") or {}).get("in_hand") == "gripper", 60, "the gripper in hand")
            eventually(lambda: client.task()["state"] == "done", 30, "the change done")
            eventually(lambda: app.ctx.tool_in_hand == "gripper", 5, "the console knows")
            refusal = "the cut needs the cutter; in hand: gripper"
            assert app.operate.start_block() == refusal
            assert app.procedure.cut_block() == refusal and not app.procedure.add_cut()
            eventually(lambda: refusal in app.procedure.cut_note.content, 5, "the Procedure tab says why")
            # A tool change step brings the cutter back: a cut may follow it.
            app.procedure.change_to.value = "cutter"
            app.procedure.add_tool_change()
            assert app.procedure.cut_block() is None
            # The Tool tab works at the gripper's tip: its handle there, its jogs move that tip.
            L = tool_spec("gripper").length_m
            assert app.ctx.tool_length_m == L
            app.joints.pose_ghost(client.state()["position"])
            eventually(
                lambda: (
                    np.linalg.norm(np.subtract(app.tool.handle.position, client.state()["tool"]["position"])) < 1e-3
                ),
                5,
                "the handle on the gripper's tip, as telemetered",
            )
            app.joints.pose_ghost(Q_WORK)  # away from home's singularity
            before = forward_kinematics(app.ctx.ghost_q, L)
            app.tool.frame.value = "world"
            assert app.tool.jog("+rx").reached  # a turn about the tip: the gripper's tip stays where it was
            after = forward_kinematics(app.ctx.ghost_q, L)
            np.testing.assert_allclose(after[:3, 3], before[:3, 3], atol=1e-6)
            assert rotation_angle(after[:3, :3], before[:3, :3]) == pytest.approx(np.radians(1.0), abs=1e-6)
            np.testing.assert_allclose(app.tool.handle.position, after[:3, 3], atol=1e-6)
        finally:
            app.close()


@pytest.mark.realtime
def test_the_standard_flap_is_the_whole_procedure_checked_on_the_ground_and_accepted_onboard(scene):
    """Standard flap from the Operate line (the flap's free edge): three cuts, the gripper, the fold to
    120° and the change back; the ground's check (cuts, changes and the fold of the flap the cuts will
    free) passes, and the arm's own check of the load agrees."""
    with fast_server(scene) as (_server, client):
        app = ConsoleApp(client, port=0, scene_model=scene)
        try:
            eventually(lambda: app.ctx.telemetry_live and app.ctx.tool_in_hand == "cutter", 30, "telemetry")
            for name, uv in zip(("start", "end"), ((-0.15, 0.075), (0.15, 0.075)), strict=True):
                app.operate.gizmo.set_uv(name, uv)
            app.operate.gizmo.request_check()
            eventually(lambda: app.ctx.cut_line is not None and app.ctx.cut_line[3], 60, "the line checked")
            assert app.procedure.add_flap()
            steps = app.procedure.steps
            assert [s["kind"] for s in steps] == ["cut", "cut", "cut", "tool_change", "fold", "tool_change"], steps
            assert [s.get("tool") for s in steps[3::2]] == ["gripper", "cutter"]
            np.testing.assert_allclose(sorted(steps[4]["edge"]), [[-0.15, 0.075], [0.15, 0.075]], atol=1e-4)
            after = len(client.events())
            app.procedure.upload()  # sent only if the ground's check passes: "Not sent: ..." otherwise
            eventually(lambda: app.procedure._check_note.startswith(("Checked", "Not sent")), 120, "the ground check")
            assert app.procedure._check_note.startswith("Checked on the ground: 6 steps"), app.procedure._check_note
            eventually(lambda: (client.procedure() or {}).get("state") == "loaded", 120, "the onboard check")
            loaded = [e for e in client.events()[after:] if e["code"] == "accepted" and "tc/procedure" in e["message"]]
            assert loaded and "6 steps" in loaded[-1]["message"], loaded
        finally:
            app.close()


# -- in Chromium ---------------------------------------------------------------------------------


@pytest.mark.browser
@pytest.mark.realtime
def test_the_page_changes_the_tool_after_three_cuts_then_lists_the_flap_draws_it_turning_and_folds_it(scene):
    """One page on a fast sim. A client runs the standard flap's three cuts while the page loads; then
    from the page: the change to the gripper previewed on the ghost (nothing sent), sent, its progress
    shown to the end; the flap listed, Fold sent, the flap's node turning about its hinge, Abort fold."""
    require_chromium()
    cuts = _fold_steps(scene)[:3]  # the change and the fold from the page
    with fast_server(scene) as (_server, client):
        app = ConsoleApp(client, port=0, scene_model=scene)
        try:
            eventually(lambda: app.ctx.telemetry_live and app.ctx.tool_in_hand == "cutter", 30, "telemetry")
            assert answer(client, client.load_procedure("cuts", cuts), timeout=60)["code"] == "accepted"
            assert answer(client, client.start_procedure())["code"] == "accepted"
            tools = app.tools
            tools.choose("cutter")
            with chromium_page(app.url, 1366, 768) as page:
                show_tab(page, "Tool")
                page.wait_for_selector("text=empty: the cutter is in hand", timeout=30_000)
                client.wait_for(lambda c: (c.procedure() or {}).get("state") in ("done", "held", "failed"), 120)
                assert client.procedure()["state"] == "done" and len(client.flaps()) == 1, client.procedure()
                # (while the cuts ran, Change tool said so: the procedure's block comes first)
                page.wait_for_selector("text=the cutter is in hand already", timeout=30_000)
                tools.choose("gripper")
                wait_enabled(page, "Change tool")
                click_until(page, "Preview change on the ghost", lambda: app.ctx.previewing)
                page.wait_for_selector("text=stow the cutter (slot1), then take the gripper (slot2)", timeout=30_000)
                # (the player's phase line, "Preview: take the gripper · …", lasts a few seconds: a page at
                # 1-3 frames/s may never show it; the ghost's tool is checked instead)
                eventually(lambda: app.scene.ghost_tool == "gripper", 60, "the ghost carries the gripper")
                page.screenshot(path=str(Path(SHOTS) / "era_console_tool_change.png"))
                assert (client.task() or {}).get("task") != "tool_change"  # a preview sends nothing
                click_until(page, "Change tool", lambda: (client.task() or {}).get("task") == "tool_change")
                eventually(lambda: tools.progress.visible or app.ctx.tool_in_hand == "gripper", 30, "progress shown")
                eventually(lambda: app.ctx.tool_in_hand == "gripper", 60, "the gripper in hand")
                page.wait_for_selector("text=Tool change: done >> visible=true", timeout=30_000)

                flap = app.scene.flap_handles["/flaps/flap0"]
                flat_wxyz = np.array(flap.wxyz)
                page.wait_for_selector("text=flap 0: 0.30 × 0.15 m, at 0° >> visible=true", timeout=30_000)
                wait_enabled(page, "Fold")
                click_until(page, "Fold", lambda: (client.task() or {}).get("task") == "fold")
                page.wait_for_selector("text=a fold is running >> visible=true", timeout=30_000)
                eventually(lambda: client.flaps()[0]["angle_deg"] > 15.0, 60, "the flap turning")
                eventually(lambda: rotation_angle(_wxyz_matrix(flap.wxyz), _wxyz_matrix(flat_wxyz)) > 0.2, 10, "drawn")
                page.screenshot(path=str(Path(SHOTS) / "era_console_fold.png"))
                click_until(page, "Abort fold", lambda: client.task()["state"] == "aborted")
        finally:
            app.close()


def _wxyz_matrix(wxyz) -> np.ndarray:
    out = np.empty(9)
    mujoco.mju_quat2Mat(out, np.asarray(wxyz, float))
    return out.reshape(3, 3)
