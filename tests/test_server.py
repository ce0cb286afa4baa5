"""The sim server on real Zenoh (loopback) with the real MuJoCo model, driven by TeleopClient."""

from __future__ import annotations

import ctypes.util
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import cv2
import numpy as np
import pytest

from era_common import gl
from era_common.link_settings import LinkSettings
from era_common.render_settings import RenderSettings
from era_common.wire import RenderInfo
from tests.helpers import (
    client_for,
    free_port,
    renderer_children,
    running_server,
    skip_unless,
    start_sim_process,
)

pytestmark = [pytest.mark.realtime]

UP, DOWN = 0.3, 0.3


@pytest.fixture(scope="module")
def delayed():
    """A server with 0.3 s up + 0.3 s down, cameras at 320x240 and 15 fps, and a client."""
    config = {"camera_width": 320, "camera_height": 240, "camera_fps": 15}
    with running_server(LinkSettings(UP, DOWN), **config) as (server, ep), client_for(ep) as client:
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        client.info()
        yield server, client


@pytest.mark.process
def test_info_describes_joints_cameras_blanket_link_and_rendering(delayed):
    _server, client = delayed
    info = client.info()
    assert [j["name"] for j in info["joints"]] == [f"joint{i}" for i in range(1, 7)]
    assert info["joints"][0]["lower"] == pytest.approx(-np.pi / 2)
    assert len(info["dh"]) == 6 and info["dh"][5]["a"] == pytest.approx(-0.837)
    assert {c["name"]: c["tool"] for c in info["cameras"]} == {"tool": None, "base": None, "inspector": "inspector"}
    assert info["cameras"][0]["width"] == 320
    assert info["blanket"]["size"] == pytest.approx([1.0, 0.6])
    assert info["link"] == {"up_delay_s": UP, "down_delay_s": DOWN, "jitter_s": 0.0, "loss": 0.0}
    assert info["state_rate"] == 50
    # How the cameras render: the GL the renderer process found, the settings, what auto resolved to there.
    render = client.sim_info().render
    assert render == RenderInfo.from_json(info["render"]) and render.gl_renderer.strip()
    assert (render.antialias, render.jpeg_quality) == ("auto", 80)
    assert render.offsamples == RenderSettings().offsamples(render.gl_renderer)
    if gl.is_software_gl(render.gl_renderer):  # this machine's llvmpipe: no 4x multisampling
        assert render.offsamples == 0


@pytest.mark.process
def test_joint_target_effect_never_appears_before_the_round_trip(delayed):
    _server, client = delayed
    q_goal = [0.2, 0.1, -0.1, 0.1, 0.0, 0.1]
    q_before = np.array(client.state()["position"])
    sent_s = time.time()
    seq = client.move_joints(q_goal)
    first_change_s = None
    ages = []
    deadline = sent_s + 30
    while time.time() < deadline:
        state = client.state()
        ages.append(time.time() - state["stamp"])
        if first_change_s is None and np.abs(np.array(state["target"]) - q_goal).max() < 1e-9:
            first_change_s = time.time()
        if np.abs(np.array(state["position"]) - q_goal).max() < 1e-3:
            break
        time.sleep(0.005)
    assert first_change_s is not None, "the target never showed up in telemetry"
    assert first_change_s - sent_s >= UP + DOWN - 0.005
    assert first_change_s - sent_s < UP + DOWN + 1.0  # the round trip, plus a loaded machine's scheduling
    np.testing.assert_allclose(client.state()["position"], q_goal, atol=1e-3)
    assert not np.allclose(q_before, q_goal)
    event = client.wait_for_event("accepted", ref_seq=seq, timeout=5)
    assert event["ref"]["key"] == "era/tc/joints"


@pytest.mark.process
def test_telemetry_age_matches_the_down_delay(delayed):
    _server, client = delayed
    # age at arrival = down delay (+ physics pacing and Zenoh on loopback: a few ms)
    arrival_ages = []
    done = []

    def listener(kind, body):
        if kind == "joint_states":
            arrival_ages.append(time.time() - body["stamp"])
            done.append(1)

    client.add_listener(listener)
    client.wait_for(lambda c: len(done) >= 100, timeout=10)
    client.remove_listener(listener)
    # Never early (the queue holds each message its full delay); late only by scheduling, which a
    # loaded 2-core machine stretches: the bounds above are loose, the one below is not.
    assert min(arrival_ages) >= DOWN - 0.002
    assert float(np.median(arrival_ages)) < DOWN + 0.03
    assert float(np.percentile(arrival_ages, 95)) < DOWN + 0.15


@pytest.mark.process
def test_both_cameras_deliver_decodable_jpegs_of_the_advertised_size_at_the_rate(delayed):
    _server, client = delayed
    client.wait_for(lambda c: c.latest_frame("tool") and c.latest_frame("base"), timeout=20)
    time.sleep(2.5)
    for name in ("tool", "base"):
        frame = client.latest_frame(name)
        image = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert image.shape == (240, 320, 3)
        assert frame.meta["width"] == 320 and frame.meta["height"] == 240
        assert image.std() > 5  # not a blank image
        # 15 fps; a loaded machine starves the renderer (nice +5) first, so only the floor is loose.
        assert 0.6 * 15 < client.rate_hz(f"camera/{name}") < 1.2 * 15
        assert DOWN - 0.002 <= frame.age_s < DOWN + 0.4


@pytest.mark.process
def test_link_changes_at_run_time(delayed):
    _server, client = delayed
    client.set_link(down_delay_s=0.05)
    client.wait_for(lambda c: c.link()["down_delay_s"] == 0.05, timeout=5)
    # What was already in flight keeps its old delay: listen from a state sent a full old delay later.
    changed_s = time.time()
    client.wait_for(lambda c: c.state()["stamp"] > changed_s + DOWN, timeout=10)
    ages = []

    def listener(kind, body):
        if kind == "joint_states":
            ages.append(time.time() - body["stamp"])

    client.add_listener(listener)
    client.wait_for(lambda c: len(ages) >= 50, timeout=10)
    client.remove_listener(listener)
    assert float(np.median(ages[-50:])) == pytest.approx(0.05, abs=0.01)
    client.set_link(down_delay_s=DOWN)
    client.wait_for(lambda c: c.link()["down_delay_s"] == DOWN, timeout=5)


@pytest.mark.process
def test_bad_telecommands_are_each_rejected_and_the_sim_keeps_real_time(delayed):
    _server, client = delayed
    bad = [
        ("joints", b"not json"),
        ("joints", b'{"seq": 9001, "position": [0, 0, 0]}'),
        ("joints", b'{"seq": 9002, "position": [NaN, 0, 0, 0, 0, 0]}'),
        ("joints", b'{"seq": 9003, "position": [3, 0, 0, 0, 0, 0]}'),
        ("joints", b'{"seq": 9004, "position": "up"}'),
        ("cut", b'{"seq": 9005, "action": "dance"}'),
        ("dance", b'{"seq": 9006}'),
        ("joints", b"x" * 1_000_000),
        ("cut", b'{"seq": 9007, "action": "start", "start": [0, 0, 9], "end": [0, 1, 9]}'),
    ]
    state_before = client.state()
    count_before = client.event_count
    for name, payload in bad:
        client.send_raw(name, payload)
    client.wait_for(lambda c: c.event_count - count_before >= len(bad), timeout=10)
    # A fence: one more bad telecommand. The uplink keeps the order, so once its answer is in, every
    # answer to the ones before it is too (a second answer to any of them would be among them).
    client.send_raw("joints", b'{"seq": 9010, "position": "fence"}')
    assert client.wait_for_event(ref_seq=9010, timeout=10)["code"] == "rejected"
    events = client.events()[-(client.event_count - count_before) :]
    events = [e for e in events if (e.get("ref") or {}).get("seq") != 9010]
    rejected = [e for e in events if e["code"] == "rejected"]
    assert len(rejected) == len(bad), [e["message"] for e in events]
    assert all(e["level"] == "error" and e["message"] for e in rejected)
    assert {e["ref"]["seq"] for e in rejected} >= {9001, 9002, 9003, 9004, 9005, 9006, 9007}
    # nothing moved: the target is unchanged, and sim time kept pace with wall time (over 2 s, so a
    # scheduling hiccup of a few tens of ms at either end weighs little)
    client.wait_for(lambda c: c.state()["stamp"] > state_before["stamp"] + 2.0, timeout=10)
    state_after = client.state()
    assert state_after["target"] == state_before["target"]
    sim_rate = (state_after["sim_time"] - state_before["sim_time"]) / (state_after["stamp"] - state_before["stamp"])
    assert sim_rate == pytest.approx(1.0, abs=0.05)


@pytest.mark.process
def test_stop_holds_the_arm(delayed):
    _server, client = delayed
    client.move_joints([-0.4, 0.2, 0.2, 0.2, 0.0, 0.0])
    client.wait_for(lambda c: np.abs(c.state()["velocity"]).max() > 0.02, timeout=10)
    seq = client.stop()
    client.wait_for_event("accepted", ref_seq=seq, timeout=5)
    # It brakes within the acceleration limits (0.3 rad/s^2 or more: < 0.5 s) and then holds.
    client.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-4, timeout=10)
    held_state = client.state()
    held = np.array(held_state["position"])
    client.wait_for(lambda c: c.state()["stamp"] > held_state["stamp"] + 1.0, timeout=10)  # a second of holding
    np.testing.assert_allclose(client.state()["position"], held, atol=1e-4)
    np.testing.assert_allclose(client.state()["target"], held, atol=1e-3)


def test_reset_returns_home():
    with running_server(LinkSettings(0.0, 0.0), cameras=False) as (_server, ep), client_for(ep) as client:
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        client.move_joints([0.3, 0, 0, 0, 0, 0])
        client.wait_for(lambda c: c.state()["position"][0] > 0.05, timeout=10)
        client.reset()
        client.wait_for(lambda c: abs(c.state()["position"][0]) < 1e-9 and c.state()["target"][0] == 0, timeout=10)


def test_order_is_preserved_and_loss_drops_about_the_asked_fraction():
    with (
        running_server(LinkSettings(0.05, 0.05, jitter_s=0.05), cameras=False, state_rate_hz=200) as (_server, ep),
        client_for(ep) as client,
    ):
        seqs = []
        client.add_listener(lambda kind, body: seqs.append(body["seq"]) if kind == "joint_states" else None)
        client.wait_for(lambda c: len(seqs) >= 400, timeout=20)
        assert seqs == sorted(seqs)
        client.set_link(loss=0.25)
        client.wait_for(lambda c: c.link()["loss"] == 0.25, timeout=5)
        changed_s = time.time()
        client.wait_for(lambda c: c.state()["stamp"] > changed_s, timeout=10)  # count from states sent after it
        start = len(seqs)
        client.wait_for(lambda c: len(seqs) - start >= 400, timeout=20)
        window = seqs[start:]
        received = len(window)
        sent = window[-1] - window[0] + 1
        assert 1 - received / sent == pytest.approx(0.25, abs=0.06)
        assert window == sorted(window)


@pytest.mark.process
def test_sigterm_shuts_down_within_two_seconds():
    port = free_port()
    proc = start_sim_process(f"tcp/127.0.0.1:{port}", "--camera-size", "160x120")
    try:
        with client_for(f"tcp/127.0.0.1:{port}") as client:
            client.wait_for(lambda c: c.state() is not None, timeout=30)
            client.wait_for(lambda c: c.latest_frame("tool") is not None, timeout=30)
        t0 = time.monotonic()
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=5)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
    output = proc.stdout.read()
    assert proc.returncode == 0, output
    assert elapsed < 2.0, f"shutdown took {elapsed:.2f} s"  # median 0.12 s of 5 on a quiet machine
    assert "shutting down" in output


@pytest.mark.process
def test_server_without_gl_runs_with_cameras_off():
    port = free_port()
    proc = start_sim_process(f"tcp/127.0.0.1:{port}", env={"MUJOCO_GL": "disable"})
    try:
        with client_for(f"tcp/127.0.0.1:{port}") as client:
            client.wait_for(lambda c: c.state() is not None, timeout=30)
            assert client.info()["cameras"] == []
            assert renderer_children(proc.pid) == []  # none started where MUJOCO_GL turns rendering off
            seq = client.move_joints([0.1, 0, 0, 0, 0, 0])
            client.wait_for_event("accepted", ref_seq=seq, timeout=10)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=5)
    output = proc.stdout.read()
    assert "cameras unavailable, running without them: MUJOCO_GL=disable turns MuJoCo's rendering off" in output
    assert json.dumps("camera_unavailable").strip('"') in output


IMPORT_SCRIPT = textwrap.dedent(
    """
    import os
    import cv2, mujoco, numpy, zenoh  # (OpenCV's import sets LD_LIBRARY_PATH: not ours)
    before = dict(os.environ)
    import sim_server, sim_server.cli, sim_server.server, sim_server.cameras
    print(sorted(set(os.environ.items()) ^ set(before.items())))
    """
)


def test_importing_the_space_segment_sets_no_environment_variable():
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    out = subprocess.run([sys.executable, "-c", IMPORT_SCRIPT], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"  # MUJOCO_GL among others: era-sim's main chooses it


def test_era_sim_never_told_mujoco_gl_chooses_egl_in_its_main_and_renders(monkeypatch):
    skip_unless(ctypes.util.find_library("EGL") is not None, "no EGL library on this machine")
    monkeypatch.delenv("MUJOCO_GL")  # (the test run chose one: conftest) era-sim is started without it
    port = free_port()
    proc = start_sim_process(f"tcp/127.0.0.1:{port}", "--camera-size", "64x48")
    try:
        with client_for(f"tcp/127.0.0.1:{port}") as client:
            client.wait_for(lambda c: c.latest_frame("tool") is not None, timeout=60)
            assert {c["name"] for c in client.info()["cameras"]} == {"tool", "base", "inspector"}
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=5)
    assert proc.returncode == 0, proc.stdout.read()


def test_contact_with_a_satellite_is_a_safety_stop_and_the_arm_can_back_off():
    # The straight arm swung down by joint 2 towards -X meets the client satellite's bus at ~72 deg.
    with running_server(LinkSettings(0.0, 0.0), cameras=False, speed=4.0) as (server, ep), client_for(ep) as client:
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        seq = client.move_joints([0.0, 1.5, 0.0, 0.0, 0.0, 0.0])
        assert client.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "accepted"
        stop = client.wait_for_event("safety_stop", timeout=30)
        assert "client_bus" in stop["message"] and stop["level"] == "error"
        client.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-3, timeout=10)
        q_stopped = client.state()["position"][1]
        assert 1.1 < q_stopped < 1.4  # stopped at the contact, well short of the 1.5 rad target
        assert client.state()["target"][1] < 1.45
        stops = [e for e in client.events() if e["code"] == "safety_stop"]
        assert len(stops) == 1  # one impact, one stop
        # Still touching, the operator pushes on: stopped again. Backing off is allowed.
        count = client.event_count
        seq = client.move_joints([0.0, 1.5, 0.0, 0.0, 0.0, 0.0])
        assert client.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "accepted"
        client.wait_for_event("safety_stop", timeout=10, after=count)
        client.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-3, timeout=10)
        assert client.state()["position"][1] < q_stopped + 0.01
        seq = client.move_joints([0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
        assert client.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "accepted"
        client.wait_for(lambda c: abs(c.state()["position"][1] - 0.5) < 2e-3, timeout=30)
        assert server.scene.forbidden_contacts(server.sim.data) == []


@pytest.mark.process
def test_a_full_camera_queue_drops_the_newest_frames_and_says_so():
    config = {"camera_width": 320, "camera_height": 240, "camera_fps": 15}
    with running_server(LinkSettings(0.0, 0.5), **config) as (server, ep), client_for(ep) as client:
        server.link.camera_downlink.max_bytes = 30_000  # a few frames: 0.5 s of two streams do not fit
        event = client.wait_for_event("link_overflow", timeout=30)
        assert event["level"] == "warning" and "camera downlink full" in event["message"]
        assert server.link.camera_downlink.queued_bytes <= 30_000
        client.wait_for(lambda c: c.latest_frame("tool") is not None, timeout=10)  # frames still arrive
        assert client.state() is not None  # and joint states are untouched


def test_a_wildcard_put_neither_resets_the_sim_nor_changes_the_link():
    """``P/**`` matches the control plane's subscribers too; only a put on the key itself counts."""
    with running_server(LinkSettings(0.0, 0.0), cameras=False) as (_server, ep), client_for(ep) as client:
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        seq = client.move_joints([0.2, 0, 0, 0, 0, 0])
        assert client.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "accepted"
        after = client.event_count
        for key in ("era/**", "era/sim/*"):
            client.session.put(key, b'{"loss": 1}')
        # The wildcard reaches the telecommand subscribers too (each rejects it as malformed), in no
        # fixed order with the link's own rejection: look for that one among them.
        said = "link updates are puts on era/sim/link"
        client.wait_for(
            lambda c: any(e["code"] == "rejected" and said in e["message"] for e in c.events(c.event_count - after)),
            timeout=10,
        )
        # A fence: a telecommand put after the wildcards (rejected: it holds no position, so it moves
        # nothing). Puts reach the sim in the order sent and a reset runs before the uplink's next
        # release, so a reset, had one been asked for, shows in the events before this answer.
        client.send_raw("joints", b'{"seq": 9020, "position": "fence"}')
        fence = client.wait_for_event(ref_seq=9020, timeout=10)
        assert fence["code"] == "rejected"
        # Events go out as they happen, joint states on the next 50 Hz tick: read a state sampled after it.
        client.wait_for(lambda c: c.state()["stamp"] > fence["stamp"], timeout=10)
        assert client.link()["loss"] == 0.0
        assert not [e for e in client.events()[-20:] if e["code"] == "reset"]
        assert client.state()["target"][0] == 0.2
