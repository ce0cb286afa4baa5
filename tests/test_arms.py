"""The second arm in the model and onboard: the registry, its attach, its kinematics on its base, its
control, and the grapple (capture inside the envelope holds the client, outside is refused)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from era_common.arms import ARM_NAMES, ARMS, ERA, GRAPPLE, HOLDER, arm_keys, arm_spec, grasp_joints
from era_common.assets import SCENE_XML
from era_common.cameras import CAMERAS
from era_common.kinematics import JOINT_NAMES, forward_kinematics, frame_transforms, jacobian
from era_common.model import SceneModel
from era_common.wire import Keys
from sim_server.arm import ArmSimulation
from sim_server.grapple_approach import GrappleApproach, plan_approach
from sim_server.holder import GrappleRefused
from sim_server.safety import SafetyMonitor

pytestmark = [pytest.mark.unit]


@pytest.fixture(scope="module")
def q_grasp() -> np.ndarray:
    """The holder's joints with its probe tip on the fixture (world-frame IK on its base)."""
    return grasp_joints()


def _at_fixture(scene: SceneModel, q_grasp) -> ArmSimulation:
    sim = ArmSimulation(scene)
    sim.holder.set_goal(q_grasp)
    for _ in range(int(14.0 / sim.dt_s)):
        sim.step()
    return sim


# -- the registry ---------------------------------------------------------------------------------


def test_the_registry_names_the_first_arm_as_today_and_the_holder_under_its_own_keys():
    assert ARM_NAMES == ("era", "holder") and ARMS[0] is ERA
    assert ERA.keys("era") == Keys("era")  # the first arm's keys are today's, exactly
    holder = arm_keys("holder", "era")
    assert holder.joint_states == "era/arm/holder/tm/joint_states"
    assert holder.tc("joints") == "era/arm/holder/tc/joints"
    assert holder.tc("stop") == "era/arm/holder/tc/stop"
    assert holder.tc("grapple") == "era/arm/holder/tc/grapple"
    assert HOLDER.cameras == () and HOLDER.tools == () and HOLDER.end_effector == "grapple"
    with pytest.raises(ValueError, match="no arm 'x': arms are era, holder"):
        arm_spec("x")


# -- the model ------------------------------------------------------------------------------------


def test_the_first_arm_keeps_its_indices_names_and_cameras(scene):
    era = scene.arms["era"]
    assert era.qpos_index == slice(0, 6) and era.dof_index == slice(0, 6) and era.actuator_index == slice(0, 6)
    assert scene.qpos_index == slice(0, 6) and scene.actuator_index == slice(0, 6)
    names = [mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in scene.joint_ids]
    assert names == list(JOINT_NAMES)
    assert scene.model.ncam == len(CAMERAS)  # the holder carries none
    assert scene.model.nsensor == 2  # the first arm's wrist force and torque only
    np.testing.assert_array_equal(scene.home_qpos, np.zeros(6))


def test_the_holder_is_attached_with_its_prefix_and_collides_with_the_first_arm_not_itself(scene):
    m, holder = scene.model, scene.arms["holder"]
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in holder.joint_ids]
    assert names == [f"holder/{n}" for n in JOINT_NAMES]
    np.testing.assert_allclose(holder.joint_lower_rad, scene.joint_lower_rad)
    np.testing.assert_allclose(holder.torque_limit_nm, scene.torque_limit_nm)
    colliding = [g for g in range(m.ngeom) if m.geom_contype[g] or m.geom_conaffinity[g]]

    def collide(a, b) -> bool:
        return bool(m.geom_contype[a] & m.geom_conaffinity[b] or m.geom_contype[b] & m.geom_conaffinity[a])

    era = [g for g in colliding if m.geom_bodyid[g] in scene.arm_body_ids]
    other = [g for g in colliding if m.geom_bodyid[g] in holder.body_ids]
    sats = [g for g in colliding if m.geom_bodyid[g] in scene.spacecraft_body_ids]
    assert era and other and sats
    assert all(collide(a, b) for a in era for b in other)
    assert all(collide(a, b) for a in other for b in sats) and all(collide(a, b) for a in era for b in sats)
    assert not any(collide(a, b) for a in other for b in other)
    assert not any(collide(a, b) for a in era for b in era)


def test_a_scene_without_the_holder_still_loads_with_the_first_arm_alone():
    one = SceneModel(mujoco.MjModel.from_xml_path(str(SCENE_XML)))
    assert list(one.arms) == ["era"] and one.other_arm_body_ids == frozenset()
    assert ArmSimulation(one).holder is None


def test_the_holder_is_home_at_reset_and_nothing_touches(scene):
    sim = ArmSimulation(scene)
    np.testing.assert_allclose(sim.holder.q, HOLDER.home_rad)
    np.testing.assert_allclose(scene.rest_qpos[scene.arms["holder"].qpos_index], HOLDER.home_rad)
    for _ in range(500):
        sim.step()
    assert scene.forbidden_contacts(sim.data) == []
    assert np.max(np.abs(sim.holder.q - HOLDER.home_rad)) < 1e-3  # the PID holds it against gravity


# -- kinematics on a base -------------------------------------------------------------------------


def test_the_holder_kinematics_in_the_world_match_mujoco(scene):
    holder = scene.arms["holder"]
    data = mujoco.MjData(scene.model)
    rng = np.random.default_rng(26)
    W = HOLDER.world_T_base()
    for _ in range(20):
        q = rng.uniform(holder.joint_lower_rad, holder.joint_upper_rad)
        data.qpos[holder.qpos_index] = q
        mujoco.mj_kinematics(scene.model, data)
        tip = forward_kinematics(q, tool_length_m=GRAPPLE.length_m, world_T_base=W)
        np.testing.assert_allclose(tip[:3, 3], data.site_xpos[holder.grapple.tip_site], atol=1e-9)
        np.testing.assert_allclose(tip[:3, :3], data.site_xmat[holder.grapple.tip_site].reshape(3, 3), atol=1e-9)
        base = frame_transforms(q, world_T_base=W)[0]
        np.testing.assert_allclose(base[:3, 3], data.site_xpos[holder.base_site], atol=1e-12)
    # The world-frame Jacobian is the base frame's turned by the base's rotation.
    q = rng.uniform(-1, 1, 6)
    J_world, J_base = jacobian(q, world_T_base=W), jacobian(q)
    np.testing.assert_allclose(J_world[:3], W[:3, :3] @ J_base[:3], atol=1e-12)
    np.testing.assert_allclose(J_world[3:], W[:3, :3] @ J_base[3:], atol=1e-12)


def test_the_first_arm_kinematics_are_unchanged_by_a_base_argument():
    q = np.array([0.3, 0.2, -0.2, 0.3, 0.1, -0.1])
    np.testing.assert_array_equal(forward_kinematics(q), forward_kinematics(q, world_T_base=None))
    np.testing.assert_allclose(forward_kinematics(q, world_T_base=np.eye(4)), forward_kinematics(q), atol=0)


def test_the_holder_reaches_the_fixture_well_inside_its_limits(q_grasp):
    assert np.max(np.abs(q_grasp)) <= np.pi / 2 - 0.2
    T = forward_kinematics(q_grasp, tool_length_m=GRAPPLE.length_m, world_T_base=HOLDER.world_T_base())
    np.testing.assert_allclose(T[:3, 3], GRAPPLE.fixture_world_m, atol=1e-6)


# -- the grapple ----------------------------------------------------------------------------------


def _client_motion_under_push(sim: ArmSimulation, push_n: float = 200.0, steps: int = 1000) -> float:
    """The largest rotation of the client on its latch (rad) under a push on the blanket along -x and +y."""
    blanket = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "blanket")
    rest = sim.client.dock_displacement(sim.data)
    peak = 0.0
    for _ in range(steps):
        sim.data.xfrc_applied[blanket] = [-push_n, push_n, 0.0, 0.0, 0.0, 0.0]
        sim.step()
        peak = max(peak, float(np.max(np.abs(sim.client.dock_displacement(sim.data) - rest)[3:])))
    sim.data.xfrc_applied[blanket] = 0.0
    return peak


def test_a_capture_inside_the_envelope_holds_the_client_on_the_brakes(scene, q_grasp):
    free = _client_motion_under_push(ArmSimulation(scene))
    sim = _at_fixture(scene, q_grasp)
    found = sim.holder.capture()
    assert found.within and found.position_m < GRAPPLE.envelope_m
    dock_before = sim.client.dock_displacement(sim.data)
    for _ in range(250):
        sim.step()
    # The capture locks the probe where it found it: it does not pull the client.
    assert np.max(np.abs(sim.client.dock_displacement(sim.data) - dock_before)[:3]) < 2e-5
    held = _client_motion_under_push(sim)
    assert held < 0.1 * free
    assert sim.holder.holding and scene.forbidden_contacts(sim.data) == []
    with pytest.raises(GrappleRefused, match="release the grapple first"):
        sim.holder.set_goal(HOLDER.home_rad)
    sim.holder.release()
    assert not sim.holder.holding and not sim.data.eq_active[scene.arms["holder"].grapple.weld_eq]


def test_a_capture_outside_the_envelope_is_refused_with_the_distance_and_nothing_moves(scene, q_grasp):
    sim = _at_fixture(scene, q_grasp + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.1]))  # the wrist rolled 5.7°
    active = sim.data.eq_active.copy()
    q = sim.holder.q
    with pytest.raises(GrappleRefused, match=r"mm and \d+\.\d\d° off the fixture: outside the envelope \(10 mm, 3°\)"):
        sim.holder.capture()
    np.testing.assert_array_equal(sim.data.eq_active, active)
    np.testing.assert_array_equal(sim.holder.q, q)
    assert not sim.holder.holding and sim.holder.last is not None and not sim.holder.last.within
    far = ArmSimulation(scene)  # at home, metres away
    with pytest.raises(GrappleRefused, match=r"the probe is \d{4}\.\d mm and"):
        far.holder.capture()


# -- safety -----------------------------------------------------------------------------------------


def test_an_arm_to_arm_contact_is_a_safety_stop_of_both_arms(scene):
    sim = ArmSimulation(scene)
    safety = SafetyMonitor(scene, sim)
    sim.holder.set_goal([0.0, -1.57, 0.0, 0.0, 0.0, 0.0])  # the holder stood up beside the servicer
    for _ in range(int(13.0 / sim.dt_s)):
        sim.step()
        assert safety.check() is None
    goal = np.array([np.radians(70), -1.3, 0.0, 0.0, 0.0, 0.0])  # the first arm leant into it, and beyond
    sim.set_goal(goal)
    message = None
    for _ in range(int(20.0 / sim.dt_s)):
        sim.step()
        message = safety.check()
        if message is not None:
            break
    assert message is not None and "holder/link" in message and message.endswith("arms stopped"), message
    assert sim.holding and not sim.holder.moving  # both held
    assert np.max(np.abs(sim.shaper.goal - goal)) > 0.05  # stopped short of the goal


def test_the_other_arm_touching_while_the_first_stays_stopped_in_contact_is_a_new_stop(scene):
    """One latch for both arms must not let the holder, moved after the first arm's stop, push on unseen."""
    sim = ArmSimulation(scene)
    safety = SafetyMonitor(scene, sim)

    def first_stop(seconds: float) -> str | None:
        for _ in range(int(seconds / sim.dt_s)):
            sim.step()
            if (message := safety.check()) is not None:
                return message
        return None

    sim.set_goal([0.0, 1.5, 0.0, 0.0, 0.0, 0.0])  # the first arm's wrist down onto the client's bus
    stopped = first_stop(15.0)
    assert stopped is not None and "client_bus" in stopped and stopped.endswith("arm stopped"), stopped
    assert first_stop(0.5) is None  # held there, still touching: the same impact
    assert scene.forbidden_contacts(sim.data)
    sim.holder.set_goal([0.0, 1.5, 0.0, 0.0, 0.0, 0.0])  # then the holder, into its own side's panel
    again = first_stop(5.0)
    assert again is not None and "holder/" in again and again.endswith("arms stopped"), again
    assert not sim.holder.moving


# -- the onboard approach ----------------------------------------------------------------------------


def test_an_approach_interrupted_by_a_stop_ends_failed_and_captures_nothing(scene):
    sim = ArmSimulation(scene)
    approach = GrappleApproach(sim.holder, plan_approach(sim.holder))
    for _ in range(500):
        sim.step()
        approach.tick()
    sim.holder.brake()
    approach.tick()
    assert not approach.running and approach.failed and "stopped during its pregrasp" in approach.result
    assert not sim.holder.holding
