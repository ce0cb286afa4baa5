"""Command authority: one operator commands; anyone watches, and anyone may stop the arm."""

from __future__ import annotations

import json

import numpy as np
import pytest

from console.client import TeleopClient
from era_common.link_settings import LinkSettings
from era_common.model import Blanket
from era_common.wire import dumps
from era_common.zenoh_session import ZenohOptions
from tests.helpers import answer, free_port, running_server, start_sim_process

pytestmark = [pytest.mark.realtime]


@pytest.fixture(scope="module")
def era_sim():
    """A real ``era-sim`` process (no cameras, zero-delay link) and its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_sim_process(endpoint, "--no-cameras")
    try:
        yield endpoint
    finally:
        proc.terminate()
        out, _ = proc.communicate(timeout=20)
        assert proc.returncode == 0, out
        assert "Traceback" not in out, out


@pytest.mark.process
def test_the_holder_commands_everything_others_only_stop(era_sim):
    options = ZenohOptions(mode="peer", connect=[era_sim])
    with TeleopClient(options, operator="alice") as alice, TeleopClient(options, operator="bob") as bob:
        alice.wait_for(lambda c: c.state() is not None, timeout=30)
        bob.wait_for(lambda c: c.state() is not None, timeout=30)
        blanket = Blanket.from_json(alice.info()["blanket"])
        line = blanket.from_plane([-0.2, 0.0, 0.0]), blanket.from_plane([0.2, 0.0, 0.0])
        # Nobody holds it: anyone may command (the plain contract).
        assert alice.authority()["holder"] is None
        seq = bob.move_joints([0.05, 0, 0, 0, 0, 0])
        assert answer(bob, seq)["code"] == "accepted"
        bob.wait_for(lambda c: c.state()["target"][0] == 0.05, timeout=5)

        reply = alice.claim_authority()
        assert reply["granted"] and reply["holder"] == "alice"
        assert bob.authority()["holder"] == "alice"
        refused = bob.claim_authority()
        assert not refused["granted"] and "held by 'alice'" in refused["message"]

        # The holder: joints, cut start, cut abort and stop are all accepted.
        seq = alice.move_joints([0.1, 0, 0, 0, 0, 0])
        assert answer(alice, seq)["code"] == "accepted"
        # (a cut is planned from where the arm is: let it settle first)
        alice.wait_for(
            lambda c: abs(c.state()["position"][0] - 0.1) < 1e-3 and max(map(abs, c.state()["velocity"])) < 1e-3,
            timeout=20,
        )
        seq = alice.start_cut(*line)
        started = answer(alice, seq)
        assert started["code"] == "accepted", started
        assert started["ref"]["operator"] == "alice" and "sent by 'alice'" in started["message"]
        alice.wait_for(lambda c: c.task()["state"] not in ("idle", "done"), timeout=10)

        # Not the holder: joints, a cut start and an abort are rejected, and the cut runs on.
        target_before = bob.state()["target"]
        for send in (
            lambda: bob.move_joints([0.2, 0, 0, 0, 0, 0]),
            lambda: bob.start_cut(*line),
            bob.abort_cut,
        ):
            event = answer(bob, send())
            assert event["code"] == "rejected" and "command authority is held by 'alice', not 'bob'" in event["message"]
        assert bob.task()["state"] not in ("aborted", "idle")

        aborted = answer(alice, alice.abort_cut())
        assert aborted["code"] == "accepted", aborted["message"]
        alice.wait_for(lambda c: c.task()["state"] == "aborted", timeout=30)
        seq = alice.stop()
        assert answer(alice, seq)["code"] == "accepted"

        # Anyone may stop, whoever holds authority: the answer names who did, so the holder sees it.
        seq = alice.move_joints([0.3, 0, 0, 0, 0, 0])
        assert answer(alice, seq)["code"] == "accepted"
        seq = bob.stop()
        stopped = answer(alice, seq)
        assert stopped["code"] == "accepted" and "tc/stop accepted" in stopped["message"]
        assert stopped["ref"]["operator"] == "bob" and "sent by 'bob'" in stopped["message"]
        bob.wait_for(lambda c: np.abs(np.subtract(c.state()["target"], target_before)).max() > 1e-6, timeout=5)
        assert alice.authority()["holder"] == "alice"  # a stop does not take authority

        # Bob takes over explicitly: now Alice is refused (her stop still goes through).
        assert bob.claim_authority(force=True)["holder"] == "bob"
        # Every kind of command that moves the arm, not only joints and cuts: each refused, nothing moving.
        # Bob's stop, seen and settled: its brake moves the setpoint until it holds.
        alice.wait_for(
            lambda c: abs(c.state()["target"][0] - 0.3) > 1e-6 and max(map(abs, c.state()["velocity"])) < 1e-4,
            timeout=20,
        )
        target_before = alice.state()["target"]
        for send in (
            lambda: alice.move_joints([0.0] * 6),
            lambda: alice.start_cut(*line),
            alice.abort_cut,
            lambda: alice.resume_cut(1),
            lambda: alice.move_tool([1.0, 2.0, 3.0], [1.0, 0.0, 0.0, 0.0]),
            lambda: alice.change_tool("gripper"),
            lambda: alice.fold(90.0, flap=0),
            lambda: alice.load_procedure("p", [{"kind": "wait"}]),
            alice.start_procedure,
            lambda: alice.go(1),
            lambda: alice.skip(1),
            alice.abort_procedure,
        ):
            event = answer(alice, send())
            assert event["code"] == "rejected" and "held by 'bob', not 'alice'" in event["message"], event
        # (each command above would move it by 0.1 rad or more; the brake's hold settles by micro-radians)
        np.testing.assert_allclose(alice.state()["target"], target_before, atol=1e-3)
        assert (alice.procedure() or {}).get("state", "none") == "none"
        assert answer(alice, alice.stop())["code"] == "accepted"
        assert answer(bob, bob.move_joints([0.0] * 6))["code"] == "accepted"
        assert not alice.release_authority()["granted"]
        assert bob.release_authority()["granted"]
        assert alice.authority()["holder"] is None
        assert answer(alice, alice.move_joints([0.0] * 6))["code"] == "accepted"


@pytest.mark.process
def test_a_sender_without_an_operator_id_is_refused_but_may_stop(era_sim):
    options = ZenohOptions(mode="peer", connect=[era_sim])
    with TeleopClient(options, operator="carol") as carol:
        carol.wait_for(lambda c: c.state() is not None, timeout=30)
        assert carol.claim_authority(force=True)["granted"]
        try:
            after = carol.event_count
            carol.send_raw("joints", b'{"seq": 5, "position": [0, 0, 0, 0, 0, 0]}')
            event = carol.wait_for_event(("accepted", "rejected"), ref_seq=5, after=after)
            assert event["code"] == "rejected" and "not a sender without an operator id" in event["message"]
            carol.send_raw("stop", b'{"seq": 6}')
            event = carol.wait_for_event(("accepted", "rejected"), ref_seq=6, after=after)
            assert event["code"] == "accepted" and "sent by a sender without an operator id" in event["message"]
        finally:
            carol.release_authority()


def test_malformed_authority_requests_change_nothing():
    with (
        running_server(LinkSettings(0.0, 0.0), cameras=False) as (_server, ep),
        TeleopClient(ZenohOptions(mode="peer", connect=[ep]), operator="carol") as carol,
    ):
        for body in (
            {"action": "grab", "operator": "carol"},
            {"action": "claim"},
            {"action": "claim", "operator": ""},
            {"action": "claim", "operator": "carol", "force": "yes"},
        ):
            # Raw, through the public session: TeleopClient only sends well-formed requests.
            replies = list(carol.session.get(carol.keys.sim_authority, payload=dumps(body), timeout=5.0))
            reply = json.loads(replies[0].ok.payload.to_bytes())
            assert reply["granted"] is False and reply["message"]
            assert reply["holder"] is None
