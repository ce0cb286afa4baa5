"""ConsoleApp against a real sim server, without a browser: ghost, cut preview, panels."""

from __future__ import annotations

import time

import numpy as np

from console.app import ConsoleApp
from era_common.link_settings import LinkSettings
from tests.helpers import client_for, free_port, running_server


def wait_until(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)


def test_ghost_follows_targets_set_elsewhere_and_the_cut_preview_checks_lines():
    with (
        running_server(LinkSettings(0.1, 0.1), cameras=False) as (_server, ep),
        client_for(ep) as console_client,
        client_for(ep) as other_operator,
    ):
        app = ConsoleApp(console_client, port=free_port())
        try:
            wait_until(lambda: console_client.state() is not None, 20, "telemetry")
            assert app.server.get_host() == "127.0.0.1"
            # Another operator moves the arm: the console's ghost and sliders follow the new target.
            goal = np.array([0.3, 0.2, -0.2, 0.1, 0.0, 0.0])
            other_operator.move_joints(goal)
            wait_until(lambda: np.abs(app.scene.ghost_q - goal).max() < 2e-3, 20, "the ghost on the new target")
            np.testing.assert_allclose([s.value for s in app.sliders], goal, atol=2e-3)
            wait_until(lambda: "tc/joints accepted" in app.event_log.content, 10, "the event log")

            # The default line across the middle of the blanket is feasible and may be started.
            wait_until(lambda: app.gizmo.result.feasible is not None, 60, "the first feasibility check")
            assert app.gizmo.result.feasible, app.gizmo.result.reason
            wait_until(lambda: not app.start_cut_button.disabled, 5, "Start enabled")
            # A line along the blanket's bottom edge is out of reach: red, the reason shown, no start.
            app.gizmo.set_uv("start", (-0.45, -0.29))
            app.gizmo.set_uv("end", (0.45, -0.29))
            wait_until(lambda: app.gizmo.result.feasible is False, 60, "the infeasible verdict")
            assert "unreachable" in app.gizmo.result.reason
            wait_until(
                lambda: app.start_cut_button.disabled and "Infeasible" in app.cut_status.content,
                5,
                "Start disabled with the reason shown",
            )
            # Command authority from the console's panel: taken, shown, and other operators are refused.
            app._request_authority(lambda: console_client.claim_authority(force=True))
            assert "You hold command authority" in app.authority_status.content
            seq = other_operator.move_joints(goal * 0)
            answer = other_operator.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=10)
            assert answer["code"] == "rejected"
            app._request_authority(console_client.release_authority)
            assert "Nobody holds command authority" in app.authority_status.content
            # Handles are held on the blanket: a point dragged off it is clamped to the outline.
            app.gizmo.set_uv("end", (3.0, 0.0))
            np.testing.assert_allclose(app.gizmo.uv("end"), [0.499, 0.0])
        finally:
            app.close()


def _viser_wire_bytes(message: bytes) -> bytes:
    """One viser websocket message, its zstd-compressed msgpack part decompressed (viser 1.1's layout:
    8-byte raw size, 8-byte compressed size, the zstd frame, then raw binary buffers)."""
    import zstandard

    compressed_size = int.from_bytes(message[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(message[16 : 16 + compressed_size])
    return inner + message[16 + compressed_size :]


def test_jpeg_pass_through_sends_the_camera_bytes_unchanged_to_a_browser_connection():
    """show_jpeg relies on viser internals: a viser that changes them fails here, not in the field."""
    import cv2
    import viser
    from websockets.sync.client import connect

    from console.image_passthrough import show_jpeg

    port = free_port()
    server = viser.ViserServer(host="127.0.0.1", port=port, verbose=False)
    try:
        pane = server.gui.add_image(np.zeros((8, 8, 3), np.uint8), label="camera", format="jpeg")
        _ok, encoded = cv2.imencode(".jpg", np.random.default_rng(0).integers(0, 255, (48, 64, 3), np.uint8))
        jpeg = encoded.tobytes()
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as ws:
            show_jpeg(pane, jpeg)
            deadline = time.monotonic() + 10
            while True:
                assert time.monotonic() < deadline, "the JPEG bytes never reached the websocket"
                try:
                    message = ws.recv(timeout=1)
                except TimeoutError:
                    continue
                if isinstance(message, bytes) and jpeg in _viser_wire_bytes(message):
                    break
    finally:
        server.stop()
