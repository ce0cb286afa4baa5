"""The MJCF model: it compiles, is up to date with its generator, and steps without warnings."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from era_common.assets import ASSETS_DIR
from era_common.assets import build as builder
from era_common.kinematics import JOINT_LOWER_RAD, JOINT_NAMES, JOINT_UPPER_RAD
from era_common.model import index_of

pytestmark = [pytest.mark.unit]

SCENES = sorted(ASSETS_DIR.glob("scene*.xml"))


@pytest.mark.parametrize("path", SCENES, ids=lambda p: p.name)
def test_scene_compiles_and_steps_under_control_noise_without_warnings(path: Path):
    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, 0)
    rng = np.random.default_rng(0)
    for _ in range(2000):
        data.ctrl[:] = rng.normal(0.0, 0.05, model.nu) * model.actuator_ctrlrange[:, 1]
        mujoco.mj_step(model, data)
    warnings = {mujoco.mjtWarning(i).name: int(w.number) for i, w in enumerate(data.warning) if w.number}
    assert warnings == {}
    assert np.all(np.isfinite(data.qpos))


def test_generated_model_is_up_to_date(tmp_path):
    builder.build(tmp_path)
    for name in ("era_arm.xml", "era_tools.xml"):
        assert (tmp_path / name).read_text() == (ASSETS_DIR / name).read_text()


def test_model_joints_masses_and_limits_follow_the_seed(scene):
    m = scene.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in scene.joint_ids]
    assert names == list(JOINT_NAMES)
    np.testing.assert_allclose(scene.joint_lower_rad, JOINT_LOWER_RAD)
    np.testing.assert_allclose(scene.joint_upper_rad, JOINT_UPPER_RAD)
    for body, mass in builder.BODY_MASS_KG.items():
        assert m.body_mass[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)] == pytest.approx(mass)
    seed_parts = [*builder.LINK_MASS_KG.values(), builder.BODY_MASS_KG["cutter"]]
    assert sum(seed_parts) == pytest.approx(31.9272)  # seed Table 2.2 total
    assert np.all(m.dof_armature[scene.dof_adr] > 0)
    assert m.opt.gravity[2] == pytest.approx(-2.5)
    assert m.opt.timestep == pytest.approx(0.002)


def test_cameras_sit_on_the_end_effector_180_degrees_apart(scene):
    m = scene.model
    data = mujoco.MjData(m)
    scene.set_joint_positions(data, scene.home_qpos)  # the cutter on the flange
    mujoco.mj_forward(m, data)
    end_effector = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link6")
    tool, base = scene.camera_ids["tool"], scene.camera_ids["base"]
    assert m.cam_bodyid[tool] == m.cam_bodyid[base] == end_effector
    # Opposite sides of the end-effector axis (its local x), looking in roughly opposite directions.
    np.testing.assert_allclose(m.cam_pos[tool][1:], -m.cam_pos[base][1:])
    look_tool = -data.cam_xmat[tool].reshape(3, 3)[:, 2]
    look_base = -data.cam_xmat[base].reshape(3, 3)[:, 2]
    assert look_tool @ look_base < -0.5
    # The tool camera sees the blade tip in front of it.
    to_tip = data.site_xpos[scene.tool_site] - data.cam_xpos[tool]
    assert to_tip @ look_tool / np.linalg.norm(to_tip) > np.cos(np.radians(m.cam_fovy[tool] / 2))


def test_blanket_faces_the_arm_and_has_the_specified_size(scene):
    blanket = scene.blanket
    np.testing.assert_allclose(blanket.normal, [1, 0, 0], atol=1e-12)
    assert blanket.size == pytest.approx((1.0, 0.6))
    assert 0.001 <= blanket.thickness <= 0.01
    assert blanket.center[0] == pytest.approx(-3.503)


def test_the_background_is_black_space_without_a_skybox(scene):
    """MuJoCo clears a picture without a skybox to black (its fog is a render flag, off by default);
    a skybox costs render time (assets/README.md)."""
    assert mujoco.mjtTexture.mjTEXTURE_SKYBOX not in set(scene.model.tex_type.tolist())


def test_joint_indices_select_the_joints_as_slices_where_consecutive(scene):
    data = mujoco.MjData(scene.model)
    m = scene.model
    data.qpos[:], data.qvel[:], data.ctrl[:] = (np.arange(n, dtype=float) for n in (m.nq, m.nv, m.nu))
    for index, ids, values in [
        (scene.qpos_index, scene.qpos_adr, data.qpos),
        (scene.dof_index, scene.dof_adr, data.qvel),
        (scene.actuator_index, scene.actuator_ids, data.ctrl),
    ]:
        assert isinstance(index, slice)  # the packaged scene's joints are 0..5 everywhere
        np.testing.assert_array_equal(values[index], values[ids])
    assert index_of([3, 4, 5]) == slice(3, 6)
    np.testing.assert_array_equal(index_of([2, 0, 1]), [2, 0, 1])
