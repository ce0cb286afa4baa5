"""The autonomous cut end to end: a real sim server on Zenoh (loopback) behind the latency link,
driven by ``TeleopClient`` (and by ``examples/03_autonomous_cut.py`` as a subprocess)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

from era_common.cut import STANDOFF_M
from era_common.link_settings import LinkSettings
from era_common.model import Blanket
from sim_server.cameras import CameraRig
from tests.helpers import PLANNED_ANSWER_TIMEOUT_S, client_for, reset_and_wait, running_server, skip_unless

pytestmark = [pytest.mark.process, pytest.mark.realtime, pytest.mark.beside_clock]

REPO = Path(__file__).resolve().parent.parent
UP, DOWN = 0.2, 0.2
DEBUG_DIR = os.environ.get("ERA_TEST_IMAGE_DIR")  # set to keep the camera test's images
CAMERA = {"camera_width": 320, "camera_height": 240, "camera_fps": 10}
#: The module's sim runs 3x real time: a cut from home (about 22 s of sim time, 19 of them the fixed
#: approach, descent, plunge and retract) takes a third of the wall time. The physics is the same
#: step for step; only the link's delays (wall time) are shorter in sim time. The example's test keeps
#: real time: its timings are what it checks.
SPEED = 3.0


def test_example_cut_runs_through_the_default_link():
    """``examples/03_autonomous_cut.py`` as users run it, against the default 2.5 s + 2.5 s link."""
    with running_server(LinkSettings(), cameras=False) as (server, endpoint):
        assert server.link.settings.up_delay_s == 2.5 and server.link.settings.down_delay_s == 2.5
        t0 = time.monotonic()
        proc = subprocess.run(
            [sys.executable, str(REPO / "examples" / "03_autonomous_cut.py"), "--connect", endpoint],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=240,
        )
        took_s = time.monotonic() - t0
        assert server.task is not None and server.task.state == "done"
    output = proc.stdout + proc.stderr
    assert proc.returncode == 0, output
    match = re.search(r"completion ([0-9.]+) %", proc.stdout)
    assert match, output
    assert float(match.group(1)) >= 99.0, output
    assert "accepted after" in proc.stdout
    answer_s = float(re.search(r"accepted after ([0-9.]+) s", proc.stdout).group(1))
    assert answer_s >= 5.0 - 0.05  # the answer needs the whole round trip
    assert took_s >= server.task.plan.duration_s + 5.0 - 0.5


@pytest.fixture(scope="module")
def link_session():
    """A server behind a 0.2 s + 0.2 s link with small cameras, at ``SPEED`` x real time, and a client."""
    with (
        running_server(LinkSettings(UP, DOWN), speed=SPEED, **CAMERA) as (server, endpoint),
        client_for(endpoint) as client,
    ):
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        info = client.info()
        yield server, client, Blanket.from_json(info["blanket"]), info


def run_cut(client, start, end, speed=0.1, timeout=120.0, on_update=None) -> dict:
    """Start a cut, wait for its acceptance, then for its end; return the final task sample."""
    after = client.event_count
    seq = client.start_cut(start, end, speed)
    answer = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=PLANNED_ANSWER_TIMEOUT_S, after=after)
    assert answer["code"] == "accepted", answer
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        task = client.task()
        if on_update is not None:
            on_update(task)
        if task["stamp"] >= answer["stamp"] and task["state"] in ("done", "aborted", "failed"):
            return task
        time.sleep(0.02)
    raise AssertionError(f"cut not finished within {timeout} s: {client.task()}")


def wait_settled(client, timeout=10.0) -> dict:
    """Wait until the arm has been at rest for a moment; return the joint state."""
    client.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-3, timeout=timeout)
    time.sleep(0.3)
    return client.state()


def test_abort_mid_cut_retracts_clear_of_the_satellite_and_a_new_cut_completes(link_session):
    _server, client, b, _info = link_session
    reset_and_wait(client)
    after = client.event_count
    start, end = b.from_plane([-0.35, -0.15, 0.0]), b.from_plane([0.35, 0.15, 0.0])
    aborted = []

    def abort_halfway(task):
        if not aborted and task["state"] == "cutting" and task["cut_length_m"] > 0.3:
            aborted.append(client.abort_cut())

    task = run_cut(client, start, end, on_update=abort_halfway)
    assert aborted and task["state"] == "aborted", task
    assert 0.3 < task["cut_length_m"] < 0.75  # aborted mid-line (0.76 m), after the link's round trip
    client.wait_for_event("accepted", ref_seq=aborted[0], timeout=5)
    client.wait_for_event("cut_aborted", timeout=5, after=after)
    state = wait_settled(client)
    tip = np.array(state["tool"]["position"])
    assert b.to_plane(tip)[2] == pytest.approx(STANDOFF_M, abs=2e-3)  # back at the stand-off height
    # A new cut from where the arm holds starts and completes.
    task = run_cut(client, b.from_plane([-0.3, 0.2, 0.0]), b.from_plane([0.2, 0.2, 0.0]))
    assert task["state"] == "done" and task["completion"] >= 0.99, task
    assert task["deviation_max_m"] <= 2e-3
    # The task sample and the event are separate keys: the event may land after the sample that says done.
    client.wait_for_event("cut_done", timeout=10, after=after)
    codes = [e["code"] for e in events_since(client, after)]
    assert "safety_stop" not in codes and "cut_failed" not in codes
    assert codes.count("cut_started") == 2 and codes.count("cut_done") == 1
    client.wait_for(lambda c: len(c.blanket()["cuts"]) == 2, timeout=10)


def events_since(client, count: int) -> list[dict]:
    """The events that arrived after ``client.event_count`` was ``count``."""
    return client.events(last=client.event_count - count) if client.event_count > count else []


@pytest.mark.parametrize(
    ("check", "uv_start", "uv_end"),
    [
        ("start_off_blanket", (-0.6, 0.0, 0.0), (0.2, 0.0, 0.0)),  # leaves the blanket's outline
        ("end_off_blanket", (-0.2, 0.0, 0.0), (0.3, 0.35, 0.0)),
        ("start_off_blanket", (-0.2, 0.0, 0.05), (0.2, 0.0, 0.0)),  # 5 cm above the blanket
        ("end_off_blanket", (-0.2, 0.0, 0.0), (0.2, 0.1, 0.02)),
        ("unreachable", (-0.49, -0.29, 0.0), (0.49, -0.29, 0.0)),  # the whole bottom edge: joint limits
    ],
)
def test_infeasible_cuts_are_rejected_naming_the_check_and_nothing_moves(link_session, check, uv_start, uv_end):
    _server, client, b, _info = link_session
    reset_and_wait(client)
    before = wait_settled(client)
    after = client.event_count
    seq = client.start_cut(b.from_plane(uv_start), b.from_plane(uv_end), 0.1)
    answer = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=PLANNED_ANSWER_TIMEOUT_S, after=after)
    assert answer["code"] == "rejected" and answer["level"] == "error"
    assert f"cut infeasible, {check}: " in answer["message"], answer["message"]
    t_answer = answer["stamp"]
    client.wait_for(lambda c: c.state()["stamp"] > t_answer + 0.5, timeout=5)
    state = client.state()
    np.testing.assert_array_equal(state["target"], before["target"])  # joint targets unchanged
    np.testing.assert_allclose(state["position"], before["position"], atol=1e-4)
    assert client.task()["state"] == "idle"
    assert not [e for e in events_since(client, after) if e["code"] == "cut_started"]


def test_reset_restores_an_uncut_blanket(link_session):
    _server, client, b, _info = link_session
    reset_and_wait(client)
    task = run_cut(client, b.from_plane([-0.1, 0.0, 0.0]), b.from_plane([0.15, 0.05, 0.0]))
    assert task["state"] == "done"
    client.wait_for(lambda c: len(c.blanket()["cuts"]) == 1, timeout=5)
    reset_and_wait(client)
    assert client.blanket()["cuts"] == []
    assert client.task()["state"] == "idle"
    np.testing.assert_allclose(wait_settled(client)["position"], np.zeros(6), atol=1e-3)


def _project(cam_pos, cam_mat, fovy_deg, width, height, points) -> np.ndarray:
    """Pixel coordinates (u right, v down) of world points in a MuJoCo camera (looks along -z, y up)."""
    pc = (np.asarray(points) - cam_pos) @ cam_mat  # camera-frame coordinates
    f = 0.5 * height / np.tan(np.radians(fovy_deg) / 2)
    depth = -pc[:, 2]
    return np.column_stack([width / 2 + f * pc[:, 0] / depth, height / 2 - f * pc[:, 1] / depth])


def _render_uncut(server, qpos) -> np.ndarray:
    """The ``tool`` camera at ``qpos`` through the same camera code, without any cut drawn (grey image)."""
    frames = []
    got = threading.Event()

    def on_frame(frame):
        if frame.camera == "tool":
            frames.append(frame)
            got.set()

    rig = CameraRig(server.scene, on_frame, fps=10, width=CAMERA["camera_width"], height=CAMERA["camera_height"])
    assert rig.start(), rig.error
    try:
        rig.submit_state(qpos, time.time(), 0.0)
        assert got.wait(10)
    finally:
        rig.stop()
    return cv2.imdecode(np.frombuffer(frames[0].jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)


def test_the_cut_is_drawn_in_the_tool_camera(link_session):
    server, client, b, info = link_session
    skip_unless(bool(info["cameras"]), "camera rendering unavailable on this machine")
    reset_and_wait(client)
    start, end = b.from_plane([-0.25, 0.05, 0.0]), b.from_plane([0.1, -0.05, 0.0])
    assert run_cut(client, start, end)["state"] == "done"
    state = wait_settled(client)
    # The arm holds at the stand-off above the end: a frame rendered after that shows the cut.
    client.wait_for(
        lambda c: c.latest_frame("tool") is not None and c.latest_frame("tool").meta["stamp"] > state["stamp"],
        timeout=5,
    )
    after = cv2.imdecode(np.frombuffer(client.latest_frame("tool").jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
    qpos = server.sim.data.qpos.copy()  # at rest: the pose of that frame
    before = _render_uncut(server, qpos)  # the same pose, the blanket uncut
    # Where the cut lies in the image.
    data = mujoco.MjData(server.scene.model)
    data.qpos[:] = qpos
    mujoco.mj_kinematics(server.scene.model, data)
    mujoco.mj_camlight(server.scene.model, data)
    cam = server.scene.camera_ids["tool"]
    fovy = float(server.scene.model.cam_fovy[cam])
    polyline = np.array(client.blanket()["cuts"][0])
    pixels = _project(
        data.cam_xpos[cam], data.cam_xmat[cam].reshape(3, 3), fovy, after.shape[1], after.shape[0], polyline
    )
    band = np.zeros_like(after, dtype=np.uint8)
    cv2.polylines(band, [np.round(pixels).astype(np.int32)], False, 255, thickness=9)
    in_band = band > 0
    assert in_band.sum() > 200, "the cut is not in the tool camera's view"
    changed = np.abs(after.astype(int) - before.astype(int)) > 40
    if DEBUG_DIR:
        for name, img in (("after", after), ("before", before), ("band", band), ("changed", changed * 255)):
            cv2.imwrite(f"{DEBUG_DIR}/tool_{name}.png", img.astype(np.uint8))
    # The cut darkens the image along its projection, and (almost) nowhere else.
    assert changed[in_band].mean() > 0.15, changed[in_band].mean()
    assert changed.sum() > 100
    assert changed[in_band].sum() >= 0.9 * changed.sum(), (changed[in_band].sum(), changed.sum())
    assert np.mean(after[changed]) < np.mean(before[changed]) - 40  # darker where it changed
