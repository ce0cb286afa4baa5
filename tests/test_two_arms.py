"""The second arm on the wire: its keys and telemetry, its commands (unknown arms and bad input rejected, nothing
moving), authority per arm from both sides, a stop from anyone stopping both, the grapple (outside the
envelope refused, a release while the first arm cuts refused) and its state (``P/arm/holder/tm/grapple``: free
with the misalignment at home, the approach's phases, holding after the capture, free after the release and the
reset)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from era_common.arms import GRAPPLE, HOLDER, grasp_joints
from era_common.link_settings import LinkSettings
from era_common.model import Blanket
from era_common.wire import SimInfo, dumps
from tests.helpers import answer, client_for, running_server
from tests.test_messages import load, schema_errors

#: Waits on the clock but bounds no time a loaded machine misses and drives no browser: beside the clock group.
pytestmark = [pytest.mark.realtime, pytest.mark.beside_clock]


def ready(client):
    """``client`` once it has both arms' joint states."""
    client.wait_for(lambda c: c.state() is not None and c.state(arm="holder") is not None, timeout=20)
    return client


def q_grasp() -> list[float]:
    return grasp_joints().tolist()


@pytest.fixture(scope="module")
def two_arms():
    """A server three times real time (the holder's moves take a few seconds), no cameras, no delay, and a
    client that has both arms' joint states."""
    with running_server(LinkSettings(0.0, 0.0), cameras=False, speed=3.0) as (server, ep), client_for(ep) as c:
        yield server, ep, ready(c)


@pytest.fixture
def sim(two_arms):
    """The server, reset (both arms home, the grapple released, nobody holding authority), and its client."""
    server, _ep, c = two_arms
    for name, authority in server.authorities.by_arm.items():
        if authority.holder is not None:
            server.authorities.of(name).release(authority.holder)
    count = c.event_count
    c.reset()
    c.wait_for_event("reset", timeout=20, after=count)  # done: the reset empties the link's queues
    c.wait_for(lambda c: c.state(arm="holder")["target"] == list(HOLDER.home_rad) and not server.sim.holder.holding, 20)
    return two_arms


def test_info_lists_both_arms_with_their_full_keys_and_the_holder_telemetry_comes_on_its_own(sim):
    _server, _ep, c = sim
    info: SimInfo = c.sim_info()
    era, holder = info.arms
    assert (era.name, holder.name) == ("era", "holder")
    assert era.keys == {"joint_states": "era/tm/joint_states", "joints": "era/tc/joints", "stop": "era/tc/stop"}
    assert holder.keys == {
        "joint_states": "era/arm/holder/tm/joint_states",
        "grapple_state": "era/arm/holder/tm/grapple",
        "joints": "era/arm/holder/tc/joints",
        "stop": "era/arm/holder/tc/stop",
        "grapple": "era/arm/holder/tc/grapple",
    }
    assert era.base.position_m == (0.0, 0.0, 0.0) and holder.base.position_m == HOLDER.base_position_m
    assert holder.cameras == () and holder.tools == () and holder.end_effector == "grapple"
    assert holder.grapple.envelope_m == GRAPPLE.envelope_m
    assert [j.name for j in era.joints] == [j.name for j in info.joints]  # the first arm as ever
    ready(c)
    state, first = c.state(arm="holder"), c.state()
    assert state["name"] == first["name"] == [f"joint{i}" for i in range(1, 7)]
    np.testing.assert_allclose(state["position"], HOLDER.home_rad, atol=1e-3)
    c.wait_for(lambda c: c.rate_hz("arm/holder/joint_states") > 0.5 * c.rate_hz("joint_states") > 0, timeout=10)
    assert c.bad_samples() == {}
    assert set(state) == set(first)  # the same message


def test_commands_for_an_unknown_arm_or_that_an_arm_does_not_take_are_rejected_and_nothing_moves(sim):
    _server, _ep, c = sim
    before = c.state()["target"], c.state(arm="holder")["target"]
    cases = [
        ("era/arm/x/tc/joints", {"seq": 7001, "position": [0.1, 0, 0, 0, 0, 0]}, "no arm 'x': arms are era, holde"),
        ("era/arm/era/tc/joints", {"seq": 7002, "position": [0.1, 0, 0, 0, 0, 0]}, "are on era/tc/<name>"),
        ("era/arm/holder/tc/cut", {"seq": 7003, "action": "abort"}, "arm 'holder' takes no tc/cut; valid:"),
        ("era/arm/holder/tc/joints", {"seq": 7004, "position": [3, 0, 0, 0, 0, 0]}, "outside the limits"),
        ("era/arm/holder/tc/grapple", {"seq": 7005, "action": "hug"}, "'action'"),
        ("era/tc/grapple", {"seq": 7006, "action": "capture"}, "the era arm has no grapple"),
    ]
    for key, body, reason in cases:
        c.session.put(key, dumps(body))
        event = c.wait_for_event(("accepted", "rejected"), ref_seq=body["seq"], timeout=10)
        assert event["code"] == "rejected" and reason in event["message"], (key, event["message"])
        assert event["ref"]["key"] == key
    c.wait_for(lambda c: c.since_last() is not None and c.since_last() < 0.2, timeout=5)
    assert (c.state()["target"], c.state(arm="holder")["target"]) == before


def test_the_holder_moves_on_its_own_keys_and_its_events_name_it(sim):
    _server, _ep, c = sim
    goal = [0.2, -0.5, 0.2, 0.0, 0.0, 0.0]  # raised off its wing
    event = answer(c, c.move_joints(goal, arm="holder"))
    assert event["code"] == "accepted" and event["message"].startswith("holder tc/joints accepted: moving to")
    assert event["ref"]["key"] == "era/arm/holder/tc/joints"
    c.wait_for(lambda c: c.state(arm="holder")["target"] == goal, timeout=5)
    assert c.state()["target"] == [0.0] * 6  # the first arm stays
    stopped = answer(c, c.stop(arm="holder"))
    assert stopped["code"] == "accepted" and "holder tc/stop accepted" in stopped["message"]


def test_authority_is_per_arm_and_a_stop_from_anyone_stops_both(sim):
    _server, ep, _c = sim
    with client_for(ep) as alice, client_for(ep) as bob, client_for(ep) as carol:
        alice.operator, bob.operator, carol.operator = "alice", "bob", "carol"
        for c in (alice, bob, carol):
            ready(c)
        took = alice.claim_authority(arm="holder")
        assert took["granted"] and "over arm 'holder'" in took["message"]
        assert took["holder"] is None  # the first arm's: nobody
        assert bob.claim_authority()["granted"]
        assert {a["arm"]: a["holder"] for a in carol.authority()["arms"]} == {"era": "bob", "holder": "alice"}
        refused = carol.claim_authority(arm="holder")
        assert not refused["granted"] and "held by 'alice'" in refused["message"]
        unknown = carol.claim_authority(arm="x")
        assert not unknown["granted"] and unknown["message"] == "no arm 'x': arms are era, holder"

        # Each commands their own arm; neither the other's; carol neither.
        assert answer(alice, alice.move_joints([0.1, -0.2, 0, 0, 0, 0], arm="holder"))["code"] == "accepted"
        assert answer(bob, bob.move_joints([0.1, 0, 0, 0, 0, 0]))["code"] == "accepted"
        for client, arm, holder in ((alice, "era", "bob"), (bob, "holder", "alice"), (carol, "era", "bob")):
            event = answer(client, client.move_joints([0.2, 0.5, 0, 0, 0, 0], arm=arm))
            assert event["code"] == "rejected", event
            assert f"is held by '{holder}', not '{client.operator}'" in event["message"]
        event = answer(carol, carol.move_joints([0.2, -0.3, 0, 0, 0, 0], arm="holder"))
        assert event["code"] == "rejected"
        assert "command authority over arm 'holder' is held by 'alice'" in event["message"]

        # Both arms under way; carol's stop (P/tc/stop, from anyone) brakes both.
        assert answer(alice, alice.move_joints([0.1, -0.8, 0, 0, 0, 0], arm="holder"))["code"] == "accepted"
        assert answer(bob, bob.move_joints([0.4, 0, 0, 0, 0, 0]))["code"] == "accepted"
        alice.wait_for(lambda c: max(map(abs, c.state(arm="holder")["velocity"])) > 0.05, timeout=10)
        stopped = answer(carol, carol.stop())
        assert stopped["code"] == "accepted" and "every arm" in stopped["message"], stopped
        carol.wait_for(lambda c: c.state()["target"][0] < 0.39 and c.state(arm="holder")["target"][1] > -0.79, 5)
        assert alice.release_authority(arm="holder")["granted"] and bob.release_authority()["granted"]


def test_a_grapple_outside_the_envelope_is_refused_and_a_release_while_the_first_arm_cuts_is_refused(sim):
    server, _ep, c = sim
    refused = answer(c, c.grapple("capture"))
    assert refused["code"] == "rejected", refused
    assert "mm and" in refused["message"] and "outside the envelope (10 mm, 3°)" in refused["message"]
    assert not server.sim.holder.holding
    c.wait_for(lambda c: max(map(abs, c.state(arm="holder")["velocity"])) < 1e-4, timeout=5)
    np.testing.assert_allclose(c.state(arm="holder")["position"], HOLDER.home_rad, atol=1e-3)  # nothing moved

    assert answer(c, c.move_joints(q_grasp(), arm="holder"))["code"] == "accepted"
    c.wait_for(
        lambda c: np.allclose(c.state(arm="holder")["position"], q_grasp(), atol=2e-4)
        and max(map(abs, c.state(arm="holder")["velocity"])) < 1e-4,
        timeout=30,
    )
    captured = answer(c, c.grapple("capture"))
    assert captured["code"] == "accepted" and "holding the client on the brakes" in captured["message"], captured
    assert server.sim.holder.holding

    blanket = Blanket.from_json(c.info()["blanket"])
    started = answer(c, c.start_cut(blanket.from_plane([-0.2, 0.0, 0.0]), blanket.from_plane([0.2, 0.0, 0.0])))
    assert started["code"] == "accepted", started
    c.wait_for(lambda c: c.task()["state"] not in ("idle", "done"), timeout=10)
    refused = answer(c, c.grapple("release"))
    assert refused["code"] == "rejected" and "the era arm runs a cut" in refused["message"], refused
    assert server.sim.holder.holding

    assert answer(c, c.abort_cut())["code"] == "accepted"
    c.wait_for(lambda c: c.task()["state"] == "aborted", timeout=60)
    released = answer(c, c.grapple("release"))
    assert released["code"] == "accepted" and "released the fixture" in released["message"], released
    assert not server.sim.holder.holding


def grapple_state_after(client, seq: int, timeout: float = 20) -> dict:
    """The first ``P/arm/holder/tm/grapple`` whose ``seq`` is past ``seq``."""
    client.wait_for(lambda c: (c.grapple_state() or {"seq": -1})["seq"] > seq, timeout)
    return client.grapple_state()


def test_the_onboard_approach_captures_the_fixture_and_says_so_and_the_grapple_state_follows(sim):
    server, _ep, c = sim
    seen: list[dict] = []
    c.add_listener(lambda kind, body: seen.append(body) if kind == "arm/holder/grapple" else None)
    # Free at home: the probe tip far from the fixture, onboard, as the ground's own estimate puts it.
    home = grapple_state_after(c, -1)
    assert home["holding"] is False and home["approach"] is None and home["last"] is None, home
    assert schema_errors(home, load("tm.grapple.json")) == []
    off = home["misalignment"]
    tip_m = np.asarray(c.state(arm="holder")["tool"]["position"])
    ground_m = float(np.linalg.norm(tip_m - GRAPPLE.fixture_world_m))  # the client near its rest pose
    assert off["within"] is False and off["angle_deg"] > GRAPPLE.envelope_deg, off
    assert abs(off["position_m"] - ground_m) < 2e-3, (off, ground_m)
    started = answer(c, c.grapple("approach"))
    assert started["code"] == "accepted" and "approaching the fixture" in started["message"], started
    # Beside it, a capture or a release of the operator's would be refused or undone by it: rejected, it runs on.
    for action in ("capture", "release", "approach"):
        refused = answer(c, c.grapple(action))
        assert refused["code"] == "rejected" and "an approach of the fixture is running" in refused["message"], refused
    done = c.wait_for_event(("grappled", "grapple_failed"), timeout=60)
    assert done["code"] == "grappled", done["message"]
    assert server.sim.holder.holding
    c.wait_for(lambda c: c.grapple_state()["holding"], timeout=5)
    held = c.grapple_state()
    assert held["approach"] is None and held["misalignment"]["within"] and held["last"]["within"], held
    assert held["misalignment"]["position_m"] <= GRAPPLE.envelope_m
    assert schema_errors(held, load("tm.grapple.json")) == []
    phases = [b["approach"] for b in seen]
    assert {"pregrasp", "approach"} <= set(phases), phases  # each phase sent as it began (on change)
    assert phases.index("pregrasp") < phases.index("approach")
    assert answer(c, c.grapple("release"))["code"] == "accepted"
    c.wait_for(lambda c: not c.grapple_state()["holding"], timeout=5)
    released = c.grapple_state()
    assert released["last"] == held["last"]  # the capture's, kept until the next capture or a reset
    # A reset during an approach ends it with the holder's trip home: no approach left, no failure after it.
    assert answer(c, c.grapple("approach"))["code"] == "accepted"
    c.wait_for(lambda c: c.grapple_state()["approach"] == "pregrasp", timeout=5)
    count = c.event_count
    c.reset()
    c.wait_for_event("reset", timeout=10, after=count)
    c.wait_for(lambda c: c.grapple_state()["approach"] is None, timeout=5)
    assert server._arm_commands.approach is None
    time.sleep(0.5)
    assert [e["code"] for e in c.events(last=c.event_count - count) if e["code"].startswith("grappl")] == []


def test_the_grapple_state_is_holding_after_a_capture_and_free_after_a_reset_at_1_hz(sim):
    server, _ep, c = sim
    assert answer(c, c.move_joints(q_grasp(), arm="holder"))["code"] == "accepted"
    c.wait_for(
        lambda c: np.allclose(c.state(arm="holder")["position"], q_grasp(), atol=2e-4)
        and max(map(abs, c.state(arm="holder")["velocity"])) < 1e-4,
        timeout=30,
    )
    at_fixture = grapple_state_after(c, c.grapple_state()["seq"])
    assert at_fixture["holding"] is False and at_fixture["misalignment"]["within"], at_fixture
    assert answer(c, c.grapple("capture"))["code"] == "accepted"
    c.wait_for(lambda c: c.grapple_state()["holding"], timeout=5)
    # Sent again at 1 Hz of sim time while nothing changes (two samples: under 1 s of wall time at 3x quiet;
    # a loaded machine can run the sim slower than real time).
    before = c.grapple_state()["seq"]
    assert grapple_state_after(c, before + 1, timeout=20)["holding"]
    count = c.event_count
    c.reset()
    c.wait_for_event("reset", timeout=20, after=count)
    c.wait_for(lambda c: not c.grapple_state()["holding"], timeout=5)
    reset = c.grapple_state()
    assert reset["last"] is None and not reset["misalignment"]["within"], reset
    assert not server.sim.holder.holding
