"""The console with two arms (issue 26, the console), in real headless Chromium against a real sim server with
both arms (four times real time, no cameras, no delay) and a real console, Zenoh on loopback:

* the holder selected from the page's always-in-view Arm selector: a slider and Apply send
  ``P/arm/holder/tc/joints`` and the holder moves in its telemetry, the first arm neither commanded nor moving;
  the first arm's cut is off with the reason;
* authority per arm from both sides: the page's operator holding the first arm and another the holder sees the
  holder's controls off with the reason; once the page takes the holder, its Apply moves it and the other's
  commands to it are rejected;
* Capture off with the reason outside the envelope and while the holder moves; the ghost put on the grasp of the
  fixture from the page and Apply sending it: Capture on at the fixture; the capture and the release from the
  page answered by the server; Release off while the first arm cuts.
"""

from __future__ import annotations

import json
import re
import threading

import numpy as np
import pytest

from console.app import ConsoleApp
from era_common.arms import HOLDER
from era_common.link_settings import LinkSettings
from era_common.model import Blanket
from tests.browser import chromium_page, click, require_chromium, show_tab, until_it_takes, wait_enabled
from tests.helpers import PLANNED_ANSWER_TIMEOUT_S, client_for, eventually, running_server
from tests.test_console import choose
from tests.test_two_arms import q_grasp

pytestmark = [pytest.mark.browser, pytest.mark.realtime]


class Console:
    """The page, the console app, its client, another operator's client and what goes on the wire's ``tc/joints``."""

    def __init__(self, page, app: ConsoleApp, other, server):
        self.page, self.app, self.other, self.server = page, app, other, server
        self._lock = threading.Lock()
        self.sent: list[tuple[str, dict]] = []
        self._sub = other.session.declare_subscriber("era/**/tc/joints", self._on_tc)

    def _on_tc(self, sample) -> None:
        with self._lock:
            self.sent.append((str(sample.key_expr), json.loads(sample.payload.to_bytes())))

    def forget_sent(self) -> None:
        with self._lock:
            self.sent.clear()

    def joints_sent(self, key: str) -> list[dict]:
        with self._lock:
            return [body for k, body in self.sent if k == key]

    def select(self, arm: str) -> None:
        """Choose ``arm`` in the page's Arm selector, until the console and the page's line say it took."""
        field = self.page.locator("label").filter(has_text=re.compile(r"^Arm$")).first.get_attribute("for")
        line = self.page.locator(f"#era-arms [data-arm='{arm}'][data-selected='1']")
        until_it_takes(lambda: choose(self.page, field, arm), lambda: self.app.ctx.arm == arm and line.count(), arm)

    def reason(self, words: str):
        return self.page.locator(".era-block:visible", has_text=words)


def click_slider(page, label: str, fraction: float) -> None:
    """Click the track of the slider ``label`` at ``fraction`` of its width (as tests/test_console.py does)."""
    track = page.locator(f"[id='{page.locator('label', has_text=label).first.get_attribute('for')}']")
    box = track.bounding_box()
    page.mouse.click(box["x"] + fraction * box["width"], box["y"] + box["height"] / 2)


@pytest.fixture(scope="module")
def console():
    require_chromium()
    with (
        running_server(LinkSettings(0.0, 0.0), cameras=False, speed=4.0) as (server, ep),
        client_for(ep) as console_client,
        client_for(ep) as other,
    ):
        other.operator = "bob"
        app = ConsoleApp(console_client, port=0)
        try:
            with chromium_page(app.url, 1366, 768) as page:
                page.wait_for_selector("text=Telemetry live", timeout=60_000)
                page.wait_for_selector("#era-arms [data-arm='holder'][data-live='1']", timeout=30_000)
                yield Console(page, app, other, server)
        finally:
            app.close()


@pytest.fixture
def fresh(console):
    """Both arms home, nobody holding either, the first arm selected."""
    other, page_operator = console.other, console.app.client.operator
    for arm in ("era", "holder"):
        holder = console.other.arm_holder(arm)
        if holder is not None:
            console.server.authorities.of(arm).release(holder)
    other.reset()  # the grapple released too (sim_server.holder)
    other.wait_for(lambda c: c.state(arm="holder")["target"] == list(HOLDER.home_rad), timeout=20)
    console.select("era")
    console.forget_sent()  # each test sees its own commands on the wire
    assert page_operator != "bob"
    return console


def test_the_holder_selected_from_the_page_moves_on_its_own_key_and_the_first_arm_stays(fresh):
    page, app, other = fresh.page, fresh.app, fresh.other
    fresh.select("holder")
    show_tab(page, "Joints")
    page.wait_for_selector("#era-sliders-arm[data-arm='holder']", timeout=10_000)
    eventually(lambda: abs(app.joints.slider_targets_rad[1] - HOLDER.home_rad[1]) < 1e-3, 10, "the holder's sliders")
    click_slider(page, "joint1", 0.6)  # +18° of -90..+90°
    wait_enabled(page, "Apply joint targets")
    click(page, "Apply joint targets")
    sent = eventually(lambda: fresh.joints_sent("era/arm/holder/tc/joints"), 20, "P/arm/holder/tc/joints")
    goal = sent[-1]["position"]
    assert 0.2 < goal[0] < 0.45 and goal[1:] == pytest.approx(list(HOLDER.home_rad[1:]), abs=2e-3), goal
    other.wait_for(lambda c: abs(c.state(arm="holder")["position"][0] - goal[0]) < 2e-3, timeout=30)
    assert fresh.joints_sent("era/tc/joints") == []
    assert other.state()["target"] == [0.0] * 6 and np.abs(other.state()["position"]).max() < 1e-3
    eventually(lambda: np.abs(app.scene.figures["holder"].arm_q[0] - goal[0]) < 2e-3, 10, "the holder drawn there")
    # The first arm's cut is off while the holder is selected, and says why.
    show_tab(page, "Operate")
    eventually(fresh.reason("the holder arm carries a grapple probe, no cutter").count, 20, "Start's reason")
    assert page.get_by_role("button", name="Start autonomous cut").is_disabled()
    # The first arm again: its sliders are its own, the cut's reason gone.
    fresh.select("era")
    eventually(lambda: np.abs(app.joints.slider_targets_rad).max() < 1e-3, 10, "the first arm's sliders")
    eventually(lambda: not fresh.reason("carries a grapple probe").count(), 20, "no holder reason")


def test_authority_per_arm_from_both_sides_on_the_page(fresh):
    page, app, other = fresh.page, fresh.app, fresh.other
    me = app.client.operator
    # The page takes the first arm; bob the holder.
    show_tab(page, "Authority")
    until_it_takes(lambda: click(page, "Take command"), lambda: other.arm_holder("era") == me, "era taken")
    assert other.claim_authority(arm="holder")["granted"]
    page.wait_for_selector("#era-arms [data-arm='holder'][data-holder='bob']", timeout=20_000)
    page.wait_for_selector("#era-arms [data-arm='era'][data-holder]:has-text('command: you')", timeout=20_000)
    # With the holder selected its controls are off, with the reason: Apply, Capture.
    fresh.select("holder")
    page.get_by_text("Command authority over the holder arm").wait_for(timeout=10_000)
    show_tab(page, "Joints")
    held = "command authority over arm 'holder' is held by 'bob'"
    eventually(lambda: fresh.reason(held).count() >= 2, 20, "the reason beside Apply and Capture")
    assert page.get_by_role("button", name="Apply joint targets").is_disabled()
    assert page.get_by_role("button", name="Capture fixture").is_disabled()
    assert app.joints.send_joint_targets() is None  # the handler sends nothing either
    # The other side: bob lets the holder go, the page takes it; bob's commands to it are rejected now.
    assert other.release_authority(arm="holder")["granted"]
    show_tab(page, "Authority")
    until_it_takes(lambda: click(page, "Take command"), lambda: other.arm_holder("holder") == me, "holder taken")
    page.get_by_text("You hold command authority over the holder arm").wait_for(timeout=10_000)
    assert other.arm_holder("era") == me  # the first arm's stays the page's
    refused = other.wait_for_event(
        ("accepted", "rejected"), ref_seq=other.move_joints([0.3, 1.3, 0.2, 0, 0, 0], arm="holder")
    )
    assert refused["code"] == "rejected" and f"held by '{me}'" in refused["message"], refused
    # Each client numbers its own commands (the page's may share bob's seq): look only past his answer.
    after_bobs = other.event_count
    show_tab(page, "Joints")
    wait_enabled(page, "Apply joint targets")
    click_slider(page, "joint1", 0.55)  # +9° of -90..+90°
    eventually(lambda: app.joints.slider_targets_rad[0] > 0.1, 10, "the slider moved")
    click(page, "Apply joint targets")
    # The wire carries bob's refused command too: the page's is the one with its operator.
    sent = eventually(
        lambda: [b for b in fresh.joints_sent("era/arm/holder/tc/joints") if b.get("operator") == me],
        20,
        "the page's holder command",
    )
    try:  # a sim far behind its 4x (a loaded machine) answers late
        accepted = other.wait_for_event(("accepted", "rejected"), ref_seq=sent[-1]["seq"], timeout=60, after=after_bobs)
    except TimeoutError:
        since = other.events(last=other.event_count - after_bobs)
        raise AssertionError(f"no answer to {sent}; events since bob's: {since}") from None
    assert accepted["code"] == "accepted" and accepted["ref"]["operator"] == me, accepted
    show_tab(page, "Authority")
    until_it_takes(lambda: click(page, "Release command"), lambda: other.arm_holder("holder") is None, "released")
    fresh.select("era")
    until_it_takes(lambda: click(page, "Release command"), lambda: other.arm_holder("era") is None, "era released")


def test_capture_is_off_with_its_reason_until_the_probe_is_on_the_fixture_and_release_while_a_cut_runs(fresh):
    page, app, other = fresh.page, fresh.app, fresh.other
    fresh.select("holder")
    show_tab(page, "Joints")
    eventually(fresh.reason("outside the envelope (10 mm, 3°)").count, 20, "Capture's reason at home")
    assert page.get_by_role("button", name="Capture fixture").is_disabled()
    # The grasp solved on the page's side, on the ghost; Apply sends it unrounded (the sliders show 0.1°).
    until_it_takes(
        lambda: click(page, "Ghost to the fixture"),
        lambda: np.abs(app.ctx.other_ghost_q["holder"] - q_grasp()).max() < 1e-6,
        "the holder's ghost on the grasp",
    )
    eventually(lambda: app.scene.figures["holder"].ghost_visible, 10, "its ghost shown apart from the arm")
    click(page, "Apply joint targets")
    sent = eventually(lambda: fresh.joints_sent("era/arm/holder/tc/joints"), 20, "the grasp sent")
    np.testing.assert_allclose(sent[-1]["position"], q_grasp(), atol=1e-6)
    eventually(fresh.reason("the holder arm is moving: a capture starts from rest").count, 20, "moving")
    wait_enabled(page, "Capture fixture", timeout_ms=40_000)
    assert "(inside the 10 mm, 3° envelope; onboard)" in app.grapple.status.content

    def answer_to(action: str) -> list[dict]:
        return [
            e
            for e in other.events(20)
            if (e.get("ref") or {}).get("key") == "era/arm/holder/tc/grapple" and action in e.get("message", "")
        ]

    until_it_takes(lambda: click(page, "Capture fixture"), lambda: answer_to("grappled"), "the capture's answer")
    assert fresh.server.sim.holder.holding
    page.get_by_text("Last grapple answer: accepted: holder tc/grapple", exact=False).wait_for(timeout=10_000)
    # A cut of the first arm: the release is off until it ends (the server would refuse it).
    blanket = Blanket.from_json(other.info()["blanket"])
    started = other.start_cut(blanket.from_plane([-0.2, 0.0, 0.0]), blanket.from_plane([0.2, 0.0, 0.0]))
    answer = other.wait_for_event(("accepted", "rejected"), ref_seq=started, timeout=PLANNED_ANSWER_TIMEOUT_S)
    assert answer["code"] == "accepted"
    eventually(fresh.reason("the era arm runs a task (a cut is running").count, 20, "Release's reason")
    assert page.get_by_role("button", name="Release fixture").is_disabled()
    aborted = other.abort_cut()
    reply = other.wait_for_event(("accepted", "rejected"), ref_seq=aborted, timeout=20)
    # (on a slow machine the cut can end before the abort lands: then there is nothing to abort)
    assert reply["code"] == "accepted" or "no cut is running" in reply["message"], reply
    # The cut ends (aborted; done if it finished first on a slow machine): the release is on again.
    other.wait_for(lambda c: (c.task() or {}).get("state") in ("aborted", "done"), timeout=60)
    wait_enabled(page, "Release fixture", timeout_ms=20_000)
    until_it_takes(lambda: click(page, "Release fixture"), lambda: answer_to("released"), "the release's answer")
    assert not fresh.server.sim.holder.holding
