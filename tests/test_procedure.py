"""The servicing procedure onboard, through a real sim server over Zenoh: checked whole before anything
moves, gates and holds answered by id (go, skip), stop and reset, the holder's and the others' answers,
and a cut's force hold inside a procedure answered through the procedure."""

from __future__ import annotations

import math
import threading

import numpy as np
import pytest

from era_client import TeleopClient
from era_common.zenoh_session import ZenohOptions
from sim_server.tool_interface import ToolMisalign
from tests.helpers import PLANNED_ANSWER_TIMEOUT_S, answer, running_server
from tests.test_console_holds import server_above_the_line

pytestmark = [pytest.mark.realtime]

HOME = [0.0] * 6


def rejected(client: TeleopClient, seq: int, reason: str) -> dict:
    event = answer(client, seq)
    assert event["code"] == "rejected" and reason in event["message"], event
    return event


def procedure(client: TeleopClient, after_seq: int | None = None) -> dict:
    """The latest ``P/tm/procedure`` (one sent after the answer to ``after_seq``, when given)."""
    if after_seq is not None:
        stamp = answer(client, after_seq)["stamp"]
        client.wait_for(lambda c: (c.procedure() or {}).get("stamp", 0) >= stamp, timeout=10)
    return client.procedure()


def held(client: TeleopClient, after_hold: int = 0) -> dict:
    """Wait for the procedure to hold on a hold newer than ``after_hold``; return its status."""
    client.wait_for(
        lambda c: (p := c.procedure()) is not None and p["state"] == "held" and p["hold"]["hold"] > after_hold,
        timeout=60,
    )
    return client.procedure()


def test_a_procedure_is_checked_whole_stops_at_its_gates_and_answers_only_its_current_hold():
    with running_server(speed=3.0, cameras=False) as (_server, endpoint):
        options = ZenohOptions(mode="peer", connect=[endpoint])
        with TeleopClient(options, operator="alice") as alice, TeleopClient(options, operator="bob") as bob:
            for c in (alice, bob):
                c.wait_for(lambda c: c.state() is not None and c.procedure() is not None, timeout=20)
            assert alice.procedure()["state"] == "none"
            rejected(alice, alice.start_procedure(), "no procedure is loaded")
            rejected(alice, alice.go(1), "no hold is waiting (procedure none): hold 1 is not current")
            rejected(alice, alice.abort_procedure(), "no procedure is running (state none)")
            far = {"kind": "move", "position": [6.0, 0.0, 0.0], "wxyz": [1, 0, 0, 0], "path": "joint"}
            a, b = [0.1, -0.1, 0.1, 0.0, 0.0, 0.0], [0.0, 0.1, 0.0, 0.1, 0.0, 0.0]
            steps = [{"kind": "move", "joints": a, "gate": True}, {"kind": "wait"}, {"kind": "move", "joints": b}]
            seq = alice.load_procedure("far", [steps[0], far])
            rejected(alice, seq, "step 1 (move (joint)): 'position' is out of reach")
            assert procedure(alice)["state"] == "none"  # nothing loaded, nothing moved
            cut = {"kind": "cut", "start": [0.0] * 3, "end": [0.1, 0.0, 0.0]}
            for bad, reason in (
                ([{"kind": "tool_change", "tool": "wrench"}], "step 0 (tool_change to wrench): tool change infeasible"),
                ([{"kind": "tool_change", "tool": "gripper"}, cut], "step 1 (cut 0.100 m at 0.1 m/s): the cut needs"),
                ([{"kind": "fold", "flap": 0, "angle_deg": 90}], "step 0 (fold to 90°): the fold needs the gripper"),
            ):
                rejected(alice, alice.load_procedure("bad", bad), reason)
            seq = alice.load_procedure("two moves", steps, autonomy="anomaly")
            event = answer(alice, seq)
            assert event["code"] == "accepted" and "3 steps" in event["message"]
            assert "gates before steps 0, 1" in event["message"]
            status = procedure(alice, seq)
            assert status["state"] == "loaded" and [s["gated"] for s in status["steps"]] == [True, True, False]
            assert status["steps"][0]["planned_s"] > 0.3 and status["steps"][1]["planned_s"] == 0.0
            assert alice.claim_authority()["granted"]
            try:
                assert answer(alice, alice.start_procedure())["code"] == "accepted"
                gate = held(alice)
                assert gate["step"] == 0 and gate["hold"]["reason"] == "gate" and gate["hold"]["proposal"] == "go"
                assert np.abs(alice.state()["velocity"]).max() < 1e-3  # held before it: nothing moved
                # The other side: someone else's answer, a stale or wrong id, a cut resume: all refused.
                rejected(bob, bob.go(gate["hold"]["hold"]), "command authority is held by 'alice', not 'bob'")
                rejected(alice, alice.go(gate["hold"]["hold"] + 1), "is not the current one")
                rejected(alice, alice.resume_cut(gate["hold"]["hold"]), "no cut is running")
                assert answer(alice, alice.go(gate["hold"]["hold"]))["code"] == "accepted"
                rejected(alice, alice.move_joints(HOME), "procedure 'two moves' is running at step 0 of 3")
                wait = held(alice, gate["hold"]["hold"])
                assert wait["step"] == 1 and wait["steps"][0]["state"] == "done"
                assert np.allclose(alice.state()["target"], a)
                rejected(alice, alice.go(gate["hold"]["hold"]), "is not the current one")  # the answered one
                assert answer(alice, alice.skip(wait["hold"]["hold"]))["code"] == "accepted"
                alice.wait_for(lambda c: c.procedure()["steps"][2]["state"] == "running", timeout=20)
                assert answer(alice, alice.stop())["code"] == "accepted"
                stopped = held(alice, wait["hold"]["hold"])
                assert stopped["hold"]["reason"] == "stop" and stopped["step"] == 2
                assert answer(alice, alice.go(stopped["hold"]["hold"]))["code"] == "accepted"
                alice.wait_for(lambda c: c.procedure()["state"] == "done", timeout=30)
                done = alice.procedure()
                assert [s["state"] for s in done["steps"]] == ["done", "skipped", "done"]
                assert all(s["actual_s"] is not None for s in done["steps"][::2])
                assert np.allclose(alice.state()["target"], b)
                codes = [e["code"] for e in alice.events() if e["code"].startswith("procedure_")]
                assert codes[0] == "procedure_started" and codes[-1] == "procedure_done"
                assert codes.count("procedure_hold") == 3
            finally:
                alice.release_authority()
            alice.reset()
            alice.wait_for(lambda c: c.procedure()["state"] == "none", timeout=20)


@pytest.mark.browser  # with the clock tiers: its sim keeps 3x real time
def test_a_cut_hold_inside_a_procedure_is_answered_through_the_procedure(scene):
    with server_above_the_line(scene) as (_server, endpoint, line), TeleopClient(
        ZenohOptions(mode="peer", connect=[endpoint]), operator="alice"
    ) as alice:
        alice.wait_for(lambda c: c.state() is not None and c.procedure() is not None, timeout=20)
        start, end = (np.asarray(p).tolist() for p in line)
        seq = alice.load_procedure("one cut", [{"kind": "cut", "start": start, "end": end}], autonomy="anomaly")
        assert answer(alice, seq)["code"] == "accepted"
        assert answer(alice, alice.start_procedure())["code"] == "accepted"
        first = held(alice)
        hold = first["hold"]
        assert hold["reason"] == "force_high" and hold["hold"] == alice.task()["hold"]["hold"]
        assert hold["proposal"] == "skip" and alice.task()["hold"]["proposal"] == "abort"  # each its own answers
        alice.wait_for(lambda c: c.task()["phase"] == "held", timeout=10)
        rejected(alice, alice.resume_cut(hold["hold"]), f"answer hold {hold['hold']} with P/tc/procedure")
        rejected(alice, alice.abort_cut(), "the cut is step 0 of procedure 'one cut'")
        assert answer(alice, alice.go(hold["hold"]))["code"] == "accepted"
        again = held(alice, hold["hold"])  # the hard point climbs on: held again, a new id
        alice.wait_for(lambda c: c.task()["phase"] == "held", timeout=10)
        assert answer(alice, alice.skip(again["hold"]["hold"]))["code"] == "accepted"
        alice.wait_for(lambda c: c.procedure()["state"] == "done", timeout=60)
        assert alice.procedure()["steps"][0]["state"] == "skipped" and alice.task()["state"] == "aborted"


def test_a_silent_ground_and_a_forced_change_of_authority_hold_the_procedure_until_the_holder_answers():
    with running_server(cameras=False, lost_ground_s=3.0) as (_server, endpoint):
        options = ZenohOptions(mode="peer", connect=[endpoint])
        with TeleopClient(options, operator="alice") as alice, TeleopClient(options, operator="bob") as bob:
            for c in (alice, bob):
                c.wait_for(lambda c: c.state() is not None and c.procedure() is not None, timeout=20)
            out, back = [0.6, 0.0, 0.0, 0.0, 0.0, 0.0], HOME
            steps = [{"kind": "move", "joints": out}, {"kind": "move", "joints": back}, {"kind": "move", "joints": out}]
            assert alice.claim_authority()["granted"]  # and its heartbeat starts
            try:
                assert answer(alice, alice.load_procedure("there and back", steps, "anomaly"))["code"] == "accepted"
                assert answer(alice, alice.start_procedure())["code"] == "accepted"
                alice._stop_heartbeat()  # the ground goes silent (the console died), authority still held
                lost = held(alice)
                assert lost["hold"]["reason"] == "lost_ground" and lost["hold"]["proposal"] == "go"
                assert "no heartbeat from 'alice' for 3." in lost["hold"]["message"]
                alice.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-3, timeout=30)
                assert np.allclose(alice.state()["target"], out)  # the step under way ended, the next waits
                assert alice.procedure()["steps"][1]["state"] == "pending"
                assert alice.claim_authority()["granted"]  # back: its heartbeat again
                assert answer(alice, alice.go(lost["hold"]["hold"]))["code"] == "accepted"
                alice.wait_for(lambda c: c.procedure()["steps"][1]["state"] == "running", timeout=20)
                assert bob.claim_authority(force=True)["granted"]
                taken = held(alice, lost["hold"]["hold"])
                assert taken["hold"]["reason"] == "authority"
                assert "passed from 'alice' to 'bob': 'bob' answers" in taken["hold"]["message"]
                rejected(alice, alice.go(taken["hold"]["hold"]), "command authority is held by 'bob', not 'alice'")
                assert answer(bob, bob.go(taken["hold"]["hold"]))["code"] == "accepted"
                bob.wait_for(lambda c: c.procedure()["state"] == "done", timeout=60)
                assert [s["state"] for s in bob.procedure()["steps"]] == ["done"] * 3
            finally:
                bob.release_authority()
                alice.release_authority()


def test_a_tool_change_step_takes_the_tool_and_the_procedure_then_cuts_only_with_the_cutter():
    with (
        running_server(speed=4.0, cameras=False) as (_server, endpoint),
        TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]), operator="alice") as alice,
    ):
        alice.wait_for(lambda c: c.state() is not None and c.latest("tool") is not None, timeout=20)
        assert alice.latest("tool")["in_hand"] == "cutter"
        steps = [{"kind": "tool_change", "tool": "inspector"}]
        assert answer(alice, alice.load_procedure("look", steps, "anomaly"))["code"] == "accepted"
        assert answer(alice, alice.start_procedure())["code"] == "accepted"
        alice.wait_for(lambda c: c.task()["task"] == "tool_change", timeout=PLANNED_ANSWER_TIMEOUT_S)
        rejected(alice, alice.abort_cut(), "the tool change is step 0 of procedure 'look'")
        alice.wait_for(lambda c: c.procedure()["state"] == "done", timeout=60)
        assert alice.latest("tool")["in_hand"] == "inspector" and alice.task()["state"] == "done"
        center = alice.info()["blanket"]["center"]
        line = [{"kind": "cut", "start": center, "end": np.add(center, [0, 0.1, 0]).tolist()}]
        rejected(alice, alice.load_procedure("cut", line), "the cut needs the cutter; in hand: inspector")


def test_a_capture_outside_the_envelope_holds_the_procedure_as_capture_failed_and_abort_ends_it():
    """The tool box 8 mm off where the ground thinks (``--tool-misalign 8,1``: outside the 5 mm envelope):
    the change's stow is refused, the procedure holds onboard with reason ``capture_failed`` proposing a
    skip, the cutter still in hand; ``abort`` (what a misaligned box calls for) ends it, nothing more moves."""
    with (
        running_server(speed=4.0, cameras=False, tool_misalign=ToolMisalign(0.008, math.radians(1.0), 25)) as (
            _server,
            endpoint,
        ),
        TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]), operator="alice") as alice,
    ):
        alice.wait_for(lambda c: c.state() is not None and c.latest("tool") is not None, timeout=20)
        steps = [{"kind": "tool_change", "tool": "gripper"}, {"kind": "wait"}]
        assert answer(alice, alice.load_procedure("change", steps, "anomaly"))["code"] == "accepted"
        assert alice.claim_authority()["granted"]
        try:
            assert answer(alice, alice.start_procedure())["code"] == "accepted"
            hold = held(alice)
            assert hold["step"] == 0 and hold["hold"]["reason"] == "capture_failed", hold
            assert hold["hold"]["proposal"] == "skip" and hold["steps"][0]["state"] == "failed"
            assert alice.latest("tool")["in_hand"] == "cutter"  # refused: nothing snapped, the cutter kept
            assert answer(alice, alice.abort_procedure())["code"] == "accepted"
            alice.wait_for(lambda c: c.procedure()["state"] == "aborted", timeout=20)
            assert alice.latest("tool")["in_hand"] == "cutter"
        finally:
            alice.release_authority()


def test_a_check_that_never_finishes_is_answered_all_the_same_and_the_next_load_goes_through():
    """Every load is answered: a check stuck past its deadline (a planner fault injected here: the
    check waits on an event) is rejected with the reason, nothing moves, and once the planner is free
    again the next load is checked and accepted."""
    with running_server(speed=3.0, cameras=False) as (server, endpoint):
        runner = server._dispatcher.procedure
        release = threading.Event()
        real_check = runner._check

        def stuck_check(*args):
            release.wait(30)
            return real_check(*args)

        runner.check_timeout_s = 1.0
        runner._check = stuck_check
        with TeleopClient(ZenohOptions(mode="peer", connect=[endpoint]), operator="alice") as alice:
            alice.wait_for(lambda c: c.state() is not None and c.procedure() is not None, timeout=20)
            target = alice.state()["target"]
            steps = [{"kind": "move", "joints": [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]}]
            rejected(alice, alice.load_procedure("stuck", steps), "the check took over 1 s and was given up: nothing")
            assert procedure(alice)["state"] == "none" and alice.state()["target"] == target
            runner._check = real_check
            release.set()  # the stuck thread finishes into a future nobody reads
            runner.check_timeout_s = 60.0
            seq = alice.load_procedure("after", steps)
            assert answer(alice, seq)["code"] == "accepted"
            assert procedure(alice, seq)["name"] == "after"  # the status sent after the answer
