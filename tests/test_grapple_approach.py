"""The holder's onboard grapple approach, simulated whole: a joint move to the pre-grasp, straight in, the capture."""

from __future__ import annotations

import numpy as np
import pytest

from era_common.arms import GRAPPLE
from era_common.cut import plan_cut
from sim_server.arm import ArmSimulation
from sim_server.blanket_features import Seam
from sim_server.cut import CutTask
from sim_server.grapple_approach import GrappleApproach, plan_approach
from sim_server.safety import SafetyMonitor

pytestmark = [pytest.mark.slow]


def test_the_onboard_approach_goes_to_the_pregrasp_then_straight_in_and_captures(scene):
    sim = ArmSimulation(scene)
    plan = plan_approach(sim.holder)
    np.testing.assert_allclose(plan.world_T_grasp[:3, 3], GRAPPLE.fixture_world_m, atol=1e-6)
    approach = GrappleApproach(sim.holder, plan)
    phases, off_line_m = [], 0.0
    start, end = plan.world_T_pregrasp[:3, 3], plan.world_T_grasp[:3, 3]
    axis = (end - start) / np.linalg.norm(end - start)
    for _ in range(int(60.0 / sim.dt_s)):
        sim.step()
        approach.tick()
        if not phases or phases[-1] != approach.phase:
            phases.append(approach.phase)
        if approach.phase == "approach":
            d = sim.holder.world_T_tip()[:3, 3] - start
            off_line_m = max(off_line_m, float(np.linalg.norm(d - (d @ axis) * axis)))
        if not approach.running:
            break
    assert phases == ["pregrasp", "approach", "capture"]
    assert not approach.failed and approach.result.startswith("grappled the fixture"), approach.result
    assert sim.holder.holding and off_line_m < 0.002  # straight in, within 2 mm
    assert sim.holder.last.position_m < 0.002


def _cut_across_a_seam(sim: ArmSimulation) -> tuple[dict, float, list[str]]:
    """A 0.5 m cut at 0.1 m/s across a taped seam in the blanket's middle: (its result, the client's largest
    rotation on its latch while cutting (rad), the safety stops)."""
    scene = sim.scene
    safety = SafetyMonitor(scene, sim)
    blanket = sim.blanket_now()
    start, end = blanket.from_plane([-0.25, 0, 0]), blanket.from_plane([0.25, 0, 0])
    plan = plan_cut(start, end, 0.1, scene, sim.q_target, blanket=blanket)
    task = CutTask(plan, sim)
    sim.start_motion(task)
    rest, turn, stops = sim.client.dock_displacement(sim.data), 0.0, []
    for _ in range(int(120.0 / sim.dt_s)):
        sim.step()
        stop = safety.check()
        if stop is not None:
            stops.append(stop)
            break
        if task.phase == "cutting":
            turn = max(turn, float(np.max(np.abs(sim.client.dock_displacement(sim.data) - rest)[3:])))
        if task.finished:
            break
    return task.result(), turn, stops


def test_the_first_arm_cuts_clear_of_the_holder_holding_and_the_client_moves_far_less(scene):
    seam = (Seam(0.0, -0.3, 0.0, 0.3, 0.03),)
    free, free_turn, _ = _cut_across_a_seam(ArmSimulation(scene, blanket_features=seam))
    sim = ArmSimulation(scene, blanket_features=seam)
    approach = GrappleApproach(sim.holder, plan_approach(sim.holder))
    while approach.running:
        sim.step()
        approach.tick()
    assert sim.holder.holding
    held, held_turn, stops = _cut_across_a_seam(sim)
    assert stops == [] and held["state"] == "done" and held["completion"] > 0.99
    assert held_turn < 0.1 * free_turn
    assert held["deviation_max_m"] <= free["deviation_max_m"] + 1e-4
