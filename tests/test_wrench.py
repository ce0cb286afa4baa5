"""The wrist force/torque sensor: where it sits in the model, what MuJoCo's reading means (the sign
convention of ``P/tm/wrench``, docs/protocol.md), the noise added onboard, the onboard limit, the
flags, and the stream on the wire from a real sim server."""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest

from era_common.assets import SCENE_XML
from era_common.assets import build as builder
from era_common.model import WRIST_BODY, WRIST_SITE, SceneModel
from era_common.wire import SimInfo, Wrench, WrenchInfo, encode, read_reply, read_sample
from era_common.wrench_settings import WrenchSettings
from sim_server.arm import ArmSimulation
from sim_server.safety import SafetyMonitor
from sim_server.wrist_sensor import WristSensor
from tests.helpers import client_for, eventually, running_server

#: A pose clear of both satellites, every joint turned (so no axis lines up with gravity by chance).
POSE = np.array([0.3, 0.2, -0.4, 0.5, 0.2, 0.7])
CUTTER_KG = builder.BODY_MASS_KG["cutter"]


def _body(model, name: str) -> int:
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name)


#: How close a settled arm's reading comes to the static one (N, N·m): the cutter is a body of its own,
#: welded to the flange (``era_common.tools``), so the static reading is that of the arm held still by its
#: controller, the weld settled (inverse dynamics holds no soft weld up), its m·a all but gone.
SETTLED_ATOL = 1e-4


def _static(scene, q, xfrc=None) -> tuple[mujoco.MjData, np.ndarray, np.ndarray]:
    """The arm held still at ``q`` by its controller for 3 s, with ``xfrc`` (force, torque at the
    cutter's centre of mass; world frame) on the cutter; returns the data and the sensor's reading
    turned into the world frame (force N, torque N·m)."""
    sim = ArmSimulation(scene, blanket_material=None)
    sim.reset(q)
    if xfrc is not None:
        sim.data.xfrc_applied[_body(scene.model, "cutter")] = xfrc
    for _ in range(1500):
        sim.step()
    data = sim.data
    world_R_site = data.site_xmat[scene.wrist_site].reshape(3, 3)
    force, torque = scene.wrist_wrench(data)
    return data, world_R_site @ force, world_R_site @ torque


@pytest.mark.unit
def test_the_sensor_is_a_massless_body_on_link6_its_site_on_the_flange_the_cutter_welded_to_it(scene):
    m = scene.model
    sensor, cutter, link6 = _body(m, WRIST_BODY), _body(m, "cutter"), _body(m, "link6")
    assert m.body_parentid[sensor] == link6 and m.body_parentid[cutter] == 0  # the cutter: a free body
    assert m.body_jntnum[sensor] == 0 and m.body_mass[sensor] == 0.0  # link 6 keeps its 4.0606 kg
    assert m.body_geomnum[sensor] == 0  # nothing to draw or collide: the console and contacts are unchanged
    assert sum(m.body_mass[_body(m, b)] for b in builder.LINK_MASS_KG) == pytest.approx(m.body_subtreemass[1])
    hold = scene.tools["cutter"].hold_eq
    assert m.eq_obj1id[hold] == scene.wrist_site and m.eq_obj2id[hold] == scene.tools["cutter"].mount_site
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
    flange = [-builder.END_EFFECTOR_LENGTH_M, 0, 0]
    np.testing.assert_allclose(link6_R.T @ (site - data.xpos[link6]), flange, atol=1e-12)
    assert mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SITE, scene.wrist_site) == WRIST_SITE


@pytest.mark.unit
def test_at_rest_the_sensor_holds_up_the_cutters_weight_about_its_centre_of_mass(scene):
    g = scene.model.opt.gravity
    for q in (np.zeros(6), POSE):
        data, force, torque = _static(scene, q)
        np.testing.assert_allclose(force, -CUTTER_KG * g, atol=SETTLED_ATOL)  # +0.048 N up: the arm holds it
        lever = data.xipos[_body(scene.model, "cutter")] - data.site_xpos[scene.wrist_site]
        np.testing.assert_allclose(torque, np.cross(lever, -CUTTER_KG * g), atol=SETTLED_ATOL)
    assert np.linalg.norm(force) == pytest.approx(0.048, abs=SETTLED_ATOL)


@pytest.mark.unit
def test_an_external_wrench_on_the_tool_reads_back_reversed_about_the_sensor_origin(scene):
    """``xfrc_applied`` (force f at the cutter's centre of mass, torque τ): at rest the arm side holds it,
    so the sensor reads -f, and -(τ + lever × f) about its origin, plus the weight."""
    f, tau = np.array([1.0, -2.0, 3.0]), np.array([0.1, 0.2, -0.3])
    _, weight_f, weight_t = _static(scene, POSE)
    data, force, torque = _static(scene, POSE, np.concatenate([f, tau]))
    lever = data.xipos[_body(scene.model, "cutter")] - data.site_xpos[scene.wrist_site]
    np.testing.assert_allclose(force - weight_f, -f, atol=SETTLED_ATOL)
    np.testing.assert_allclose(torque - weight_t, -(tau + np.cross(lever, f)), atol=SETTLED_ATOL)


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


# -- the noise, added onboard ---------------------------------------------------------------------


def _held_still(scene) -> ArmSimulation:
    sim = ArmSimulation(scene)
    sim.reset(POSE)
    mujoco.mj_forward(sim.model, sim.data)
    return sim


@pytest.mark.unit
def test_the_noise_is_seeded_gaussian_of_the_set_sigma_per_component(scene):
    sim = _held_still(scene)
    settings = WrenchSettings(noise_force_n=0.05, noise_torque_nm=0.002)
    truth = np.concatenate(scene.wrist_wrench(sim.data))

    def readings(seed, n=4000):
        sensor = WristSensor(scene, sim.data, settings, seed=seed)
        out = np.empty((n, 6))
        for i in range(n):
            sensor.read()
            out[i] = np.concatenate([sensor.force_n, sensor.torque_nm])
        return out

    a = readings(7)
    np.testing.assert_array_equal(a, readings(7))  # a seed repeats the run
    assert not np.array_equal(a[:10], readings(8)[:10])
    error = a - truth
    sigma = np.repeat([0.05, 0.002], 3)
    np.testing.assert_allclose(error.std(axis=0), sigma, rtol=0.05)  # 4000 samples: the std within ~2 %
    assert np.all(np.abs(error.mean(axis=0)) < 4 * sigma / np.sqrt(len(a)))
    assert abs(np.corrcoef(error[:, 0], error[:, 1])[0, 1]) < 0.1  # independent axes
    quiet = WristSensor(scene, sim.data, WrenchSettings(noise_force_n=0.0, noise_torque_nm=0.0), seed=1)
    quiet.read()
    np.testing.assert_array_equal(np.concatenate([quiet.force_n, quiet.torque_nm]), truth)
    reading = quiet.reading()
    assert reading.frame == WRIST_SITE and reading.force_n == tuple(truth[:3])
    assert quiet.telemetry().sim_time_s == sim.data.time


@pytest.mark.unit
def test_a_model_without_the_sensor_cannot_have_one(tmp_path):
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    for sensor in list(spec.sensors):
        spec.delete(sensor)
    bare = SceneModel(spec.compile())
    assert bare.wrist_force_index is None
    with pytest.raises(ValueError, match="no wrist force/torque sensor"):
        WristSensor(bare, mujoco.MjData(bare.model), WrenchSettings())


# -- the onboard limit ----------------------------------------------------------------------------


def _push(sim, force_world=(0.0, 0.0, 0.0), torque_world=(0.0, 0.0, 0.0)) -> None:
    sim.data.xfrc_applied[_body(sim.model, "cutter")] = np.concatenate([force_world, torque_world])


def _run(sim, sensor, safety, ticks: int) -> list[str]:
    """Step ``ticks`` physics ticks as the server does (step, read, check); the stops' messages."""
    stops = []
    for _ in range(ticks):
        sim.step()
        sensor.read()
        message = safety.check_wrench(sensor.force_n, sensor.torque_nm)
        if message is not None:
            stops.append(message)
    return stops


@pytest.mark.unit
def test_a_wrench_under_the_limit_does_not_stop_the_arm_and_one_over_it_does_once_per_excursion(scene):
    sim = _held_still(scene)
    settings = WrenchSettings()  # 40 N, 8 N·m
    sensor = WristSensor(scene, sim.data, settings, seed=3)
    safety = SafetyMonitor(scene, sim, settings)
    sim.set_goal(POSE + 0.05)  # moving: a stop is seen as the hold it makes
    _push(sim, force_world=(0.0, 30.0, -20.0))  # 36 N
    assert _run(sim, sensor, safety, 100) == [] and not sim.holding
    _push(sim, force_world=(0.0, 36.0, -20.0))  # 41.2 N: over
    (stop,) = _run(sim, sensor, safety, 100)  # once, though it stays over for 100 ticks
    assert re.fullmatch(r"wrist wrench over its limit: force 41\.\d N > 40 N: arm stopped", stop), stop
    assert sim.holding
    sim.set_goal(POSE)  # the operator moves on, still over the limit: no second stop
    assert _run(sim, sensor, safety, 50) == [] and not sim.holding
    _push(sim, force_world=(0.0, 35.0, -15.0))  # 38 N: under the limit but above the 90 % re-arm level
    _run(sim, sensor, safety, 10)
    _push(sim, force_world=(0.0, 36.0, -20.0))
    assert _run(sim, sensor, safety, 10) == []  # the same excursion
    _push(sim)  # let go: the excursion ends
    _run(sim, sensor, safety, 10)
    _push(sim, torque_world=(0.0, 0.0, 9.0))  # 9 N·m about the cutter's centre of mass: a torque stop
    (stop,) = _run(sim, sensor, safety, 10)
    # The weld carries the torque to the sensor within a few ticks: the stop fires on the way up to 9 N·m.
    assert re.fullmatch(r"wrist wrench over its limit: torque (9\.0|8\.\d)\d N·m > 8 N·m: arm stopped", stop), stop
    safety.reset()
    assert len(_run(sim, sensor, safety, 5)) == 1  # after a sim reset a standing excursion stops again
    assert SafetyMonitor(scene, sim).check_wrench(np.full(3, 1e3), np.full(3, 1e3)) is None  # no limits: none


@pytest.mark.unit
def test_the_limit_is_on_the_measured_wrench_weight_and_noise_included(scene):
    """A limit just above what the tool's weight reads is crossed by the weight plus the noise."""
    sim = _held_still(scene)
    settings = WrenchSettings(limit_force_n=1.0, noise_force_n=0.6)  # 0.048 N of weight, σ 0.6 N per axis
    sensor = WristSensor(scene, sim.data, settings, seed=5)
    stops = _run(sim, sensor, SafetyMonitor(scene, sim, settings), 50)
    assert stops and stops[0].startswith("wrist wrench over its limit: force")


# -- the flags ------------------------------------------------------------------------------------


@pytest.mark.unit
def test_the_wrench_flags_reach_the_config_and_bad_values_are_one_line_naming_the_flag(capsys):
    from era_teleop.launcher import build_parser as teleop_parser
    from sim_server.cli import build_parser, config_from_args, main

    assert config_from_args(build_parser().parse_args([])).wrench == WrenchSettings()
    flags = ["--wrench-rate", "250", "--wrench-noise-force", "0", "--wrench-noise-torque", "0.01"]
    flags += ["--wrench-limit-force", "25", "--wrench-limit-torque", "4.5"]
    expected = WrenchSettings(250.0, 0.0, 0.01, 25.0, 4.5)
    assert config_from_args(build_parser().parse_args(flags)).wrench == expected
    assert config_from_args(teleop_parser().parse_args(flags)).wrench == expected  # era-teleop takes them too
    for bad, says in (
        (["--wrench-rate", "0"], "--wrench-rate must be within 1..500 Hz, got 0"),
        (["--wrench-rate", "1000"], "--wrench-rate must be within 1..500 Hz, got 1000"),
        (["--wrench-rate", "fast"], "--wrench-rate must be a number of Hz, got 'fast'"),
        (["--wrench-noise-force", "-0.1"], "--wrench-noise-force must be within 0..10 N, got -0.1"),
        (["--wrench-noise-torque", "nan"], "--wrench-noise-torque must be within 0..1 N·m, got nan"),
        (["--wrench-limit-force", "0.5"], "--wrench-limit-force must be within 1..1000 N, got 0.5"),
        (["--wrench-limit-force", "inf"], "--wrench-limit-force must be within 1..1000 N, got inf"),
        (["--wrench-limit-torque", "0"], "--wrench-limit-torque must be within 0.1..200 N·m, got 0"),
    ):
        assert main(bad) == 2
        assert capsys.readouterr().err.strip().splitlines() == [f"era-sim: {says}"]
    with pytest.raises(ValueError, match=r"^'rate_hz' must be within 1..500 Hz, got True$"):
        WrenchSettings(rate_hz=True)


# -- on the wire, from a real sim server ----------------------------------------------------------


@pytest.mark.realtime
def test_a_real_sim_streams_the_wrench_at_its_rate_and_stops_over_the_limit_with_the_wrench_in_the_event(scene):
    cutter = _body(scene.model, "cutter")
    with running_server(scene=scene, cameras=False, seed=11) as (server, endpoint), client_for(endpoint) as client:
        client.wait_for(lambda c: c.latest("wrench") is not None and c.state() is not None, timeout=20)
        info = read_reply(SimInfo, client.info()).wrench
        assert info == WrenchInfo(frame=WRIST_SITE, **WrenchSettings().to_json())
        client.wait_for(lambda c: c.rate_hz("wrench") > 0, timeout=10)
        sample = read_sample("wrench", encode(Wrench.from_json(client.latest("wrench"))))
        assert sample.frame == WRIST_SITE
        # At home, at rest: the cutter's weight held up, within 3σ of the noise (+2 %) per component.
        world_R_site = server.sim.data.site_xmat[scene.wrist_site].reshape(3, 3)
        weight_site = world_R_site.T @ (-CUTTER_KG * scene.model.opt.gravity)
        assert np.all(np.abs(np.array(sample.force_n) - weight_site) <= 0.02 * 0.048 + 3 * info.noise_force_n)
        # A rate of 100 Hz: the sim times of consecutive samples 10 ms apart.
        seen: list[float] = []
        client.add_listener(lambda kind, body: seen.append(body["sim_time"]) if kind == "wrench" else None)
        eventually(lambda: len(seen) >= 20, 10, "20 wrench samples")
        np.testing.assert_allclose(np.diff(seen[:20]), 0.01, atol=1e-9)
        assert 60 < client.rate_hz("wrench") < 140
        # Under the limit, nothing; over it (a push on the tool), a safety stop carrying the wrench.
        seq = client.move_joints([0.02, 0.0, 0.0, 0.0, 0.0, 0.0])
        assert client.wait_for_event(ref_seq=seq, timeout=10)["code"] == "accepted"
        server.sim.data.xfrc_applied[cutter] = [0.0, 0.0, -30.0, 0.0, 0.0, 0.0]
        eventually(lambda: (w := client.latest("wrench")) and np.linalg.norm(w["force"]) > 25, 10, "the push read")
        server.sim.data.xfrc_applied[cutter] = [0.0, 0.0, -45.0, 0.0, 0.0, 0.0]
        stop = client.wait_for_event("safety_stop", timeout=10)
        server.sim.data.xfrc_applied[cutter] = 0.0
        assert stop["message"].startswith("wrist wrench over its limit: force 4")
        assert stop["wrench"]["frame"] == WRIST_SITE and np.linalg.norm(stop["wrench"]["force"]) > 40
        assert [e["code"] for e in client.events()].count("safety_stop") == 1
        assert server.sim.holding
