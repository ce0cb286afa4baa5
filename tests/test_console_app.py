"""ConsoleApp against a real sim server, without a browser: ghost, cut preview, panels."""

from __future__ import annotations

import time
from urllib.error import HTTPError
from urllib.request import urlopen

import numpy as np
import pytest

from console.app import ConsoleApp
from era_common.link_settings import LinkSettings
from tests.helpers import client_for, console_frame, running_server
from tests.helpers import eventually as wait_until  # the one wait (tests/helpers.py), by its old name here

#: Waits on the clock but bounds no time a loaded machine misses and drives no browser: beside the clock group.
pytestmark = [pytest.mark.realtime, pytest.mark.beside_clock]


def test_ghost_follows_targets_set_elsewhere_and_the_cut_preview_checks_lines():
    with (
        running_server(LinkSettings(0.1, 0.1), cameras=False) as (_server, ep),
        client_for(ep) as console_client,
        client_for(ep) as other_operator,
    ):
        app = ConsoleApp(console_client, port=0)
        try:
            wait_until(lambda: console_client.state() is not None, 20, "telemetry")
            assert app.front_door.host == "127.0.0.1" and app.server.get_host() == "127.0.0.1"
            # Another operator moves the arm: the console's ghost and sliders follow the new target.
            goal = np.array([0.3, 0.2, -0.2, 0.1, 0.0, 0.0])
            other_operator.move_joints(goal)
            wait_until(lambda: np.abs(app.scene.ghost_q - goal).max() < 2e-3, 20, "the ghost on the new target")
            np.testing.assert_allclose(app.joints.slider_targets_rad, goal, atol=2e-3)
            wait_until(lambda: "tc/joints accepted" in app.event_log.content, 10, "the event log")

            # The default line across the middle of the blanket is feasible and may be started.
            wait_until(lambda: app.gizmo.result.feasible is not None, 60, "the first feasibility check")
            assert app.gizmo.result.feasible, app.gizmo.result.reason
            wait_until(lambda: not app.operate.start_cut_button.disabled, 5, "Start enabled")
            # A handle moved and Start pressed before the new line is checked: the old line is not cut.
            # (The checker is held on its lock, so the press comes first whatever the machine's speed.)
            sent_before = len(console_client.sent_commands())
            with app.gizmo._lock:
                app.gizmo.set_uv("start", (-0.15, 0.0))
                app.operate.start_cut()
                assert app.gizmo.checked.feasible is None and app.gizmo.result.feasible  # the old line's verdict
                assert app.operate.start_cut_button.disabled and "Checking" in app.operate.cut_status.content
            assert len(console_client.sent_commands()) == sent_before  # nothing sent
            wait_until(lambda: app.gizmo.checked.feasible, 60, "the new line checked")
            wait_until(lambda: not app.operate.start_cut_button.disabled, 5, "Start enabled again")
            app.operate.start_cut()
            (cut,) = console_client.sent_commands()[sent_before:]
            np.testing.assert_allclose(cut.payload["start"], app.gizmo.point("start"))
            console_client.abort_cut()
            app.gizmo.set_uv("start", (-0.2, 0.0))
            # A line along the blanket's bottom edge is out of reach: red, the reason shown, no start.
            app.gizmo.set_uv("start", (-0.45, -0.29))
            app.gizmo.set_uv("end", (0.45, -0.29))
            wait_until(lambda: app.gizmo.result.feasible is False, 60, "the infeasible verdict")
            assert "unreachable" in app.gizmo.result.reason
            wait_until(
                lambda: app.operate.start_cut_button.disabled and "Infeasible" in app.operate.cut_status.content,
                5,
                "Start disabled with the reason shown",
            )
            # Command authority from the console's panel: taken, shown, and other operators are refused.
            app.authority.request(lambda: console_client.claim_authority(force=True))
            assert "You hold command authority" in app.authority_status.content
            seq = other_operator.move_joints(goal * 0)
            answer = other_operator.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=10)
            assert answer["code"] == "rejected"
            app.authority.request(console_client.release_authority)
            assert "Nobody holds command authority" in app.authority_status.content
            # Handles are held on the blanket: a point dragged off it is clamped to the outline.
            app.gizmo.set_uv("end", (3.0, 0.0))
            np.testing.assert_allclose(app.gizmo.uv("end"), [0.499, 0.0])
        finally:
            app.close()


def test_the_preview_plays_the_plan_on_the_ghost_and_sends_nothing():
    with (
        running_server(LinkSettings(0.0, 0.0), cameras=False) as (_server, ep),
        client_for(ep) as console_client,
    ):
        app = ConsoleApp(console_client, port=0)
        try:
            wait_until(lambda: app.gizmo.result.feasible, 60, "a feasible line")
            plan = app.gizmo.result.plan
            rest = app.scene.ghost_q.copy()
            sent = len(console_client.sent_commands())
            seen: list[np.ndarray] = []
            app.operate.preview_speedup.value = 5.0  # fast, yet the cut's ends last a few 20 ms samples
            app.operate.toggle_preview()
            wait_until(lambda: app.operate.previewing, 5, "the preview")
            while app.operate.previewing:
                seen.append(app.scene.ghost_q.copy())
                time.sleep(0.02)
            # It went through the cut's start and end (within a step of joint interpolation)...
            for q in (plan.q_cut_start, plan.q_cut_end):
                assert min(np.abs(s - q).max() for s in seen) < 0.05
            # ...back on the sliders' pose afterwards, and not one telecommand was sent.
            np.testing.assert_allclose(app.scene.ghost_q, rest)
            assert len(console_client.sent_commands()) == sent
        finally:
            app.close()


@pytest.mark.process
def test_one_public_port_relays_viser_and_passes_the_camera_bytes_through_unchanged():
    """The front door: viser's page and websocket relayed, the frame channel carrying the very JPEG
    bytes the client received, the latest-frame route, and a page of another origin refused."""
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    cameras = {"camera_width": 64, "camera_height": 48, "camera_fps": 10}
    with running_server(LinkSettings(0.0, 0.0), **cameras) as (_server, ep), client_for(ep) as client:
        received: dict[int, bytes] = {}

        def keep(kind: str, meta: dict) -> None:
            if kind == "camera/tool":
                received[meta["seq"]] = client.latest_frame("tool").jpeg

        client.add_listener(keep)
        wait_until(lambda: received, 30, "a tool camera frame")  # from here on the console's frames are in it
        app = ConsoleApp(client, port=0)
        try:
            with urlopen(app.url + "/") as response:
                assert response.status == 200 and b"<html" in response.read().lower()
            ws_url = app.url.replace("http://", "ws://")
            with connect(ws_url, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
                assert isinstance(ws.recv(timeout=20), bytes)  # viser's first messages, through the relay
            header, jpeg = console_frame(app.url, lambda h: h["camera"] == "tool", timeout_s=30)
            assert jpeg == received[header["seq"]] and (header["width"], header["height"]) == (64, 48)
            assert 0 <= header["age_s"] < 5
            with urlopen(app.url + "/era/camera/tool.jpg") as response:
                assert response.headers["Content-Type"] == "image/jpeg"
                assert response.read() in received.values()
            # The console's own predicted tool view travels the same channel (rendered at the ghost pose).
            predicted, picture = console_frame(app.url, lambda h: h["camera"] == "predicted", timeout_s=60)
            assert predicted["predicted"] is True and picture[:2] == b"\xff\xd8"
            with pytest.raises(InvalidStatus, match="403"):
                connect(ws_url + "/era/frames", origin="http://elsewhere.example", open_timeout=10)
            with pytest.raises(HTTPError, match="404"):
                urlopen(app.url + "/era/nothing-here")
        finally:
            app.close()
            client.remove_listener(keep)
