"""The camera registry is the one place: a camera added to it is built, rendered, published and shown."""

from __future__ import annotations

import json
import shutil
from urllib.request import urlopen

import mujoco
import numpy as np
import pytest

from console.app import ConsoleApp
from era_common.assets import ASSETS_DIR, SCENE_XML
from era_common.assets import build as builder
from era_common.cameras import CAMERAS, CameraSpec
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel, load_model
from tests.helpers import client_for, console_frame, free_port, running_server

#: A third camera, on the end-effector's side, looking at the blade.
SIDE = CameraSpec("side", "side_cam", "side camera", 50.0, (-0.5, 0.2, 0.0), (0.8, 0.0, 0.0), (0, 0, 1))
THREE = (*CAMERAS, SIDE)


@pytest.fixture(scope="module")
def three_camera_scene(tmp_path_factory) -> SceneModel:
    """The scene rebuilt by the MJCF builder with the registry plus ``SIDE``, compiled by MuJoCo."""
    out = tmp_path_factory.mktemp("three_cameras")
    builder.build(out, cameras=THREE)
    shutil.copy(SCENE_XML, out / SCENE_XML.name)
    return SceneModel(load_model(out / SCENE_XML.name), cameras=THREE)


def test_the_builder_places_a_third_camera_and_leaves_the_two_where_they_were(three_camera_scene, scene):
    m, packaged = three_camera_scene.model, scene.model
    assert m.ncam == 3 and list(three_camera_scene.camera_ids) == ["tool", "base", "side"]
    end_effector = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link6")
    assert all(m.cam_bodyid[i] == end_effector for i in three_camera_scene.camera_ids.values())
    for name in ("tool", "base"):  # seed Fig. 5.2 placement, to the digit
        mine, theirs = three_camera_scene.camera_ids[name], scene.camera_ids[name]
        np.testing.assert_array_equal(m.cam_pos[mine], packaged.cam_pos[theirs])
        np.testing.assert_array_equal(m.cam_quat[mine], packaged.cam_quat[theirs])
        assert m.cam_fovy[mine] == packaged.cam_fovy[theirs]
    side = three_camera_scene.camera_ids["side"]
    np.testing.assert_allclose(m.cam_pos[side], SIDE.position_m, atol=1e-9)
    assert three_camera_scene.camera_info("side") == {"name": "side", "fovy": 50.0}
    # The side camera looks along -z of its frame, at the point it was given.
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    body_R = data.xmat[end_effector].reshape(3, 3)
    look_at = data.xpos[end_effector] + body_R @ np.array(SIDE.look_at_m)
    to_target = look_at - data.cam_xpos[side]
    look = -data.cam_xmat[side].reshape(3, 3)[:, 2]
    assert look @ to_target / np.linalg.norm(to_target) == pytest.approx(1.0, abs=1e-6)
    # The committed model carries the registry's cameras only (test_model checks it is the builder's output).
    assert (ASSETS_DIR / "era_arm.xml").read_text().count("<camera ") == len(CAMERAS)


def test_a_model_without_a_registry_camera_is_refused_with_the_cameras_it_has(scene):
    with pytest.raises(ValueError, match=r"lacks the cameras \['side_cam'\]; it has \['tool_cam', 'base_cam'\]"):
        SceneModel(scene.model, cameras=THREE)


def test_a_third_camera_is_rendered_published_listed_and_shown(three_camera_scene):
    config = {"camera_width": 64, "camera_height": 48, "camera_fps": 10}
    with (
        running_server(LinkSettings(0.0, 0.0), scene=three_camera_scene, **config) as (_server, ep),
        client_for(ep) as client,
    ):
        info = client.info(timeout=10)
        if not info["cameras"]:
            pytest.skip("camera rendering unavailable on this machine")
        assert [c["name"] for c in info["cameras"]] == ["tool", "base", "side"]
        assert info["cameras"][2] == {"name": "side", "fovy": 50.0, "width": 64, "height": 48, "fps": 10.0}
        app = ConsoleApp(client, port=free_port(), scene_model=three_camera_scene)
        try:
            with urlopen(app.url + "/era/config.json") as response:  # what the page builds its panes from
                panes = json.load(response)["cameras"]
            assert panes[2] == {"name": "side", "label": "side camera"} and len(panes) == 3
            client.wait_for(lambda c: all(c.latest_frame(n) is not None for n in ("tool", "base", "side")), 30)
            frame = client.latest_frame("side")
            assert (frame.meta["width"], frame.meta["height"]) == (64, 48) and frame.jpeg[:2] == b"\xff\xd8"
            header, _jpeg = console_frame(app.url, lambda h: h["camera"] == "side")
            assert (header["width"], header["height"]) == (64, 48)
        finally:
            app.close()
