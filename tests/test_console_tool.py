"""The Tool tab against a real sim: jogs, the fixture and the handle move the ghost; a send moves the arm.

A real sim server and a real ConsoleApp in this process (so the test reads the ghost and the viser
camera a browser reports); the keys in real headless Chromium.
"""

from __future__ import annotations

import json
import time
from urllib.error import HTTPError
from urllib.request import urlopen

import numpy as np
import pytest

from console.app import ConsoleApp
from console.panels.tool import JOG_PATH, STEP_LABELS
from era_common.cut.planning import blade_rotation
from era_common.kinematics import forward_kinematics, inverse_kinematics
from era_common.link_settings import LinkSettings
from era_common.rotations import rotation_angle, wxyz_to_matrix
from tests.browser import chromium_page, require_chromium, show_tab, until_it_takes
from tests.helpers import PLANNED_ANSWER_TIMEOUT_S, client_for, eventually, running_server

pytestmark = [pytest.mark.realtime]

DELAY_S = 0.1


@pytest.fixture(scope="module")
def console():
    """(app, console client, another operator's client) on a real sim, 0.1 s + 0.1 s link."""
    with (
        running_server(LinkSettings(DELAY_S, DELAY_S), cameras=False) as (_server, ep),
        client_for(ep) as console_client,
        client_for(ep) as other,
    ):
        app = ConsoleApp(console_client, port=0)
        try:
            eventually(lambda: console_client.state() is not None and app.ctx.telemetry_live, 30, "telemetry")
            yield app, console_client, other
        finally:
            app.close()


#: The blade's roll about the blanket's normal in these tests: 60 degrees leaves every joint 7 degrees
#: or more from its limits over the blanket's centre (at 0 joint 1 is on its limit).
ROLL_RAD = np.radians(60.0)


def above_blanket(app, height_m: float) -> np.ndarray:
    b = app.scene_model.blanket
    T = np.eye(4)
    T[:3, :3] = blade_rotation(b, ROLL_RAD)
    T[:3, 3] = b.center + (b.thickness / 2 + height_m) * b.normal
    return inverse_kinematics(T, app.scene_model.home_qpos)


def ghost_tip(app) -> np.ndarray:
    return forward_kinematics(app.ctx.ghost_q)


def test_jogs_move_the_ghost_in_the_blanket_frame_and_a_joint_send_takes_the_arm_there(console):
    app, client, _other = console
    tool = app.tool
    app.joints.pose_ghost(above_blanket(app, 0.08))
    start = ghost_tip(app)
    tool.frame.value = "blanket"
    tool.step.value = STEP_LABELS[2]  # 10 mm, 5 degrees
    for _ in range(3):
        assert tool.jog("+x").reached  # +u
    tool.jog("-y")  # -v
    moved = ghost_tip(app)
    b = app.scene_model.blanket
    np.testing.assert_allclose(b.to_plane(moved[:3, 3]) - b.to_plane(start[:3, 3]), [0.03, -0.01, 0.0], atol=1e-6)
    assert rotation_angle(moved[:3, :3], start[:3, :3]) < 1e-6
    assert "Ghost: reached" in tool.reach_note.content
    # The sliders show the joints the ghost shows, exactly, and the arm's target does not pull them back.
    np.testing.assert_allclose(app.joints.slider_targets_rad, app.ctx.ghost_q, atol=1e-6)
    np.testing.assert_allclose(app.scene.ghost_q, app.ctx.ghost_q)
    time.sleep(2 * DELAY_S + 1.5)
    np.testing.assert_allclose(forward_kinematics(app.ctx.ghost_q), moved, atol=1e-9)

    count = client.event_count
    seq = tool.send_joint_move()
    assert seq is not None
    answer = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=10, after=count)
    assert answer["code"] == "accepted" and answer["ref"]["key"] == "era/tc/joints", answer

    def arm_on_ghost() -> bool:
        tip = client.state()["tool"]
        off_m = np.linalg.norm(np.asarray(tip["position"]) - moved[:3, 3])
        return off_m < 1e-3 and rotation_angle(wxyz_to_matrix(tip["wxyz"]), moved[:3, :3]) < np.radians(1.0)

    eventually(arm_on_ghost, 60, "the arm's blade tip on the ghost's, within 1 mm and 1 degree")


def test_the_fixture_holds_jogs_and_drags_on_the_blanket_and_a_drag_past_reach_stops_the_ghost(console):
    app, _client, _other = console
    tool, b = app.tool, app.scene_model.blanket
    app.joints.pose_ghost(above_blanket(app, 0.03))
    tool.frame.value = "tool camera"
    tool.step.value = STEP_LABELS[1]
    tool.depth_mm.value = 3.0
    tool.fixture.value = True  # snaps the ghost onto the fixture: 3 mm deep, blade square
    T = ghost_tip(app)
    assert b.to_plane(T[:3, 3])[2] == pytest.approx(0.0, abs=1e-6)
    assert "Ghost: reached" in tool.reach_note.content
    for name in ("-z", "+ry", "+x"):  # into the picture, a tilt, a move sideways
        tool.jog(name)
        T = ghost_tip(app)
        assert b.to_plane(T[:3, 3])[2] == pytest.approx(0.0, abs=1e-6), name
        assert float(T[:3, 0] @ b.normal) == pytest.approx(1.0, abs=1e-9), name  # the blade square to it
        if name != "+x":  # what the fixture took out of the jog is said
            assert "fixture held it" in tool.reach_note.content, name

    # A drag of the handle (what viser's callbacks do as a browser drags it): 4 cm along v.
    tool.fixture.value = False
    start = ghost_tip(app)
    tool.frame.value = "world"
    tool.drag_handle_to(start[:3, 3] + 0.04 * b.v)
    np.testing.assert_allclose(ghost_tip(app)[:3, 3], start[:3, 3] + 0.04 * b.v, atol=1e-6)
    # Past the reach: the ghost stops at the last reachable pose and says so; the handle goes back to it.
    before = ghost_tip(app)
    tool.drag_handle_to((8.0, 0.0, 0.0))
    stopped = ghost_tip(app)
    assert np.linalg.norm(stopped[:3, 3] - before[:3, 3]) > 0.05
    assert "Ghost stopped" in tool.reach_note.content and "mm" in tool.reach_note.content
    np.testing.assert_allclose(np.asarray(tool.handle.position), stopped[:3, 3], atol=1e-9)


def test_the_jog_route_names_what_is_wrong(console):
    app, _client, _other = console
    for query, status in (("", 400), ("?client=x", 400), ("?client=987654", 404)):
        with pytest.raises(HTTPError) as err:
            urlopen(f"{app.url}{JOG_PATH}{query}", timeout=5)
        assert err.value.code == status
        assert "error" in json.loads(err.value.read())


@pytest.mark.browser
def test_the_jog_pad_keys_jog_the_ghost_and_never_reach_the_camera(console):
    require_chromium()
    app, _client, _other = console
    app.joints.pose_ghost(above_blanket(app, 0.1))
    with chromium_page(app.url, 1366, 768) as page:
        page.wait_for_selector("#era-tab", state="attached", timeout=60_000)
        client_id = int(page.evaluate("document.getElementById('era-tab').dataset.client"))
        viser_client = app.server.get_clients()[client_id]
        show_tab(page, "Tool")
        app.tool.frame.value = "tool camera"
        app.tool.step.value = STEP_LABELS[1]

        def camera() -> np.ndarray:
            return np.asarray(viser_client.camera.position, dtype=float)

        # Off the pad, the arrow keys move viser's camera (the rule's other side).
        page.mouse.click(300, 300)
        before = camera()
        until_it_takes(lambda: hold(page, "ArrowUp"), lambda: np.abs(camera() - before).max() > 1e-3, "camera moved")
        # On the pad: each key is a jog of the ghost, and the camera stays.
        page.locator("#era-jogpad").click()
        eventually(lambda: page.evaluate("document.activeElement.id") == "era-jogpad", 10, "the pad focused")
        time.sleep(1.0)  # the camera's last update in
        before, q0 = camera(), app.ctx.ghost_q.copy()
        T0 = forward_kinematics(q0)
        hold(page, "ArrowLeft")
        eventually(lambda: (page.evaluate("window.eraJog") or {}).get("move") == "-x", 10, "the jog's answer")
        moved_m = np.linalg.norm(ghost_tip(app)[:3, 3] - T0[:3, 3])
        assert moved_m == pytest.approx(0.001, abs=1e-6)  # one key down: one jog (no auto-repeat here)
        page.keyboard.press("3")  # the largest step
        eventually(lambda: app.tool.step.value == STEP_LABELS[2], 10, "step 3 picked")
        page.keyboard.press("Shift+PageUp")  # a turn about +z of the picture
        eventually(lambda: (page.evaluate("window.eraJog") or {}).get("move") == "+rz", 10, "the turn's answer")
        time.sleep(1.0)
        np.testing.assert_allclose(camera(), before, atol=1e-6)


def hold(page, key: str, seconds: float = 0.6) -> None:
    page.keyboard.down(key)
    time.sleep(seconds)
    page.keyboard.up(key)


def test_a_straight_line_send_moves_the_tip_to_the_ghost_and_waits_for_rest(console):
    app, client, other = console
    tool = app.tool
    q_start = above_blanket(app, 0.06)
    app.joints.pose_ghost(q_start)
    app.tool.send_joint_move()
    eventually(lambda: tool.send_line.disabled, 10, "Send straight line disabled while the joint move is on its way")
    eventually(lambda: not tool.send_line.disabled, 60, "Send straight line enabled once the arm is at rest")
    assert np.abs(np.subtract(client.state()["target"], app.ctx.ghost_q)).max() < 1e-12
    tool.frame.value = "blanket"
    tool.step.value = STEP_LABELS[2]
    for name in ("+x", "+x", "-y", "+rz"):  # 20 mm along u, 10 mm along -v, 5 degrees about the normal
        assert tool.jog(name).reached
    goal = ghost_tip(app)
    # The slowest line (5 mm/s: over 4 s for the 22 mm), so the motion outlasts the checks below on a loaded machine.
    tool.line_speed_mm_s.value = 5.0
    # The button holds rest over a second of sim time, as the onboard check needs (a settling joint passes
    # through zero speed): offered now, the line is accepted.
    eventually(lambda: tool._line_block() is None, 30, "Send straight line offered: the arm still for a second")
    count = client.event_count
    seq = tool.send_line_move()
    # On its way, then moving: a second line would be rejected onboard, so the console does not offer one.
    assert "from rest" in (tool._line_block() or ""), "no block while the line is on its way"
    answer = client.wait_for_event(
        ("accepted", "rejected"), ref_seq=seq, timeout=PLANNED_ANSWER_TIMEOUT_S, after=count
    )
    assert answer["code"] == "accepted" and answer["ref"]["key"] == "era/tc/tool_pose", answer
    assert "line of" in answer["message"]
    eventually(
        lambda: tool.send_line.disabled and "from rest" in tool.line_note.content and tool.line_note.visible,
        10,
        "Send straight line disabled while the arm moves, with the reason shown",
    )

    def arm_on_goal() -> bool:
        tip = client.state()["tool"]
        return np.linalg.norm(np.subtract(tip["position"], goal[:3, 3])) < 1e-3 and rotation_angle(
            wxyz_to_matrix(tip["wxyz"]), goal[:3, :3]
        ) < np.radians(1.0)

    eventually(arm_on_goal, 60, "the blade tip on the ghost's after the line")
    # The other side of the rule: with another operator holding command, the console's sends are refused.
    assert other.request_authority("claim").granted
    try:
        eventually(lambda: not tool.send_line.disabled, 60, "at rest again")
        tool.jog("-x")
        for send in (tool.send_line_move, tool.send_joint_move):
            count = client.event_count
            seq = send()
            refused = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=10, after=count)
            assert refused["code"] == "rejected" and "authority" in refused["message"], refused
    finally:
        other.release_authority()
