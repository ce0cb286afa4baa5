"""Command authority: one operator commands, anyone watches; others' telecommands are rejected."""

from __future__ import annotations

import numpy as np

from console.client import TeleopClient
from sim_server.link import LinkSettings
from sim_server.zenoh_session import ZenohOptions
from tests.helpers import running_server


def test_only_the_holder_commands_while_authority_is_held():
    with running_server(LinkSettings(0.05, 0.05), cameras=False) as (_server, ep):
        options = ZenohOptions(mode="peer", connect=[ep])
        with TeleopClient(options, operator="alice") as alice, TeleopClient(options, operator="bob") as bob:
            alice.wait_for(lambda c: c.state() is not None, timeout=20)
            bob.wait_for(lambda c: c.state() is not None, timeout=20)
            # Nobody holds it: anyone may command (the plain contract).
            assert alice.authority()["holder"] is None
            seq = bob.move_joints([0.05, 0, 0, 0, 0, 0])
            assert bob.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "accepted"
            bob.wait_for(lambda c: c.state()["target"][0] == 0.05, timeout=5)

            reply = alice.claim_authority()
            assert reply["granted"] and reply["holder"] == "alice"
            assert bob.authority()["holder"] == "alice"
            refused = bob.claim_authority()
            assert not refused["granted"] and "held by 'alice'" in refused["message"]

            target_before = bob.state()["target"]
            seq = bob.move_joints([0.2, 0, 0, 0, 0, 0])
            event = bob.wait_for_event(("accepted", "rejected"), ref_seq=seq)
            assert event["code"] == "rejected" and "command authority is held by 'alice'" in event["message"]
            for name in ("cut", "stop"):  # every telecommand needs authority, a stop included
                seq = bob.stop() if name == "stop" else bob.abort_cut()
                answer = bob.wait_for_event(("accepted", "rejected"), ref_seq=seq)
                assert answer["code"] == "rejected", answer
            np.testing.assert_allclose(bob.state()["target"], target_before)

            seq = alice.move_joints([0.1, 0, 0, 0, 0, 0])
            assert alice.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "accepted"
            alice.wait_for_event("authority", timeout=5)

            # Bob takes over explicitly; then Alice is the one refused.
            assert bob.claim_authority(force=True)["holder"] == "bob"
            seq = alice.move_joints([0.0, 0, 0, 0, 0, 0])
            assert alice.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "rejected"
            assert not alice.release_authority()["granted"]
            assert bob.release_authority()["granted"]
            assert alice.authority()["holder"] is None
            seq = alice.move_joints([0.0, 0, 0, 0, 0, 0])
            assert alice.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "accepted"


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
            reply = carol._query(carol.keys.sim_authority, 5.0, body)
            assert reply["granted"] is False and reply["message"]
            assert reply["holder"] is None
