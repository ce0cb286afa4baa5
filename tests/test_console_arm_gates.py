"""What the console says about the selected arm, without a browser (issue 26, the console): the gates of another
arm's controls (a replay, its own telemetry, its authority held by another), the first arm's tasks' reason while
another arm is selected, and the state line of each arm (its grapple in words)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from console import text
from console.panels.base import ConsoleContext
from console.panels.in_flight import arm_of, command_name
from era_common.wire import AuthorityState

pytestmark = [pytest.mark.unit]


def context(operator: str = "me") -> ConsoleContext:
    client = SimpleNamespace(operator=operator)
    return ConsoleContext(client, None, SimpleNamespace(home_qpos=np.zeros(6)), *([None] * 5))


def test_the_holders_gate_says_replay_then_its_own_telemetry_then_its_authority_and_the_first_arms_stays():
    ctx = context()
    ctx.telemetry_live = True
    ctx.authority = AuthorityState.from_json(
        {"holder": "bob", "since": 1.0, "arms": [{"arm": "era", "holder": "bob"}, {"arm": "holder", "holder": "bob"}]}
    )
    assert ctx.selected_block() is None and ctx.first_arm_block() is None  # the first arm: as ever
    ctx.arm = "holder"
    assert ctx.selected_block() == "no telemetry from the holder arm: commands wait until it is heard from"
    ctx.others_live = {"holder": True}
    assert ctx.selected_block() == (
        "command authority over arm 'holder' is held by 'bob': Take command in the Authority tab"
    )
    assert ctx.arm_block("holder") is None  # Take command is not blocked by another's authority
    ctx.authority = AuthorityState.from_json({"holder": "bob", "arms": [{"arm": "holder", "holder": "me"}]})
    assert ctx.selected_block() is None and ctx.arm_holder("era") == "bob" and ctx.arm_holder("holder") == "me"
    assert ctx.first_arm_block() == (
        "the holder arm carries a grapple probe, no cutter nor tools: select era in Arm, at the top"
    )
    ctx.replay = {"file": "/tmp/x/two.mcap"}
    assert ctx.selected_block().startswith("replay of two.mcap: ")


def test_each_arms_line_says_live_moving_who_commands_and_the_grapple():
    line = text.arm_line_html(
        "holder", selected=True, since_s=0.1, live=True, moving=True, holder="bob", operator="me", grapple="x"
    )
    assert "▶ holder</b> · joint states live · moving · command: bob · grapple: x" in line
    assert "data-selected='1'" in line and "data-holder='bob'" in line
    line = text.arm_line_html("era", selected=False, since_s=3.4, live=False, moving=False, holder="me", operator="me")
    assert "no joint states for 3 s · command: you" in line and "still" not in line
    assert "telemetry live" not in line.lower()  # the banner's words, which the tests wait for, are the banner's
    line = text.arm_line_html("era", selected=False, since_s=None, live=False, moving=None, holder=None, operator="me")
    assert "no joint states yet · command: nobody" in line


def test_the_grapple_in_words_holding_free_with_the_misalignment_and_not_telemetered_before_any_state():
    free = {"holding": False, "misalignment": {"position_m": 0.7594, "angle_deg": 18.26, "within": False}}
    assert text.grapple_words(free | {"approach": None}) == "free · 759 mm, 18.3° from the fixture"
    assert text.grapple_words(free | {"approach": "pregrasp"}).endswith("from the fixture · approaching (pregrasp)")
    assert text.grapple_words(free | {"holding": True, "approach": None}) == "holding the client"
    assert text.grapple_words(None) == text.GRAPPLE_NOT_TELEMETERED == "not telemetered"  # an older sim


def test_another_arms_commands_in_flight_are_named_with_their_arm():
    holder = SimpleNamespace(key="era/arm/holder/tc/grapple", payload={"action": "capture"})
    first = SimpleNamespace(key="era/tc/joints", payload={})
    assert (arm_of(holder), command_name(holder)) == ("holder", "holder grapple capture")
    assert (arm_of(first), command_name(first)) == ("era", "joints")
