"""The client satellite on its docking latch: mass properties, the latch's stiffness and modes, its pose on
the wire, and a cut that stays accurate in the blanket's frame while the client moves (or sits displaced)."""

from __future__ import annotations

import copy
import json

import mujoco
import numpy as np
import pytest
import viser

from console.app import ConsoleApp
from console.scene import ConsoleScene
from era_common.client import DOCK_JOINTS, pose_from_wxyz
from era_common.cut import plan_cut
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel
from era_common.wire import JointStates, Keys, parse_json_sample
from sim_server.arm import ArmSimulation
from sim_server.blanket import BlanketCuts
from sim_server.blanket_features import Seam
from sim_server.cut import CutTask
from sim_server.downlink import Downlink
from sim_server.link import LatencyLink
from tests.helpers import client_for, eventually, running_server

#: Waits on the clock but bounds no time a loaded machine misses and drives no browser: beside the clock group.
pytestmark = [pytest.mark.beside_clock]

#: What era_common/assets/README.md ("The client satellite") documents.
MASS_KG = 350.0
STIFFNESS = (1e6, 1e6, 1e6, 5e4, 5e4, 5e4)  # N/m x3, N·m/rad x3
DAMPING = (1871.0, 1871.0, 1871.0, 524.0, 524.0, 524.0)  # N·s/m x3, N·m·s/rad x3
MODES_HZ = (1.306, 1.450, 2.036, 8.507, 13.284, 16.404)  # the latch alone (no gravity), rounded as documented
LOWEST_MODE_DAMPING_RATIO = 0.0425


def bus_and_panels_inertia() -> tuple[float, np.ndarray, np.ndarray]:
    """The README's sum: a 330 kg bus box (1.6 x 1.8 x 1.8 m) and two 10 kg panels (1.0 x 3.0 x 0.02 m) at
    (-0.2, +-2.45, 0) in the client frame: (mass, centre of mass, inertia about it)."""

    def box(m, ext, pos):
        a, b, c = ext
        return (
            m,
            np.array(pos, float),
            np.diag([m / 12 * (b * b + c * c), m / 12 * (a * a + c * c), m / 12 * (a * a + b * b)]),
        )

    parts = [
        box(330, (1.6, 1.8, 1.8), (0, 0, 0)),
        box(10, (1.0, 3.0, 0.02), (-0.2, 2.45, 0)),
        box(10, (1.0, 3.0, 0.02), (-0.2, -2.45, 0)),
    ]
    mass = sum(p[0] for p in parts)
    com = sum(p[0] * p[1] for p in parts) / mass
    inertia = np.zeros((3, 3))
    for m, p, i in parts:
        d = p - com
        inertia += i + m * (d @ d * np.eye(3) - np.outer(d, d))
    return mass, com, inertia


def latch_only(scene: SceneModel, damping_factor: float = 1.0) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """A copy of the scene without gravity and without the latch's preload (springref 0), the latch's damping
    times ``damping_factor``: the spring-damper alone, the arm at rest at home with nothing acting on it."""
    model = copy.deepcopy(scene.model)
    model.opt.gravity[:] = 0.0
    model.qpos_spring[scene.client.qpos_adr] = 0.0
    model.dof_damping[scene.client.dof_adr] *= damping_factor
    data = mujoco.MjData(model)
    scene.place_tools(data, model=model)
    mujoco.mj_forward(model, data)
    return model, data


@pytest.mark.unit
def test_the_client_has_the_documented_mass_and_inertia(scene):
    client = scene.client
    mass, com, inertia = bus_and_panels_inertia()
    assert client.mass_kg == MASS_KG == mass  # the blanket and its body add nothing (massless, as before)
    model = scene.model
    np.testing.assert_allclose(model.body_ipos[client.body], com, atol=1e-6)
    np.testing.assert_allclose(model.body_inertia[client.body], np.diag(inertia), rtol=1e-5)
    assert model.body_mass[client.blanket_body] == 0.0


@pytest.mark.unit
def test_the_latch_has_the_documented_stiffness_and_damping(scene):
    np.testing.assert_array_equal(scene.client.stiffness, STIFFNESS)
    np.testing.assert_array_equal(scene.client.damping, DAMPING)
    names = [
        mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_JOINT, scene.model.dof_jntid[d])
        for d in scene.client.dof_adr
    ]
    assert tuple(names) == DOCK_JOINTS


@pytest.mark.unit
def test_the_client_rests_where_the_model_puts_it_under_the_scenes_gravity(scene):
    """The latch's preload (springref) carries the client's weight: with the arm holding at home for 2 s the
    client moves less than a nanometre (an equilibrium, not a settling)."""
    sim = ArmSimulation(scene)
    rest = scene.client.world_T_client_rest
    for _ in range(1000):
        sim.step()
    moved = scene.client.world_T_client(sim.data)
    np.testing.assert_allclose(moved, rest, atol=1e-9)
    np.testing.assert_allclose(sim.data.qpos[scene.client.qpos_adr], 0.0, atol=1e-9)


@pytest.mark.unit
def test_a_force_at_the_latch_moves_the_client_by_force_over_stiffness(scene):
    """Static stiffness, measured: a constant force at the latch, then a constant torque, on the latch alone
    (heavily damped to settle fast): the slides give F/k, the hinges T/k, to 1 %."""
    model, data = latch_only(scene, damping_factor=20.0)
    client = scene.client
    latch = data.site_xpos[client.dock_site].copy()
    force = np.array([120.0, -200.0, 150.0])
    data.xfrc_applied[client.body, :3] = force
    data.xfrc_applied[client.body, 3:] = np.cross(latch - data.xipos[client.body], force)  # the force at the latch
    for _ in range(2000):
        mujoco.mj_step(model, data)
    q = data.qpos[client.qpos_adr]
    np.testing.assert_allclose(q[:3], force / np.array(STIFFNESS[:3]), rtol=0.01)
    np.testing.assert_allclose(q[3:], 0.0, atol=1e-6)
    model, data = latch_only(scene, damping_factor=20.0)
    torque = np.array([40.0, -60.0, 25.0])
    data.xfrc_applied[client.body, 3:] = torque
    for _ in range(3000):
        mujoco.mj_step(model, data)
    q = data.qpos[client.qpos_adr]
    np.testing.assert_allclose(q[3:], torque / np.array(STIFFNESS[3:]), rtol=0.01)


@pytest.mark.unit
def test_the_latch_rings_at_its_documented_frequency_and_damping(scene):
    """The latch's modes (its stiffness against the client's mass matrix) are the README's; released from its
    lowest mode shape, the client rings at that frequency (zero crossings over 3 s, 0.5 %) and decays at about
    its damping ratio (log decrement, 15 %)."""
    model, data = latch_only(scene)
    client = scene.client
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    mass = full[np.ix_(client.dof_adr, client.dof_adr)]
    lower_inv = np.linalg.inv(np.linalg.cholesky(mass))  # K v = w² M v, as a symmetric problem
    w2, y = np.linalg.eigh(lower_inv @ np.diag(STIFFNESS) @ lower_inv.T)
    shapes = lower_inv.T @ y
    np.testing.assert_allclose(np.sqrt(w2) / (2 * np.pi), MODES_HZ, atol=0.002)
    shape = shapes[:, 0] / np.max(np.abs(shapes[:, 0])) * 1e-4  # 0.1 mm / 0.1 mrad at most: linear
    data.qpos[client.qpos_adr] = shape
    mujoco.mj_forward(model, data)
    probe = int(np.argmax(np.abs(shape)))
    trace = []
    for _ in range(1500):
        mujoco.mj_step(model, data)
        trace.append(data.qpos[client.qpos_adr[probe]])
    trace = np.array(trace) / shape[probe]
    t = np.arange(1, trace.size + 1) * model.opt.timestep
    crossings = t[1:][np.sign(trace[1:]) != np.sign(trace[:-1])]
    measured_hz = (crossings.size - 1) / (2 * (crossings[-1] - crossings[0]))
    assert measured_hz == pytest.approx(MODES_HZ[0], rel=0.005)
    peaks = [np.max(trace[(t >= a) & (t < b)]) for a, b in zip(crossings[1::2][:-1], crossings[1::2][1:], strict=False)]
    decrement = np.log(peaks[0] / peaks[-1]) / (len(peaks) - 1)
    zeta = decrement / np.sqrt(4 * np.pi**2 + decrement**2)
    assert zeta == pytest.approx(LOWEST_MODE_DAMPING_RATIO, rel=0.15)


@pytest.mark.unit
def test_joint_states_carry_the_client_pose_and_it_places_the_blanket(scene):
    """``P/tm/joint_states.client`` is the client's body frame now (as MuJoCo has it, to 1e-12); a receiver
    puts ``P/sim/info``'s blanket where it is with it, to 1e-9."""
    sim = ArmSimulation(scene)
    sim.data.qpos[scene.client.qpos_adr] = [2e-3, -1e-3, 0.5e-3, 1e-3, -2e-3, 3e-3]
    mujoco.mj_forward(sim.model, sim.data)
    link = LatencyLink(LinkSettings(up_delay_s=0.0, down_delay_s=0.0))
    Downlink(Keys("era"), link).joint_states(sim)
    ((key, payload, _, _),) = link.downlink.pop_due(now_s=float("inf"))
    assert key == "era/tm/joint_states"
    sample = parse_json_sample(JointStates.kind, payload)
    np.testing.assert_allclose(sample["client"]["position"], sim.data.xpos[scene.client.body], atol=1e-12)
    np.testing.assert_allclose(sample["client"]["wxyz"], sim.data.xquat[scene.client.body], atol=1e-12)
    world_T_client = pose_from_wxyz(sample["client"]["position"], sample["client"]["wxyz"])
    seen, truth = scene.client.blanket_at_pose(world_T_client), sim.blanket_now()
    for field in ("center", "normal", "u", "v"):
        np.testing.assert_allclose(getattr(seen, field), getattr(truth, field), atol=1e-9)
    gid = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_GEOM, "blanket")
    np.testing.assert_allclose(truth.center, sim.data.geom_xpos[gid], atol=1e-12)  # the blanket geom is there
    np.testing.assert_allclose(truth.normal, sim.data.geom_xmat[gid].reshape(3, 3)[:, 0], atol=1e-12)
    assert json.loads(payload)["client"].keys() == {"position", "wxyz"}


SEAM = Seam(0.0, -0.3, 0.0, 0.3, 0.03)


def cut_across_seam(scene: SceneModel, offset_q=None, plan_on_rest: bool = False) -> dict:
    """A 0.3 m cut along u at v = 0.05 m across a seam at u = 0, the client either moving freely on its latch
    from rest, or sitting displaced by ``offset_q`` (dock joints, its new rest: springref moved by as much)."""
    if offset_q is not None:
        model = copy.deepcopy(scene.model)
        model.qpos_spring[scene.client.qpos_adr] += offset_q
        scene = SceneModel(model)
    sim = ArmSimulation(scene, blanket_features=(SEAM,))
    if offset_q is not None:
        sim.data.qpos[scene.client.qpos_adr] = offset_q
        mujoco.mj_forward(sim.model, sim.data)
    blanket = scene.blanket if plan_on_rest else sim.blanket_now()
    start, end = blanket.from_plane([-0.15, 0.05, 0.0]), blanket.from_plane([0.15, 0.05, 0.0])
    plan = plan_cut(start, end, 0.1, scene, q_current=sim.q_target, blanket=blanket)
    task, cuts = CutTask(plan, sim), BlanketCuts(scene.blanket)
    sim.start_motion(task)
    center_rest = sim.blanket_now().center  # where it sat when the cut began
    moved_max_m = 0.0
    for _ in range(int(60.0 / sim.dt_s)):
        sim.step()
        cuts.update(sim.tip_in_blanket())
        moved_max_m = max(moved_max_m, float(np.linalg.norm(sim.blanket_now().center - center_rest)))
        if task.finished:
            break
    uv_rest = [scene.blanket.to_plane(line)[:, :2] for line in cuts.polylines()]
    return {"result": task.result(), "uv": uv_rest, "moved_max_m": moved_max_m}


@pytest.mark.slow
def test_a_cut_across_a_seam_moves_the_client_and_stays_accurate_in_the_blanket_frame(scene):
    """The blade's reaction moves the client (tens of micrometres: benchmarks/README.md, bench_client), yet the
    cut, measured in the blanket's frame, is done and within 0.1 mm of its line; the recorded cut lies on the
    line where it was made on the blanket (rest coordinates) within 0.1 mm."""
    run = cut_across_seam(scene)
    res = run["result"]
    assert res["state"] == "done" and res["completion"] > 0.99
    assert res["deviation_max_m"] < 1e-4
    assert 1e-6 < run["moved_max_m"] < 1e-3  # it moved, by micrometres
    (uv,) = run["uv"]
    assert np.max(np.abs(uv[:, 1] - 0.05)) < 1e-4
    assert uv[0, 0] == pytest.approx(-0.15, abs=2e-3) and uv[-1, 0] == pytest.approx(0.15, abs=2e-3)


@pytest.mark.slow
def test_a_cut_planned_where_the_blanket_is_now_is_accurate_on_a_displaced_client(scene):
    """A client sitting 3 mm off and 3 mrad turned on its latch: planned against the blanket where it is, the
    cut is within 0.1 mm of its line in the blanket's frame and lands where it was asked on the blanket;
    planned against the blanket at rest instead, it would miss by millimetres (what the live pose is for)."""
    offset = np.array([3e-3, -2e-3, 1e-3, 3e-3, 0.0, -2e-3])
    good = cut_across_seam(scene, offset)
    res = good["result"]
    assert res["state"] == "done" and res["completion"] > 0.99 and res["deviation_max_m"] < 1e-4
    (uv,) = good["uv"]
    assert np.max(np.abs(uv[:, 1] - 0.05)) < 1e-4
    stale = cut_across_seam(scene, offset, plan_on_rest=True)
    uv_stale = np.vstack(stale["uv"])
    assert np.max(np.abs(uv_stale[:, 1] - 0.05)) > 1e-3


@pytest.mark.unit
def test_the_console_scene_draws_the_client_and_its_blanket_where_its_pose_puts_them(scene):
    """``ConsoleScene.set_client``: the client's and the blanket's nodes move as MuJoCo moves their bodies
    (1e-9); the servicer's stay."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        drawn = ConsoleScene(server, scene)
        servicer = drawn.static_handles["servicer"].position.copy()
        data = mujoco.MjData(scene.model)
        data.qpos[scene.client.qpos_adr] = [2e-3, -1e-3, 0.5e-3, 1e-3, -2e-3, 3e-3]
        mujoco.mj_kinematics(scene.model, data)
        drawn.set_client(scene.client.world_T_client(data))
        for name in ("client", "blanket"):
            body = mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, name)
            np.testing.assert_allclose(drawn.static_handles[name].position, data.xpos[body], atol=1e-9)
            np.testing.assert_allclose(drawn.static_handles[name].wxyz, data.xquat[body], atol=1e-9)
        np.testing.assert_array_equal(drawn.static_handles["servicer"].position, servicer)
    finally:
        server.stop()


@pytest.mark.realtime
def test_the_console_draws_the_client_where_its_telemetry_puts_it(scene):
    """A steady 2 kN push on the client (it turns and shifts on its latch by centimetres, ringing at about
    1.3 Hz until its damping settles it) reaches the console's 3D scene through ``P/tm/joint_states.client``:
    once settled, the client's node is where the telemetered pose puts it, far from where it rested."""
    with (
        running_server(LinkSettings(0.05, 0.05), scene=scene, cameras=False) as (server, ep),
        client_for(ep) as client,
    ):
        app = ConsoleApp(client, port=0, scene_model=scene)
        try:
            eventually(lambda: app.ctx.telemetry_live, 30, "telemetry")
            node = app.scene.static_handles["client"]
            rest = np.array(node.position)
            server.sim.data.xfrc_applied[scene.client.body, :3] = (0.0, 2000.0, 0.0)  # one array write

            def drawn_off_m() -> float:
                return float(np.abs(np.array(node.position) - client.state()["client"]["position"]).max())

            eventually(lambda: drawn_off_m() < 2e-4 and np.array(node.position)[1] - rest[1] > 5e-3, 60, "drawn")
        finally:
            app.close()
