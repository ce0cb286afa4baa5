"""The onboard autonomous MLI cut: validation, planning, execution quality, abort, blanket cut record.

Everything steps ``ArmSimulation`` directly as fast as it goes (no real time, no Zenoh).
"""

from __future__ import annotations

import time

import mujoco
import numpy as np
import pytest

from era_common.assets import SCENE_XML
from era_common.collision import ClearanceChecker
from era_common.cut import CutInfeasible, Phase, plan_cut
from era_common.model import SceneModel
from sim_server.arm import ArmSimulation
from sim_server.blanket import BlanketCuts
from sim_server.cut import CutTask
from tests.lines import random_line

#: Random lines cut one after the other (the first from home, the others from the last stand-off). Fewer than
#: the 30 (and 10 from home) of one arm: every tick steps both arms now, and the fixtures must end within the
#: 300 s timeout on a loaded machine (they took 300+ s beside the clock tests).
N_CHAINED_LINES = 15
#: Random lines planned from home; the first ``N_HOME_EXECUTED`` of them are also cut (from home).
N_HOME_LINES = 30
N_HOME_EXECUTED = 6
#: Lines (u, v of start and end, m) that the planner used to reject from home with ``collision``:
#: every joint-space route straight to the stand-off swung the blade within 9-10 mm of the client's bus.
FORMERLY_REJECTED_UV = [
    ((0.161, -0.197), (-0.298, -0.022)),
    ((-0.097, -0.086), (0.421, -0.171)),
    ((-0.079, -0.136), (0.454, -0.069)),
]


def run(sim: ArmSimulation, task: CutTask, cuts: BlanketCuts | None = None, max_s=120.0, on_tick=None):
    """Step until the task finishes; return the forbidden contacts seen (list of (tick, pairs))."""
    sim.start_motion(task)
    forbidden, tip_site = [], sim.scene.tool_site
    for tick in range(int(max_s / sim.dt_s)):
        sim.step()
        if cuts is not None:
            cuts.update(sim.data.site_xpos[tip_site])
        if sim.data.ncon:  # forbidden_contacts walks the contact list: only when there is one
            pairs = sim.scene.forbidden_contacts(sim.data)
            if pairs:
                forbidden.append((tick, pairs))
        if on_tick is not None:
            on_tick(tick)
        if task.finished:
            return forbidden
    raise AssertionError(f"task still {task.state}/{task.phase} after {max_s} s")


def cut_lines(scene, lines, from_home: bool) -> list[dict]:
    """Plan and cut ``lines`` one after the other on one simulation (``from_home``: reset before each)."""
    sim, cuts = ArmSimulation(scene), BlanketCuts(scene.blanket)
    results = []
    for start, end in lines:
        if from_home:
            sim.reset()
        cpu0 = time.thread_time()
        plan = plan_cut(start, end, 0.1, scene, q_current=sim.q_target)
        planning_cpu_s = time.thread_time() - cpu0
        version = cuts.version
        task = CutTask(plan, sim)
        states, phases = [], []

        def record(_tick, task=task, states=states, phases=phases):
            states.append(task.state)
            phases.append(task.phase)

        forbidden = run(sim, task, cuts, on_tick=record)
        results.append(
            {
                "plan": plan,
                "planning_cpu_s": planning_cpu_s,
                "result": task.result(),
                "forbidden": forbidden,
                "states": states,
                "phases": phases,
                "polyline": cuts.polylines()[-1],
                "version_bumped": cuts.version > version,
            }
        )
    return results


def _dedup(seq):
    return [s for k, s in enumerate(seq) if k == 0 or s != seq[k - 1]]


@pytest.fixture(scope="module")
def chained_cut_results(scene):
    """Cut N random lines one after the other (the first from home, then from the last stand-off)."""
    rng = np.random.default_rng(20260601)
    return cut_lines(scene, [random_line(scene.blanket, rng) for _ in range(N_CHAINED_LINES)], from_home=False)


@pytest.fixture(scope="module")
def home_lines(scene):
    rng = np.random.default_rng(20260602)
    return [random_line(scene.blanket, rng) for _ in range(N_HOME_LINES)]


@pytest.fixture(scope="module")
def home_cut_results(scene, home_lines):
    return cut_lines(scene, home_lines[:N_HOME_EXECUTED], from_home=True)


@pytest.fixture(scope="module", params=["chained", "from_home"])
def random_cut_results(request):
    return request.getfixturevalue({"chained": "chained_cut_results", "from_home": "home_cut_results"}[request.param])


@pytest.mark.slow
def test_random_lines_are_cut_completely_and_accurately(random_cut_results):
    for r in random_cut_results:
        res, plan = r["result"], r["plan"]
        where = f"line {plan.start_m.round(3).tolist()} -> {plan.end_m.round(3).tolist()}"
        assert res["state"] == "done", where
        assert res["completion"] >= 0.99, where
        assert res["deviation_max_m"] <= 2e-3, where
        assert res["depth_error_max_m"] <= 2e-3, where
        assert r["forbidden"] == [], where
        assert res["cutting_duration_ratio"] == pytest.approx(1.0, abs=0.10), where


@pytest.mark.slow
def test_phases_run_in_order(random_cut_results):
    for r in random_cut_results:
        plan = r["plan"]
        assert _dedup(r["states"]) == ["approach", "cutting", "retract", "done"]
        expected = ["depart"] if plan.depart_m > 0 else []
        expected += ["approach"] + (["descend"] if plan.pre_standoff_m > plan.standoff_m else [])
        assert _dedup(r["phases"]) == [*expected, "plunge", "cutting", "retract", "done"]
        # Every phase took about its planned time (the settle waits add a little).
        for phase, planned_s in plan.durations_s.items():
            assert r["result"]["phase_durations_s"].get(phase, 0.0) == pytest.approx(planned_s, abs=0.3), phase


@pytest.mark.slow
def test_approach_comes_in_along_the_normal_from_the_pre_standoff(random_cut_results):
    for r in random_cut_results:
        plan = r["plan"]
        assert 0.12 <= plan.pre_standoff_m <= 0.35  # farther out than the stand-off, as the joint limits allow
        np.testing.assert_allclose(plan.approach_waypoints[-1], plan.q_pre_standoff)


@pytest.mark.slow
def test_chained_cuts_depart_along_the_normal_first(chained_cut_results):
    # After a cut the arm holds at the stand-off, blade into the blanket: the next cut rises first.
    assert all(r["plan"].depart_m >= 0.02 for r in chained_cut_results[1:])
    assert chained_cut_results[0]["plan"].depart_m == 0.0  # from home


#: The worst line's planning CPU (s, the planning thread's own clock). The tool box and the tools beside
#: the arm (issue 24) give the clearance checks more bodies: the worst went from about 1.5 to 2.05 s in a
#: quiet fresh-clone run, and to 2.9 s with a busy loop beside the suite's two workers (the thread's CPU
#: time stretches too when both cores are shared). The median's bound is the one that says "fast".
PLAN_CPU_MAX_S = 3.5


@pytest.mark.slow
def test_planning_is_fast(random_cut_results):
    # CPU time of the planning thread: wall time also counts whatever else the machine runs.
    times = [r["planning_cpu_s"] for r in random_cut_results]
    assert np.median(times) < 1.0 and max(times) < PLAN_CPU_MAX_S, times


@pytest.mark.slow
def test_random_lines_from_home_are_all_accepted(scene, home_lines):
    times = []
    for start, end in home_lines:
        cpu0 = time.thread_time()
        plan = plan_cut(start, end, 0.1, scene)  # raises CutInfeasible when rejected
        times.append(time.thread_time() - cpu0)
        assert plan.pre_standoff_m > plan.standoff_m
    assert np.median(times) < 1.0 and max(times) < PLAN_CPU_MAX_S, times


@pytest.mark.slow
@pytest.mark.parametrize("uv", FORMERLY_REJECTED_UV)
def test_formerly_rejected_lines_from_home_are_planned(scene, uv):
    plan = plan_cut(_on(scene, *uv[0]), _on(scene, *uv[1]), 0.1, scene)
    assert plan.pre_standoff_m >= 0.12


@pytest.mark.slow
def test_formerly_rejected_line_is_cut_keeping_clear_of_the_hull(scene):
    """The whole cut, executed, with the actual arm's clearance from the spacecraft measured every 5 ticks."""
    uv = FORMERLY_REJECTED_UV[0]
    plan = plan_cut(_on(scene, *uv[0]), _on(scene, *uv[1]), 0.1, scene)
    sim = ArmSimulation(scene)
    task = CutTask(plan, sim)
    checker = ClearanceChecker(scene)
    checker.required_clearance(0.005)  # the approach was planned for 10 mm; allow 5 mm of tracking error
    close = []

    def watch(tick):
        if tick % 5 == 0 and task.phase in ("approach", "descend"):
            found = checker.clashes(sim.q)
            if found:
                close.append((tick, task.phase, str(found[0])))

    assert run(sim, task, on_tick=watch) == []
    assert close == []
    assert task.state == "done" and task.result()["completion"] >= 0.99


@pytest.mark.slow
def test_blanket_polyline_follows_the_blade(random_cut_results, scene):
    for r in random_cut_results:
        line, plan = r["polyline"], r["plan"]
        assert r["version_bumped"]
        offsets = line - plan.start_m
        along = offsets @ plan.direction
        lateral = np.linalg.norm(offsets - along[:, None] * plan.direction, axis=1)
        assert lateral.max() <= 4e-3  # the tip enters the material up to 3 mm above the mid-plane
        assert along.min() <= 0.002 and along.max() >= plan.length_m - 0.002
        spacing = np.linalg.norm(np.diff(line, axis=0), axis=1)
        assert np.all(spacing[:-1] >= 0.002 - 1e-12)


@pytest.mark.unit
def test_plan_holds_the_contract(scene):
    start, end = scene.blanket.from_plane([-0.2, 0.1, 0.002]), scene.blanket.from_plane([0.3, -0.1, -0.001])
    plan = plan_cut(start, end, 0.05, scene)
    normal = scene.blanket.normal
    for q, p in [
        (plan.q_cut_start, plan.start_m),
        (plan.q_cut_end, plan.end_m),
        (plan.q_standoff_start, plan.standoff_start_m),
        (plan.q_standoff_end, plan.standoff_end_m),
    ]:
        data = mujoco.MjData(scene.model)
        scene.set_joint_positions(data, q)
        mujoco.mj_kinematics(scene.model, data)
        np.testing.assert_allclose(data.site_xpos[scene.tool_site], p, atol=1e-5)
        blade_dir = -data.site_xmat[scene.tool_site].reshape(3, 3)[:, 0]
        np.testing.assert_allclose(blade_dir, -normal, atol=1e-5)  # the blade points into the blanket
        assert np.all(np.abs(q) <= np.pi / 2 - 0.02)
    assert scene.blanket.to_plane(plan.start_m)[2] == pytest.approx(0.0, abs=1e-12)  # mid-plane depth
    np.testing.assert_allclose(plan.standoff_start_m - plan.start_m, 0.10 * normal)
    np.testing.assert_allclose(plan.pre_standoff_start_m - plan.start_m, plan.pre_standoff_m * normal)
    assert 0.10 < plan.pre_standoff_m <= 0.35 and plan.depart_m == 0.0  # from home: no departure
    np.testing.assert_allclose(plan.q_from, scene.home_qpos)
    np.testing.assert_allclose(plan.approach_waypoints[0], scene.home_qpos)
    np.testing.assert_allclose(plan.approach_waypoints[-1], plan.q_pre_standoff)
    data = mujoco.MjData(scene.model)
    scene.set_joint_positions(data, plan.q_pre_standoff)
    mujoco.mj_kinematics(scene.model, data)
    np.testing.assert_allclose(data.site_xpos[scene.tool_site], plan.pre_standoff_start_m, atol=1e-5)
    assert np.all(np.abs(plan.q_pre_standoff) <= np.pi / 2 - 0.02)
    assert set(plan.durations_s) == {"depart", "approach", "descend", "plunge", "cutting", "retract"}
    assert plan.durations_s["descend"] == pytest.approx((plan.pre_standoff_m - 0.10) / 0.05 + 1.0)
    assert plan.duration_s == pytest.approx(sum(plan.durations_s.values()))
    assert plan.durations_s["cutting"] == pytest.approx(plan.length_m / 0.05 + 1.0)


def _scene_with(edit) -> SceneModel:
    spec = mujoco.MjSpec.from_file(str(SCENE_XML))
    edit(spec)
    return SceneModel(spec.compile())


@pytest.fixture(scope="module")
def far_scene():
    """The client satellite 2 m further away: the blanket lies beyond the arm's reach."""

    def edit(spec):
        spec.body("client").pos = [-6.306, 0.0, 1.0]

    return _scene_with(edit)


@pytest.fixture(scope="module")
def obstructed_scene():
    """A plate on the client 5-15 cm in front of the whole blanket: every stand-off collides."""

    def edit(spec):
        plate = spec.body("client").add_geom()
        plate.name = "obstacle"
        plate.type = mujoco.mjtGeom.mjGEOM_BOX
        plate.size = [0.05, 0.6, 0.4]
        plate.pos = [0.803 + 0.10, 0.0, 0.0]
        plate.contype, plate.conaffinity = 0, 1

    return _scene_with(edit)


def _on(scene, u, v, n=0.0):
    return scene.blanket.from_plane([u, v, n])


@pytest.mark.unit
@pytest.mark.parametrize(
    ("check", "make"),
    [
        ("start_off_blanket", lambda s: (_on(s, -0.2, 0.0, 0.003 + 0.05), _on(s, 0.2, 0.0), 0.1)),
        ("start_off_blanket", lambda s: (_on(s, -0.6, 0.0), _on(s, 0.2, 0.0), 0.1)),
        ("end_off_blanket", lambda s: (_on(s, -0.2, 0.0), _on(s, 0.2, 0.0, 0.05), 0.1)),
        ("end_off_blanket", lambda s: (_on(s, 0.0, 0.0), _on(s, 0.3, 0.35), 0.1)),
        ("too_short", lambda s: (_on(s, 0.0, 0.0), _on(s, 0.03, 0.03), 0.1)),
        ("speed", lambda s: (_on(s, -0.2, 0.0), _on(s, 0.2, 0.0), 0.0)),
        ("speed", lambda s: (_on(s, -0.2, 0.0), _on(s, 0.2, 0.0), 0.15)),
        ("speed", lambda s: (_on(s, -0.2, 0.0), _on(s, 0.2, 0.0), float("nan"))),
        ("invalid_input", lambda s: ([np.nan, 0.0, 1.0], _on(s, 0.2, 0.0), 0.1)),
    ],
)
def test_invalid_requests_are_rejected_before_anything_moves(scene, check, make):
    sim = ArmSimulation(scene)
    q_before = sim.q.copy()
    start, end, speed = make(scene)
    with pytest.raises(CutInfeasible) as err:
        plan_cut(start, end, speed, scene, q_current=sim.q_target)
    assert err.value.check == check
    assert check in str(err.value)
    for _ in range(50):
        sim.step()
    assert sim.motion is None
    np.testing.assert_allclose(sim.q, q_before, atol=1e-6)


@pytest.mark.unit
def test_unreachable_line_is_rejected(far_scene):
    b = far_scene.blanket
    with pytest.raises(CutInfeasible) as err:
        plan_cut(b.from_plane([-0.2, 0.0, 0.0]), b.from_plane([0.2, 0.1, 0.0]), 0.1, far_scene)
    assert err.value.check == "unreachable"
    assert "joint limits" in str(err.value)


@pytest.mark.unit
def test_obstructed_line_is_rejected_as_collision(obstructed_scene):
    b = obstructed_scene.blanket
    with pytest.raises(CutInfeasible) as err:
        plan_cut(b.from_plane([-0.2, 0.0, 0.0]), b.from_plane([0.2, 0.1, 0.0]), 0.1, obstructed_scene)
    assert err.value.check == "collision"
    assert "within" in str(err.value)


@pytest.mark.slow
def test_abort_mid_cut_retracts_cleanly_and_a_new_cut_completes(scene):
    sim, cuts = ArmSimulation(scene), BlanketCuts(scene.blanket)
    b = scene.blanket
    plan = plan_cut(b.from_plane([-0.35, -0.15, 0.0]), b.from_plane([0.35, 0.15, 0.0]), 0.1, scene)
    task = CutTask(plan, sim)

    def abort_halfway(_tick):
        if task.phase == "cutting" and task.quality.cut_length_m > 0.4 * plan.length_m:
            assert task.abort()

    forbidden = run(sim, task, cuts, on_tick=abort_halfway)
    assert forbidden == []
    assert task.state == "aborted" and task.finished
    assert not task.abort()  # nothing left to abort
    tip = sim.world_T_tool()[:3, 3]
    assert b.to_plane(tip)[2] == pytest.approx(plan.standoff_m, abs=2e-3)  # back at the stand-off height
    res = task.result()
    assert 0.35 < res["completion"] < 0.6
    # The setpoint holds: nothing moves any more.
    for _ in range(500):
        sim.step()
    np.testing.assert_allclose(sim.world_T_tool()[:3, 3], tip, atol=5e-4)
    # A new cut from here starts and completes.
    plan2 = plan_cut(b.from_plane([-0.3, 0.2, 0.0]), b.from_plane([0.2, 0.2, 0.0]), 0.1, scene, q_current=sim.q_target)
    task2 = CutTask(plan2, sim)
    assert run(sim, task2, cuts) == []
    assert task2.state == "done" and task2.result()["completion"] >= 0.99
    assert len(cuts.polylines()) == 2


@pytest.mark.slow
def test_abort_during_approach_stops_on_the_path(scene):
    sim = ArmSimulation(scene)
    b = scene.blanket
    plan = plan_cut(b.from_plane([-0.2, 0.0, 0.0]), b.from_plane([0.2, 0.0, 0.0]), 0.1, scene)
    task = CutTask(plan, sim)

    def abort_early(tick):
        if tick == 1000:
            task.abort()

    assert run(sim, task, on_tick=abort_early) == []
    assert task.state == "aborted" and task.elapsed_s < 5.0
    # Stopped on the checked joint-space path (one of its straight segments).
    gaps = []
    for q0, q1 in zip(plan.approach_waypoints[:-1], plan.approach_waypoints[1:], strict=True):
        s = float(np.clip((sim.q_target - q0) @ (q1 - q0) / max((q1 - q0) @ (q1 - q0), 1e-12), 0, 1))
        gaps.append(np.max(np.abs(sim.q_target - (q0 + s * (q1 - q0)))))
    assert min(gaps) <= 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("phase", ["depart", "descend"])
def test_abort_during_a_move_along_the_normal_brakes_on_the_line(scene, phase):
    b = scene.blanket
    sim = ArmSimulation(scene)
    previous = plan_cut(b.from_plane([-0.3, 0.1, 0.0]), b.from_plane([0.1, 0.1, 0.0]), 0.1, scene)
    sim.reset(previous.q_standoff_end)  # at rest where the previous cut ended
    plan = plan_cut(b.from_plane([0.0, -0.1, 0.0]), b.from_plane([0.3, 0.0, 0.0]), 0.1, scene, q_current=sim.q_target)
    assert plan.depart_m > 0 and plan.pre_standoff_m > plan.standoff_m
    task = CutTask(plan, sim)
    line_point = previous.standoff_end_m if phase == "depart" else plan.start_m
    aborted_at = []

    def abort_in_phase(tick):
        if not aborted_at and task.phase == phase and task.elapsed_s - task._phase_start_s > 1.0:
            assert task.abort()
            aborted_at.append(task.elapsed_s)

    assert run(sim, task, on_tick=abort_in_phase) == []
    assert task.state == "aborted" and task.result()["cut_length_m"] == 0.0
    assert task.elapsed_s - aborted_at[0] < 0.5  # braked at once
    for _ in range(500):
        sim.step()
    tip = sim.world_T_tool()[:3, 3]
    offset = tip - line_point
    lateral = offset - (offset @ b.normal) * b.normal
    assert np.linalg.norm(lateral) < 1e-3  # stopped on the line along the normal
    assert plan.standoff_m - 1e-3 < b.to_plane(tip)[2] < plan.pre_standoff_m + 1e-3
    blade_dir = -sim.world_T_tool()[:3, 0]
    assert blade_dir @ -b.normal > 0.999  # the blade still points into the blanket


@pytest.mark.unit
def test_fail_holds_the_setpoint(scene):
    sim = ArmSimulation(scene)
    b = scene.blanket
    plan = plan_cut(b.from_plane([-0.2, 0.0, 0.0]), b.from_plane([0.2, 0.0, 0.0]), 0.1, scene)
    task = CutTask(plan, sim)
    sim.start_motion(task)
    for _ in range(500):
        sim.step()
    task.fail("operator says so")
    q_hold = sim.q_target.copy()
    for _ in range(10):
        sim.step()
    assert task.state == "failed" and task.finished and task.telemetry().message == "operator says so"
    np.testing.assert_allclose(sim.q_target, q_hold)


@pytest.mark.unit
def test_task_refuses_a_plan_from_another_pose(scene):
    sim = ArmSimulation(scene)
    b = scene.blanket
    plan = plan_cut(b.from_plane([-0.2, 0.0, 0.0]), b.from_plane([0.2, 0.0, 0.0]), 0.1, scene)
    sim.reset(np.full(6, 0.3))
    task = CutTask(plan, sim)
    sim.start_motion(task)
    sim.step()
    assert task.state == "failed" and "plan again" in task.message


@pytest.mark.slow
def test_telemetry_matches_the_contract(scene):
    sim = ArmSimulation(scene)
    b = scene.blanket
    plan = plan_cut(b.from_plane([-0.1, 0.0, 0.0]), b.from_plane([0.1, 0.05, 0.0]), 0.1, scene)
    task = CutTask(plan, sim)
    progress = []
    run(sim, task, on_tick=lambda _t: progress.append(task.progress))
    assert np.all(np.diff(progress) >= -1e-12) and progress[-1] == 1.0
    tm = task.telemetry().to_json()
    contract = {"task", "state", "progress", "cut_length_m", "deviation_rms_m", "deviation_max_m", "message"}
    extra = {"completion", "depth_error_max_m", "duration_s", "planned_duration_s", "phase"}
    assert contract | extra <= set(tm)
    assert tm["task"] == "cut" and tm["state"] == "done"
    assert tm["cut_length_m"] == pytest.approx(plan.length_m, rel=0.01)
    assert tm["planned_duration_s"] == pytest.approx(plan.duration_s)


@pytest.mark.unit
def test_blanket_cuts_polylines_and_reset(scene):
    b = scene.blanket
    cuts = BlanketCuts(b)
    assert cuts.polylines() == [] and cuts.to_json() == []
    path = [b.from_plane([u, 0.0, 0.01]) for u in np.linspace(-0.3, -0.2, 20)]  # above: no cut
    path += [b.from_plane([u, 0.0, 0.0]) for u in np.linspace(-0.2, 0.0, 1001)]  # in the material
    path += [b.from_plane([0.0, 0.0, 0.05])]  # out
    path += [b.from_plane([0.1, v, 0.001]) for v in np.linspace(0.0, 0.1, 101)]  # second cut
    for p in path:
        cuts.update(p)
    lines = cuts.polylines()
    assert len(lines) == 2 and cuts.cutting
    np.testing.assert_allclose(lines[0][0], b.from_plane([-0.2, 0.0, 0.0]))
    np.testing.assert_allclose(lines[0][-1], b.from_plane([0.0, 0.0, 0.0]))
    assert np.all(np.linalg.norm(np.diff(lines[0], axis=0), axis=1)[:-1] >= 0.002 - 1e-12)
    assert len(lines[0]) <= 0.2 / 0.002 + 2
    np.testing.assert_allclose(lines[1][-1], b.from_plane([0.1, 0.1, 0.001]))
    assert cuts.total_length_m() == pytest.approx(0.3, abs=1e-9)
    json_lines = cuts.to_json()
    assert len(json_lines) == 2 and len(json_lines[0][0]) == 3
    version = cuts.version
    cuts.update(b.from_plane([0.3, 0.3 + 0.01, 0.0]))  # off the outline: ends the open cut
    assert not cuts.cutting and cuts.version > version
    cuts.reset()
    assert cuts.polylines() == [] and cuts.version > version


@pytest.mark.unit
def test_a_plans_keyframes_run_from_where_it_starts_through_the_cut_in_its_planned_time(scene, home_lines):
    """``CutPlan.keyframes`` (the ground's preview): in time order, from ``q_from`` through the cut's
    ends to the retract, the last at the planned duration, each phase's configuration at its end."""
    start, end = home_lines[0]
    plan = plan_cut(start, end, 0.1, scene)
    frames = plan.keyframes()
    times = [t for t, _phase, _q in frames]
    assert times[0] == 0.0 and times == sorted(times)
    assert times[-1] == pytest.approx(plan.duration_s)
    np.testing.assert_array_equal(frames[0][2], plan.q_from)
    by_phase = {phase: q for _t, phase, q in frames}
    np.testing.assert_array_equal(by_phase[Phase.PLUNGE], plan.q_cut_start)
    np.testing.assert_array_equal(by_phase[Phase.CUTTING], plan.q_cut_end)
    np.testing.assert_array_equal(frames[-1][2], plan.q_standoff_end)
    assert frames[-1][1] == Phase.RETRACT
