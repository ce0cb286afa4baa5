"""The inspection camera tool's camera (``era_common.cameras``, ``tool="inspector"``): rendered, published
and shown only while the inspector is in hand; a real sim (fast, small frames) and a ConsoleApp in process."""

from __future__ import annotations

import time

import cv2
import numpy as np
import pytest

from console.app import ConsoleApp
from era_common.cameras import CAMERAS, FIXED_CAMERA_NAMES, not_in_hand_words
from era_common.link_settings import LinkSettings
from tests.helpers import client_for, eventually, running_server, skip_unless
from tests.tool_wire import CHANGE_TIMEOUT_S, FAST, answer, change_ends

INSPECTOR = next(c for c in CAMERAS if c.name == "inspector")
SMALL = {"camera_width": 64, "camera_height": 48, "camera_fps": 10}


@pytest.mark.unit
def test_the_inspector_camera_is_mounted_only_with_its_tool_in_hand(scene):
    assert scene.mounted_cameras("cutter") == FIXED_CAMERA_NAMES == ("tool", "base")
    assert scene.mounted_cameras(None) == FIXED_CAMERA_NAMES
    assert scene.mounted_cameras("inspector") == ("tool", "base", "inspector")
    assert [scene.camera_tool(n) for n in scene.camera_ids] == [None, None, "inspector"]


@pytest.mark.process
@pytest.mark.realtime
def test_the_inspector_s_frames_and_pane_come_with_the_inspector_in_hand_only(scene):
    with (
        running_server(LinkSettings(0.0, 0.0), scene=scene, speed=FAST, **SMALL) as (server, ep),
        client_for(ep) as client,
    ):
        info = client.info(timeout=10)
        skip_unless(bool(info["cameras"]), "camera rendering unavailable on this machine")
        assert {c["name"]: c["tool"] for c in info["cameras"]} == {"tool": None, "base": None, "inspector": "inspector"}
        app = ConsoleApp(client, port=0, scene_model=scene)
        try:
            words = "the inspection camera is on the inspector tool: not in hand"
            assert not_in_hand_words(INSPECTOR) == words
            # The cutter in hand: the fixed two send, the inspector's pane is blank and says where it is.
            client.wait_for(lambda c: all(c.latest_frame(n) is not None for n in FIXED_CAMERA_NAMES), 30)
            seq = {n: client.latest_frame(n).meta["seq"] for n in FIXED_CAMERA_NAMES}
            client.wait_for(lambda c: all(c.latest_frame(n).meta["seq"] >= seq[n] + 5 for n in seq), 30)
            assert client.latest_frame("inspector") is None  # 5 periods of the others: not one of it
            assert app.frames.note("inspector") == (words, True)
            rendered = server.camera_rig.frames_rendered

            assert answer(client, client.change_tool("inspector"))["code"] == "accepted"
            assert change_ends(client, CHANGE_TIMEOUT_S)["state"] == "done"
            client.wait_for(lambda c: c.latest_frame("inspector") is not None, 20)
            frame = client.latest_frame("inspector")
            image = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR)
            assert image.shape == (48, 64, 3) and (frame.meta["width"], frame.meta["height"]) == (64, 48)
            assert server.camera_rig.frames_rendered > rendered
            eventually(lambda: app.frames.note("inspector") == ("", False), 10, "the pane live once it is held")
            t0 = time.monotonic()
            first = frame.meta["seq"]
            client.wait_for(lambda c: c.latest_frame("inspector").meta["seq"] >= first + 3, 10)
            print(f"inspector frames at {3 / (time.monotonic() - t0):.1f} fps with it in hand")
        finally:
            app.close()
