"""D-H kinematics: the seed's validation cases, agreement with MuJoCo, Jacobian, IK."""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest

from era_common.kinematics import (
    DH_TABLE,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    MAX_REACH_M,
    AdaptiveDamping,
    UnreachableError,
    adaptive_damping,
    dh_transform,
    forward_kinematics,
    frame_transforms,
    inverse_kinematics,
    jacobian,
    rotation_error,
    sample_workspace,
    solve_ik_near,
)
from era_common.rotations import (
    axis_angle_matrix,
    matrix_to_wxyz,
    pose_matrix,
    rotation_angle,
    slerp_matrix,
    wxyz_to_matrix,
)

pytestmark = [pytest.mark.unit]

# Seed Fig. 3.4 (MATLAB output), q in degrees -> base_T_tool.
SEED_FK_CASES = [
    ([0, 0, 0, 0, 0, 0], [[0, 1, 0, 0], [0, 0, -1, 0], [-1, 0, 0, 5.006], [0, 0, 0, 1]]),
    ([0, 90, 0, 0, 0, 0], [[1, 0, 0, -4.429], [0, 0, -1, 0], [0, 1, 0, 0.577], [0, 0, 0, 1]]),
    ([90, 0, 0, 90, 0, 0], [[1, 0, 0, -2.633], [0, 1, 0, 0], [0, 0, 1, 2.373], [0, 0, 0, 1]]),
]


def random_q(rng, n):
    return rng.uniform(JOINT_LOWER_RAD, JOINT_UPPER_RAD, size=(n, 6))


@pytest.mark.parametrize(("q_deg", "expected"), SEED_FK_CASES)
def test_forward_kinematics_reproduces_seed_cases(q_deg, expected):
    np.testing.assert_allclose(forward_kinematics(np.radians(q_deg)), expected, atol=1e-9)


def test_frame_chain_is_the_product_of_the_dh_transforms():
    # The chain is written out in scalars: the seed's product of dh_transform matrices, up to rounding.
    for q in random_q(np.random.default_rng(7), 200):
        expected = [np.eye(4)]
        for qi, row in zip(q, DH_TABLE, strict=True):
            expected.append(expected[-1] @ dh_transform(qi + row.theta_offset_rad, row.d_m, row.a_m, row.alpha_rad))
        for got, want in zip(frame_transforms(q), expected, strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)


def _rotation_vector_reference(base_R_target, base_R_current):
    """The matrix form of ``rotation_error`` (away from 180 degrees)."""
    r_err = base_R_target @ base_R_current.T
    angle = np.arccos(np.clip((np.trace(r_err) - 1.0) / 2.0, -1.0, 1.0))
    axis_raw = np.array([r_err[2, 1] - r_err[1, 2], r_err[0, 2] - r_err[2, 0], r_err[1, 0] - r_err[0, 1]])
    return 0.5 * axis_raw if angle < 1e-9 else angle * axis_raw / (2.0 * np.sin(angle))


def test_rotation_error_is_the_matrix_form_to_the_last_bit():
    qs = random_q(np.random.default_rng(8), 200)
    for q_a, q_b in itertools.pairwise(qs):
        r_a, r_b = forward_kinematics(q_a)[:3, :3], forward_kinematics(q_b)[:3, :3]
        r_near = forward_kinematics(q_a + 1e-7)[:3, :3]
        for target, current in [(r_a, r_b), (r_a, r_near), (r_a, r_a)]:
            np.testing.assert_array_equal(rotation_error(target, current), _rotation_vector_reference(target, current))


def test_adaptive_damping_of_a_sequence_is_adaptive_damping_of_each(monkeypatch):
    # A path into the stretched-out singularity at q = 0 (damped there) and back out, in small steps.
    q_far = np.array([0.3, 0.6, -0.9, 0.7, -0.4, 0.2])
    path = [s * q_far for s in np.concatenate([np.linspace(1.0, 0.0, 1500), np.linspace(0.0, 1.0, 1500)])]
    expected = [adaptive_damping(jacobian(q)) for q in path]
    assert max(expected) > 0.04 and expected.count(0.0) > 2000
    svd, svds = np.linalg.svd, []
    monkeypatch.setattr(np.linalg, "svd", lambda *a, **kw: svds.append(1) or svd(*a, **kw))
    damping = AdaptiveDamping()
    assert [damping(jacobian(q)) for q in path] == expected
    assert len(svds) < len(path) / 4  # the SVD ran where the bound could not vouch for zero damping
    # Another shape of Jacobian (the IK's position rows) is computed afresh.
    assert damping(jacobian(np.zeros(6))[:3]) == adaptive_damping(jacobian(np.zeros(6))[:3])


def test_mujoco_tool_tip_matches_dh_forward_kinematics(scene):
    data = mujoco.MjData(scene.model)
    rng = np.random.default_rng(0)
    for q in random_q(rng, 200):
        scene.set_joint_positions(data, q)
        mujoco.mj_kinematics(scene.model, data)
        world_T_base = np.eye(4)
        world_T_base[:3, :3] = data.site_xmat[scene.base_site].reshape(3, 3)
        world_T_base[:3, 3] = data.site_xpos[scene.base_site]
        world_T_tool = np.eye(4)
        world_T_tool[:3, :3] = data.site_xmat[scene.tool_site].reshape(3, 3)
        world_T_tool[:3, 3] = data.site_xpos[scene.tool_site]
        np.testing.assert_allclose(np.linalg.inv(world_T_base) @ world_T_tool, forward_kinematics(q), atol=1e-9)


def test_jacobian_matches_mujoco_and_finite_differences(scene):
    data = mujoco.MjData(scene.model)
    rng = np.random.default_rng(1)
    jacp = np.zeros((3, scene.model.nv))
    jacr = np.zeros((3, scene.model.nv))
    eps = 1e-6
    for q in random_q(rng, 100):
        jac = jacobian(q)
        scene.set_joint_positions(data, q)
        mujoco.mj_forward(scene.model, data)
        # The cutter is a body of its own welded to the flange: the tip's Jacobian is that of its point on link 6.
        tip, link6 = data.site_xpos[scene.tool_site], scene.model.site_bodyid[scene.wrist_site]
        mujoco.mj_jac(scene.model, data, jacp, jacr, tip, link6)
        np.testing.assert_allclose(jac[:3], jacp[:, scene.dof_adr], atol=1e-9)
        np.testing.assert_allclose(jac[3:], jacr[:, scene.dof_adr], atol=1e-9)
        # Linear rows by central differences of the FK position.
        for i in range(6):
            dq = np.zeros(6)
            dq[i] = eps
            dp = (forward_kinematics(q + dq)[:3, 3] - forward_kinematics(q - dq)[:3, 3]) / (2 * eps)
            np.testing.assert_allclose(jac[:3, i], dp, atol=1e-6)


def test_inverse_kinematics_recovers_random_poses_within_limits():
    rng = np.random.default_rng(2)
    for q in random_q(rng, 60):
        target = forward_kinematics(q)
        q_ik = inverse_kinematics(target)
        assert np.all(q_ik >= JOINT_LOWER_RAD) and np.all(q_ik <= JOINT_UPPER_RAD)
        np.testing.assert_allclose(forward_kinematics(q_ik), target, atol=1e-5)


def test_inverse_kinematics_position_only():
    rng = np.random.default_rng(3)
    for q in random_q(rng, 20):
        target = forward_kinematics(q)
        q_ik = inverse_kinematics(target, position_only=True)
        np.testing.assert_allclose(forward_kinematics(q_ik)[:3, 3], target[:3, 3], atol=1e-5)


def test_inverse_kinematics_seed_home_case():
    # Seed Fig. 3.5: the home tip position (0, 0, 5.006) gives q = 0.
    np.testing.assert_allclose(inverse_kinematics(forward_kinematics(np.zeros(6))), np.zeros(6), atol=1e-6)


def test_inverse_kinematics_raises_for_unreachable_pose():
    target = np.eye(4)
    target[:3, 3] = [6.0, 0.0, 0.0]  # beyond the 5.006 m reach
    with pytest.raises(UnreachableError, match="unreachable"):
        inverse_kinematics(target, restarts=4)


def test_inverse_kinematics_rejects_non_finite_target():
    target = np.eye(4)
    target[0, 3] = np.nan
    with pytest.raises(ValueError, match="finite"):
        inverse_kinematics(target)


def test_ik_near_follows_small_steps_continuously_from_its_seed():
    # A drag: 1 cm and 1 degree steps from a pose; each solution stays on the seed's branch.
    q = np.array([0.3, 0.4, -0.6, 0.2, 0.5, -0.1])
    T = forward_kinematics(q)
    turn = axis_angle_matrix([0.0, 1.0, 0.0], np.radians(1.0))
    for _step in range(20):
        T = T.copy()
        T[:3, 3] += [0.01, 0.0, -0.005]
        T[:3, :3] = turn @ T[:3, :3]
        found = solve_ik_near(T, q)
        assert found.reached and found.position_error_m < 1e-6 and found.at_limit == ()
        assert np.abs(found.q_rad - q).max() < 0.1, "a step of 1 cm and 1 degree is a small joint step"
        np.testing.assert_allclose(forward_kinematics(found.q_rad), T, atol=1e-5)
        q = found.q_rad


def test_ik_near_says_how_far_off_and_which_joint_limit_stops_it():
    q = np.array([0.0, 0.0, 0.0, 0.0, np.pi / 2 - 0.01, 0.0])  # joint 5 near its upper limit
    T = forward_kinematics(q)
    T[:3, :3] = axis_angle_matrix(T[:3, 1], 0.3) @ T[:3, :3]  # about the tool's y: joint 5's way, past its limit
    found = solve_ik_near(T, q)
    assert not found.reached and found.position_error_m + found.rotation_error_rad > 1e-2, found
    assert found.at_limit == (4,), found  # joint5, 0-based
    assert np.all(found.q_rad >= JOINT_LOWER_RAD) and np.all(found.q_rad <= JOINT_UPPER_RAD)
    beyond = np.eye(4)
    beyond[:3, 3] = [6.0, 0.0, 0.0]
    far = solve_ik_near(beyond, np.zeros(6))
    assert not far.reached and far.position_error_m > 0.9  # 6 m from the base, 5.006 m of reach


def test_rotations_round_trip_and_interpolate_about_one_axis():
    rng = np.random.default_rng(5)
    for _ in range(20):
        R = forward_kinematics(random_q(rng, 1)[0])[:3, :3]
        wxyz = matrix_to_wxyz(R)
        assert abs(np.linalg.norm(wxyz) - 1.0) < 1e-12
        np.testing.assert_allclose(wxyz_to_matrix(wxyz), R, atol=1e-12)
        np.testing.assert_allclose(pose_matrix([1, 2, 3], wxyz)[:3, 3], [1, 2, 3])
    R0 = np.eye(3)
    R1 = axis_angle_matrix([0, 0, 1], np.radians(90))
    half = slerp_matrix(R0, R1, 0.5)
    np.testing.assert_allclose(half, axis_angle_matrix([0, 0, 1], np.radians(45)), atol=1e-12)
    assert rotation_angle(R0, half) == pytest.approx(np.radians(45))
    np.testing.assert_allclose(slerp_matrix(R0, R1, 1.0), R1, atol=1e-12)


def test_workspace_samples_stay_within_the_seed_reach():
    points = sample_workspace(5000)
    distance_from_base = np.linalg.norm(points, axis=1)
    assert distance_from_base.max() <= MAX_REACH_M + 1e-9
    assert distance_from_base.max() > 4.5  # the sampling does reach out near full extension
