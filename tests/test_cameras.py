"""The camera registry is the one place: a camera added to it is built, rendered, published and shown.

And the cameras' renderer: a process of its own that starts, stops and dies without the sim, renders
only what changed, and tells each frame's camera pose.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import signal
import threading
from urllib.request import urlopen

import mujoco
import numpy as np
import pytest

from console.app import ConsoleApp
from era_common.assets import ASSETS_DIR, SCENE_XML
from era_common.assets import build as builder
from era_common.cameras import CAMERA_NAMES, CAMERAS, FIXED_CAMERA_NAMES, CameraSpec
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel, load_model
from era_common.render_process import RENDERER_NICE
from era_common.zenoh_session import ZenohOptions
from tests.helpers import (
    Program,
    client_for,
    console_frame,
    eventually,
    free_port,
    ppid_and_state,
    renderer_children,
    running_server,
    skip_unless,
    start_sim_process,
)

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


@pytest.mark.unit
def test_the_builder_places_a_third_camera_and_leaves_the_two_where_they_were(three_camera_scene, scene):
    m, packaged = three_camera_scene.model, scene.model
    assert m.ncam == len(THREE) and list(three_camera_scene.camera_ids) == ["tool", "base", "inspector", "side"]
    end_effector = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link6")
    ids = three_camera_scene.camera_ids
    assert all(m.cam_bodyid[ids[c.name]] == end_effector for c in THREE if c.tool is None)
    # A tool's camera rides on the tool's body (era_common.tools), at its pose in the tool's mount frame.
    inspector = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "inspector")
    assert m.cam_bodyid[ids["inspector"]] == inspector
    np.testing.assert_allclose(m.cam_pos[ids["inspector"]], (-0.22, 0.0, 0.0), atol=1e-9)
    for name in ("tool", "base"):  # seed Fig. 5.2 placement, to the digit
        mine, theirs = three_camera_scene.camera_ids[name], scene.camera_ids[name]
        np.testing.assert_array_equal(m.cam_pos[mine], packaged.cam_pos[theirs])
        np.testing.assert_array_equal(m.cam_quat[mine], packaged.cam_quat[theirs])
        assert m.cam_fovy[mine] == packaged.cam_fovy[theirs]
    side = three_camera_scene.camera_ids["side"]
    np.testing.assert_allclose(m.cam_pos[side], SIDE.position_m, atol=1e-9)
    assert three_camera_scene.camera_fovy_deg("side") == 50.0
    # The side camera looks along -z of its frame, at the point it was given.
    data = mujoco.MjData(m)
    mujoco.mj_forward(m, data)
    body_R = data.xmat[end_effector].reshape(3, 3)
    look_at = data.xpos[end_effector] + body_R @ np.array(SIDE.look_at_m)
    to_target = look_at - data.cam_xpos[side]
    look = -data.cam_xmat[side].reshape(3, 3)[:, 2]
    assert look @ to_target / np.linalg.norm(to_target) == pytest.approx(1.0, abs=1e-6)
    # The committed model carries the registry's cameras only (test_model checks it is the builder's output).
    assert (ASSETS_DIR / "era_arm.xml").read_text().count("<camera ") == len(FIXED_CAMERA_NAMES)
    assert (ASSETS_DIR / "era_tools.xml").read_text().count("<camera ") == len(CAMERAS) - len(FIXED_CAMERA_NAMES)


@pytest.mark.unit
def test_a_model_without_a_registry_camera_is_refused_with_the_cameras_it_has(scene):
    has = r"it has \['tool_cam', 'base_cam', 'inspector_cam'\]"  # the inspection tool carries a camera too
    with pytest.raises(ValueError, match=r"lacks the cameras \['side_cam'\]; " + has):
        SceneModel(scene.model, cameras=THREE)


@pytest.mark.process
@pytest.mark.realtime
def test_a_third_camera_is_rendered_published_listed_and_shown(three_camera_scene):
    config = {"camera_width": 64, "camera_height": 48, "camera_fps": 10}
    with (
        running_server(LinkSettings(0.0, 0.0), scene=three_camera_scene, **config) as (_server, ep),
        client_for(ep) as client,
    ):
        info = client.info(timeout=10)
        if not info["cameras"]:
            pytest.skip("camera rendering unavailable on this machine")
        assert [c["name"] for c in info["cameras"]] == ["tool", "base", "inspector", "side"]
        side = {"name": "side", "fovy": 50.0, "width": 64, "height": 48, "fps": 10.0, "tool": None}
        assert info["cameras"][3] == side and info["cameras"][2]["tool"] == "inspector"
        app = ConsoleApp(client, port=0, scene_model=three_camera_scene)
        try:
            with urlopen(app.url + "/era/config.json") as response:  # what the page builds its panes from
                panes = json.load(response)["cameras"]
            assert panes[3] == {"name": "side", "label": "side camera"}
            assert [p["name"] for p in panes[4:]] == ["predicted"]  # the console's own, after the sim's
            client.wait_for(lambda c: all(c.latest_frame(n) is not None for n in ("tool", "base", "side")), 30)
            frame = client.latest_frame("side")
            assert (frame.meta["width"], frame.meta["height"]) == (64, 48) and frame.jpeg[:2] == b"\xff\xd8"
            header, _jpeg = console_frame(app.url, lambda h: h["camera"] == "side")
            assert (header["width"], header["height"]) == (64, 48)
        finally:
            app.close()


# -- the renderer process, render on change, the pose in the attachment ----------------------------

SMALL = {"camera_width": 64, "camera_height": 48, "camera_fps": 10}


def _gone(pid: int) -> bool:
    st = ppid_and_state(pid)
    return st is None or st[1] == "Z"  # a zombie has exited (whoever adopted it reaps it)


@pytest.mark.process
@pytest.mark.realtime
def test_the_renderer_process_starts_and_stops_with_the_server():
    with running_server(LinkSettings(0.0, 0.0), **SMALL) as (server, ep), client_for(ep) as client:
        rig = server.camera_rig
        skip_unless(rig is not None, "camera rendering unavailable on this machine")
        pid = rig.pid
        assert pid != os.getpid() and ppid_and_state(pid)[0] == os.getpid()
        assert renderer_children(os.getpid()) == [pid]
        with open(f"/proc/{pid}/stat") as f:  # proc(5) field 19: nice; short of cores, the physics goes first
            assert int(f.read().rsplit(")", 1)[1].split()[16]) == min(19, os.nice(0) + RENDERER_NICE)
        client.wait_for(lambda c: c.latest_frame("tool") is not None, timeout=20)
    assert _gone(pid) and renderer_children(os.getpid()) == []


@pytest.mark.process
@pytest.mark.realtime
def test_the_renderer_of_era_sim_ends_when_era_sim_is_killed():
    """The child never outlives its parent: SIGKILL of era-sim (no shutdown at all) ends the renderer."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with Program(start_sim_process(endpoint, "--camera-size", "64x48"), "era-sim") as sim:
        sim.wait_line("cameras tool, base")
        [renderer] = renderer_children(sim.proc.pid)
        sim.kill()
        eventually(lambda: _gone(renderer), 15, "the renderer process ending after its parent was killed")


@pytest.mark.process
@pytest.mark.realtime
def test_a_killed_renderer_is_an_event_and_joint_states_keep_coming():
    with running_server(LinkSettings(0.0, 0.0), **SMALL) as (server, ep), client_for(ep) as client:
        rig = server.camera_rig
        skip_unless(rig is not None, "camera rendering unavailable on this machine")
        client.wait_for(lambda c: c.state() is not None and c.latest_frame("tool") is not None, timeout=20)
        os.kill(rig.pid, signal.SIGKILL)
        event = client.wait_for_event("camera_unavailable", timeout=20)
        assert event["level"] == "warning" and "killed by SIGKILL" in event["message"], event
        assert client.info()["cameras"] == [] and not server.cameras_active
        # The sim runs on: joint states keep coming, and the arm still answers.
        client.wait_for(lambda c: c.state()["stamp"] > event["stamp"] + 0.5, timeout=10)
        seq = client.move_joints([0.1, 0, 0, 0, 0, 0])
        assert client.wait_for_event(ref_seq=seq, timeout=10)["code"] == "accepted"
        client.wait_for(lambda c: abs(c.state()["position"][0] - 0.1) < 1e-3, timeout=20)
        assert server.fatal_error is None


class Frames:
    """Every camera frame on the wire (its attachment and JPEG bytes) and every joint state, in order."""

    def __init__(self, session, client):
        self.lock = threading.Lock()
        self.frames: dict[str, list[tuple[dict, bytes]]] = {name: [] for name in CAMERA_NAMES}
        self.q_at: dict[float, list[float]] = {}  # sim_time -> joint positions
        self._sub = session.declare_subscriber("era/tm/camera/*", self._on_frame)
        client.add_listener(self._on_state)

    def _on_frame(self, sample) -> None:
        meta = json.loads(sample.attachment.to_bytes())
        with self.lock:
            self.frames[str(sample.key_expr).rsplit("/", 1)[1]].append((meta, sample.payload.to_bytes()))

    def _on_state(self, kind: str, body: dict) -> None:
        if kind == "joint_states":
            with self.lock:
                self.q_at[body["sim_time"]] = body["position"]

    def of(self, camera: str, since: int = 0) -> list[tuple[dict, bytes]]:
        with self.lock:
            return list(self.frames[camera][since:])


@pytest.fixture(scope="module")
def watched():
    """A server (64x48 cameras at 10 fps), a client, and ``Frames`` recording what it publishes."""
    with (
        running_server(LinkSettings(0.0, 0.0), **SMALL) as (server, ep),
        client_for(ep) as client,
        ZenohOptions(mode="peer", connect=[ep]).open() as session,
    ):
        skip_unless(server.camera_rig is not None, "camera rendering unavailable on this machine")
        frames = Frames(session, client)
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        yield server, client, frames


def _move_and_settle(client, q) -> None:
    """Move the arm to ``q`` and wait until it stands still there (1e-6 rad, 1e-6 rad/s)."""
    seq = client.move_joints(q)
    assert client.wait_for_event(ref_seq=seq, timeout=10)["code"] == "accepted"

    def still(c) -> bool:
        state = c.state()
        return np.abs(np.subtract(state["position"], q)).max() < 1e-6 and np.abs(state["velocity"]).max() < 1e-6

    client.wait_for(still, timeout=30)


@pytest.mark.process
@pytest.mark.realtime
def test_a_still_arm_gives_unchanged_frames_and_a_moving_one_new_renders(watched):
    server, client, frames = watched
    rig = server.camera_rig
    _move_and_settle(client, [0, 0, 0, 0, 0.1, 0.2])
    # Still: the same bytes again and again, with fresh stamps and seq numbers, and nothing rendered.
    start = len(frames.of("tool"))
    eventually(lambda: len(frames.of("tool", start)) >= 1, 10, "a frame after settling")
    mark, rendered = len(frames.of("tool")), rig.frames_rendered
    eventually(lambda: len(frames.of("tool", mark)) >= 6, 10, "frames of the still arm")
    still = frames.of("tool", mark)
    assert rig.frames_rendered == rendered, "a still arm was rendered again"
    assert all(m["unchanged"] for m, _ in still) and len({jpeg for _, jpeg in still}) == 1
    # Each carries the camera pose of the state rendered, the image's, not of the fresh stamp.
    assert len({(tuple(m["position"]), tuple(m["wxyz"]), m["fovy_deg"]) for m, _ in still}) == 1
    before = frames.of("tool")[:mark]
    last_render = next(i for i in reversed(range(len(before))) if not before[i][0]["unchanged"])
    chain = [m["seq"] for m, _ in before[last_render:] + still]
    if chain == list(range(chain[0], chain[0] + len(chain))):  # (camera frames may drop on a busy link)
        assert still[0][1] == before[last_render][1]  # the bytes of this camera's last render, untouched
        assert still[0][0]["position"] == before[last_render][0]["position"]
    stamps = [m["stamp"] for m, _ in still]
    assert all(b > a for a, b in itertools.pairwise(stamps)) and stamps[-1] - stamps[0] > 0.3
    assert all(b > a for a, b in itertools.pairwise(m["sim_time"] for m, _ in still))
    # Moving: every frame is a new render, and the seq numbers count on.
    moved = len(frames.of("tool"))
    client.move_joints([0, 0, 0, 0, -0.2, -0.4])
    eventually(lambda: sum(not m["unchanged"] for m, _ in frames.of("tool", moved)) >= 6, 20, "rendered frames")
    assert rig.frames_rendered > rendered
    renders = [j for m, j in frames.of("tool", moved) if not m["unchanged"]][:6]
    assert len(set(renders)) == 6 and still[0][1] not in renders
    seqs = [m["seq"] for m, _ in frames.of("tool", mark)]
    assert all(b > a for a, b in itertools.pairwise(seqs))


@pytest.mark.process
@pytest.mark.realtime
def test_the_attachment_carries_the_cameras_world_pose_in_the_state_rendered(watched):
    server, client, frames = watched
    model = server.scene.model
    mark = {name: len(frames.of(name)) for name in FIXED_CAMERA_NAMES}
    client.move_joints([0.2, 0.1, -0.1, 0.2, 0.3, -0.3])
    data = mujoco.MjData(model)
    link6 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "link6")

    def exact_matches(name):  # rendered frames whose state is one of the joint states received
        with frames.lock:
            q_at = dict(frames.q_at)
        found = frames.of(name, mark[name])
        return [(m, q_at[m["sim_time"]]) for m, _ in found if not m["unchanged"] and m["sim_time"] in q_at]

    fixed = FIXED_CAMERA_NAMES
    eventually(lambda: all(len(exact_matches(n)) >= 3 for n in fixed), 30, "frames with a matching joint state")
    # Cameras are offered the state on joint-state ticks: every render's state is one telemetered.
    with frames.lock:
        q_at = dict(frames.q_at)
    for name in FIXED_CAMERA_NAMES:
        renders = [m for m, _ in frames.of(name, mark[name]) if not m["unchanged"] and m["sim_time"] <= max(q_at)]
        assert renders and all(m["sim_time"] in q_at for m in renders), name
    for spec in (c for c in CAMERAS if c.tool is None):  # the cutter in hand
        cam = server.scene.camera_ids[spec.name]
        for meta, q in exact_matches(spec.name):
            server.scene.set_joint_positions(data, q)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            np.testing.assert_allclose(meta["position"], data.cam_xpos[cam], rtol=0, atol=1e-12)
            R = np.empty(9)
            mujoco.mju_quat2Mat(R, np.array(meta["wxyz"]))
            np.testing.assert_allclose(R, data.cam_xmat[cam], rtol=0, atol=1e-12)
            assert np.linalg.norm(meta["wxyz"]) == pytest.approx(1.0, abs=1e-12)
            assert meta["fovy_deg"] == spec.fovy_deg == model.cam_fovy[cam]
            # The convention the docs give: the camera looks along its -z, so the point the camera
            # was aimed at (its registry look-at, on link 6) lies on that axis, in front of it (to
            # the 7 digits the MJCF keeps of the camera's pose).
            R = R.reshape(3, 3)
            target = data.xpos[link6] + data.xmat[link6].reshape(3, 3) @ np.array(spec.look_at_m)
            p_cam = R.T @ (target - np.array(meta["position"]))
            assert p_cam[2] < 0 and np.hypot(p_cam[0], p_cam[1]) < 1e-6 * abs(p_cam[2])
            if spec.name == "tool":  # it sees the blade tip: inside its frustum (horizontal fov from the aspect)
                p_cam = R.T @ (data.site_xpos[server.scene.tool_site] - np.array(meta["position"]))
                tan_y = np.tan(np.radians(meta["fovy_deg"]) / 2)
                u, v = p_cam[0] / -p_cam[2], p_cam[1] / -p_cam[2]
                assert p_cam[2] < 0 and abs(v) < tan_y and abs(u) < tan_y * meta["width"] / meta["height"]
