"""The wrist force/torque sensor: where it sits in the model, what MuJoCo's reading means (the sign
convention of ``P/tm/wrench``, docs/protocol.md), the noise added onboard, the onboard limit, the
flags, and the stream on the wire from a real sim server."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from era_common.assets import build as builder
from era_common.model import WRIST_BODY, WRIST_SITE
from sim_server.arm import ArmSimulation

#: A pose clear of both satellites, every joint turned (so no axis lines up with gravity by chance).
POSE = np.array([0.3, 0.2, -0.4, 0.5, 0.2, 0.7])
CUTTER_KG = builder.LINK_MASS_KG["cutter"]


def _body(model, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


def _static(scene, q, xfrc=None) -> tuple[mujoco.MjData, np.ndarray, np.ndarray]:
    """The arm held still at ``q`` (inverse dynamics with zero velocity and acceleration), with
    ``xfrc`` (force, torque at the cutter's centre of mass; world frame) on the cutter; returns the
    data and the sensor's reading turned into the world frame (force N, torque N·m)."""
    data = mujoco.MjData(scene.model)
    scene.set_joint_positions(data, q)
    if xfrc is not None:
        data.xfrc_applied[_body(scene.model, "cutter")] = xfrc
    mujoco.mj_inverse(scene.model, data)  # qvel = qacc = 0: the arm stands still whatever acts on it
    world_R_site = data.site_xmat[scene.wrist_site].reshape(3, 3)
    force, torque = scene.wrist_wrench(data)
    return data, world_R_site @ force, world_R_site @ torque


@pytest.mark.unit
def test_the_sensor_is_a_massless_body_between_link6_and_the_cutter_with_its_site_on_the_flange(scene):
    m = scene.model
    sensor, cutter, link6 = _body(m, WRIST_BODY), _body(m, "cutter"), _body(m, "link6")
    assert m.body_parentid[sensor] == link6 and m.body_parentid[cutter] == sensor
    assert m.body_jntnum[sensor] == 0 and m.body_mass[sensor] == 0.0  # link 6 keeps its 4.0606 kg
    assert m.body_geomnum[sensor] == 0  # nothing to draw or collide: the console and contacts are unchanged
    assert sum(m.body_mass[_body(m, b)] for b in builder.LINK_MASS_KG) == pytest.approx(m.body_subtreemass[1])
    data = mujoco.MjData(m)
    scene.set_joint_positions(data, POSE)
    mujoco.mj_kinematics(m, data)
    # On the tool flange, 0.577 m along link 6's axis; axes those of D-H frame n (the tool tip's),
    # the blade tip 0.260 m along its -x.
    site, tip = data.site_xpos[scene.wrist_site], data.site_xpos[scene.tool_site]
    site_R, tip_R = (data.site_xmat[s].reshape(3, 3) for s in (scene.wrist_site, scene.tool_site))
    np.testing.assert_allclose(site_R, tip_R, atol=1e-12)
    np.testing.assert_allclose(site_R.T @ (tip - site), [-0.260, 0, 0], atol=1e-12)
    link6_R = data.xmat[link6].reshape(3, 3)
    np.testing.assert_allclose(link6_R.T @ (site - data.xpos[link6]), [-builder.END_EFFECTOR_LENGTH_M, 0, 0], atol=1e-12)
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, scene.wrist_site) == WRIST_SITE


@pytest.mark.unit
def test_at_rest_the_sensor_holds_up_the_cutters_weight_about_its_centre_of_mass(scene):
    g = scene.model.opt.gravity
    for q in (np.zeros(6), POSE):
        data, force, torque = _static(scene, q)
        np.testing.assert_allclose(force, -CUTTER_KG * g, atol=1e-12)  # +0.048 N up: the arm holds the tool
        lever = data.xipos[_body(scene.model, "cutter")] - data.site_xpos[scene.wrist_site]
        np.testing.assert_allclose(torque, np.cross(lever, -CUTTER_KG * g), atol=1e-12)
    assert np.linalg.norm(force) == pytest.approx(0.048)


@pytest.mark.unit
def test_an_external_wrench_on_the_tool_reads_back_reversed_about_the_sensor_origin(scene):
    """``xfrc_applied`` (force f at the cutter's centre of mass, torque τ): at rest the arm side holds it,
    so the sensor reads -f, and -(τ + lever × f) about its origin, plus the weight."""
    f, tau = np.array([1.0, -2.0, 3.0]), np.array([0.1, 0.2, -0.3])
    _, weight_f, weight_t = _static(scene, POSE)
    data, force, torque = _static(scene, POSE, np.concatenate([f, tau]))
    lever = data.xipos[_body(scene.model, "cutter")] - data.site_xpos[scene.wrist_site]
    np.testing.assert_allclose(force - weight_f, -f, atol=1e-12)
    np.testing.assert_allclose(torque - weight_t, -(tau + np.cross(lever, f)), atol=1e-12)


@pytest.mark.unit
def test_the_arm_under_its_controller_settles_to_the_static_reading(scene):
    """The same through the real controller and ``mj_step``: held by its PID, the arm settles, and the
    reading is the static one (the inertial load all but gone) within 1e-4 N and N·m."""
    sim = ArmSimulation(scene)
    sim.reset(POSE)
    f = np.array([0.0, 0.5, -0.5])
    sim.data.xfrc_applied[_body(scene.model, "cutter")] = np.concatenate([f, np.zeros(3)])
    for _ in range(1500):  # 3 s
        sim.step()
    force, torque = scene.wrist_wrench(sim.data)
    world_R_site = sim.data.site_xmat[scene.wrist_site].reshape(3, 3)
    _, static_f, static_t = _static(scene, scene.joint_positions(sim.data), np.concatenate([f, np.zeros(3)]))
    np.testing.assert_allclose(world_R_site @ force, static_f, atol=1e-4)
    np.testing.assert_allclose(world_R_site @ torque, static_t, atol=1e-4)
