"""The console's 3D scene against the MJCF: meshes per body, arm and ghost poses, D-H frames, cut lines.

A real viser server on 127.0.0.1 (no browser): the node handles are read back and compared with
MuJoCo's own forward kinematics and with ``era_common.kinematics``.
"""

from __future__ import annotations

import io
import math

import mujoco
import numpy as np
import pytest
import trimesh
import viser

from console.scene import (
    ARM_ROOT,
    CUTS_NODE,
    FRAMED_NDC,
    GHOST_ROOT,
    VIEW_FROM,
    ConsoleScene,
    framing_camera,
    project_ndc,
)
from era_common.kinematics import JOINT_LOWER_RAD, JOINT_UPPER_RAD, forward_kinematics, frame_transforms
from era_common.model import ARM_BODIES, SPACECRAFT_BODIES
from era_common.tools import TOOLS

pytestmark = [pytest.mark.unit]

POSE_TOL = 1e-9


@pytest.fixture(scope="module")
def server():
    srv = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield srv
    srv.stop()


@pytest.fixture(scope="module")
def console_scene(server, scene) -> ConsoleScene:
    return ConsoleScene(server, scene)


@pytest.fixture()
def rng():
    return np.random.default_rng(7)


def random_q(rng) -> np.ndarray:
    return rng.uniform(JOINT_LOWER_RAD, JOINT_UPPER_RAD)


def mujoco_body_poses(scene, q) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{body: (xpos, xquat)}`` of the arm bodies from a fresh MjData (world frame, wxyz)."""
    data = mujoco.MjData(scene.model)
    scene.set_joint_positions(data, q)
    mujoco.mj_kinematics(scene.model, data)
    ids = {b: mujoco.mj_name2id(scene.model, mujoco.mjtObj.mjOBJ_BODY, b) for b in ARM_BODIES}
    return {b: (data.xpos[i].copy(), data.xquat[i].copy()) for b, i in ids.items()}


def glb_vertices_faces(handle) -> tuple[np.ndarray, np.ndarray]:
    mesh = trimesh.load(io.BytesIO(handle.glb_data), file_type="glb", force="mesh", process=False)
    return np.asarray(mesh.vertices, dtype=float), np.asarray(mesh.faces)


def visual_geoms(model, body_id) -> list[int]:
    return [g for g in range(model.ngeom) if model.geom_bodyid[g] == body_id and model.geom_group[g] in (1, 2)]


def body_T_geom(model, gid) -> np.ndarray:
    T = np.eye(4)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[gid])
    T[:3, :3] = rot.reshape(3, 3)
    T[:3, 3] = model.geom_pos[gid]
    return T


def mesh_geom_vertices(model, gid) -> np.ndarray:
    """Vertices of a mesh geom's asset in the body frame."""
    mid = model.geom_dataid[gid]
    v0, nv = model.mesh_vertadr[mid], model.mesh_vertnum[mid]
    T = body_T_geom(model, gid)
    return model.mesh_vert[v0 : v0 + nv] @ T[:3, :3].T + T[:3, 3]


def nearest_distances(points: np.ndarray, cloud: np.ndarray) -> np.ndarray:
    """Distance (m) from each of ``points`` to the nearest point of ``cloud``."""
    diff = np.asarray(points, dtype=float)[:, None, :] - np.asarray(cloud, dtype=float)[None, :, :]
    return np.linalg.norm(diff, axis=-1).min(axis=1)


def count_distinct(points: np.ndarray, tol: float = 1e-6) -> int:
    """Number of distinct positions among ``points`` (closer than ``tol`` counts as one)."""
    pts = np.asarray(points, dtype=float)
    dist = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
    first = np.argmax(dist < tol, axis=1)  # index of the first point coinciding with each one
    return int(np.count_nonzero(first == np.arange(len(pts))))


def wxyz_to_matrix(wxyz) -> np.ndarray:
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(wxyz, dtype=float))
    return rot.reshape(3, 3)


def test_one_node_per_visual_body(console_scene, scene):
    assert set(console_scene.static_handles) == set(SPACECRAFT_BODIES)
    assert set(console_scene.arm_handles) == set(ARM_BODIES)
    assert set(console_scene.ghost_handles) == set(ARM_BODIES)
    assert {h.name for h in console_scene.arm_handles.values()} == {f"{ARM_ROOT}/{b}" for b in ARM_BODIES}
    assert {h.name for h in console_scene.ghost_handles.values()} == {f"{GHOST_ROOT}/{b}" for b in ARM_BODIES}


@pytest.mark.parametrize("body", ARM_BODIES)
def test_arm_meshes_are_the_mjcf_visual_geoms(console_scene, scene, body):
    """Every vertex of the body's visual mesh geoms is in the node, and the faces add up (collision geoms not)."""
    model = scene.model
    body_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    geoms = visual_geoms(model, body_id)
    vertices, faces = glb_vertices_faces(console_scene.arm_handles[body])
    expected_faces = 0
    for gid in geoms:
        if model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_MESH:
            assert nearest_distances(mesh_geom_vertices(model, gid), vertices).max() < 1e-6
            expected_faces += model.mesh_facenum[model.geom_dataid[gid]]
        else:  # the camera housings on link6: boxes, 12 triangles each
            assert model.geom_type[gid] == mujoco.mjtGeom.mjGEOM_BOX
            expected_faces += 12
    assert len(faces) == expected_faces
    if len(geoms) == 1:  # a single mesh: exactly its vertices, no more
        assert count_distinct(vertices) == model.mesh_vertnum[model.geom_dataid[geoms[0]]]
    ghost = console_scene.ghost_handles[body]
    assert len(ghost.faces) == expected_faces
    assert len(ghost.vertices) == len(vertices)
    # The ghost is the same mesh inflated along its vertex normals (a shell: no z-fighting with the arm).
    inflate = console_scene.style.ghost_inflate_m
    offsets = np.linalg.norm(ghost.vertices - vertices, axis=1)
    np.testing.assert_allclose(offsets, inflate, atol=1e-6)


def test_static_bodies_sit_where_mujoco_puts_them(console_scene, scene):
    """The blanket node spans the blanket in the world frame: 1.0 m x 0.6 m x 6 mm at its centre."""
    blanket = scene.blanket
    handle = console_scene.static_handles["blanket"]
    vertices, faces = glb_vertices_faces(handle)
    world = vertices @ wxyz_to_matrix(handle.wxyz).T + handle.position
    uvn = blanket.to_plane(world)
    half = np.array([blanket.size[0] / 2, blanket.size[1] / 2, blanket.thickness / 2])
    np.testing.assert_allclose(uvn.min(axis=0), -half, atol=1e-6)
    np.testing.assert_allclose(uvn.max(axis=0), half, atol=1e-6)
    assert len(faces) == 12
    # The servicer's bus top face is the arm base plane z = -0.02 m (bus centre -0.72, half 0.7).
    servicer = console_scene.static_handles["servicer"]
    s_world = glb_vertices_faces(servicer)[0] @ wxyz_to_matrix(servicer.wxyz).T + servicer.position
    assert s_world[:, 2].max() == pytest.approx(0.0, abs=1e-6)  # the adapter disc tops out at the base
    assert s_world[:, 1].max() == pytest.approx(4.0, abs=1e-6)  # solar panel tip: 2.4 + 1.6 m


def test_set_arm_poses_every_body_as_mujoco(console_scene, scene, rng):
    for _ in range(5):
        q = random_q(rng)
        console_scene.set_arm(q)
        for body, (xpos, xquat) in mujoco_body_poses(scene, q).items():
            handle = console_scene.arm_handles[body]
            np.testing.assert_allclose(handle.position, xpos, atol=POSE_TOL, err_msg=body)
            np.testing.assert_allclose(handle.wxyz, xquat, atol=POSE_TOL, err_msg=body)
        np.testing.assert_array_equal(console_scene.arm_q, q)


def test_ghost_moves_independently(console_scene, scene, rng):
    q_arm, q_ghost = random_q(rng), random_q(rng)
    console_scene.set_arm(q_arm)
    console_scene.set_ghost(q_ghost)
    arm_expected, ghost_expected = mujoco_body_poses(scene, q_arm), mujoco_body_poses(scene, q_ghost)
    for body in ARM_BODIES:
        np.testing.assert_allclose(console_scene.ghost_handles[body].position, ghost_expected[body][0], atol=POSE_TOL)
        np.testing.assert_allclose(console_scene.ghost_handles[body].wxyz, ghost_expected[body][1], atol=POSE_TOL)
        np.testing.assert_allclose(console_scene.arm_handles[body].position, arm_expected[body][0], atol=POSE_TOL)
    tip = "cutter"
    assert np.linalg.norm(console_scene.ghost_handles[tip].position - console_scene.arm_handles[tip].position) > 0.01
    # Moving the arm again leaves the ghost where it was.
    ghost_before = console_scene.ghost_handles[tip].position.copy()
    console_scene.set_arm(random_q(rng))
    np.testing.assert_array_equal(console_scene.ghost_handles[tip].position, ghost_before)


def test_ghost_visibility_toggle(console_scene):
    console_scene.set_ghost_visible(False)
    assert not any(h.visible for h in console_scene.ghost_handles.values())
    assert all(h.visible for h in console_scene.arm_handles.values())
    console_scene.set_ghost_visible(True)
    shown = {name for name, h in console_scene.ghost_handles.items() if h.visible}
    assert shown == {*(f"link{i}" for i in range(1, 7)), "cutter"} & set(console_scene.ghost_handles)


def test_the_tool_in_hand_rides_the_flange_and_the_others_sit_in_their_slots(console_scene, scene):
    q = np.array([0.3, -0.2, 0.4, 0.1, 0.5, -0.3])
    console_scene.set_arm(q)
    console_scene.set_ghost(q)
    flange = forward_kinematics(q, tool_length_m=0.0)
    adr = {t.name: scene.tools[t.name].qpos_adr for t in TOOLS}
    slot_of = {name: scene.model.qpos0[a : a + 3] for name, a in adr.items()}
    for tool in ("gripper", None, "cutter"):
        console_scene.set_tool_in_hand(tool)
        for t in TOOLS:
            position = np.asarray(console_scene.arm_handles[t.name].position)
            expected = flange[:3, 3] if t.name == tool else slot_of[t.name]
            np.testing.assert_allclose(position, expected, atol=1e-6, err_msg=f"{t.name} with {tool} in hand")
            assert console_scene.ghost_handles[t.name].visible == (t.name == tool)


def assert_dh_frames_at(console_scene, q):
    frames = frame_transforms(q)
    assert len(console_scene.dh_frame_handles) == len(frames) == 7
    for i, (handle, base_T_i) in enumerate(zip(console_scene.dh_frame_handles, frames, strict=True)):
        np.testing.assert_allclose(handle.position, base_T_i[:3, 3], atol=POSE_TOL, err_msg=f"frame {i}")
        np.testing.assert_allclose(wxyz_to_matrix(handle.wxyz), base_T_i[:3, :3], atol=POSE_TOL, err_msg=f"frame {i}")


def test_dh_frames_follow_the_telemetered_arm(console_scene, rng):
    q1, q2, q3 = random_q(rng), random_q(rng), random_q(rng)
    console_scene.set_dh_frames_visible(True)
    console_scene.set_arm(q1)
    assert all(h.visible for h in console_scene.dh_frame_handles)
    assert_dh_frames_at(console_scene, q1)
    # The ghost does not move the frames.
    console_scene.set_ghost(q3)
    assert_dh_frames_at(console_scene, q1)
    # Hidden frames are brought up to date from the cached q when shown again.
    console_scene.set_dh_frames_visible(False)
    console_scene.set_arm(q2)
    assert not any(h.visible for h in console_scene.dh_frame_handles)
    console_scene.set_dh_frames_visible(True)
    assert_dh_frames_at(console_scene, q2)
    console_scene.set_dh_frames_visible(False)


def test_dh_frame_n_is_the_blade_tip_body_pose(console_scene, scene, rng):
    """Cross-check of model and D-H table as the operator sees it: frame n sits on the cutter's tool_tip site."""
    q = random_q(rng)
    data = mujoco.MjData(scene.model)
    scene.set_joint_positions(data, q)
    mujoco.mj_kinematics(scene.model, data)
    np.testing.assert_allclose(frame_transforms(q)[-1][:3, 3], data.site_xpos[scene.tool_site], atol=1e-9)


def test_set_cuts_draws_lines_just_outside_the_blanket(console_scene, scene):
    blanket = scene.blanket
    line_a = blanket.from_plane(np.array([[-0.2, 0.0, 0.0], [0.0, 0.05, 0.0], [0.2, 0.1, 0.0]]))
    line_b = blanket.from_plane(np.array([[-0.3, -0.1, 0.0], [0.3, -0.1, 0.0]]))
    console_scene.set_cuts([line_a, line_b])
    handle = console_scene.cuts_handle
    assert handle is not None and handle.name == CUTS_NODE and handle.visible
    assert handle.points.shape == (3, 2, 3)
    uvn = blanket.to_plane(handle.points.astype(float))
    np.testing.assert_allclose(uvn[..., 2], blanket.thickness / 2 + console_scene.style.cut_lift_m, atol=1e-6)
    np.testing.assert_allclose(uvn[0, :, :2], [[-0.2, 0.0], [0.0, 0.05]], atol=1e-6)
    # An update reuses the node; an empty list hides it.
    console_scene.set_cuts([line_b])
    assert console_scene.cuts_handle is handle and handle.points.shape == (1, 2, 3)
    console_scene.set_cuts([])
    assert not handle.visible
    console_scene.set_cuts([line_a])
    assert handle.visible and handle.points.shape == (2, 2, 3)


def test_tool_path_is_drawn_as_given(console_scene):
    path = np.array([[-3.4, 0.0, 1.0], [-3.45, 0.05, 1.0], [-3.5, 0.1, 1.0]])
    console_scene.set_tool_path(path)
    np.testing.assert_allclose(console_scene.tool_path_handle.points[:, 0], path[:-1], atol=1e-6)
    console_scene.set_tool_path(None)
    assert not console_scene.tool_path_handle.visible


@pytest.mark.parametrize("bad", [np.zeros(5), np.full(6, np.nan), np.zeros((2, 6))])
def test_bad_joint_vector_is_refused(console_scene, bad):
    with pytest.raises(ValueError, match="6 finite joint angles"):
        console_scene.set_arm(bad)
    with pytest.raises(ValueError, match="6 finite joint angles"):
        console_scene.set_ghost(bad)


@pytest.mark.unit
def test_the_initial_view_frames_a_box_in_the_free_part_of_the_page_as_close_as_fits():
    corners = np.array([[x, y, z] for x in (-3.5, 1.0) for y in (-1.0, 1.0) for z in (-0.2, 5.0)])
    fov = math.radians(50.0)
    position, look_at = framing_camera(corners, VIEW_FROM, fov)
    ndc = project_ndc(corners, position, look_at, fov, 1366 / 768)
    (x0, x1), (y0, y1) = FRAMED_NDC
    assert np.all((ndc[:, 0] >= x0) & (ndc[:, 0] <= x1) & (ndc[:, 1] >= y0) & (ndc[:, 1] <= y1)), ndc
    assert max(np.ptp(ndc[:, 0]) / (x1 - x0), np.ptp(ndc[:, 1]) / (y1 - y0)) > 0.85  # close: it fills the region
    direction = (position - look_at) / np.linalg.norm(position - look_at)
    np.testing.assert_allclose(direction, np.array(VIEW_FROM) / np.linalg.norm(VIEW_FROM), atol=1e-12)
    far, _ = framing_camera(2.0 * corners, VIEW_FROM, fov)  # twice the size: about twice as far
    assert np.linalg.norm(far - 2.0 * corners.mean(axis=0)) / np.linalg.norm(position - corners.mean(axis=0)) > 1.8
