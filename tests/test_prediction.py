"""The predicted tool view (``console.prediction``) and the onboard model error (``era-sim --joint-offset``).

Real renderer processes, a real sim server on loopback Zenoh: the predicted picture at a pose is the
sim's own tool frame at that pose; it draws the cuts and the planned line; it renders only on change
and costs nothing while nothing changes; without GL it says why; it closes its process. With a joint
offset onboard, the telemetered blade tip leaves the ground model's by what that offset turns it.
"""

from __future__ import annotations

import ctypes.util
import itertools
import os
import subprocess
import sys
import textwrap
import threading
import time

import cv2
import mujoco
import numpy as np
import pytest

from console.prediction import LINE_LIFT_M, PredictedView, camera_settings
from console.prediction_error import (
    mean_abs_error,
    model_error,
    offset_px,
    pixel_of,
    predicted_tip_error,
    ssim,
)
from era_common.kinematics import forward_kinematics
from era_common.link_settings import LinkSettings
from era_common.render_process import camera_pose
from era_common.render_settings import RenderSettings
from era_common.rotations import wxyz_to_matrix
from era_common.scene_lines import SIMPLIFY_TOL_M, simplify_polyline
from era_common.wire import SimInfo
from tests.helpers import client_for, eventually, running_server, skip_unless

#: A pose with the blade 10 cm above the blanket (u -0.16 m, v -0.02 m), reached from home without a clash.
Q_NEAR = np.array([-1.40240531, 0.60209293, -0.74085034, -1.4545498, 0.72059109, 0.13856788])
Q_NEAR_2 = Q_NEAR + np.array([0.05, -0.03, 0.04, 0.0, 0.05, 0.1])
SIZE = (320, 240)
TIMEOUT_S = 60.0


class Pictures:
    """What a view hands on: every (meta, jpeg), with a condition to wait on."""

    def __init__(self):
        self.got: list[tuple[dict, bytes]] = []
        self.cond = threading.Condition()

    def __call__(self, meta: dict, jpeg: bytes) -> None:
        with self.cond:
            self.got.append((meta, jpeg))
            self.cond.notify_all()

    def wait(self, n: int, timeout_s: float = TIMEOUT_S) -> list[tuple[dict, bytes]]:
        with self.cond:
            if not self.cond.wait_for(lambda: len(self.got) >= n, timeout_s):
                raise TimeoutError(f"{len(self.got)} pictures in {timeout_s} s, wanted {n}")
            return list(self.got)


@pytest.fixture(scope="module")
def view(scene):
    pictures = Pictures()
    with PredictedView(scene, pictures, *SIZE) as v:
        ready = v.wait_ready(TIMEOUT_S)
        skip_unless(ready, f"offscreen rendering unavailable on this machine: {v.error}")
        yield v, pictures


def _blanket_line(scene, uv0, uv1) -> np.ndarray:
    """A line on the blanket's mid-plane (world, m) between two (u, v) points."""
    return scene.blanket.from_plane(np.array([[*uv0, 0.0], [*uv1, 0.0]]))


def _cyan_pixels(jpeg: bytes) -> int:
    """Pixels of the planned line's colour (cyan: blue and green high, red low; shaded by the light)."""
    bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).astype(int)
    b, g, r = bgr[..., 0], bgr[..., 1], bgr[..., 2]
    return int(np.count_nonzero((b > 120) & (g > 100) & (r < 90) & (b - r > 80)))


def _render_one(
    v: PredictedView, pictures: Pictures, *args, stamp: float | None = None, **kwargs
) -> tuple[dict, bytes]:
    """Ask for a picture and return it (the one stamped with this update's ``stamp``, not an earlier one)."""
    stamp = next(STAMPS) if stamp is None else stamp
    assert v.update(*args, stamp=stamp, **kwargs)
    with pictures.cond:
        assert pictures.cond.wait_for(lambda: any(m["stamp"] == stamp for m, _ in pictures.got), TIMEOUT_S)
        return next((m, j) for m, j in pictures.got if m["stamp"] == stamp)


STAMPS = itertools.count(2000.0)


@pytest.mark.process
@pytest.mark.realtime
def test_a_new_pose_is_a_new_picture_with_the_cameras_pose_at_it(view, scene):
    v, pictures = view
    m = scene.model
    data = mujoco.MjData(m)
    metas = []
    for q, stamp in ((Q_NEAR, 1000.0), (Q_NEAR_2, 1001.0)):
        meta, jpeg = _render_one(v, pictures, q, stamp=stamp)
        metas.append((meta, jpeg))
        scene.set_joint_positions(data, q)
        mujoco.mj_kinematics(m, data)
        mujoco.mj_camlight(m, data)
        position, wxyz, fovy = camera_pose(m, data, scene.camera_ids["tool"])
        np.testing.assert_allclose(meta["position"], position, rtol=0, atol=1e-12)
        np.testing.assert_allclose(meta["wxyz"], wxyz, rtol=0, atol=1e-12)
        assert meta["fovy_deg"] == fovy == 60.0
        assert (meta["width"], meta["height"], meta["predicted"], meta["stamp"]) == (*SIZE, True, stamp)
        assert meta["q"] == q.tolist()
        assert cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).shape == (SIZE[1], SIZE[0], 3)
    (a, ja), (b, jb) = metas
    assert b["seq"] == a["seq"] + 1
    assert ssim(ja, jb) < 0.95 and mean_abs_error(ja, jb) > 5  # the blanket moved in the picture


@pytest.mark.process
@pytest.mark.realtime
def test_nothing_changed_renders_nothing_and_costs_nothing(view, scene):
    v, pictures = view
    cuts = [_blanket_line(scene, (-0.2, 0.0), (-0.1, 0.02))]
    line = _blanket_line(scene, (-0.25, -0.05), (0.0, 0.05))
    _render_one(v, pictures, Q_NEAR, cuts, line)
    renders, n = v.renders, len(pictures.got)
    thread_ticks, child_ticks = _ticks(os.getpid(), v._thread.native_id), _ticks(v.pid)
    for _ in range(200):
        assert not v.update(Q_NEAR, cuts, line)  # the very same
        assert not v.update(Q_NEAR + 0.5 * v.min_change_rad, [c.copy() for c in cuts], line + 0.5e-4)  # below it
    time.sleep(1.5)  # would let a poll loop show up in the CPU counters
    assert (v.renders, len(pictures.got)) == (renders, n)
    assert _ticks(os.getpid(), v._thread.native_id) - thread_ticks == 0  # the view's thread slept throughout
    assert _ticks(v.pid) - child_ticks <= 2  # the renderer: a parent check once a second (µs), nothing else
    # Each of the three inputs, changed just beyond its threshold, asks for one picture.
    assert v.update(Q_NEAR + 2 * v.min_change_rad, cuts, line)
    assert v.update(Q_NEAR + 2 * v.min_change_rad, [*cuts, cuts[0] + 0.01], line)
    assert v.update(Q_NEAR + 2 * v.min_change_rad, [*cuts, cuts[0] + 0.01], line + 2e-4)
    pictures.wait(n + 1)
    eventually(lambda: v.renders >= renders + 1 and not v._pending, TIMEOUT_S, "the renders asked for")
    assert renders + 1 <= v.renders <= renders + 3


def _ticks(pid: int, tid: int | None = None) -> int:
    """utime + stime (clock ticks) of a process, or of one of its threads."""
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    with open(path) as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])


@pytest.mark.process
@pytest.mark.realtime
def test_the_planned_line_is_drawn_in_its_colour_and_the_cuts_dark(view, scene):
    v, pictures = view
    line = _blanket_line(scene, (-0.3, -0.1), (0.0, 0.05))
    _meta, bare = _render_one(v, pictures, Q_NEAR + 1e-3, [], None)
    _meta, with_line = _render_one(v, pictures, Q_NEAR + 1e-3, [], line)
    assert _cyan_pixels(bare) == 0 and _cyan_pixels(with_line) > 100
    _meta, other_colour = _render_one(v, pictures, Q_NEAR + 1e-3, [], line, line_rgb=(230, 50, 40))
    assert _cyan_pixels(other_colour) == 0
    # A cut along the same line: dark where the planned line was (the cut's capsules cover the line's).
    _meta, cut = _render_one(v, pictures, Q_NEAR + 1e-3, [line], line)
    grey_line, grey_cut = (cv2.imdecode(np.frombuffer(j, np.uint8), cv2.IMREAD_GRAYSCALE) for j in (with_line, cut))
    on_line = np.abs(grey_line.astype(int) - cv2.imdecode(np.frombuffer(bare, np.uint8), 0).astype(int)) > 40
    assert np.mean(grey_cut[on_line]) < np.mean(grey_line[on_line]) - 40
    assert _cyan_pixels(cut) < _cyan_pixels(with_line) / 10


@pytest.mark.process
@pytest.mark.realtime
def test_the_latest_request_wins_and_nothing_queues(view):
    v, pictures = view
    n, renders = len(pictures.got), v.renders
    qs = [Q_NEAR + 1e-3 * k for k in range(40)]
    for q in qs:
        v.update(q)
    eventually(
        lambda: not v._pending and len(pictures.got) > n and pictures.got[-1][0]["q"] == qs[-1].tolist(),
        TIMEOUT_S,
        "the last picture",
    )
    assert v.renders - renders < len(qs) / 2  # skipped, not queued


@pytest.mark.process
@pytest.mark.realtime
def test_a_minimum_interval_renders_the_first_change_at_once_and_the_newest_after_it(scene):
    pictures = Pictures()
    with PredictedView(scene, pictures, 64, 48, min_interval_s=0.5) as v:
        skip_unless(v.wait_ready(TIMEOUT_S), f"offscreen rendering unavailable: {v.error}")
        _render_one(v, pictures, Q_NEAR)
        time.sleep(0.6)  # a quiet spell longer than the interval
        t0 = time.monotonic()
        first = _render_one(v, pictures, Q_NEAR + 0.01)  # leading edge: not held back
        t_first = time.monotonic()
        for k in range(2, 6):  # within the interval: held, the newest wins
            assert v.update(Q_NEAR + 0.01 * k, stamp=3000.0 + k)
        newest = pictures.wait(len(pictures.got) + 1)[-1]
        t_newest = time.monotonic()
        assert newest[0]["stamp"] == 3005.0 and newest[0]["q"] == (Q_NEAR + 0.05).tolist()
        assert first[0]["seq"] + 1 == newest[0]["seq"]  # 3002..3004 were never rendered
        assert t_newest - t0 >= 0.5 and t_first - t0 < t_newest - t0  # held until the interval passed


@pytest.mark.process
@pytest.mark.realtime
def test_the_sims_camera_size_fovy_and_rendering_restart_the_renderer(scene):
    # A sim on a GPU: 4x multisampling (whatever this console's GL would choose), JPEG quality 60.
    gpu = {"gl_renderer": "NVIDIA GeForce RTX 4090/PCIe/SSE2", "gl_vendor": "NVIDIA Corporation",
           "gl_version": "4.6.0 NVIDIA 550.54", "antialias": "auto", "offsamples": 4, "jpeg_quality": 60}
    info = {"cameras": [{"name": "base", "width": 9, "height": 9, "fovy": 70.0}, {"name": "tool", "width": 96,
            "height": 64, "fps": 15.0, "fovy": 45.0}], "render": gpu}  # fmt: skip
    info = SimInfo.from_json(info)
    announced = RenderSettings("on", msaa_samples=4, jpeg_quality=60)
    assert camera_settings(info) == {"width": 96, "height": 64, "fovy_deg": 45.0, "render": announced}
    assert camera_settings(SimInfo.from_json({"cameras": []})) == {}
    pictures = Pictures()
    with PredictedView(scene, pictures, 64, 48) as v:
        skip_unless(v.wait_ready(TIMEOUT_S), f"offscreen rendering unavailable: {v.error}")
        meta, _ = _render_one(v, pictures, Q_NEAR)
        assert (meta["width"], meta["height"], meta["fovy_deg"]) == (64, 48, 60.0)
        own = v.render_info  # before the sim's info: its own auto, on its own GL
        assert (own.antialias, own.jpeg_quality) == ("auto", 80)
        assert own.offsamples == RenderSettings().offsamples(own.gl_renderer)
        first_pid = v.pid
        # Settings that render as the running renderer does (its auto, said as on or off) restart nothing.
        assert not v.configure(render=RenderSettings.same_as(own.offsamples, 80)) and v.pid == first_pid
        assert v.render_settings == RenderSettings.same_as(own.offsamples, 80)
        assert v.configure(**camera_settings(info)) and not v.configure(**camera_settings(info))
        meta, jpeg = pictures.wait(2)[1]  # the same pose again, at the new size, without a new update
        assert (meta["width"], meta["height"], meta["fovy_deg"], meta["q"]) == (96, 64, 45.0, Q_NEAR.tolist())
        assert cv2.imdecode(np.frombuffer(jpeg, np.uint8), 0).shape == (64, 96)
        assert v.pid != first_pid and not _alive(first_pid)
        # It renders as the sim announced: its samples per pixel and JPEG quality, not its own auto's.
        assert (v.render_info.offsamples, v.render_info.jpeg_quality, v.render_info.antialias) == (4, 60, "on")
        assert v.render_info.gl_renderer == own.gl_renderer
    with pytest.raises(ValueError, match="out of range"):
        PredictedView(scene, pictures, 8, 8)
    with pytest.raises(ValueError, match="not one of the scene's cameras"):
        PredictedView(scene, pictures, camera="side")


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.process
@pytest.mark.realtime
def test_close_ends_the_renderer_process_and_a_killed_one_is_a_clear_error(scene):
    errors: list[str] = []
    v = PredictedView(scene, Pictures(), 64, 48, on_error=errors.append)
    skip_unless(v.wait_ready(TIMEOUT_S), f"offscreen rendering unavailable: {v.error}")
    pid = v.pid
    os.kill(pid, 9)
    eventually(lambda: v.error is not None, TIMEOUT_S, "an error after the renderer was killed")
    assert v.error == "no predicted view: the renderer process ended: it was killed by SIGKILL"
    eventually(lambda: errors, TIMEOUT_S, "on_error called")  # after v.error is set, from the view's thread
    assert errors == [v.error] and not v.ready
    assert not v.update(Q_NEAR)  # no prediction: nothing asked for, nothing raised
    v.close()
    second = PredictedView(scene, Pictures(), 64, 48)
    assert second.wait_ready(TIMEOUT_S)
    pid = second.pid
    second.close()
    second.close()  # twice is fine
    assert not _alive(pid) and not second._thread.is_alive() and second.error is None


NO_GL_SCRIPT = textwrap.dedent(
    """
    from console.prediction import PredictedView
    from era_common.model import SceneModel

    if __name__ == "__main__":
        errors = []
        view = PredictedView(SceneModel(), lambda meta, jpeg: None, on_error=errors.append)
        print("ready", view.wait_ready(30))
        print("update", view.update([0.0] * 6))
        print("error", view.error)
        print("on_error", errors == [view.error])
        view.close()
    """
)


@pytest.mark.process
def test_without_gl_there_is_no_prediction_and_a_clear_reason():
    env = os.environ | {"MUJOCO_GL": "disable"}
    cwd = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run(
        [sys.executable, "-c", NO_GL_SCRIPT], env=env, cwd=cwd, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    assert lines["ready"] == "False" and lines["update"] == "False" and lines["on_error"] == "True"
    assert lines["error"] == (
        "no predicted view: MUJOCO_GL=disable turns MuJoCo's rendering off "
        "(set MUJOCO_GL=egl; EGL needs libegl1 libegl-mesa0 libgl1-mesa-dri)"
    )


@pytest.mark.unit
def test_ssim_is_one_for_the_same_picture_and_wang_s_formula_for_flat_ones():
    rng = np.random.default_rng(3)
    noise = rng.integers(0, 256, (48, 64)).astype(np.uint8)
    assert ssim(noise, noise) == pytest.approx(1.0, abs=1e-12) and mean_abs_error(noise, noise) == 0
    a, b = np.full((48, 64), 100.0), np.full((48, 64), 140.0)
    c1 = (0.01 * 255) ** 2
    assert ssim(a, b) == pytest.approx((2 * 100 * 140 + c1) / (100**2 + 140**2 + c1), rel=1e-9)
    assert mean_abs_error(a, b) == 40
    assert ssim(noise, rng.integers(0, 256, (48, 64)).astype(np.uint8)) < 0.1
    with pytest.raises(ValueError, match="different sizes"):
        ssim(noise, noise[:, :32])


@pytest.mark.process
@pytest.mark.realtime
def test_a_point_shows_where_the_pictures_camera_pose_projects_it(view, scene):
    """``pixel_of`` against the renderer itself: a short planned line drawn on the blanket around the
    spot a ray through pixel (160, 200) meets shows, in its colour, centred where ``pixel_of`` says."""
    v, pictures = view
    meta, _jpeg = _render_one(v, pictures, Q_NEAR + 3e-3)
    width, height = SIZE
    focal_px = height / 2 / np.tan(np.radians(meta["fovy_deg"]) / 2)
    ray = wxyz_to_matrix(meta["wxyz"]) @ np.array([(160 - width / 2) / focal_px, -(200 - height / 2) / focal_px, -1.0])
    blanket = scene.blanket
    face = blanket.center + blanket.normal * (blanket.thickness / 2 + LINE_LIFT_M)
    origin = np.array(meta["position"])
    spot = origin + ray * ((face - origin) @ blanket.normal) / (ray @ blanket.normal)
    half = 0.02 * blanket.u
    line = np.array([spot - half, spot + half]) - blanket.normal * (blanket.thickness / 2 + LINE_LIFT_M)
    meta, jpeg = _render_one(v, pictures, Q_NEAR + 3e-3, [], line)
    bgr = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR).astype(int)
    rows, cols = np.nonzero((bgr[..., 0] > 120) & (bgr[..., 1] > 100) & (bgr[..., 2] < 90))
    assert len(rows) > 10
    col, row = pixel_of(meta, spot)
    assert (col, row) == pytest.approx((160.0, 200.0), abs=1e-6)
    # The pixels of the line's colour lie along the segment between its ends' projections (on average
    # within a pixel of it: pixel centres at +0.5, a capsule 1.5 px wide here, JPEG at its edges) and
    # reach both ends within 2 px; a wrong convention (a flipped axis, the fov) is tens of px off.
    a, b = (np.array(pixel_of(meta, p + blanket.normal * (blanket.thickness / 2 + LINE_LIFT_M))) for p in line)
    centres = np.column_stack([cols, rows]) + 0.5
    along = np.clip((centres - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
    assert np.linalg.norm(centres - (a + along[:, None] * (b - a)), axis=1).mean() < 1.0
    assert min(np.linalg.norm(centres - a, axis=1)) < 2.0 and min(np.linalg.norm(centres - b, axis=1)) < 2.0
    assert offset_px(meta, meta, spot) == 0.0
    assert pixel_of(meta, 2 * origin - spot) is None  # behind the camera


@pytest.mark.process
@pytest.mark.realtime
def test_the_predicted_view_is_the_sims_own_tool_frame_at_the_same_pose(view, scene):
    """The real sim, its real tool camera: settled at a pose, its frame and the prediction at the
    telemetered joint angles are the same picture (the same MJCF), and no model error shows."""
    v, pictures = view
    with (
        running_server(LinkSettings(0.0, 0.0), speed=4.0, camera_width=SIZE[0], camera_height=SIZE[1]) as (srv, ep),
        client_for(ep) as client,
    ):
        skip_unless(srv.camera_rig is not None, "camera rendering unavailable on this machine")
        q = _settle_at(client, Q_NEAR)
        frame = _fresh_tool_frame(client)
        meta, predicted = _render_one(v, pictures, q)
        assert ssim(predicted, frame.jpeg) > 0.99 and mean_abs_error(predicted, frame.jpeg) < 1.0
        # The sim renders again only beyond 1e-5 rad of motion: its frame may show the arm up to that
        # far from the settled pose (tens of µm at the camera, 5 m out).
        np.testing.assert_allclose(meta["position"], frame.meta["position"], rtol=0, atol=1e-4)
        error = model_error(client.state())
        assert error.position_m < 1e-6 and error.angle_rad < 1e-6


def _settle_at(client, q_target, timeout_s: float = TIMEOUT_S) -> np.ndarray:
    """Move to ``q_target`` and wait until the arm stands still there; its telemetered joint angles."""
    seq = client.move_joints(q_target)
    assert client.wait_for_event(ref_seq=seq, timeout=10)["code"] == "accepted"

    def still(c) -> bool:
        state = c.state()
        if state is None:
            return False
        q, qdot = np.array(state["position"]), np.array(state["velocity"])
        return np.abs(q - q_target).max() < 1e-5 and np.abs(qdot).max() < 1e-6

    client.wait_for(still, timeout=timeout_s)
    return np.array(client.state()["position"])


def _fresh_tool_frame(client):
    """A tool frame taken onboard after now (the arm stands still: it shows the settled pose)."""
    now = time.time()
    client.wait_for(lambda c: (f := c.latest_frame("tool")) is not None and f.meta["stamp"] > now, timeout=20)
    return client.latest_frame("tool")


@pytest.mark.process
@pytest.mark.realtime
def test_a_joint_offset_onboard_moves_the_real_tip_off_the_ground_model_by_what_it_turns(view, scene):
    """``era-sim --joint-offset 3 0.5``: the encoder (tracked and telemetered) reads the target, the
    link stands 0.5° further: the telemetered tip and the real picture are those of the true pose."""
    v, pictures = view
    offset = np.radians([0.0, 0.0, 0.5, 0.0, 0.0, 0.0])
    config = {"speed": 4.0, "camera_width": SIZE[0], "camera_height": SIZE[1], "joint_offset_rad": tuple(offset)}
    with running_server(LinkSettings(0.0, 0.0), **config) as (srv, ep), client_for(ep) as client:
        skip_unless(srv.camera_rig is not None, "camera rendering unavailable on this machine")
        q = _settle_at(client, Q_NEAR)  # the telemetered joints reach the target: the encoders say so
        state = client.state()
        tool = state["tool"]
        truth = predicted_tip_error(q + offset, tool["position"], tool["wxyz"])
        assert truth.position_m < 1e-6 and truth.angle_rad < 1e-6  # the telemetered tip is the real one
        expected_m = np.linalg.norm(forward_kinematics(q + offset)[:3, 3] - forward_kinematics(q)[:3, 3])
        error = model_error(state)
        assert expected_m > 0.02  # 0.5° on joint 3 (the shoulder), 3.4 m from the tip here
        assert error.position_m == pytest.approx(expected_m, abs=1e-6)
        assert error.angle_rad == pytest.approx(offset[2], abs=1e-6)
        frame = _fresh_tool_frame(client)
        truth_meta, at_truth = _render_one(v, pictures, q + offset)
        model_meta, at_model = _render_one(v, pictures, q)
        assert ssim(at_truth, frame.jpeg) > 0.99
        assert mean_abs_error(at_model, frame.jpeg) > 3 * mean_abs_error(at_truth, frame.jpeg)
        # The blanket spot under the blade: where the real frame shows it, and the prediction.
        spot = scene.blanket.from_plane(scene.blanket.to_plane(tool["position"]) * [1, 1, 0])
        assert offset_px(truth_meta, frame.meta, spot) < 0.05 < 2 < offset_px(model_meta, frame.meta, spot)


@pytest.mark.unit
def test_joint_offset_flag_errors_name_the_flag(capsys):
    from sim_server.cli import build_parser, config_from_args, main

    args = build_parser().parse_args(["--joint-offset", "2", "0.5", "--joint-offset", "joint6", "-1"])
    assert config_from_args(args).joint_offset_rad == pytest.approx(np.radians([0, 0.5, 0, 0, 0, -1.0]), abs=1e-15)
    assert config_from_args(build_parser().parse_args([])).joint_offset_rad == (0.0,) * 6
    for bad, says in (
        (["7", "0.5"], "--joint-offset: joint must be 1..6 (or joint1..), got '7'"),
        (["2", "x"], "--joint-offset: DEG must be a number of degrees, got 'x'"),
        (["2", "12"], "--joint-offset: 12° for joint2 is not within ±10° (a model error)"),
        (["2", "nan"], "--joint-offset: nan° for joint2 is not within ±10° (a model error)"),
    ):
        assert main(["--joint-offset", *bad]) == 2
        assert capsys.readouterr().err.strip().splitlines() == [f"era-sim: {says}"]


UNSET_GL_SCRIPT = textwrap.dedent(
    """
    import os, sys, threading
    from console.prediction import PredictedView
    from era_common.model import SceneModel

    if __name__ == "__main__":
        got = threading.Event()
        view = PredictedView(SceneModel(), lambda meta, jpeg: got.set(), 64, 48)
        print("ready", view.wait_ready(60))
        print("picture", view.update([0.1] * 6) and got.wait(30))
        print("gl", os.environ.get("MUJOCO_GL"))
        print("sim_server", "sim_server" in sys.modules)
        view.close()
    """
)


@pytest.mark.process
@pytest.mark.realtime
def test_a_console_that_never_set_mujoco_gl_renders_with_egl_and_no_sim_server():
    """era-console imports no sim_server (which chooses MUJOCO_GL for the sim): the view chooses it."""
    skip_unless(ctypes.util.find_library("EGL") is not None, "no EGL library on this machine")
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    cwd = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = subprocess.run(
        [sys.executable, "-c", UNSET_GL_SCRIPT], env=env, cwd=cwd, capture_output=True, text=True, timeout=90
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ready", "True", "picture", "True", "gl", "egl", "sim_server", "False"]


@pytest.mark.process
@pytest.mark.realtime
def test_the_tool_in_hand_is_drawn_on_the_flange_and_a_change_of_it_is_a_new_picture(view):
    v, pictures = view
    _render_one(v, pictures, Q_NEAR + 0.05, tool_in_hand="cutter")  # away first: the module's view is shared
    _, with_cutter = _render_one(v, pictures, Q_NEAR, tool_in_hand="cutter")
    assert not v.update(Q_NEAR, tool_in_hand="cutter")  # nothing changed: no picture
    meta, with_gripper = _render_one(v, pictures, Q_NEAR, tool_in_hand="gripper")
    assert meta["q"] == Q_NEAR.tolist()
    # The tool camera looks along the tool: the gripper's jaws, 30 cm out, fill another part of the picture.
    assert mean_abs_error(with_cutter, with_gripper) > 2
    _, again = _render_one(v, pictures, Q_NEAR, tool_in_hand="cutter")
    assert mean_abs_error(with_cutter, again) < 0.5
    with pytest.raises(ValueError, match="unknown tool 'wrench'"):
        v.update(Q_NEAR, tool_in_hand="wrench")


def _dense(line: np.ndarray, step_m: float = 0.002, jitter_m: float = 2e-5) -> np.ndarray:
    """``line``'s two ends sampled every ``step_m`` with a tracking error of ``jitter_m``, as a cut is recorded."""
    k = int(np.linalg.norm(line[1] - line[0]) / step_m) + 1
    pts = line[0] + np.linspace(0.0, 1.0, k)[:, None] * (line[1] - line[0])
    return pts + np.random.default_rng(7).normal(0.0, jitter_m, pts.shape)


@pytest.mark.unit
def test_a_cut_sampled_every_2_mm_is_drawn_as_its_straight_runs(scene):
    """``simplify_polyline``: a straight cut of 500 samples is its two ends, an L its three corners, and no
    dropped sample stands farther than the tolerance from what is drawn."""
    straight = _dense(_blanket_line(scene, (-0.4, 0.0), (0.4, 0.1)))
    assert len(straight) > 400 and len(simplify_polyline(straight)) == 2
    first, second = _blanket_line(scene, (-0.2, 0.1), (0.1, 0.1)), _blanket_line(scene, (0.1, 0.1), (0.1, -0.1))
    corner = first[1]
    ell = np.vstack([_dense(first), _dense(second)[1:]])
    kept = simplify_polyline(ell)
    assert len(kept) == 3 and np.linalg.norm(kept[1] - corner) < 1e-3
    for p in ell:  # every sample within the tolerance of the drawn segments
        a, b = kept[:-1], kept[1:]
        t = np.clip(np.einsum("ij,ij->i", p - a, b - a) / np.einsum("ij,ij->i", b - a, b - a), 0.0, 1.0)
        assert np.linalg.norm(a + t[:, None] * (b - a) - p, axis=1).min() <= SIMPLIFY_TOL_M + 1e-12
    np.testing.assert_array_equal(simplify_polyline(straight[:2]), straight[:2])


@pytest.mark.process
@pytest.mark.realtime
def test_a_densely_sampled_cut_looks_like_its_straight_line(view, scene):
    """The renderer draws a cut of 2 mm samples as its straight runs: the picture is the one of the line
    through its ends (the capsules a dense cut once cost: benchmarks/bench_renderer_memory.py)."""
    v, pictures = view
    line = _blanket_line(scene, (-0.2, 0.0), (-0.1, 0.02))
    _, sparse = _render_one(v, pictures, Q_NEAR, [line])
    _, none = _render_one(v, pictures, Q_NEAR)
    _, dense = _render_one(v, pictures, Q_NEAR, [_dense(line)])
    assert mean_abs_error(sparse, none) > 0.05, "the cut shows"
    assert mean_abs_error(sparse, dense) < 0.02, "and the dense one looks the same"
    # 10 000 samples of earlier cuts (out of sight, behind the camera): drawn a capsule a sample they would
    # fill the renderer's 10 000 geoms and the new cut would not show at all.
    behind = _dense(np.array([[20.0, -10.0, -5.0], [20.0, 10.0, -5.0]]))
    assert len(behind) >= 10_000
    _, only_behind = _render_one(v, pictures, Q_NEAR, [behind])
    _, both = _render_one(v, pictures, Q_NEAR, [behind, _dense(line)])
    assert mean_abs_error(only_behind, none) < 0.02 and mean_abs_error(both, sparse) < 0.02, "the new cut shows"
