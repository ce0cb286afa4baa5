"""The console's views of issue 12 (plots, camera frustums, workspace) on a real viser server, fed by a
real ``TeleopClient`` from a real sim server (MuJoCo, cameras rendered with EGL, Zenoh on loopback).

No browser: what viser would send is read back from the handles and from the messages queued for
the page (``viser_compat.queued_messages``), and compared with the telemetry, MuJoCo and the kinematics.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import cv2
import mujoco
import numpy as np
import pytest
import viser

from console.app import DEGREES, RADIANS
from console.frustums import CameraFrustums, opencv_wxyz_from_mujoco_camera, thumbnail_rgb
from console.plots import (
    JOINT_HOLD_TOL_RAD,
    WRENCH_SAMPLE_PERIOD_S,
    AgePlot,
    CutPlots,
    JointPlots,
    StripHistory,
    WrenchPlots,
)
from console.scene import ArmPoser
from console.viser_compat import gui_updates, handle_uuid, queued_messages, scene_updates
from console.workspace import WorkspaceCloud, limit_warnings
from era_client import TeleopClient
from era_common.cameras import FIXED_CAMERA_NAMES
from era_common.cut.geometry import lateral_deviation_m
from era_common.kinematics import JOINT_NAMES, MAX_REACH_M, inverse_kinematics
from era_common.link_settings import LinkSettings
from era_common.model import Blanket
from era_common.zenoh_session import ZenohOptions
from sim_server.cut.quality import CutQuality
from tests.helpers import (
    PLANNED_ANSWER_TIMEOUT_S,
    client_for,
    free_port,
    reset_and_wait,
    running_server,
    skip_unless,
)

CAMERA = {"camera_width": 64, "camera_height": 48, "camera_fps": 10}
SPEED = 4.0  # the sim runs 4x real time: moves and the cut take a quarter of the wall time


def rotation(wxyz) -> np.ndarray:
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, np.asarray(wxyz, dtype=float))
    return mat.reshape(3, 3)


@pytest.fixture(scope="module")
def rig():
    with (
        running_server(LinkSettings(0.0, 0.0), speed=SPEED, **CAMERA) as (sim, endpoint),
        client_for(endpoint) as client,
    ):
        client.wait_for(lambda c: c.state() is not None, timeout=30)
        info = client.info()
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
        try:
            yield SimpleNamespace(
                sim=sim,
                endpoint=endpoint,
                client=client,
                info=info,
                server=server,
                blanket=Blanket.from_json(info["blanket"]),
            )
        finally:
            server.stop()


def move_and_settle(client, q, tol_rad=2e-4, timeout=30.0) -> dict:
    """Send joint targets and wait until the arm is at rest within ``tol_rad`` of them; the joint state then."""
    q = np.asarray(q, dtype=float)
    client.move_joints(q)
    client.wait_for(
        lambda c: (
            np.allclose(c.state()["target"], q, atol=1e-12)
            and np.abs(np.asarray(c.state()["position"]) - q).max() < tol_rad
            and np.abs(c.state()["velocity"]).max() < 5 * tol_rad
        ),
        timeout=timeout,
    )
    return client.state()


# --------------------------------------------------------------------------------------------
# Pure parts
# --------------------------------------------------------------------------------------------


@pytest.mark.unit
def test_strip_history_is_bounded_merges_holds_and_cuts_the_window_exactly():
    history = StripHistory(1, period_s=0.25, maxlen=8, hold_tol=1e-5)
    assert history.add(0.0, [0.0]) and not history.add(0.1, [5.0])  # within the period: dropped
    for k in range(1, 40):  # a ramp: one point per sample, the deque keeps the last 8
        history.add(0.25 * k, [float(k)])
    assert len(history) == 8
    t, v = history.window()
    np.testing.assert_allclose(t, 0.25 * np.arange(32, 40))
    # A hold: the value stops changing; one point starts it, then the last point moves.
    for k in range(40, 100):
        history.add(0.25 * k, [39.0])
    t, v = history.window()
    np.testing.assert_allclose(t[-3:], [0.25 * 38, 0.25 * 39, 0.25 * 99])
    np.testing.assert_array_equal(v[-3:, 0], [38.0, 39.0, 39.0])
    # The window starts on the line drawn: interpolated between the points around its start.
    t, v = history.window(start_t=0.25 * 38.5)
    assert t[0] == pytest.approx(0.25 * 38.5) and v[0, 0] == pytest.approx(38.5) and len(t) == 3
    # A clock jump back clears it.
    assert history.add(1.0, [1.0]) and len(history) == 1


@pytest.mark.process
@pytest.mark.realtime
def test_lateral_deviation_is_across_the_line_in_the_plane_and_the_onboard_quality_sums_it(rig):
    # By hand: a line along x in the z = 0 plane; along-line and normal offsets do not count.
    x_line = ([0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(lateral_deviation_m([[5.0, 0.03, 0.4], [-1.0, -0.2, -3.0]], *x_line), [0.03, 0.2])
    assert lateral_deviation_m([0.5, 0.0, 0.7], *x_line).shape == ()
    blanket = rig.blanket
    rng = np.random.default_rng(3)
    start, end = blanket.from_plane([-0.2, -0.1, 0.0]), blanket.from_plane([0.25, 0.1, 0.0])
    tips = blanket.from_plane(np.column_stack([rng.uniform(-0.3, 0.3, (200, 2)), rng.uniform(-0.01, 0.01, 200)]))
    ours = lateral_deviation_m(tips, start, end, blanket.normal)
    quality = CutQuality(start, end, blanket)
    for p, expected in zip(tips, ours, strict=True):
        quality.add(p, cutting=True)
        assert quality.deviation_max_m >= expected - 1e-15
    assert ours.max() == pytest.approx(quality.deviation_max_m, rel=1e-12)
    assert np.sqrt(np.mean(ours**2)) == pytest.approx(quality.deviation_rms_m, rel=1e-12)


@pytest.mark.unit
def test_limit_warnings_name_the_joints_at_beyond_or_near_a_limit(scene):
    lower, upper = scene.joint_lower_rad, scene.joint_upper_rad
    margin = math.radians(2.0)
    assert limit_warnings(scene.home_qpos, lower, upper, margin) == []
    q = np.zeros(6)
    q[0] = upper[0] + 0.01  # beyond
    q[1] = upper[1]  # at
    q[3] = lower[3] + math.radians(1.5)  # near
    q[4] = lower[4] + math.radians(2.5)  # not near enough
    q[5] = upper[5] - 1e-9  # at, to within rounding
    warnings = limit_warnings(q, lower, upper, margin)
    assert warnings == [
        "joint1 beyond its upper limit (+90.0°): the arm rejects it",
        "joint2 at its upper limit (+90.0°)",
        "joint4 1.5° from its lower limit (-90.0°)",
        "joint6 at its upper limit (+90.0°)",
    ]
    assert limit_warnings(q, lower, upper, margin, unit=RADIANS)[1] == "joint2 at its upper limit (+1.571 rad)"
    assert limit_warnings(q, lower, upper, margin, unit=DEGREES) == warnings
    with pytest.raises(ValueError, match="one entry per joint"):
        limit_warnings(q[:5], lower, upper, margin)
    with pytest.raises(ValueError, match="margin_rad"):
        limit_warnings(q, lower, upper, -1.0)


@pytest.mark.unit
def test_a_mujoco_camera_turned_opencv_looks_the_same_way_image_up_flipped():
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        mj, cv = rotation(q), rotation(opencv_wxyz_from_mujoco_camera(q))
        np.testing.assert_allclose(cv[:, 2], -mj[:, 2], atol=1e-12)  # optical axis: cv +z = mj -z
        np.testing.assert_allclose(cv[:, 1], -mj[:, 1], atol=1e-12)  # image down: cv +y = mj -y
        np.testing.assert_allclose(cv[:, 0], mj[:, 0], atol=1e-12)  # image right: shared


@pytest.mark.unit
def test_thumbnails_fit_160x120_keep_the_aspect_and_never_upscale():
    rng = np.random.default_rng(1)
    for (w, h), expected in (((640, 480), (160, 120)), ((64, 48), (64, 48)), ((1000, 200), (160, 32))):
        image = cv2.GaussianBlur(rng.integers(0, 255, (h, w, 3), dtype=np.uint8), (0, 0), 3)
        jpeg = cv2.imencode(".jpg", image)[1].tobytes()
        thumb = thumbnail_rgb(jpeg, w, h)
        assert (thumb.shape[1], thumb.shape[0]) == expected and thumb.dtype == np.uint8
        small = cv2.cvtColor(cv2.resize(image, expected, interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
        assert np.abs(thumb.astype(int) - small.astype(int)).mean() < 6  # the same picture, smaller
    with pytest.raises(ValueError, match="JPEG"):
        thumbnail_rgb(b"\xff\xd8\xff not really", 64, 48)


# --------------------------------------------------------------------------------------------
# Plots
# --------------------------------------------------------------------------------------------


@pytest.mark.process
def test_wrench_plots_keep_each_period_s_peak_and_draw_the_limit(rig):
    # A client of its own, on a Zenoh session no sim reaches: the rig's sim streams a live wrench.
    alone = TeleopClient(ZenohOptions(mode="peer", listen=[f"tcp/127.0.0.1:{free_port()}"]))
    plots = WrenchPlots(rig.server.gui, alone)
    try:
        t0 = 1_700_000_000.0
        for k in range(60):  # 0.6 s at 100 Hz, 0.01 N of force; one 10 ms spike of 12 N at 0.33 s
            force = [0.0, 0.0, 12.0 if k == 33 else 0.01]
            plots._on_telemetry("wrench", {"stamp": t0 + 0.01 * k, "force": force, "torque": [0.0, 0.001, 0.0]})
        plots.set_limits(40.0, 8.0)
        assert plots.sample_count == int(0.6 / WRENCH_SAMPLE_PERIOD_S) - 1  # the last bin still open
        assert plots.update(now_s=1.0) == 2
        t, _fx, _fy, fz, f_norm, limit = plots.plots[0].sent
        assert np.nanmax(fz) == 12.0  # along z, as pushed
        assert np.nanmax(f_norm) == 12.0 and np.count_nonzero(f_norm > 1.0) == 1  # the spike is kept
        assert set(limit.tolist()) == {40.0}
        assert set(plots.plots[1].sent[5].tolist()) == {8.0}
        assert np.all(np.diff(t) >= WRENCH_SAMPLE_PERIOD_S - 1e-9)
        plots._on_telemetry("wrench", {"stamp": t0 + 1.0, "force": [float("nan"), 0, 0], "torque": [0, 0, 0]})
        assert plots.update(now_s=2.0) == 0  # a NaN sample is not plotted (and closes no bin)
    finally:
        plots.close()
        alone.close()


@pytest.mark.process
@pytest.mark.realtime
def test_joint_plots_show_target_and_telemetry_in_the_console_unit(rig):
    client = rig.client
    unit = [DEGREES]
    received: dict[float, dict] = {}  # every joint state, by onboard stamp

    def keep(kind, body):
        if kind == "joint_states":
            received[body["stamp"]] = body

    client.add_listener(keep)
    plots = JointPlots(rig.server.gui, client, lambda: unit[0])
    try:
        start = np.asarray(client.state()["position"])
        goal = start + np.array([0.3, -0.2, 0.25, 0.0, -0.3, 0.35])
        move_and_settle(client, goal)
        time.sleep(0.6)  # a few more samples at rest (a hold: the last point moves)
        now = time.time()
        assert plots.update(now) == 6
        for j, plot in enumerate(plots.plots):
            x, target, telemetry = plot.sent
            assert np.all(np.diff(x) > 0) and x[-1] - x[0] <= 60.0 + 1e-9
            assert x[-1] == pytest.approx(client.state()["stamp"], abs=0.3)  # onboard time, to the latest sample
            assert target[-1] == pytest.approx(math.degrees(goal[j]), abs=1e-9)
            # Each point is the sample of its stamp (a hold's end: within twice the hold tolerance).
            hold_deg = math.degrees(2 * JOINT_HOLD_TOL_RAD)
            for t_k, q_k in zip(x, telemetry, strict=True):
                assert q_k == pytest.approx(math.degrees(received[t_k]["position"][j]), abs=hold_deg)
            if goal[j] != start[j]:  # the move is in the plot: from the start to the goal
                assert min(telemetry) <= math.degrees(min(start[j], goal[j])) + 0.05
                assert max(telemetry) >= math.degrees(max(start[j], goal[j])) - 0.05
            assert plot.handle.axes[1]["label"] == f"{JOINT_NAMES[j]} (°)"
        # Another unit: the same history re-sent in it, the axis relabelled.
        before = [plot.sent for plot in plots.plots]
        unit[0] = RADIANS
        assert plots.update(now + 1.0) == 6
        for plot, (x0, t0, p0) in zip(plots.plots, before, strict=True):
            x1, t1, p1 = plot.sent
            n = min(len(x0), len(x1))  # samples may have come meanwhile
            np.testing.assert_allclose(t1[:n] * DEGREES.per_rad, t0[:n], rtol=1e-12)
            np.testing.assert_allclose(p1[:n] * DEGREES.per_rad, p0[:n], rtol=1e-12)
            assert plot.handle.axes[1]["label"].endswith("(rad)")
        # An update within 0.5 s of the last does nothing.
        assert plots.update(now + 1.2) == 0
    finally:
        client.remove_listener(keep)
        plots.close()


@pytest.mark.process
@pytest.mark.realtime
def test_while_telemetry_is_lost_joint_plots_send_nothing_and_the_age_rises(rig):
    client, server = rig.client, rig.server
    plots = JointPlots(server.gui, client, DEGREES)
    age = AgePlot(server.gui, client)
    try:
        client.wait_for(lambda c: plots.sample_count > 0, timeout=10)
        client.set_link(loss=1.0)
        client.wait_for(lambda c: c.since_last("joint_states") > 1.0, timeout=10)
        now = time.time()
        plots.update(now)
        age.update(now)
        uuids = {handle_uuid(p.handle) for p in plots.plots}
        with queued_messages(server) as messages:
            for k in range(1, 4):
                assert plots.update(now + k) == 0
                assert age.update(now + k) == 1  # the age plot keeps moving
        assert gui_updates(messages, uuids) == []
        t, ages = age.plot.sent
        np.testing.assert_allclose(t[-4:], now + np.arange(4), atol=1e-9)
        assert np.all(np.diff(ages[-4:]) == pytest.approx(1.0, abs=0.05))  # one second older each second
        assert ages[-1] > 3.0
    finally:
        client.set_link(loss=0.0)
        plots.close()
        age.close()
    client.wait_for(lambda c: c.since_last("joint_states") < 0.2, timeout=10)


@pytest.mark.process
@pytest.mark.realtime
def test_the_age_plot_shows_the_downlink_delay(rig):
    client = rig.client
    age = AgePlot(rig.server.gui, client)
    try:
        client.set_link(down_delay_s=0.5)
        t_set = time.time()
        client.wait_for(lambda c: c.state()["stamp"] > t_set + 0.2, timeout=10)  # sent after the change
        stamps = []
        for _ in range(3):
            expected = client.telemetry_age()
            stamps.append(time.time())
            assert age.update(stamps[-1]) == 1
            assert age.plot.sent[1][-1] == pytest.approx(expected, abs=0.1)
            time.sleep(0.5)
        x, ages = age.plot.sent
        assert np.all((ages[-3:] > 0.45) & (ages[-3:] < 0.9)), ages
        np.testing.assert_array_equal(x[-3:], stamps)
    finally:
        client.set_link(down_delay_s=0.0)
        age.close()


@pytest.mark.process
@pytest.mark.realtime
def test_cut_plots_follow_a_cut_and_are_cleared_by_the_next(rig):
    client, server, blanket = rig.client, rig.server, rig.blanket
    reset_and_wait(client)
    with client_for(rig.endpoint) as watcher:  # another console: it did not send the cut
        watcher.wait_for(lambda c: c.task() is not None, timeout=10)
        plots = CutPlots(server.gui, client, blanket)
        watching = CutPlots(server.gui, watcher, blanket)
        try:
            start, end = blanket.from_plane([-0.15, 0.05, 0.0]), blanket.from_plane([0.15, -0.05, 0.0])
            after = client.event_count
            seq = client.start_cut(start, end, 0.1)
            answered = client.wait_for_event(
                ("accepted", "rejected"), ref_seq=seq, timeout=PLANNED_ANSWER_TIMEOUT_S, after=after
            )
            assert answered["code"] == "accepted", answered
            line_known_while_cutting = []
            deadline = time.monotonic() + 60
            while True:
                now = time.time()
                plots.update(now)
                watching.update(now)
                task = client.task()
                if task.get("phase") == "cutting":
                    line_known_while_cutting.append((plots.line_known, watching.line_known))
                if task["state"] in ("done", "aborted", "failed") and task["stamp"] > 0:
                    break
                assert time.monotonic() < deadline, task
                time.sleep(0.05)  # the cutting phase lasts about a second here: sample it often
            assert task["state"] == "done", task
            client.wait_for_event("cut_done", timeout=5, after=after)
            watcher.wait_for(lambda c: any(e["code"] == "cut_done" for e in c.events(5)), timeout=5)
            time.sleep(0.2)
            now = time.time() + 1.0
            plots.update(now)
            watching.update(now)
            # The console that sent the cut knew its line from the start; the other learnt it at the end.
            assert line_known_while_cutting and all(ours for ours, _ in line_known_while_cutting)
            assert not any(theirs for _, theirs in line_known_while_cutting)
            assert plots.line_known and watching.line_known
            for p in (plots, watching):
                x, *shown = p.deviation_plot.sent  # in the plot's unit
                lateral_mm, rms_mm, max_mm = (1e3 * a / p.deviation_unit.per_m for a in shown)
                assert len(x) >= 10 and np.all(np.diff(x) > 0)  # 3 s of cutting (sim), sampled at 10 Hz
                assert np.all(lateral_mm <= 1000 * task["deviation_max_m"] + 0.01)
                assert np.all(np.diff(max_mm) >= 0) and max_mm[-1] <= 1000 * task["deviation_max_m"] + 1e-9
                assert np.all(rms_mm >= 0) and rms_mm[-1] <= max_mm[-1]
                # The axis: in um while the largest is under a mm, its ticks distinct and covering the data.
                assert p.deviation_unit.symbol == ("mm" if 1000 * task["deviation_max_m"] >= 1.0 else "µm")
                ticks = p.deviation_plot.ticks
                assert len(set(ticks.labels)) == len(ticks.labels) >= 3
                assert ticks.lo <= 0.0 and ticks.hi >= max(p.deviation_plot.sent[3])
                xc, completion, progress = p.completion_plot.sent
                assert xc[0] < 0.5 and xc[-1] == pytest.approx(task["duration_s"], abs=1e-9)
                assert completion[-1] == pytest.approx(100 * task["completion"], abs=1e-9) and completion[-1] >= 99.0
                assert progress[-1] == 100.0 and np.all(np.diff(completion) >= -1e-9)
                assert x[0] > xc[0] and x[-1] < xc[-1]  # the cutting phase lies within the task
            np.testing.assert_allclose(watching.deviation_plot.sent[1], plots.deviation_plot.sent[1], atol=1e-6)
            assert watching.deviation_plot.handle.series[1]["show"] is True
            first_duration = task["duration_s"]
            # A new cut clears the plots: they start again from its start.
            after = client.event_count
            seq = client.start_cut(blanket.from_plane([-0.1, -0.1, 0.0]), blanket.from_plane([0.1, -0.1, 0.0]), 0.1)
            client.wait_for_event("cut_started", timeout=PLANNED_ANSWER_TIMEOUT_S, after=after)
            client.wait_for(lambda c: c.task()["state"] not in ("done", "idle"), timeout=10)
            time.sleep(0.3)
            plots.update(now + 2.0)
            xc, completion, _ = plots.completion_plot.sent
            assert len(xc) > 0 and xc[0] < 0.5 and xc[-1] < first_duration / 2 and completion[-1] < 5.0
            assert len(plots.deviation_plot.sent[0]) == 0  # approaching: nothing cut yet
        finally:
            client.stop()
            plots.close()
            watching.close()


# --------------------------------------------------------------------------------------------
# Camera frustums
# --------------------------------------------------------------------------------------------


def mujoco_cameras(sim, qpos) -> mujoco.MjData:
    model = sim.scene.model
    data = mujoco.MjData(model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    return data


@pytest.mark.process
@pytest.mark.realtime
def test_frustums_sit_at_each_camera_pose_and_look_where_mujoco_looks(rig, scene):
    skip_unless(bool(rig.info["cameras"]), "camera rendering unavailable on this machine")
    client, sim = rig.client, rig.sim
    frustums = CameraFrustums(rig.server, client, scene)
    try:
        assert not any(c.handle.visible for c in frustums.cameras.values())  # no pose known yet
        state = move_and_settle(client, [-1.2, 0.3, -0.5, 0.6, 0.7, -0.8], tol_rad=1e-5)  # 0.05 mm at the tip
        for name in FIXED_CAMERA_NAMES:  # the inspector's camera sends nothing while its tool is stowed
            client.wait_for(
                lambda c, name=name: (f := c.latest_frame(name)) is not None and f.meta["stamp"] > state["stamp"],
                timeout=10,
            )
        frustums.update()
        data = mujoco_cameras(sim, sim.sim.data.qpos.copy())  # at rest: the pose those frames were rendered in
        tip = data.site_xpos[scene.tool_site]
        assert not frustums.cameras["inspector"].handle.visible  # no frame, no pose: not drawn
        for name in FIXED_CAMERA_NAMES:
            camera = frustums.cameras[name]
            cam = scene.camera_ids[name]
            handle = camera.handle
            R_mj = data.cam_xmat[cam].reshape(3, 3)
            R = rotation(handle.wxyz)
            assert handle.visible
            np.testing.assert_allclose(handle.position, data.cam_xpos[cam], atol=1e-4)
            np.testing.assert_allclose(R[:, 2], -R_mj[:, 2], atol=1e-4)  # looks where MuJoCo's camera looks
            np.testing.assert_allclose(R[:, 1], -R_mj[:, 1], atol=1e-4)  # image up is MuJoCo's up
            assert handle.fov == pytest.approx(math.radians(scene.model.cam_fovy[cam]))
            assert handle.aspect == pytest.approx(CAMERA["camera_width"] / CAMERA["camera_height"])
            frame = client.latest_frame(name)
            decoded = cv2.cvtColor(
                cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
            )
            assert handle.image.shape == decoded.shape  # 64x48 is smaller than a thumbnail: kept
            assert np.abs(handle.image.astype(int) - decoded.astype(int)).mean() < 8
        # The tool camera's frustum holds the blade tip: in front of it and within its field of view.
        tool = frustums.cameras["tool"].handle
        p_cam = rotation(tool.wxyz).T @ (tip - np.asarray(tool.position))  # OpenCV camera frame
        assert p_cam[2] > 0
        assert abs(p_cam[1] / p_cam[2]) < math.tan(tool.fov / 2)
        assert abs(p_cam[0] / p_cam[2]) < math.tan(tool.fov / 2) * tool.aspect
    finally:
        frustums.close()


@pytest.mark.process
@pytest.mark.realtime
def test_frustum_thumbnails_are_rate_limited_and_stop_while_hidden(rig, scene):
    skip_unless(bool(rig.info["cameras"]), "camera rendering unavailable on this machine")
    client, server = rig.client, rig.server
    frustums = CameraFrustums(server, client, scene)
    names = {c.handle.name for c in frustums.cameras.values()}
    try:
        q = np.asarray(client.state()["position"])
        q[0] = -1.5
        move_and_settle(client, q, tol_rad=1e-3)
        goal = q.copy()
        goal[0] = 1.5  # joint1 turns 3 rad at 0.2 rad/s: the pictures change for 15 s (sim), 3.7 s here
        client.move_joints(goal)
        client.wait_for(lambda c: np.abs(np.asarray(c.state()["velocity"])).max() > 0.1, timeout=10)
        with queued_messages(server) as messages:
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.6:
                frustums.update()
                time.sleep(0.05)
        shown_s = time.monotonic() - t0
        updates = scene_updates(messages, names)
        images = [m for m in updates if "_image_data" in getattr(m, "updates", {})]
        poses = [m for m in updates if type(m).__name__ == "SetOrientationMessage"]
        for name in FIXED_CAMERA_NAMES:
            sent = frustums.thumbnails_sent(name)
            assert 2 <= sent <= shown_s * 2.0 + 1, sent  # at most 2 Hz, and while frames change
        assert len(images) == sum(frustums.thumbnails_sent(n) for n in frustums.cameras)
        assert len(poses) >= 2 * len(FIXED_CAMERA_NAMES)  # the poses follow the frames (at up to their rate)
        # Hidden: nothing decoded, nothing sent, while the arm still moves.
        frustums.set_visible(False)
        sent_before = {n: frustums.thumbnails_sent(n) for n in frustums.cameras}
        with queued_messages(server) as messages:
            for _ in range(12):
                frustums.update()
                time.sleep(0.05)
        assert scene_updates(messages, names) == []
        assert {n: frustums.thumbnails_sent(n) for n in frustums.cameras} == sent_before
        assert np.abs(np.asarray(client.state()["velocity"])).max() > 0.01  # it did move meanwhile
        frustums.set_visible(True)  # shown again: at the latest pose at once
        assert all(frustums.cameras[n].handle.visible for n in FIXED_CAMERA_NAMES)
        latest = client.latest_frame("tool").meta
        assert latest["seq"] - frustums.cameras["tool"].seq <= 2
    finally:
        client.stop()
        frustums.close()


# --------------------------------------------------------------------------------------------
# Workspace
# --------------------------------------------------------------------------------------------


@pytest.mark.process
@pytest.mark.realtime
def test_the_workspace_cloud_is_sampled_off_thread_on_first_show_and_is_reachable(rig, scene):
    cloud = WorkspaceCloud(rig.server, scene)
    try:
        assert cloud.handle is None and not cloud.ready  # nothing sampled before it is shown
        cloud.set_visible(True)
        assert not cloud.ready  # returned at once: the sampling runs in its thread
        assert cloud.wait_ready(60), cloud.error
        handle, points = cloud.handle, cloud.points_world_m
        assert handle.visible and points.shape == (cloud.n_points, 3)
        drawn = np.asarray(handle.points, dtype=float) + np.asarray(handle.position)
        assert np.abs(drawn - points).max() < 5e-3  # float16 about the centre: within a few mm
        world_T_base = ArmPoser(scene).world_T_base
        assert np.linalg.norm(points - world_T_base[:3, 3], axis=1).max() <= MAX_REACH_M
        # Every point is reachable: IK finds joint angles within the limits, and MuJoCo's tool site is there.
        data = mujoco.MjData(scene.model)
        rng = np.random.default_rng(2)
        for p in points[rng.choice(len(points), 6, replace=False)]:
            target = np.eye(4)
            target[:3, 3] = p
            q = inverse_kinematics(np.linalg.inv(world_T_base) @ target, position_only=True, pos_tol_m=1e-7)
            assert np.all(q >= scene.joint_lower_rad) and np.all(q <= scene.joint_upper_rad)
            scene.set_joint_positions(data, q)
            mujoco.mj_kinematics(scene.model, data)
            np.testing.assert_allclose(data.site_xpos[scene.tool_site], p, atol=1e-6)
        near = np.all(np.asarray(handle.colors) == (60, 230, 110), axis=1)
        assert 0 < near.sum() < len(points) / 10  # some points reach the blanket's face
        # Toggles: hide and show the same node, sampled once.
        cloud.set_visible(False)
        assert not handle.visible
        cloud.set_visible(True)
        assert cloud.handle is handle and handle.visible
    finally:
        cloud.close()
