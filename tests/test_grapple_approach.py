"""The holder's onboard grapple approach, simulated whole: a joint move to the pre-grasp, straight in, the capture."""

from __future__ import annotations

import numpy as np
import pytest

from era_common.arms import GRAPPLE
from sim_server.arm import ArmSimulation
from sim_server.grapple_approach import GrappleApproach, plan_approach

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
