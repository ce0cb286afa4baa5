"""The blanket resists the blade (issue 23, item 2): the cutting-force model's components and signs,
the features (seams, hard points) and their flag, and the force as the wrist sensor reads it in a
real MuJoCo run of the arm under its controller."""

from __future__ import annotations

import itertools
import math

import mujoco
import numpy as np
import pytest

from era_common.cut import plan_cut
from sim_server.arm import ArmSimulation
from sim_server.blanket_features import HardPoint, Seam, parse_feature, toughness
from sim_server.control import LineMotion
from sim_server.cutting_force import TOOL_BODY, BlanketMaterial, cutting_force_uvn, regularization_mps

M = BlanketMaterial()
THICK = 0.006
MID = THICK / 2  # the cut depth: the mid-plane
ALIGNED = (0.0, 1.0)  # the disc's normal along v: a cut along u is in the disc's plane


def force(depth=MID, v=(0.05, 0.0, 0.0), disc=ALIGNED, tough=1.0, material=M):
    return np.array(cutting_force_uvn(material, THICK, depth, v, disc, tough))


# -- the model, unit by unit ------------------------------------------------------------------------


@pytest.mark.unit
def test_at_rest_and_at_the_outer_face_there_is_no_force():
    np.testing.assert_array_equal(force(v=(0.0, 0.0, 0.0)), 0.0)
    np.testing.assert_array_equal(force(depth=0.0, v=(0.05, 0.0, 0.0)), 0.0)  # no layer above the tip yet
    # Near rest the force is a damper no stiffer than the cap: no stiction step for the integrator.
    slow = force(v=(1e-5, 0.0, 0.0))
    assert 0 < -slow[0] / 1e-5 <= M.max_damping_ns_per_m * (1 + 1e-9)


@pytest.mark.unit
def test_the_cutting_resistance_opposes_the_travel_and_is_the_layers_engaged_times_their_resistance():
    for direction in ((1.0, 0.0), (-0.6, 0.8), (0.0, -1.0)):
        v = 0.05 * np.array(direction)
        f = force(v=(*v, 0.0), disc=(-direction[1], direction[0]))  # the disc along the travel
        assert f[2] == 0.0
        assert np.dot(f[:2], v) < 0 and abs(f[0] * v[1] - f[1] * v[0]) < 1e-12  # straight against the travel
    # At the mid-plane half the 20 layers are engaged, 0.1 N each, plus the flanks' friction.
    expected = 10 * 0.1 + 0.5 * (0.2 + 2.0 * 0.05)
    eps = regularization_mps(M, 10 * 0.1 + 10 * 0.1 + 0.5 * 0.2)
    assert -force()[0] == pytest.approx(expected * 0.05 / math.hypot(0.05, eps), rel=1e-12)
    depths = np.linspace(0.0, THICK, 7)
    along = [-force(depth=d)[0] for d in depths]
    assert all(b > a for a, b in itertools.pairwise(along))  # more layers, more force
    assert -force(depth=THICK)[0] == pytest.approx(2 * along[3], rel=0.05)  # full depth: twice (ε grows too)
    assert -force(depth=2 * THICK)[0] == -force(depth=THICK)[0]  # clamped to the material


@pytest.mark.unit
def test_friction_grows_with_speed_and_the_force_is_nearly_flat_over_cut_speeds():
    along = {s: -force(v=(s, 0.0, 0.0))[0] for s in (0.005, 0.02, 0.05, 0.1)}
    assert along[0.005] < along[0.02] < along[0.05] < along[0.1]
    friction_only = BlanketMaterial(cut_per_layer_n=0.0, side_ratio=0.0)
    slow, fast = (-force(v=(s, 0, 0), material=friction_only)[0] for s in (0.02, 0.1))
    assert fast == pytest.approx(0.5 * (0.2 + 2.0 * 0.1), rel=0.01) and fast > 1.5 * slow
    assert along[0.1] / along[0.02] < 1.2  # the layers dominate: the cut is mostly speed-independent


@pytest.mark.unit
def test_a_yawed_disc_feels_a_side_force_across_its_plane():
    aligned = force()
    assert aligned[1] == 0.0  # travel in the disc's plane: no side force
    for yaw_deg in (10.0, 30.0, 90.0):
        yaw = math.radians(yaw_deg)
        disc = np.array([-math.sin(yaw), math.cos(yaw)])  # the disc's normal, turned by yaw: its plane from u
        side = force(disc=disc)[:2] - aligned[:2]  # what the yaw adds to the cut along -u
        across_velocity = np.dot((0.05, 0.0), disc)
        assert abs(side[0] * disc[1] - side[1] * disc[0]) < 1e-12  # across the disc's plane
        assert np.dot(side, disc) * across_velocity < 0  # against the velocity's component across it
        # side_ratio x the cutting resistance (10 layers x 0.1 N) x sin(yaw), regularized as the rest
        assert np.linalg.norm(side) == pytest.approx(M.side_ratio * 1.0 * math.sin(yaw), rel=0.02)
    broadside = force(disc=(1.0, 0.0))  # the disc square to the travel: the cut and as much again
    assert broadside[1] == 0.0 and broadside[0] == pytest.approx(aligned[0] - M.side_ratio * 1.0, rel=0.02)


@pytest.mark.unit
def test_plunging_meets_a_normal_force_and_rising_does_not():
    down, up = force(v=(0.0, 0.0, -0.02)), force(v=(0.0, 0.0, 0.02))
    pierce = 1.5 * 0.02 / math.hypot(0.02, regularization_mps(M, 1.5))
    assert down[2] == pytest.approx(pierce, rel=1e-12)  # along +n: out of the material
    np.testing.assert_array_equal(down[:2], 0.0)
    np.testing.assert_array_equal(up, 0.0)
    assert force(v=(0.0, 0.0, -0.02), tough=2.5)[2] > 2 * down[2]  # a seam is harder to pierce too


@pytest.mark.unit
def test_seams_and_hard_points_make_the_blanket_tougher_where_they_lie():
    seam = Seam(-0.1, 0.0, 0.1, 0.0, 0.02)
    hard = HardPoint(0.2, 0.1, 0.01)

    def factor(u, v, *features):
        return toughness(features, u, v, M.seam_factor, M.hard_point_peak_factor)

    assert factor(0.0, 0.0) == 1.0
    assert factor(0.05, 0.009, seam) == M.seam_factor and factor(0.05, 0.011, seam) == 1.0
    assert factor(0.105, 0.0, seam) == M.seam_factor and factor(0.111, 0.0, seam) == 1.0  # past its end
    assert factor(0.2, 0.1, hard) == M.hard_point_peak_factor
    assert factor(0.21, 0.1, hard) == pytest.approx(1.0)  # its edge: no step
    edge, half = factor(0.2095, 0.1, hard), factor(0.205, 0.1, hard)
    assert edge > 5 and half > 0.7 * M.hard_point_peak_factor  # steep: 5x within half a mm of the edge
    both = HardPoint(0.0, 0.0, 0.01)
    assert factor(0.0, 0.0, seam, both) == M.seam_factor + M.hard_point_peak_factor - 1  # they add


# -- the flag ---------------------------------------------------------------------------------------


@pytest.mark.unit
def test_blanket_features_reach_the_config_and_bad_input_is_one_line_naming_the_flag(capsys):
    from era_teleop.launcher import build_parser as teleop_parser
    from sim_server.cli import build_parser, config_from_args, main

    flags = ["--blanket-feature", "hard_point,0.1,-0.05,0.01", "--blanket-feature", "seam,-0.4,0,0.4,0.0,0.03"]
    expected = (HardPoint(0.1, -0.05, 0.01), Seam(-0.4, 0.0, 0.4, 0.0, 0.03))
    assert config_from_args(build_parser().parse_args(flags)).blanket_features == expected
    assert config_from_args(teleop_parser().parse_args(flags)).blanket_features == expected
    assert config_from_args(build_parser().parse_args([])).blanket_features == ()
    for bad, says in (
        (
            "bump,0,0,0.01",
            "unknown kind 'bump' in 'bump,0,0,0.01' (one of: hard_point,U,V,RADIUS; seam,U1,V1,U2,V2,WIDTH)",
        ),
        ("hard_point,0,0", "hard_point takes U,V,RADIUS (3 numbers, m), got 2 in 'hard_point,0,0'"),
        ("seam,0,0,0.1,0,0.01,7", "seam takes U1,V1,U2,V2,WIDTH (5 numbers, m), got 6 in 'seam,0,0,0.1,0,0.01,7'"),
        ("hard_point,nan,0,0.01", "U must be a finite number of m, got 'nan' in 'hard_point,nan,0,0.01'"),
        ("hard_point,0,x,0.01", "V must be a number of m, got 'x' in 'hard_point,0,x,0.01'"),
        ("hard_point,0,0,0", "RADIUS must be within 0..0.1 m (> 0), got 0 in 'hard_point,0,0,0'"),
        ("hard_point,0,0,-0.01", "RADIUS must be within 0..0.1 m (> 0), got -0.01 in 'hard_point,0,0,-0.01'"),
        ("seam,0,0,0.1,0,0.5", "WIDTH must be within 0..0.1 m (> 0), got 0.5 in 'seam,0,0,0.1,0,0.5'"),
        ("seam,0.1,0,0.1,0,0.01", "a seam's two ends must differ, got (0.1, 0) twice in 'seam,0.1,0,0.1,0,0.01'"),
        ("hard_point,0.6,0,0.01", "hard_point point (0.6, 0) m is outside the blanket (|u| <= 0.5 m, |v| <= 0.3 m)"),
        ("seam,0,0,0.2,-0.31,0.01", "seam point (0.2, -0.31) m is outside the blanket (|u| <= 0.5 m, |v| <= 0.3 m)"),
    ):
        assert main(["--blanket-feature", bad]) == 2, bad
        assert capsys.readouterr().err.strip().splitlines() == [f"era-sim: --blanket-feature: {says}"]
    with pytest.raises(ValueError, match="unknown kind ''"):
        parse_feature("")


# -- in MuJoCo, under the controller ------------------------------------------------------------------


@pytest.fixture(scope="module")
def line_plan(scene):
    """A 0.16 m cut along u through the blanket's centre (the planner's pose and roll)."""
    b = scene.blanket
    return plan_cut(b.from_plane([-0.08, 0.0, 0.0]), b.from_plane([0.08, 0.0, 0.0]), 0.05, scene)


def external_force_world(sim) -> np.ndarray:
    """The external force on the tool (world, N) from the wrist sensor's noise-free reading: the sensor reads
    what the arm side exerts, -f and the tool's weight held up (docs/protocol.md, ``P/tm/wrench``)."""
    m, d = sim.model, sim.data
    tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, TOOL_BODY)
    reading_world = d.site_xmat[sim.scene.wrist_site].reshape(3, 3) @ sim.scene.wrist_wrench(d)[0]
    return -reading_world - m.body_subtreemass[tool] * m.opt.gravity


def cut_along(sim, plan, features_speed=0.05, span=None):
    """Cut from the plan's first point along its line at ``features_speed``; per tick: (u, applied (world),
    felt by the sensor (world), inside)."""
    start, end = span if span is not None else (plan.start_m, plan.end_m)
    motion = LineMotion(start, end, features_speed, plan.world_R_tool, sim.q_target)
    sim.start_motion(motion)
    rows = []
    for _ in range(round(motion.duration_s / sim.dt_s)):
        applied = np.array(sim.resistance.force_world_n)
        sim.step()
        tip = sim.data.site_xpos[sim.scene.tool_site]
        rows.append(
            (
                sim.scene.blanket.to_plane(tip)[0],
                applied,
                external_force_world(sim),
                sim.scene.blanket.inside_material(tip),
            )
        )
    return rows


@pytest.mark.unit
def test_the_wrist_sensor_feels_the_blanket_during_a_cut_and_nothing_outside_it(scene, line_plan):
    sim = ArmSimulation(scene)
    sim.reset(line_plan.q_standoff_start)  # 0.1 m above the start: outside the material
    for _ in range(50):
        sim.step()
    assert sim.resistance.force_world_n == (0.0, 0.0, 0.0)
    assert np.linalg.norm(external_force_world(sim)) < 1e-3  # the weight only (compensated), at rest
    sim.reset(line_plan.q_cut_start)  # at the cut depth, at rest: nothing yet
    sim.step()
    assert np.linalg.norm(sim.resistance.force_world_n) < 1e-6
    rows = cut_along(sim, line_plan, span=(line_plan.start_m, line_plan.start_m + 0.06 * line_plan.direction))
    cruise = [r for r in rows[len(rows) // 3 : -len(rows) // 3]]
    applied = np.array([r[1] for r in cruise])
    felt = np.array([r[2] for r in cruise])
    # The sensor reads the force applied (one tick later: the reading is of the step that applied it).
    np.testing.assert_allclose(felt[1:], applied[1:], atol=0.01)
    along = -felt @ line_plan.direction
    # About the model's 1.15 N at the mid-plane at 0.05 m/s (plus its side force: the planner's roll).
    assert np.all(along > 0.9) and np.all(np.linalg.norm(felt, axis=1) < 2.5)
    # Up and out of the material: the force goes, and it comes back on the way down (the plunge).
    up = line_plan.normal * 0.005
    here = sim.data.site_xpos[scene.tool_site].copy()
    rows = cut_along(sim, line_plan, 0.01, span=(here, here + up))
    assert not rows[-1][3] and np.linalg.norm(rows[-1][2]) < 0.01
    rows = cut_along(sim, line_plan, 0.01, span=(here + up, here))
    pierce = [r[1] @ line_plan.normal for r in rows if r[3]]
    assert max(pierce) > 1.0 and min(pierce) >= 0.0  # pushed back out (1.5 N, regularized): the plunge


@pytest.mark.unit
def test_a_seam_raises_the_force_over_its_width_and_a_hard_point_steeply(scene, line_plan):
    b = scene.blanket
    seam = Seam(0.0, -0.1, 0.0, 0.1, 0.02)  # across the line at u = 0, 20 mm wide
    hard = HardPoint(0.04, 0.0, 0.01)  # on the line at u = 0.04
    sim = ArmSimulation(scene, blanket_features=(seam, hard))
    sim.reset(line_plan.q_cut_start)
    rows = cut_along(sim, line_plan, span=(line_plan.start_m, b.from_plane([0.06, 0, 0])))
    u = np.array([r[0] for r in rows])
    along = np.array([-(r[2] @ line_plan.direction) for r in rows])
    plain = np.median(along[(u > -0.03) & (u < -0.015)])
    on_seam = np.median(along[(u > -0.008) & (u < 0.008)])
    assert on_seam == pytest.approx(M.seam_factor * plain, rel=0.1)
    assert np.median(along[(u > 0.015) & (u < 0.025)]) == pytest.approx(plain, rel=0.1)  # past the seam
    ramp = along[(u > 0.03) & (u < 0.04)]
    print(f"plain {plain:.2f} N, seam {on_seam:.2f} N, hard point up to {ramp.max():.2f} N at 0.05 m/s")
    assert ramp.max() > 8 * plain  # steep: within 10 mm of its edge, eight times the blanket at 0.05 m/s
    assert along[(u > 0.028) & (u < 0.03)].max() < 1.5 * plain  # and nothing before its edge
    # Stopped on the hard point's centre, the arm comes to rest there: the regularized resistance is a
    # damper the integrator takes, no chatter (the tip's velocity never turns back tick to tick).
    here = sim.data.site_xpos[scene.tool_site].copy()
    cut_along(sim, line_plan, span=(here, b.from_plane([0.04, 0, 0])))
    assert sim.resistance.toughness_factor > 0.9 * M.hard_point_peak_factor
    sim.motion = None
    sim.shaper.reset(sim.q_target)
    velocities = []
    for _ in range(250):
        sim.step()
        velocities.append(sim.resistance._jacp @ sim.data.qvel)
    steps = np.diff(np.array(velocities), axis=0)[5:]  # after the switch from the motion to the hold
    assert np.max(np.linalg.norm(velocities[-50:], axis=1)) < 5e-3
    assert np.all(np.sum(steps[1:] * steps[:-1], axis=1) >= -1e-12)  # no tick-to-tick reversals
