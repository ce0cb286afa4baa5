"""The second arm in the console's 3D scene (issue 26, the console): its bodies and its ghost where MuJoCo puts
them on its base pose, and, against a real sim server (no browser), its bodies following its own
``P/arm/holder/tm/joint_states`` while the first arm's stay.

A real viser server on 127.0.0.1: the node handles are read back and compared with MuJoCo's forward kinematics
of the same scene and with ``era_common.kinematics`` on the holder's base (``ArmSpec.world_T_base``).
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import viser

from console.arm_figure import OTHER_ARMS_ROOT, OTHER_GHOSTS_ROOT
from console.scene import ConsoleScene, visual_geoms_by_body
from era_common.arms import GRAPPLE, HOLDER
from era_common.kinematics import forward_kinematics
from era_common.link_settings import LinkSettings
from tests.helpers import client_for, eventually, running_server

#: Waits on the clock but bounds no time a loaded machine misses and drives no browser: beside the clock group.
pytestmark = [pytest.mark.beside_clock]

POSE_TOL = 1e-9


@pytest.fixture(scope="module")
def console_scene(scene) -> ConsoleScene:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield ConsoleScene(server, scene)
    server.stop()


def mujoco_holder_poses(scene, q) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{body: (xpos, xquat)}`` of the holder's bodies with its joints at ``q`` (rad), the rest at rest."""
    ids = scene.arms["holder"]
    data = mujoco.MjData(scene.model)
    data.qpos[:] = scene.rest_qpos
    data.qpos[ids.qpos_index] = q
    mujoco.mj_kinematics(scene.model, data)
    name = lambda b: mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_BODY, b)  # noqa: E731
    return {name(b): (data.xpos[b].copy(), data.xquat[b].copy()) for b in ids.body_ids}


def handle_T(handle) -> np.ndarray:
    T = np.eye(4)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(handle.wxyz, dtype=float))
    T[:3, :3] = rot.reshape(3, 3)
    T[:3, 3] = handle.position
    return T


@pytest.mark.unit
def test_the_holder_has_a_node_per_visual_body_and_a_ghost_and_none_among_the_static_bodies(console_scene, scene):
    figure = console_scene.figures["holder"]
    ids = scene.arms["holder"]
    drawn = {mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in visual_geoms_by_body(scene.model)}
    holder_bodies = {mujoco.mj_id2name(scene.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in ids.body_ids} & drawn
    assert set(figure.body_names) == holder_bodies
    assert {f"holder/link{i}" for i in range(1, 7)} | {"holder/grapple"} == holder_bodies
    assert {h.name for h in figure.arm_handles.values()} == {f"{OTHER_ARMS_ROOT}/{b}" for b in holder_bodies}
    assert {h.name for h in figure.ghost_handles.values()} == {f"{OTHER_GHOSTS_ROOT}/{b}" for b in holder_bodies}
    assert not holder_bodies & set(console_scene.static_handles)
    assert not figure.ghost_visible  # hidden until its ghost differs from its telemetered arm


@pytest.mark.unit
def test_the_holder_and_its_ghost_are_posed_as_mujoco_on_its_base_independently(console_scene, scene):
    figure = console_scene.figures["holder"]
    rng = np.random.default_rng(26)
    ids = scene.arms["holder"]
    era_before = {n: np.array(h.position) for n, h in console_scene.arm_handles.items()}
    for _ in range(3):
        q = rng.uniform(ids.joint_lower_rad, ids.joint_upper_rad)
        ghost_q = rng.uniform(ids.joint_lower_rad, ids.joint_upper_rad)
        figure.set_arm(q)
        figure.set_ghost(ghost_q)
        for handles, at in ((figure.arm_handles, q), (figure.ghost_handles, ghost_q)):
            expected = mujoco_holder_poses(scene, at)
            for name, handle in handles.items():
                np.testing.assert_allclose(handle.position, expected[name][0], atol=POSE_TOL)
                assert abs(np.dot(handle.wxyz, expected[name][1])) == pytest.approx(1.0, abs=1e-9)
        # The probe's tip (GRAPPLE.length_m along -x of the probe body) is D-H frame n on the holder's base.
        tip = handle_T(figure.arm_handles["holder/grapple"]) @ np.array([-GRAPPLE.length_m, 0, 0, 1])
        fk = forward_kinematics(q, tool_length_m=GRAPPLE.length_m, world_T_base=HOLDER.world_T_base())
        np.testing.assert_allclose(tip[:3], fk[:3, 3], atol=1e-6)
    # link1 turns about the base's z at the base: the registry's base position, world frame.
    np.testing.assert_allclose(figure.arm_handles["holder/link1"].position[:2], HOLDER.base_position_m[:2], atol=1e-9)
    for name, handle in console_scene.arm_handles.items():  # the first arm's nodes did not move
        np.testing.assert_array_equal(handle.position, era_before[name])
    figure.set_ghost_visible(True)
    assert all(h.visible for h in figure.ghost_handles.values())
    figure.set_ghost_visible(False)
    assert not any(h.visible for h in figure.ghost_handles.values())


@pytest.mark.realtime
def test_the_holders_bodies_follow_its_telemetry_and_the_first_arms_stay():
    from console.app import ConsoleApp

    with (
        running_server(LinkSettings(0.0, 0.0), cameras=False, speed=4.0) as (_server, ep),
        client_for(ep) as console_client,
        client_for(ep) as other,
    ):
        app = ConsoleApp(console_client, port=0)
        try:
            eventually(lambda: console_client.state(arm="holder") is not None, 20, "the holder's joint states")
            figure, scene = app.scene.figures["holder"], app.scene_model
            era_before = {n: np.array(h.position) for n, h in app.scene.arm_handles.items()}
            goal = [0.5, -0.5, 0.4, 0.3, -0.2, 0.1]  # clear of the servicer and its wings from home (its base on +Y)
            other.move_joints(goal, arm="holder")

            def drawn_where_telemetered() -> bool:
                state = console_client.state(arm="holder")
                moved = np.abs(np.subtract(state["position"], goal)).max() < 1e-3
                return moved and np.abs(figure.arm_q - state["position"]).max() < 1e-4

            eventually(drawn_where_telemetered, 30, "the holder drawn at its telemetered goal")
            # Drawn at its telemetered joints (it still settles by less than the drawing's resolution: 1e-4 rad
            # a joint, up to 0.5 mm a joint at its 5 m reach, and six joints add up); the exact poses are the
            # test above's.
            # One sample for the bodies and the tip: the tip is 5 m out, where that resolution counts most.
            state = console_client.state(arm="holder")
            expected = mujoco_holder_poses(scene, state["position"])
            for name, handle in figure.arm_handles.items():
                np.testing.assert_allclose(handle.position, expected[name][0], atol=2e-3)
            # The probe tip drawn where the holder's telemetry puts it (its ``tool``), world frame.
            tip = handle_T(figure.arm_handles["holder/grapple"]) @ np.array([-GRAPPLE.length_m, 0, 0, 1])
            np.testing.assert_allclose(tip[:3], state["tool"]["position"], atol=2e-3)
            # Its ghost: on its commanded target (the console's sliders follow it), hidden over the arm.
            eventually(lambda: np.abs(figure.ghost_q - goal).max() < 1e-6, 10, "the holder's ghost on its target")
            eventually(lambda: not figure.ghost_visible, 10, "its ghost hidden over the arm")
            assert console_client.state()["target"] == [0.0] * 6
            for name, handle in app.scene.arm_handles.items():
                np.testing.assert_allclose(handle.position, era_before[name], atol=1e-6)
        finally:
            app.close()
