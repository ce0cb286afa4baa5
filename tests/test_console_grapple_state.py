"""The console's grapple from the holder's grapple state (``P/arm/holder/tm/grapple``), without a browser: a real
sim server with both arms (four times real time, no cameras, no delay), a real console (its viser server on
127.0.0.1, its refresh thread) and another operator's client, Zenoh on loopback.

The holder's line says "free · … mm, …° from the fixture" at home and "holding the client" once captured;
Release is off with "the holder holds nothing" while free, Capture off with "holding already" while it holds
and, while free, with the envelope's reason by the onboard misalignment; a release and a reset make it free; an
onboard approach keeps Capture off until it ends.
"""

from __future__ import annotations

import re

import pytest

from console.app import ConsoleApp
from era_common.arms import HOLDER
from era_common.link_settings import LinkSettings
from tests.helpers import answer, client_for, eventually, running_server
from tests.test_two_arms import q_grasp

#: Waits on the clock but bounds no time a loaded machine misses and drives no browser: beside the clock group.
pytestmark = [pytest.mark.realtime, pytest.mark.beside_clock]

FREE = re.compile(r"grapple: free · (\d+) mm, (\d+\.\d)° from the fixture")


@pytest.fixture(scope="module")
def console():
    with (
        running_server(LinkSettings(0.0, 0.0), cameras=False, speed=4.0) as (server, ep),
        client_for(ep) as console_client,
        client_for(ep) as other,
    ):
        other.operator = "bob"
        app = ConsoleApp(console_client, port=0)
        try:
            eventually(lambda: app.ctx.others_live.get("holder"), 30, "the holder's joint states in the console")
            yield app, other, server
        finally:
            app.close()


def holder_line(app) -> str:
    return next(line for line in app.arms.lines.content.split("</div>") if "data-arm='holder'" in line)


def free_mm(app) -> float | None:
    """The probe tip's distance from the fixture (mm) the holder's line says while free; None otherwise."""
    found = FREE.search(holder_line(app))
    return None if found is None else float(found.group(1))


def test_the_line_and_the_gates_follow_the_grapple_state_free_holding_released_and_reset(console):
    app, other, server = console
    app.arms.select("holder")
    grapple = app.grapple
    # Free at home: the line with the onboard misalignment; Release off with its reason, Capture off outside.
    mm = eventually(lambda: free_mm(app), 20, "the holder's line: free, with the misalignment")
    onboard = other.grapple_state()["misalignment"]
    assert abs(mm - onboard["position_m"] * 1e3) < 5.0  # the same state, a text refresh apart (still at home)
    reason = "the holder holds nothing: there is nothing to release"
    assert grapple.release_block() == reason
    eventually(lambda: grapple.release_button.disabled and reason in grapple.release_note.content, 10, "Release off")
    # (still at home, once its joint states have shown it so for a second: a capture starts from rest)
    eventually(lambda: "outside the envelope (10 mm, 3°)" in (grapple.capture_block() or ""), 20, "Capture off outside")
    eventually(  # the status refreshes with the text panels (5 Hz), the gate on every tick
        lambda: "onboard)" in grapple.status.content and "Grapple: <b>free · " in grapple.status.content, 10, "status"
    )

    # At the fixture: Capture on, by the onboard misalignment; captured, it is off with "holding already".
    assert answer(other, other.move_joints(q_grasp(), arm="holder"))["code"] == "accepted"
    eventually(lambda: grapple.capture_block() is None, 40, "Capture on at the fixture")
    assert other.grapple_state()["misalignment"]["within"]
    assert answer(other, other.grapple("capture"))["code"] == "accepted"
    eventually(lambda: "grapple: holding the client" in holder_line(app), 10, "the line: holding")
    assert grapple.capture_block().startswith("holding already")
    eventually(lambda: grapple.capture_button.disabled and "holding already" in grapple.capture_note.content, 10, "")
    eventually(lambda: not grapple.release_button.disabled, 10, "Release on while it holds")
    assert grapple.release_block() is None

    # Released: free again, Release off; a reset: free at home.
    assert answer(other, other.grapple("release"))["code"] == "accepted"
    eventually(lambda: grapple.release_block() == reason and free_mm(app) is not None, 10, "free again")
    assert not server.sim.holder.holding
    other.reset()
    other.wait_for(lambda c: c.state(arm="holder")["target"] == list(HOLDER.home_rad), timeout=20)
    eventually(lambda: abs((free_mm(app) or 0.0) - mm) < 5.0, 20, "free at home again after the reset")
    assert grapple.release_block() == reason

    # An onboard approach running: Capture off with it as the reason (the server refuses one beside it).
    assert answer(other, other.grapple("approach"))["code"] == "accepted"
    approach = "the holder arm's onboard approach runs"
    eventually(lambda: (grapple.capture_block() or "").startswith(approach), 10, "Capture off during the approach")
    eventually(lambda: "onboard approach runs" in grapple.capture_note.content, 10, "the reason beside Capture")
    other.reset()
    eventually(lambda: not (grapple.capture_block() or "").startswith(approach), 20, "the approach ended by the reset")
