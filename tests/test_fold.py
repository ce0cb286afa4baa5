"""Folding a flap back (issue 24 part 4): the flap planner's checks, and through a real sim server on Zenoh
(loopback) stepped faster than real time: a procedure's three cuts free a flap, the gripper is taken and
the fold takes the flap to 120°, listed on ``P/tm/blanket``; every bad fold is rejected with nothing
moving; an abort lets go and backs out; a reset leaves no flaps."""

from __future__ import annotations

import numpy as np
import pytest

from era_common.flaps import find_flaps
from era_common.fold import FoldInfeasible, plan_fold
from era_common.kinematics import DEFAULT_ACCEL_LIMIT_RADPS2, DEFAULT_VELOCITY_LIMIT_RADPS
from tests.tool_wire import answer, at_rest, fast_server

#: The standard flap (bench_procedure's): a 0.30 m free edge at v = 0.075, 0.15 m sides, the hinge at v = -0.075.
FLAP_UV = (
    ((-0.15, -0.075), (-0.15, 0.075)),
    ((-0.15, 0.075), (0.15, 0.075)),
    ((0.15, 0.075), (0.15, -0.075)),
)
EDGE = [[-0.15, 0.075], [0.15, 0.075]]
LIMITS = (DEFAULT_VELOCITY_LIMIT_RADPS, DEFAULT_ACCEL_LIMIT_RADPS2)
#: Its wire test waits on the clock but bounds no time a loaded machine misses: beside the clock group.
pytestmark = [pytest.mark.beside_clock]


@pytest.mark.unit
def test_the_planner_needs_the_gripper_and_says_the_range_it_reaches(scene):
    (flap,) = find_flaps([np.array(line) for line in FLAP_UV], scene.blanket.size)
    with pytest.raises(FoldInfeasible, match=r"^the fold needs the gripper; in hand: cutter$"):
        plan_fold(scene, flap, 120.0, "cutter", np.zeros(6), *LIMITS)
    with pytest.raises(FoldInfeasible, match=r"to 180° is out of reach: from 0° the arm reaches 0\.\.1[0-9]{2}°"):
        plan_fold(scene, flap, 180.0, "gripper", np.zeros(6), *LIMITS)
    plan = plan_fold(scene, flap, 120.0, "gripper", np.zeros(6), *LIMITS)
    # the arc ends with the tip on the edge at 120° (the checked samples' last solution)
    assert plan.arc.q_samples_rad[-1].shape == (6,) and 20.0 < plan.duration_s < 120.0


def _steps(scene) -> list[dict]:
    b = scene.blanket
    cuts = [
        {
            "kind": "cut",
            "start": b.from_plane([*p, 0.0]).tolist(),
            "end": b.from_plane([*q, 0.0]).tolist(),
            "speed": 0.1,
        }
        for p, q in FLAP_UV
    ]
    return [*cuts, {"kind": "tool_change", "tool": "gripper"}, {"kind": "fold", "edge": EDGE, "angle_deg": 120}]


def _rejected(arm, seq: int, says: str) -> None:
    reply = answer(arm, seq)
    assert reply["code"] == "rejected" and says in reply["message"], reply


@pytest.mark.realtime
def test_three_cuts_a_change_and_a_fold_to_120_degrees_and_every_bad_fold_moves_nothing(scene):
    with fast_server(scene) as (server, arm):
        _rejected(arm, arm.fold(120, flap=0), "the fold needs the gripper; in hand: cutter")
        # A procedure names the flap by the free edge its cuts will make: checked at load.
        wrong = [*_steps(scene)[:-1], {"kind": "fold", "edge": [[-0.15, 0.2], [0.15, 0.2]], "angle_deg": 120}]
        _rejected(arm, arm.load_procedure("wrong edge", wrong), "step 4 (fold to 120°): no flap's free edge is")
        assert answer(arm, arm.load_procedure("flap", _steps(scene)), timeout=60)["code"] == "accepted"
        assert arm.claim_authority()["granted"]
        assert answer(arm, arm.start_procedure())["code"] == "accepted"
        arm.wait_for(lambda c: (c.procedure() or {}).get("state") in ("done", "held", "failed"), timeout=300)
        assert arm.procedure()["state"] == "done", arm.procedure()
        arm.wait_for(lambda c: c.flaps() and abs(c.flaps()[0]["angle_deg"] - 120) < 2.0, timeout=10)
        (flap,) = arm.flaps()
        assert flap["id"] == 0
        np.testing.assert_allclose(sorted(flap["edge"]), EDGE, atol=1e-3)  # the cuts as made, to the planner's mm
        np.testing.assert_allclose([p[1] for p in flap["hinge"]], [-0.075, -0.075], atol=1e-3)
        print(f"flap folded to {flap['angle_deg']:.2f}° (asked 120°)")

        at_rest(arm)  # a fold starts from rest: refused while the last one's arm settles, whatever else is wrong
        target, task = arm.state()["target"], server.task
        for seq, says in (
            (arm.fold(90, flap=3), "no flap 3 on the blanket (flaps: 0)"),
            (arm.fold(90, edge=[[-0.15, 0.0], [0.15, 0.0]]), "no flap's free edge is"),
            (arm.fold(181, flap=0), "'angle_deg' must be within 0..180"),
            (arm.fold(179, flap=0), "is out of reach: from 120° the arm reaches"),
        ):
            _rejected(arm, seq, says)
        assert arm.state()["target"] == target and server.task is task  # nothing moved, no new task

        assert answer(arm, arm.fold(60, edge=EDGE))["code"] == "accepted"
        arm.wait_for(lambda c: c.latest("task")["task"] == "fold" and c.latest("task")["state"] == "folding", 10)
        _rejected(arm, arm.fold(30, flap=0), "a fold is already running")
        arm.wait_for(lambda c: c.latest("task")["phase"] == "fold", timeout=60)
        arm.wait_for(lambda c: c.flaps()[0]["angle_deg"] < 115.0, timeout=60)  # on its way down, then abort
        assert answer(arm, arm.abort_cut())["code"] == "accepted"
        arm.wait_for(lambda c: c.latest("task")["state"] == "aborted", timeout=30)
        angle = np.degrees(server.sim.flaps.angle_rad(0))
        assert 60 < angle < 116 and server.sim.flaps.grasped is None  # let go where it was, on the way down

        arm.reset()
        arm.wait_for(lambda c: c.blanket() is not None and c.flaps() == [] and c.blanket()["cuts"] == [], timeout=10)
        assert server.sim.flaps.formed == ()
