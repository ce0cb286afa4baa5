"""The console in real headless Chromium against a real ``era-teleop`` on loopback (small delays)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from console.cut_gizmo import FEASIBLE_RGB, INFEASIBLE_RGB, PENDING_RGB
from era_common.arms import ERA
from era_common.cameras import CAMERAS
from era_common.zenoh_session import ZenohOptions
from tests.browser import (
    PANES_DRAWN,
    chromium_page,
    click,
    click_until,
    require_chromium,
    show_tab,
    slider,
    until_it_takes,
    wait_enabled,
)
from tests.helpers import PLANNED_ANSWER_TIMEOUT_S, client_for, free_port

pytestmark = [pytest.mark.browser, pytest.mark.process, pytest.mark.realtime]

DELAY_S = 0.2
LINE_RGBS = [list(FEASIBLE_RGB), list(INFEASIBLE_RGB), list(PENDING_RGB)]  # the planned line's colours


@pytest.fixture(scope="module")
def launched():
    """``era-teleop`` as a user runs it, on free ports, 0.2 s + 0.2 s link, small cameras: started, not
    yet awaited (``teleop`` waits for it; ``page`` starts Chromium meanwhile)."""
    require_chromium()
    web_port, zenoh_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "era_teleop",
            "--port",
            str(web_port),
            "--listen",
            endpoint,
            "--up-delay",
            str(DELAY_S),
            "--down-delay",
            str(DELAY_S),
            "--camera-size",
            "320x240",
            "--camera-fps",
            "10",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=os.environ | {"PYTHONUNBUFFERED": "1"},
    )
    lines: list[str] = []
    threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
    try:
        yield proc, f"http://127.0.0.1:{web_port}", endpoint, lines
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


@pytest.fixture(scope="module")
def teleop(launched):
    """The ``era-teleop`` of ``launched`` once it says it is ready: (url, endpoint, output lines)."""
    proc, url, endpoint, lines = launched
    deadline = time.monotonic() + 60
    while not any("era-teleop ready" in line for line in lines):
        assert proc.poll() is None, "".join(lines)
        assert time.monotonic() < deadline, "era-teleop did not come up:\n" + "".join(lines)
        time.sleep(0.2)
    return url, endpoint, lines


@pytest.fixture(scope="module")
def page(launched, request):
    with chromium_page("about:blank") as page:  # Chromium starts while era-teleop does
        url, _endpoint, _lines = request.getfixturevalue("teleop")
        page.goto(url, wait_until="domcontentloaded", timeout=60_000)
        page.wait_for_selector("text=Telemetry live", timeout=60_000)
        yield page


def test_page_shows_six_joint_sliders_and_a_pane_per_camera(page, teleop):
    show_tab(page, "Joints")
    for i in range(1, 7):
        assert slider(page, f"joint{i}").count() == 1
    for camera in CAMERAS:
        assert page.get_by_text(camera.label, exact=False).count() >= 1
    # every pane draws decoded camera images of the advertised size
    page.wait_for_function(PANES_DRAWN, arg=[[c.name for c in CAMERAS if c.tool is None], 320, 240], timeout=60_000)
    # The inspector's pane, with the cutter in hand: where its camera is, and no picture.
    page.get_by_text("the inspection camera is on the inspector tool: not in hand").wait_for(timeout=30_000)
    page.screenshot(path=os.path.join(os.environ.get("ERA_SCREENSHOT_DIR", "/tmp"), "era_console.png"))


def test_moving_a_slider_sends_tc_joints_and_the_arm_follows(page, teleop):
    _url, endpoint, _lines = teleop
    seen: list[dict] = []
    options = ZenohOptions(mode="peer", connect=[endpoint])
    with options.open() as session, client_for(endpoint) as watcher:
        sub = session.declare_subscriber("era/tc/joints", lambda s: seen.append(json.loads(s.payload.to_bytes())))
        watcher.wait_for(lambda c: c.state() is not None, timeout=20)
        show_tab(page, "Joints")
        track = page.locator(f"[id='{page.locator('label', has_text='joint1').first.get_attribute('for')}']")
        track.scroll_into_view_if_needed()
        box = track.bounding_box()
        page.mouse.click(box["x"] + 0.7 * box["width"], box["y"] + box["height"] / 2)
        page.get_by_role("button", name="Apply joint targets").click()
        deadline = time.monotonic() + 20
        while not seen and time.monotonic() < deadline:
            time.sleep(0.05)
        sub.undeclare()
        assert seen, "no P/tc/joints command was sent"
        q_goal = seen[-1]["position"]
        assert 0.5 < q_goal[0] < 0.75  # about 70 % along the joint1 slider: +36° of -90..+90°
        watcher.wait_for(lambda c: abs(c.state()["position"][0] - q_goal[0]) < 2e-3, timeout=30)


def set_vector2(page, label: str, values) -> None:
    inputs = page.locator(".mantine-NumberInput-input")
    first = page.locator("label", has_text=label).first.get_attribute("for")
    ids = inputs.evaluate_all("(fields) => fields.map((f) => f.id)")  # one round trip to a busy page
    k = ids.index(first)
    for offset, value in enumerate(values):
        field = inputs.nth(k + offset)
        # A busy page can redraw the field from the server's value between the fill and the Enter:
        # type again until it holds the value (the page's own echo of what the console took).
        def type_value(field=field, value=value) -> None:
            field.fill(str(value))
            field.press("Enter")

        until_it_takes(
            type_value,
            lambda field=field, value=value: abs(float(field.input_value() or "nan") - float(value)) < 1e-9,
            f"{label}[{offset}] = {value}",
        )


def set_cut_line(page, start_uv, end_uv, length_text: str) -> None:
    """Type the cut line's ends (blanket u, v, m) into the Operate tab until the console's verdict names
    ``length_text`` ("0.300 m line"). The fields hold what was typed even when a loaded page's update never
    reached the console (a fresh-clone run beside a busy loop: no verdict in 60 s): the verdict is the sign
    the console took the line, typed again otherwise."""

    def set_line() -> None:
        set_vector2(page, "Start (u, v) m", start_uv)
        set_vector2(page, "End (u, v) m", end_uv)

    verdict = page.locator(f"text=/{length_text}|Infeasible/")
    until_it_takes(set_line, lambda: verdict.count() > 0, f"the console's verdict on the {length_text}", each_s=20)
    assert length_text in verdict.first.text_content(), verdict.first.text_content()


def test_setting_the_cut_handles_and_starting_the_cut_completes_it(page, teleop):
    _url, endpoint, _lines = teleop
    with client_for(endpoint) as watcher:
        watcher.wait_for(lambda c: c.state() is not None, timeout=20)
        show_tab(page, "Operate")
        set_cut_line(page, (-0.15, 0.05), (0.15, 0.05), "0.300 m line")  # this line's verdict, not the last one's
        button = page.get_by_role("button", name="Start autonomous cut")
        page.wait_for_function(
            "() => [...document.querySelectorAll('button')].some(b => b.textContent.includes('Start autonomous cut')"
            " && !b.disabled)",
            timeout=30_000,
        )
        button.click()
        watcher.wait_for(lambda c: (c.task() or {}).get("state") in ("approach", "cutting"), timeout=20)
        # While it runs, on a 1366x768 screen: Stop and both camera panes in view, the panes drawing
        # new frames although the moving arm keeps the 3D view busy.
        page.set_viewport_size({"width": 1366, "height": 768})
        try:
            in_view = [page.get_by_role("button", name="Stop (Esc)")]
            in_view += [page.locator(f"#era-cam-{c.name}") for c in CAMERAS]
            for element in in_view:
                box = element.bounding_box()
                assert box and box["x"] >= 0 and box["y"] >= 0, box
                assert box["x"] + box["width"] <= 1366 and box["y"] + box["height"] <= 768, box
            fixed = [c.name for c in CAMERAS if c.tool is None]  # the inspector's pane waits for its tool
            drawn = page.evaluate("names => names.map((n) => window.eraConsole.stats[n].drawn)", fixed)
            page.wait_for_function(
                "([names, before]) => names.every((n, i) => window.eraConsole.stats[n].drawn >= before[i] + 10)",
                arg=[fixed, drawn],
                timeout=30_000,
            )
            page.screenshot(path=os.path.join(os.environ.get("ERA_SCREENSHOT_DIR", "/tmp"), "era_console_cut.png"))
        finally:
            page.set_viewport_size({"width": 1500, "height": 950})
        watcher.wait_for(lambda c: (c.task() or {}).get("state") in ("done", "failed", "aborted"), timeout=180)
        task = watcher.task()
        assert task["state"] == "done", task
        assert task["completion"] >= 0.99
        assert task["deviation_max_m"] <= 2e-3
        page.wait_for_selector("text=line cut 100.0 %", timeout=10_000)
        # The same line again asks first: the click turns Start into a confirmation and sends nothing
        # (the label changes only on the branch that returns before sending).
        page.wait_for_selector("text=This line is cut already", timeout=20_000)
        button.click()
        page.get_by_role("button", name="Cut it again? Click to confirm").wait_for(timeout=20_000)
        page.wait_for_selector("text=click again within 5 s to cut it again", timeout=10_000)
        assert watcher.task()["state"] == "done"


def test_the_planned_line_is_drawn_over_the_camera_frames_with_their_own_pose(page, teleop):
    """After the cut above the arm holds over the blanket: the planned line, projected with each
    frame's camera pose (attachment position, wxyz, fovy_deg), lies over the tool camera's image
    where an independent projection (MuJoCo's quaternion, a pinhole) puts it; the toggle hides it."""
    import mujoco

    from era_common.model import Blanket

    _url, endpoint, _lines = teleop
    with client_for(endpoint) as watcher:
        watcher.wait_for(lambda c: c.latest_frame("tool") is not None, timeout=20)
        blanket = Blanket.from_json(watcher.info()["blanket"])
        watcher.wait_for(lambda c: c.blanket() is not None and c.blanket()["cuts"], timeout=20)
        cut = np.array(watcher.blanket()["cuts"][-1])  # the cut just made: along the planned line
        meta = watcher.latest_frame("tool").meta
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, np.array(meta["wxyz"], dtype=float))
        f = meta["height"] / 2 / np.tan(np.radians(meta["fovy_deg"]) / 2)
        for s in np.linspace(0.1, 0.9, 9):  # a point of the line (on the blanket's face) in the image
            point = cut[0] + s * (cut[-1] - cut[0]) + blanket.normal * blanket.thickness / 2
            c = rot.reshape(3, 3).T @ (point - np.array(meta["position"]))
            x, y = meta["width"] / 2 + f * c[0] / -c[2], meta["height"] / 2 - f * c[1] / -c[2]
            if c[2] < 0 and 4 <= x < meta["width"] - 4 and 4 <= y < meta["height"] - 4:
                break
        else:
            pytest.fail(f"the line is not in the tool camera's view: {meta}")
        where = {"name": "tool", "x": int(x), "y": int(y), "point": point.tolist()}
        probe = f"() => window.eraConsole.ask('probe', {json.dumps(where)})"
        seen = page.evaluate(probe)
        np.testing.assert_allclose(seen["projected"], [x, y], atol=0.5)  # the page's projection, same point
        # The line is there, in its feasibility colour (planned again from where the arm is now).
        assert min(np.abs(np.subtract(seen["rgba"][:3], rgb)).max() for rgb in LINE_RGBS) < 70, seen
        button = page.locator("[data-camera=tool] button.era-overlay")
        button.click(force=True)
        try:
            page.wait_for_function(
                f"async () => {{ const v = await ({probe})(); return {json.dumps(LINE_RGBS)}.every("
                "(c) => c.some((x, i) => Math.abs(v.rgba[i] - x) > 70)); }",
                timeout=10_000,
            )
        finally:
            button.click(force=True)


def test_stop_holds_the_arm(page, teleop):
    _url, endpoint, _lines = teleop
    with client_for(endpoint) as watcher:
        watcher.wait_for(lambda c: c.state() is not None, timeout=20)
        show_tab(page, "Link")  # before the move: a busy page can take seconds to switch
        goal = [-1.5, 0.3, 0.3, 0.3, 0.0, 0.0]  # a 7.5 s move at joint 1's 0.2 rad/s
        watcher.move_joints(goal)
        watcher.wait_for(lambda c: np.abs(c.state()["velocity"]).max() > 0.02, timeout=20)
        count = watcher.event_count
        page.locator("body").press("Escape")  # the Link tab open: Esc stops from any tab
        event = watcher.wait_for_event(("accepted", "rejected"), timeout=10, after=count)
        assert event["ref"]["key"] == "era/tc/stop" and event["code"] == "accepted", event
        assert event["ref"]["operator"] != watcher.operator and "sent by" in event["message"], event

        def on_hold(c) -> bool:
            state = c.state()
            return np.abs(np.subtract(state["position"], state["target"])).max() < 2e-4

        # The brake ends in a hold setpoint short of the goal; the arm settles on it and stays.
        watcher.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-4 and on_hold(c), timeout=20)
        hold = np.array(watcher.state()["target"])
        assert np.abs(hold - goal).max() > 0.05  # it stopped short
        time.sleep(1.5)
        np.testing.assert_allclose(watcher.state()["target"], hold)
        np.testing.assert_allclose(watcher.state()["position"], hold, atol=2e-4)


def test_the_operator_who_took_command_stops_starts_and_aborts_with_the_buttons(page, teleop):
    """After "Take command" the console's buttons act for its operator; others are refused meanwhile."""
    _url, endpoint, _lines = teleop
    with client_for(endpoint) as other:
        other.wait_for(lambda c: c.state() is not None, timeout=20)
        # From home: the stop test before leaves the arm where its brake held it, and the line is planned from there.
        other.move_joints(list(ERA.home_rad))
        other.wait_for(lambda c: np.abs(np.subtract(c.state()["position"], ERA.home_rad)).max() < 1e-3, timeout=60)
        show_tab(page, "Authority")
        click_until(page, "Take command", lambda: other.authority()["holder"] is not None)
        console_operator = other.authority()["holder"]
        page.wait_for_selector("text=You hold command authority", timeout=20_000)
        page.wait_for_selector("#era-banner >> text=Command: you", timeout=20_000)
        show_tab(page, "Operate")
        # A line of its own (0.25 m): the one cut to 100 % before would ask to be confirmed first.
        set_cut_line(page, (-0.1, -0.05), (0.15, -0.05), "0.250 m line")
        try:
            refused = other.wait_for_event(("accepted", "rejected"), ref_seq=other.move_joints([0.0] * 6))
            assert refused["code"] == "rejected" and f"held by '{console_operator}'" in refused["message"]

            def press(name: str, key: str, state: tuple[str, ...], each_s: float = 10.0) -> dict:
                count = other.event_count

                def answered() -> list[dict]:
                    news = other.events(last=other.event_count - count) if other.event_count > count else []
                    return [e for e in news if (e.get("ref") or {}).get("key") == f"era/tc/{key}"]

                # Clicked again only while no answer came: a dropped click, never a second command (a cut's
                # start is answered after its plan: ``each_s`` waits for that, or a second click is refused first).
                answer = until_it_takes(lambda: click(page, name), answered, f"an answer to {name!r}", each_s=each_s)[0]
                assert answer["ref"]["key"] == f"era/tc/{key}", answer
                assert answer["code"] == "accepted", answer["message"]
                assert answer["ref"]["operator"] == console_operator
                other.wait_for(lambda c: (c.task() or {}).get("state") in state, timeout=60)
                return answer

            wait_enabled(page, "Start autonomous cut")
            press("Start autonomous cut", "cut", ("approach", "cutting"), PLANNED_ANSWER_TIMEOUT_S)
            press("Abort cut", "cut", ("aborted",))
            other.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-3, timeout=60)
            wait_enabled(page, "Start autonomous cut")
            press("Start autonomous cut", "cut", ("approach", "cutting"), PLANNED_ANSWER_TIMEOUT_S)
            other.wait_for(lambda c: np.abs(c.state()["velocity"]).max() > 0.01, timeout=20)
            stopped = press("Stop (Esc)", "stop", ("aborted",))
            assert "cancelled by tc/stop" in other.task()["message"], (stopped, other.task())
            other.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-4, timeout=20)
        finally:
            show_tab(page, "Authority")
            click_until(page, "Release command", lambda: other.authority()["holder"] is None)


def choose(page, select_id: str, option: str) -> None:
    """Pick ``option`` in the Mantine select (a viser dropdown) whose input has ``select_id``."""
    page.locator(f"[id='{select_id}']").click(force=True)
    page.get_by_role("option", name=option, exact=True).click(force=True)


def test_angles_show_in_degrees_and_the_units_toggle_changes_them(page, teleop):
    show_tab(page, "Joints")
    assert page.locator("label", has_text="joint1 (°)").count() == 1
    thumb = slider(page, "joint1 (°)")
    assert (thumb.get_attribute("aria-valuemin"), thumb.get_attribute("aria-valuemax")) == ("-90", "90")
    page.wait_for_selector("text=telemetered (°)", timeout=10_000)
    units = page.locator("label", has_text="Angles").first.get_attribute("for")
    choose(page, units, "radians")
    page.wait_for_selector("label:has-text('joint1 (rad)')", timeout=10_000)
    page.wait_for_selector("text=telemetered (rad)", timeout=10_000)
    assert slider(page, "joint1 (rad)").get_attribute("aria-valuemax") == "1.570796"
    choose(page, units, "degrees")
    page.wait_for_selector("label:has-text('joint1 (°)')", timeout=10_000)


#: Installed on the document in the bubble phase, where viser's camera controls listen.
RECORD_DOCUMENT_KEYS = (
    "() => { window.keysSeen = []; document.addEventListener('keydown', (e) => keysSeen.push(e.key)); }"
)


def test_arrow_keys_on_a_slider_move_it_by_a_tenth_of_a_degree_and_not_the_3d_view(page, teleop):
    show_tab(page, "Joints")
    page.evaluate(RECORD_DOCUMENT_KEYS)
    thumb = slider(page, "joint6 (°)")
    before = float(thumb.get_attribute("aria-valuenow"))
    thumb.focus()
    for _ in range(3):
        thumb.press("ArrowRight")
    page.wait_for_function(
        "([el, v]) => Math.abs(parseFloat(el.getAttribute('aria-valuenow')) - v) < 1e-6",
        arg=[thumb.element_handle(), round(before + 0.3, 1)],
        timeout=10_000,
    )
    assert page.evaluate("() => keysSeen") == []  # the view's keyboard controls never saw them
    page.evaluate("() => document.activeElement.blur()")
    page.keyboard.press("ArrowRight")  # elsewhere the arrows are the 3D view's, as in viser
    assert page.evaluate("() => keysSeen") == ["ArrowRight"]
    page.get_by_role("button", name="Ghost to telemetry").click(force=True)


def test_the_floating_stop_stays_in_view_and_stops_when_the_panel_is_scrolled(page, teleop):
    _url, endpoint, _lines = teleop
    page.set_viewport_size({"width": 1366, "height": 768})
    try:
        show_tab(page, "Joints")
        page.get_by_text("Show workspace").scroll_into_view_if_needed()  # the panel scrolled down
        stop = page.locator("#era-stop")
        box = stop.bounding_box()
        assert box and box["y"] >= 0 and box["y"] + box["height"] <= 768, box
        with client_for(endpoint) as watcher:
            watcher.wait_for(lambda c: c.state() is not None, timeout=20)
            count = watcher.event_count
            stop.click(force=True)
            event = watcher.wait_for_event(("accepted", "rejected"), timeout=10, after=count)
            assert event["ref"]["key"] == "era/tc/stop" and event["code"] == "accepted", event
    finally:
        page.set_viewport_size({"width": 1500, "height": 950})
