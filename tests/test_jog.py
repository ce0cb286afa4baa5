"""Cartesian jogs of the ghost (console.jog): each frame's axes, turns about the tip, the fixture, reach."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from console.jog import (
    JOG_STEPS,
    JOGS,
    JogFrames,
    blade_roll_rad,
    jog_label,
    jogged,
    on_fixture,
    reach,
    square_error_rad,
)
from era_common.cut.planning import blade_rotation
from era_common.kinematics import JOINT_LOWER_RAD, JOINT_UPPER_RAD, forward_kinematics, inverse_kinematics
from era_common.model import SceneModel
from era_common.rotations import axis_angle_matrix, rotation_angle

pytestmark = [pytest.mark.unit]

ONE_MM = JOG_STEPS[1]  # (0.001 m, 1 degree)


@pytest.fixture(scope="module")
def scene() -> SceneModel:
    return SceneModel()


def above_blanket(scene: SceneModel, height_m: float = 0.05, roll_rad: float = 0.3) -> np.ndarray:
    """Joint angles with the blade square to the blanket, ``height_m`` off its centre."""
    b = scene.blanket
    T = np.eye(4)
    T[:3, :3] = blade_rotation(b, roll_rad)
    T[:3, 3] = b.center + (b.thickness / 2 + height_m) * b.normal
    return inverse_kinematics(T, scene.home_qpos)


def camera_at(scene: SceneModel, q) -> tuple[np.ndarray, np.ndarray]:
    """MuJoCo's tool camera at joint angles ``q``: (world position, world_R_camera)."""
    data = mujoco.MjData(scene.model)
    scene.set_joint_positions(data, q)
    mujoco.mj_kinematics(scene.model, data)
    mujoco.mj_camlight(scene.model, data)
    cam = scene.camera_ids["tool"]
    return data.cam_xpos[cam].copy(), data.cam_xmat[cam].reshape(3, 3).copy()


def pixel(point, cam_p, cam_R) -> tuple[float, float, float]:
    """Where ``point`` lands in the camera's picture: (right, down, depth), any focal length."""
    x, y, z = cam_R.T @ (np.asarray(point) - cam_p)  # MuJoCo camera: x right, y up, looking along -z
    return x / -z, -y / -z, -z


def test_left_up_and_in_are_so_in_the_tool_camera_picture(scene):
    frames = JogFrames(scene)
    q = above_blanket(scene, 0.2)
    T = forward_kinematics(q)
    cam_p, cam_R = camera_at(scene, q)  # the picture the operator sees at the ghost, from MuJoCo itself
    before = pixel(T[:3, 3], cam_p, cam_R)
    axes = frames.world_R_frame("tool camera", T)
    np.testing.assert_allclose(axes, cam_R, atol=1e-9)  # the mount is fixed on link 6: same at any pose
    for name, word, check in (
        ("-x", "left", lambda a: a[0] < before[0]),
        ("+x", "right", lambda a: a[0] > before[0]),
        ("+y", "up", lambda a: a[1] < before[1]),
        ("-y", "down", lambda a: a[1] > before[1]),
        ("-z", "in", lambda a: a[2] > before[2]),
        ("+z", "out", lambda a: a[2] < before[2]),
    ):
        assert jog_label("tool camera", JOGS[name]) == word
        after = jogged(T, axes, JOGS[name], ONE_MM)
        assert np.linalg.norm(after[:3, 3] - T[:3, 3]) == pytest.approx(0.001)
        assert check(pixel(after[:3, 3], cam_p, cam_R)), (word, before, pixel(after[:3, 3], cam_p, cam_R))
        np.testing.assert_allclose(after[:3, :3], T[:3, :3])  # a move does not turn the tool


def test_turns_keep_the_blade_tip_and_turn_about_the_frame_axis(scene):
    frames = JogFrames(scene)
    T = forward_kinematics(above_blanket(scene))
    for frame in ("tool camera", "tool", "blanket", "world"):
        axes = frames.world_R_frame(frame, T)
        assert np.linalg.det(axes) == pytest.approx(1.0)  # right-handed, orthonormal
        np.testing.assert_allclose(axes.T @ axes, np.eye(3), atol=1e-9)
        for name in ("+rx", "-ry", "+rz"):
            after = jogged(T, axes, JOGS[name], JOG_STEPS[2])
            np.testing.assert_allclose(after[:3, 3], T[:3, 3], atol=1e-12)
            assert rotation_angle(after[:3, :3], T[:3, :3]) == pytest.approx(math.radians(5.0))
            turned = after[:3, :3] @ T[:3, :3].T  # world frame: the turn's axis is the frame's
            axis = axes[:, JOGS[name].axis]
            np.testing.assert_allclose(turned @ axis, axis, atol=1e-12)
    blanket = frames.world_R_frame("blanket", T)
    np.testing.assert_allclose(blanket, np.column_stack([scene.blanket.u, scene.blanket.v, scene.blanket.normal]))
    np.testing.assert_allclose(frames.world_R_frame("tool", T), T[:3, :3])
    with pytest.raises(ValueError, match="unknown jog frame"):
        frames.world_R_frame("camera", T)


def test_the_fixture_holds_the_tip_at_depth_the_blade_square_and_keeps_the_roll(scene):
    b = scene.blanket
    T = forward_kinematics(above_blanket(scene, 0.05, roll_rad=0.3))
    tilted = T.copy()
    tilted[:3, :3] = axis_angle_matrix(b.u, math.radians(4.0)) @ T[:3, :3]  # 4 degrees off square
    tilted[:3, 3] += 0.02 * b.u - 0.03 * b.normal
    held = on_fixture(tilted, b, depth_m=0.003)
    u, v, n = b.to_plane(held[:3, 3])
    assert n == pytest.approx(0.0, abs=1e-12)  # 3 mm below the surface of a 6 mm blanket: its mid-plane
    assert (u, v) == pytest.approx(tuple(b.to_plane(tilted[:3, 3])[:2]))
    assert square_error_rad(held[:3, :3], b) == pytest.approx(0.0, abs=1e-9)
    assert square_error_rad(tilted[:3, :3], b) == pytest.approx(math.radians(4.0), abs=1e-6)
    # The roll about the normal is the tilted blade's (its projection on the blanket), kept exactly.
    assert blade_roll_rad(held[:3, :3], b) == pytest.approx(blade_roll_rad(tilted[:3, :3], b), abs=1e-12)
    assert blade_roll_rad(held[:3, :3], b) == pytest.approx(0.3, abs=0.01)
    above = on_fixture(tilted, b, depth_m=-0.05)  # a stand-off: 5 cm above the surface
    assert b.to_plane(above[:3, 3])[2] == pytest.approx(b.thickness / 2 + 0.05)
    far = T.copy()
    far[:3, 3] = b.from_plane(np.array([3.0, -2.0, 0.5]))  # beyond the outline: held on its edge
    u, v, _n = b.to_plane(on_fixture(far, b, 0.003)[:3, 3])
    assert (u, v) == pytest.approx((b.size[0] / 2, -b.size[1] / 2))


def test_reach_is_continuous_and_stops_at_the_last_reachable_pose(scene):
    q = above_blanket(scene, 0.1)
    T = forward_kinematics(q)
    near = jogged(T, np.eye(3), JOGS["+y"], JOG_STEPS[2])
    found = reach(T, near, q)
    assert found.reached and np.abs(found.q_rad - q).max() < 0.05
    np.testing.assert_allclose(forward_kinematics(found.q_rad), near, atol=1e-5)

    out = T.copy()
    out[:3, 3] = [8.0, 0.0, 0.0]  # far past the 5.006 m reach
    stopped = reach(T, out, q)
    assert not stopped.reached and stopped.short_m > 2.9
    assert np.all(stopped.q_rad >= JOINT_LOWER_RAD) and np.all(stopped.q_rad <= JOINT_UPPER_RAD)
    tip = forward_kinematics(stopped.q_rad)[:3, 3]
    assert np.linalg.norm(tip - T[:3, 3]) > 0.1, "a drag past the reach still goes as far as it can"
    assert stopped.short_m == pytest.approx(float(np.linalg.norm(out[:3, 3] - tip)))
    stayed = reach(T, out, q, partial=False)
    assert not stayed.reached and np.array_equal(stayed.q_rad, q)
