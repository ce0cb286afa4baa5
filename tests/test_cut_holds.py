"""The cut's force anomaly holds: the band (``era_common.cut.force_band``), the onboard monitor on a
real cut through a hard point, a seam and plain blanket (``sim_server.cut_monitor``, ``CutTask``), and
the hold answered; over the wire and in the console: tests/test_console_holds.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from era_common.cut import Phase, plan_cut
from era_common.cut.force_band import ForceBand, ForceBandSettings
from era_common.wrench_settings import WrenchSettings
from sim_server.arm import ArmSimulation
from sim_server.blanket_features import HardPoint, Seam
from sim_server.cut import CutTask
from sim_server.cut.task import hold_brake_mps2
from sim_server.cut_monitor import CutForceMonitor
from sim_server.wrist_sensor import WristSensor

SIGMA_N = 0.02
EPS_MPS = 0.0035
#: A hard point 2 cm in radius, its centre on the line v = 0, 20 cm from the line's start.
HARD_POINT = HardPoint(0.05, 0.0, 0.02)
LINE_UV = ((-0.15, 0.0), (0.2, 0.0))


def synthetic_cut(band: ForceBand, force, speed_mps=0.1, ramp_s=1.0, length_m=0.3, dt_s=0.002, seed=0):
    """Feed ``band`` a cut's samples: speed ramping up over ``ramp_s``, the force ``force(along_m, v)`` plus
    noise of ``SIGMA_N`` on each of two axes; return the first anomaly (or None) and the samples fed."""
    rng = np.random.default_rng(seed)
    along, t, n = 0.0, 0.0, 0
    while along < length_m:
        v = speed_mps * min(1.0, t / ramp_s)
        f = force(along, v)
        measured = float(np.hypot(f + rng.normal(0, SIGMA_N), rng.normal(0, SIGMA_N)))
        anomaly = band.update(along, v, measured)
        n += 1
        if anomaly is not None:
            return anomaly, n
        along += v * dt_s
        t += dt_s
    return None, n


def plain(along_m, v):
    """A plain blanket 20 % tougher than the nominal prior (1.4 N + 1 N·s/m): what the fit must learn."""
    s = v / np.sqrt(v * v + EPS_MPS**2)
    return 1.2 * (1.4 * s + 1.0 * v * s)


def new_band(**settings) -> ForceBand:
    return ForceBand((1.4, 1.0), EPS_MPS, SIGMA_N, ForceBandSettings(**settings))


@pytest.mark.unit
def test_the_band_learns_a_tougher_blanket_and_a_clean_line_never_holds():
    for seed in range(5):
        band = new_band()
        anomaly, n = synthetic_cut(band, plain, seed=seed)
        assert anomaly is None and n > 1700  # 0.3 m: 1 s of ramp, 2.5 s at 0.1 m/s
        assert not band.learning
        assert band.theta[0] == pytest.approx(1.2 * 1.4, rel=0.05)  # learnt, not the prior
        assert band.sigma_n == pytest.approx(SIGMA_N, rel=0.3)


@pytest.mark.unit
def test_a_step_out_of_the_band_holds_after_two_samples_and_one_spike_does_not():
    band = new_band()
    assert synthetic_cut(band, plain, length_m=0.05)[0] is None
    expected, low, high = band.band_n(0.1)
    assert band.update(0.05, 0.1, high + 1.0) is None  # one spike
    assert band.update(0.05, 0.1, expected) is None
    assert band.update(0.05, 0.1, high + 0.01) is None
    anomaly = band.update(0.05, 0.1, high + 0.01)
    assert anomaly is not None and anomaly.reason == "force_high" and not anomaly.learning
    assert anomaly.high_n == pytest.approx(high) and "above its band" in anomaly.describe()
    band.update(0.05, 0.1, low - 0.01)
    low_anomaly = band.update(0.05, 0.1, low - 0.01)
    assert low_anomaly.reason == "force_low" and "left the material" in low_anomaly.describe()


@pytest.mark.unit
def test_a_hard_point_at_the_very_start_is_an_anomaly_not_what_the_blanket_is():
    band = new_band()
    anomaly, _n = synthetic_cut(band, lambda along, v: 6.0 * plain(along, v))
    assert anomaly is not None and anomaly.reason == "force_high" and anomaly.learning


@pytest.mark.unit
def test_a_resume_takes_the_force_held_at_and_no_more():
    band = new_band()
    synthetic_cut(band, plain, length_m=0.05)
    expected = band.band_n(0.1)[0]
    band.update(0.05, 0.1, 2.5 * expected)
    seam = band.update(0.05, 0.1, 2.5 * expected)
    band.accept(seam)
    assert band.update(0.06, 0.1, 2.5 * expected) is None  # the seam the operator knows
    band.update(0.07, 0.1, 1.6 * 2.5 * expected)
    again = band.update(0.07, 0.1, 1.6 * 2.5 * expected)  # climbing further: a hard point
    assert again is not None and again.reason == "force_high"
    band.update(0.08, 0.1, 0.0)
    band.accept(band.update(0.08, 0.1, 0.0))
    assert band.update(0.09, 0.1, 0.0) is None and band.update(0.09, 0.1, 0.0) is None  # low side off


@pytest.mark.unit
@pytest.mark.parametrize(
    "settings", [{"learn_m": -1}, {"rel_low": 1.5}, {"persist": 0}, {"k_sigma": float("nan")}, {"prior_high": 0.5}]
)
def test_bad_band_settings_are_refused(settings):
    with pytest.raises(ValueError):
        ForceBandSettings(**settings)


def run_cut(scene, features, answer=None, max_s=60.0):
    """Cut ``LINE_UV`` from home on an in-process sim with the wrist sensor and the monitor; ``answer(task)``
    is called on every held tick. Returns (task, sim, tips along u while held, m)."""
    b = scene.blanket
    sim = ArmSimulation(scene, blanket_features=features)
    sensor = WristSensor(scene, sim.data, WrenchSettings(), seed=3)
    (u0, v0), (u1, v1) = LINE_UV
    plan = plan_cut(b.from_plane([u0, v0, 0.0]), b.from_plane([u1, v1, 0.0]), 0.1, scene)
    task = CutTask(plan, sim, monitor=CutForceMonitor(scene, sensor, plan))
    sim.start_motion(task)
    held_at_u = []
    for _ in range(int(max_s / sim.dt_s)):
        sim.step()
        sensor.read()
        if task.phase == Phase.HELD:
            held_at_u.append(b.plane_point(sim.data.site_xpos[scene.tool_site])[0])
            if answer is not None:
                answer(task)
        if task.finished:
            break
    return task, sim, held_at_u


@pytest.mark.slow
def test_a_hard_point_holds_the_cut_within_its_budget_and_a_resume_holds_again_then_abort_retracts(scene):
    answers = []

    def answer(task):
        if not answers:
            answers.append(task.resume(task.hold.hold))
        elif len(task.holds) == 2 and len(answers) == 1:
            assert task.abort()
            answers.append("abort")

    task, sim, held_at_u = run_cut(scene, [HARD_POINT], answer)
    first, second = task.holds
    assert (first.hold, second.hold) == (1, 2) and first.reason == second.reason == "force_high"
    assert first.proposal == "abort" and "hard point" in first.message
    assert first.force_n > first.band_n[1] and first.wrench.frame == "wrist_ft"
    assert "resumed: cutting the last" in answers[0]
    edge_u = HARD_POINT.u_m - HARD_POINT.radius_m
    past_edge_m = held_at_u[0] - edge_u
    # The budget: the crossing seen within 3 ticks (1 stale + 2 in a row), then braking at the
    # deceleration the joints' limits allow there; 1 mm for the force to reach the band past the edge.
    brake = hold_brake_mps2(task.plan.q_cut_start, task.plan.direction, sim.shaper.accel_limit_radps2)
    budget_m = 1e-3 + 0.1 * 3 * sim.dt_s + 0.1**2 / (2 * brake)
    print(f"held {past_edge_m * 1e3:.2f} mm past the edge (budget {budget_m * 1e3:.2f} mm at {brake:.2f} m/s²)")
    assert 0 < past_edge_m <= budget_m
    assert task.state == "aborted" and task.hold is None
    assert task.result()["holds"] == [1, 2]


@pytest.mark.slow
def test_plain_blanket_never_holds_and_a_seam_holds_once_then_resumes_to_the_end(scene):
    task, _sim, held = run_cut(scene, [])
    assert task.state == "done" and task.holds == [] and held == []
    assert task.result()["completion"] == pytest.approx(1.0, abs=1e-3)

    task, _sim, held = run_cut(scene, [Seam(0.0, -0.3, 0.0, 0.3, 0.03)], lambda t: t.resume(t.hold.hold))
    assert task.state == "done" and len(task.holds) == 1 and task.holds[0].reason == "force_high"
    assert task.result()["completion"] == pytest.approx(1.0, abs=1e-3)
    assert abs(held[0]) <= 0.015 + 0.01  # held on the seam's tape
