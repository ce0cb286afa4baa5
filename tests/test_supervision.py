"""Supervision: a dead thread the arm needs ends the server (loudly, non-zero); dead cameras do not.

The faults are injected by making one real component raise (the physics step, the renderer), in a
real sim server on loopback Zenoh; everything else is the production code path.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from era_common.link_settings import LinkSettings
from sim_server.arm import ArmSimulation
from sim_server.cameras import CameraRig
from tests.helpers import client_for, free_port, running_server, skip_unless

pytestmark = [pytest.mark.realtime]


class InjectedFaultError(RuntimeError):
    pass


@pytest.mark.process
def test_a_dead_physics_thread_is_reported_and_makes_era_sim_exit_non_zero(tmp_path):
    """era-sim whose physics step raises once the test says so (a file appears, after the client
    hears telemetry): a server_failed event, a log line, exit code 1."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    trigger = tmp_path / "fail-now"
    script = textwrap.dedent(
        f"""
        import os, sys
        from sim_server import cli
        from sim_server.arm import ArmSimulation

        step = ArmSimulation.step

        def failing_step(self, *args, **kwargs):
            if os.path.exists({str(trigger)!r}):
                raise RuntimeError("injected fault in the physics step")
            return step(self, *args, **kwargs)

        ArmSimulation.step = failing_step
        sys.exit(cli.main(["--listen", "{endpoint}", "--no-cameras", "--up-delay", "0", "--down-delay", "0"]))
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        with client_for(endpoint) as client:
            client.wait_for(lambda c: c.state() is not None, timeout=30)
            trigger.touch()  # only now: the client is subscribed, so the one-shot event reaches it
            failed = client.wait_for_event("server_failed", timeout=30)
        out, _ = proc.communicate(timeout=20)
    finally:
        proc.kill()
    assert failed["level"] == "error" and "the physics thread ended" in failed["message"], failed
    assert "injected fault in the physics step" in failed["message"]
    assert proc.returncode == 1, out
    assert "CRITICAL" in out and "injected fault" in out, out


def test_a_dead_publisher_thread_stops_the_server(monkeypatch):
    fatal = threading.Event()
    with running_server(LinkSettings(0.0, 0.0), cameras=False) as (server, ep), client_for(ep) as client:
        server.on_fatal = fatal.set
        client.wait_for(lambda c: c.state() is not None, timeout=20)

        def broken_wait(_timeout_s):
            raise InjectedFaultError("injected fault in the downlink queue")

        monkeypatch.setattr(server.link.downlink, "wait_due", broken_wait)
        assert fatal.wait(10), "on_fatal was not called"
        assert "the downlink thread ended" in server.fatal_error and "InjectedFaultError" in server.fatal_error


def failing_renderer(*args) -> None:
    """The real renderer process (``era_common.render_process.serve``), whose renders raise once the arm
    has moved 0.1 rad from where the first render saw it (the test's move: after its client listens,
    whatever renders a loaded machine makes before it).

    Runs in the spawned renderer process (``CameraRig.renderer_main``), so it is imported there by name.
    """
    from era_common import render_process

    render, first = render_process.Renderer.render, []

    def failing_render(self, request):
        if not first:
            first.append(request.qpos)
        if float(max(abs(a - b) for a, b in zip(request.qpos, first[0], strict=True))) > 0.1:
            raise InjectedFaultError("injected fault in the renderer")
        return render(self, request)

    render_process.Renderer.render = failing_render
    render_process.serve(*args)


@pytest.mark.process
def test_a_renderer_that_dies_turns_the_cameras_off_and_the_sim_runs_on(monkeypatch):
    monkeypatch.setattr(CameraRig, "renderer_main", staticmethod(failing_renderer))
    config = {"camera_width": 64, "camera_height": 48, "camera_fps": 10}
    with running_server(LinkSettings(0.0, 0.0), **config) as (server, ep), client_for(ep) as client:
        # (the rig is kept only when it started, i.e. when this machine renders at all)
        skip_unless(server.camera_rig is not None, "camera rendering unavailable on this machine")
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        # Moving the arm makes new renders, which fail once it is 0.1 rad on: the client listens by then.
        client.move_joints([0, 0, 0, 0, 0, 0.3])
        event = client.wait_for_event("camera_unavailable", timeout=30)
        assert "injected fault in the renderer" in event["message"]
        assert client.info()["cameras"] == []
        # The arm still moves and reports.
        seq = client.move_joints([0.1, 0, 0, 0, 0, 0])
        assert client.wait_for_event(("accepted", "rejected"), ref_seq=seq)["code"] == "accepted"
        client.wait_for(lambda c: abs(c.state()["position"][0] - 0.1) < 1e-3, timeout=20)
        assert server.fatal_error is None
        stamp = client.state()["stamp"]
        client.wait_for(lambda c: c.state()["stamp"] > stamp, timeout=10)
        assert np.isfinite(client.state()["position"]).all()


def test_an_unexpected_error_while_executing_a_telecommand_rejects_it_and_the_arm_runs_on(monkeypatch):
    """A bug behind a valid command: that command is rejected (internal error), the loop keeps its rate."""
    with running_server(LinkSettings(0.0, 0.0), cameras=False) as (server, ep), client_for(ep) as client:
        client.wait_for(lambda c: c.state() is not None, timeout=20)

        def broken_set_goal(self, q):
            raise InjectedFaultError("injected fault in set_goal")

        monkeypatch.setattr(ArmSimulation, "set_goal", broken_set_goal)
        seq = client.move_joints([0.2, 0, 0, 0, 0, 0])
        answer = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=10)
        assert answer["code"] == "rejected" and "internal error (InjectedFaultError)" in answer["message"], answer
        monkeypatch.undo()
        seq = client.move_joints([0.2, 0, 0, 0, 0, 0])
        assert client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=10)["code"] == "accepted"
        assert server.fatal_error is None
