"""The flight recorder end to end: a real sim (``era-sim``) behind a 0.2 s + 0.2 s link, a real cut,
``era-record`` writing MCAP, the ``mcap`` reader reading it back, ``era-replay`` playing it to a
``TeleopClient``, ``era-foxglove`` answering a Foxglove WebSocket client, and the console's Record
panel clicked in Chromium. Real Zenoh on loopback throughout."""

from __future__ import annotations

import asyncio
import base64
import functools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

import cv2
import numpy as np
import pytest
import websockets
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory

from era_common.kinematics import forward_kinematics, frame_transforms
from era_common.link_settings import LinkSettings
from era_common.model import Blanket
from era_common.rotations import matrix_to_wxyz
from era_common.tools import tool_spec
from era_common.zenoh_session import ZenohOptions
from recorder.cli import record_main, recording_metadata, replay_main
from recorder.sinks import McapSink
from recorder.tap import SessionTap
from tests.helpers import (
    PLANNED_ANSWER_TIMEOUT_S,
    Program,
    client_for,
    free_port,
    running_server,
    start_sim_process,
    wait_for_port,
)
from tests.lines import random_line
from tests.test_messages import schema_errors

UP, DOWN = 0.2, 0.2
SIM_SPEED = "4"  # sim time per wall time: the ~22 s cut in ~6 s
CAMERA_SIZE = (320, 240)
ENV = os.environ | {"PYTHONUNBUFFERED": "1"}
#: Required fields of the Foxglove schemas (docs.foxglove.dev message schemas): what every message
#: of these types must carry. Message fields must be set, strings and bytes non-empty.
FOXGLOVE_REQUIRED = {
    "foxglove.CompressedImage": ("timestamp", "frame_id", "data", "format"),
    "foxglove.JointStates": ("timestamp", "joints"),
    "foxglove.FrameTransforms": ("transforms",),
    "foxglove.SceneUpdate": ("entities",),
    "foxglove.Log": ("timestamp", "level", "message", "name"),
}
FRAME_TRANSFORM_REQUIRED = ("timestamp", "parent_frame_id", "child_frame_id", "translation", "rotation")


def program(*args: str) -> Program:
    """``python -m recorder <args>`` as a ``Program`` (its output collected)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "recorder", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=ENV,
    )
    return Program(proc, f"recorder {args[0]}")


def missing_fields(message, names) -> list[str]:
    """The fields of a decoded protobuf message that are unset (messages) or empty (strings, bytes, lists)."""
    missing = []
    for name in names:
        field = message.DESCRIPTOR.fields_by_name[name]
        if field.message_type is not None and not field.is_repeated:
            present = message.HasField(name)
        else:
            present = bool(getattr(message, name)) or field.type == field.TYPE_ENUM
        if not present:
            missing.append(name)
    return missing


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A sim with cameras, recorded by ``era-record`` through an authority claim, a link change and a cut."""
    path = tmp_path_factory.mktemp("recording") / "cut.mcap"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    size = f"{CAMERA_SIZE[0]}x{CAMERA_SIZE[1]}"
    sim_args = ("--speed", SIM_SPEED, "--camera-size", size, "--up-delay", str(UP), "--down-delay", str(DOWN))
    with Program(start_sim_process(endpoint, *sim_args), "era-sim") as sim, client_for(endpoint) as client:
        client.wait_for(lambda c: c.state() is not None and c.latest_frame("tool") is not None, timeout=90)
        blanket = Blanket.from_json(client.info()["blanket"])
        peers_before = len(client.session.info.peers_zid())  # the sim
        with program("record", "-o", str(path), "--connect", endpoint) as recorder:
            recorder.wait_line("era-record: recording")
            # Peers do not forward for each other: the client's own puts (link, cut) reach the
            # recorder only once gossip gave the two a transport of their own.
            deadline = time.monotonic() + 30
            while len(client.session.info.peers_zid()) <= peers_before:
                assert time.monotonic() < deadline, "the client never got a transport to the recorder"
                time.sleep(0.05)
            t_recording = time.time()
            client.wait_for(lambda c: c.state()["stamp"] > t_recording + 0.5, timeout=10)  # telemetry recorded
            assert client.claim_authority()["granted"]
            client.set_link(up_delay_s=UP)
            start, end = random_line(blanket, np.random.default_rng(13), 0.15, 0.2)
            after = client.event_count
            seq = client.start_cut(start, end)
            answer = client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=20, after=after)
            assert answer["code"] == "accepted", answer
            frames_seen = {}
            deadline = time.monotonic() + 90
            while not (client.task()["stamp"] > answer["stamp"] and client.task()["state"] == "done"):
                assert time.monotonic() < deadline, client.task()
                frame = client.latest_frame("tool")
                frames_seen[frame.meta["seq"]] = frame.jpeg
                time.sleep(0.05)
            done_s = time.time()
            client.session.put("era/tm/joint_states", b"not json")  # what a receiver drops: recorded raw
            client.wait_for(lambda c: c.state()["stamp"] > done_s, timeout=10)  # the end is recorded too
            exit_s, code, output = recorder.terminate()
        yield {
            "path": path,
            "endpoint": endpoint,
            "client": client,
            "cut_seq": seq,
            "frames_seen": frames_seen,
            "recorder_output": recorder.output(),
            "recorder_exit": (exit_s, code, output),
            "sim": sim,
        }


@functools.cache
def read_all(path: Path):
    """Summary, metadata and every message (decoded where the schema is protobuf) of a file (read once)."""
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        messages = defaultdict(list)  # topic -> [(schema, message, decoded or bytes)]
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if schema is not None and schema.encoding == "protobuf":
                decoded = DecoderFactory().decoder_for(channel.message_encoding, schema)(message.data)
            else:
                decoded = json.loads(message.data)
            messages[channel.topic].append((schema, message, decoded))
    return summary, metadata, messages


@pytest.mark.process
@pytest.mark.realtime
def test_era_record_closes_on_sigterm_with_a_file_the_mcap_reader_reads_whole(session):
    _exit_s, code, output = session["recorder_exit"]
    assert code == 0, session["recorder_output"]
    assert "era-record: wrote" in output
    assert "messages" in session["recorder_output"].split("era-record: recording", 1)[1]  # a progress line
    summary, metadata, messages = read_all(session["path"])
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == sum(len(v) for v in messages.values())
    assert summary.statistics.chunk_count >= 1
    with open(session["path"], "rb") as f:
        assert all(ci.compression == "zstd" for ci in make_reader(f).get_summary().chunk_indexes)
    assert metadata["era.recording"]["prefix"] == "era"


@pytest.mark.process
@pytest.mark.realtime
def test_every_channel_has_a_schema_and_the_json_ones_validate(session):
    summary, _metadata, messages = read_all(session["path"])
    topics = {ch.topic for ch in summary.channels.values()}
    expected = {
        "era/tm/joint_states",
        "era/tm/task",
        "era/tm/blanket",
        "era/tm/events",
        "era/tm/camera/tool",
        "era/tm/camera/base",
        "era/tm/camera/tool/attachment",
        "era/tc/cut",
        "era/sim/info",
        "era/sim/link",
        "era/foxglove/joint_states",
        "era/foxglove/tf",
        "era/foxglove/scene",
        "era/foxglove/log",
    }
    assert expected <= topics, expected - topics
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        assert schema is not None and schema.data, channel.topic
        if channel.message_encoding == "json":
            assert schema.encoding == "jsonschema", channel.topic
            json_schema = json.loads(schema.data)
            for _schema, _message, body in messages[channel.topic]:
                assert schema_errors(body, json_schema) == [], (channel.topic, body)
        else:
            assert (channel.message_encoding, schema.encoding) == ("protobuf", "protobuf"), channel.topic
            assert schema.name in FOXGLOVE_REQUIRED, schema.name
    raw = [body for _s, _m, body in messages["era/recorder/raw"]]
    assert [(r["key"], base64.b64decode(r["payload_base64"])) for r in raw] == [("era/tm/joint_states", b"not json")]
    assert raw[0]["reason"].startswith("payload is not valid JSON")


@pytest.mark.process
@pytest.mark.realtime
def test_joint_states_have_no_gaps_and_the_times_are_receive_and_onboard(session):
    _summary, _metadata, messages = read_all(session["path"])
    states = messages["era/tm/joint_states"]
    seqs = [body["seq"] for _s, _m, body in states]
    assert len(seqs) > 100 and np.all(np.diff(seqs) == 1)
    for _schema, message, body in states:
        assert message.publish_time == round(body["stamp"] * 1e9)
        assert message.sequence == body["seq"]
    age_s = np.array([(m.log_time - m.publish_time) / 1e9 for _s, m, _b in states])
    assert np.median(age_s) >= DOWN - 0.005  # received one downlink delay after it was sampled
    assert np.median(age_s) < DOWN + 0.3
    views = messages["era/foxglove/joint_states"]
    assert len(views) == len(states)
    for (_s, m, body), (_s2, m2, view) in zip(states, views, strict=True):
        assert (m2.log_time, m2.publish_time) == (m.log_time, m.publish_time)
        assert [j.name for j in view.joints] == body["name"]
        assert [j.position for j in view.joints] == body["position"]


@pytest.mark.process
@pytest.mark.realtime
def test_every_camera_frame_is_the_jpeg_as_it_came(session):
    _summary, _metadata, messages = read_all(session["path"])
    for camera in ("tool", "base"):
        images = messages[f"era/tm/camera/{camera}"]
        attachments = messages[f"era/tm/camera/{camera}/attachment"]
        assert len(images) > 20 and len(images) == len(attachments)
        for (_s, m, image), (_s2, m2, meta) in zip(images, attachments, strict=True):
            assert image.format == "jpeg" and image.frame_id == f"{camera}_camera"
            assert m.sequence == m2.sequence == meta["seq"] and m.publish_time == round(meta["stamp"] * 1e9)
            decoded = cv2.imdecode(np.frombuffer(image.data, np.uint8), cv2.IMREAD_COLOR)
            assert decoded is not None and decoded.shape == (CAMERA_SIZE[1], CAMERA_SIZE[0], 3)
    recorded = {
        meta["seq"]: image.data
        for (_s, _m, image), (_s2, _m2, meta) in zip(
            messages["era/tm/camera/tool"], messages["era/tm/camera/tool/attachment"], strict=True
        )
    }
    seen = session["frames_seen"]
    common = set(seen) & set(recorded)
    assert len(common) > 10
    assert all(recorded[seq] == seen[seq] for seq in common)  # byte for byte: no re-encode


@pytest.mark.process
@pytest.mark.realtime
def test_foxglove_views_carry_their_required_fields_and_the_frames_match_the_telemetry(session):
    _summary, _metadata, messages = read_all(session["path"])
    for topic, entries in messages.items():
        for schema, _message, decoded in entries:
            if schema.name in FOXGLOVE_REQUIRED:
                assert missing_fields(decoded, FOXGLOVE_REQUIRED[schema.name]) == [], topic
            if schema.name == "foxglove.FrameTransforms":
                for transform in decoded.transforms:
                    assert missing_fields(transform, FRAME_TRANSFORM_REQUIRED) == [], topic
    # The chain world -> dh_0 -> ... -> dh_6 is the blade tip the sim telemetered.
    for (_s, _m, body), (_s2, _m2, tf) in list(
        zip(messages["era/tm/joint_states"], messages["era/foxglove/tf"], strict=True)
    )[::50]:
        world_T = np.eye(4)
        for transform in tf.transforms[:7]:
            t, r = transform.translation, transform.rotation
            step = np.eye(4)
            step[:3, :3] = quaternion_matrix(r.w, r.x, r.y, r.z)
            step[:3, 3] = t.x, t.y, t.z
            world_T = world_T @ step
        assert [t.child_frame_id for t in tf.transforms[:7]] == [f"dh_{i}" for i in range(7)]
        np.testing.assert_allclose(world_T, forward_kinematics(body["position"]), atol=1e-9)
        # The sim's tool pose is MuJoCo's site, the D-H chain's end within a few mm while the arm moves.
        np.testing.assert_allclose(world_T[:3, 3], body["tool"]["position"], atol=5e-3)
        assert (tf.transforms[7].parent_frame_id, tf.transforms[7].child_frame_id) == ("dh_6", "wrist_ft")
        assert {t.child_frame_id for t in tf.transforms[8:]} == {"tool_camera", "base_camera", "inspector_camera"}
    scene = messages["era/foxglove/scene"][-1][2]
    cuts = next(e for e in scene.entities if e.id == "cuts")
    assert len(cuts.lines) == 1 and len(cuts.lines[0].points) > 10  # the cut, as a polyline
    assert any(e.id == "blanket" and e.cubes for e in scene.entities)
    codes = [log.name for _s, _m, log in messages["era/foxglove/log"]]
    assert "cut_done" in codes and "authority" in codes


def quaternion_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


@pytest.mark.process
@pytest.mark.realtime
def test_the_commands_the_cut_and_the_sim_info_on_each_change_are_recorded(session):
    _summary, _metadata, messages = read_all(session["path"])
    client = session["client"]
    commands = [body for _s, _m, body in messages["era/tc/cut"]]
    assert [c["seq"] for c in commands] == [session["cut_seq"]] and commands[0]["action"] == "start"
    tasks = [body["state"] for _s, _m, body in messages["era/tm/task"]]
    assert tasks[-1] == "done" and "cutting" in tasks
    infos = [body for _s, _m, body in messages["era/sim/info"]]
    assert len(infos) >= 3  # at start, after the authority event, after the link put
    assert infos[0]["authority"]["holder"] is None
    assert infos[-1]["authority"]["holder"] == client.operator
    assert [body for _s, _m, body in messages["era/sim/link"]] == [{"up_delay_s": UP}]


@pytest.mark.process
@pytest.mark.realtime
def test_replay_plays_the_cut_to_done_with_ages_as_live_and_never_executes_a_telecommand(session):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = ("--listen", endpoint, "--speed", "2", "--paused")
    with program("replay", str(session["path"]), *args) as replay:
        replay.wait_line("era-replay: paused")
        with client_for(endpoint, prefix="replay") as client:
            shown_commands = []
            client.session.declare_subscriber(
                "replay/replay/tc/**", lambda s: shown_commands.append((str(s.key_expr), s.payload.to_bytes()))
            )
            # --paused: sim/info answers from the recording, and nothing goes out before the resume
            # (so the subscriber above sees the recorded command however slowly this client connected).
            assert wait_status(client, "paused")["messages"] == 0
            info = client.info()
            assert info["prefix"] == "replay" and info["replay"]["original_prefix"] == "era"
            cameras = {c["name"]: c["tool"] for c in info["cameras"]}
            assert cameras == {"tool": None, "base": None, "inspector": "inspector"}
            assert client.state() is None
            client.session.put("replay/replay/control", b'{"action": "resume"}')
            wait_status(client, "playing")
            client.wait_for(lambda c: c.state() is not None and c.latest_frame("tool") is not None, timeout=20)
            state = client.state()
            assert state["stamp"] - state["original_stamp"] > 1.0  # shifted to replay time
            assert DOWN - 0.05 < client.telemetry_age() < DOWN + 0.5  # the age it had live
            frame = client.latest_frame("tool")
            assert frame.meta["stamp"] != frame.meta["original_stamp"]
            # A console's command is answered, never executed; the recorded ones are shown.
            assert not client.claim_authority()["granted"]
            seq = client.move_joints([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
            assert "not executed" in client.wait_for_event("rejected", ref_seq=seq, timeout=10)["message"]
            # Pause and resume through the control key.
            client.session.put("replay/replay/control", b'{"action": "pause"}')
            paused = wait_status(client, "paused")
            time.sleep(0.5)
            assert wait_status(client, "paused")["messages"] == paused["messages"]  # nothing went out
            client.session.put("replay/replay/control", b'{"action": "resume"}')
            wait_status(client, "playing")
            client.wait_for(lambda c: c.task() is not None and c.task()["state"] == "done", timeout=60)
            client.wait_for(lambda c: "replay/tm/joint_states" in c.bad_samples(), timeout=30)
            assert client.bad_samples()["replay/tm/joint_states"].count == 1  # the malformed one, as live
            replay.proc.wait(timeout=60)
    assert replay.proc.returncode == 0, replay.output()
    assert "era-replay: finished" in replay.output()
    # The recorded telecommands: the cut, and the heartbeats its holder sent (one a second).
    cuts = [payload for key, payload in shown_commands if key == "replay/replay/tc/cut"]
    others = {key for key, _ in shown_commands} - {"replay/replay/tc/cut", "replay/replay/tc/heartbeat"}
    assert len(cuts) == 1 and not others, shown_commands
    assert json.loads(cuts[0])["seq"] == session["cut_seq"]


def wait_status(client, state: str, timeout_s: float = 10.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while True:
        replies = list(client.session.get("replay/replay/status", timeout=2))
        status = json.loads(replies[0].ok.payload.to_bytes())
        if status["state"] == state:
            return status
        assert time.monotonic() < deadline, status
        time.sleep(0.05)


@pytest.mark.process
@pytest.mark.realtime
def test_replay_refuses_a_window_outside_the_recording_naming_the_flag(session, capsys):
    assert replay_main([str(session["path"]), "--start", "9999"]) == 2
    assert capsys.readouterr().err.startswith("era-replay: --start 9999 is outside the recording's")
    assert replay_main([str(session["path"]), "--prefix", "era"]) == 2
    assert "--prefix 'era' is the recording's own" in capsys.readouterr().err
    assert replay_main([str(session["path"]), "--speed", "0"]) == 2
    assert "--speed" in capsys.readouterr().err


@pytest.mark.unit
def test_era_record_names_the_flag_of_a_file_it_cannot_create(tmp_path, capsys):
    existing = tmp_path / "taken.mcap"
    existing.write_bytes(b"")
    assert record_main(["-o", str(existing)]) == 2
    assert (
        capsys.readouterr().err.strip()
        == f"era-record: -o {existing}: the file exists (choose another name, or --overwrite)"
    )
    assert record_main(["-o", str(tmp_path / "no" / "such" / "dir.mcap")]) == 2
    assert capsys.readouterr().err.startswith(f"era-record: -o {tmp_path / 'no'}")


@pytest.mark.process
@pytest.mark.realtime
def test_era_record_stops_on_ctrl_c_and_after_its_duration_with_whole_files(session, tmp_path):
    interrupted, timed = tmp_path / "interrupted.mcap", tmp_path / "timed.mcap"
    with (
        program("record", "-o", str(interrupted), "--connect", session["endpoint"]) as by_signal,
        program("record", "-o", str(timed), "--connect", session["endpoint"], "--duration", "2") as by_duration,
    ):
        by_signal.wait_line("era-record: recording")
        by_duration.proc.wait(timeout=60)
        by_signal.proc.send_signal(signal.SIGINT)
        assert by_signal.proc.wait(timeout=30) == 0, by_signal.output()
    assert by_duration.proc.returncode == 0, by_duration.output()
    for path in (interrupted, timed):
        summary, _metadata, messages = read_all(path)
        assert summary.statistics.message_count == sum(len(v) for v in messages.values())
        assert len(messages["era/tm/joint_states"]) > 10 and messages["era/sim/info"]


@pytest.mark.process
@pytest.mark.realtime
def test_era_foxglove_advertises_the_channels_and_sends_joint_states(session):
    port = free_port()
    with program("foxglove", "--connect", session["endpoint"], "--port", str(port)) as server:
        server.wait_line("era-foxglove: serving")
        wait_for_port(port, 10)
        cameras = ["era/tm/camera/tool", "era/tm/camera/base"]
        received = asyncio.run(foxglove_client(port, ["era/foxglove/joint_states", "era/tm/joint_states"], cameras))
        _exit_s, code, _output = server.terminate()
    assert code == 0
    channels = received["channels"]
    assert {"era/tm/camera/tool", "era/tm/camera/base", "era/foxglove/tf"} <= set(channels)
    view_channel = channels["era/foxglove/joint_states"]
    assert (view_channel["encoding"], view_channel["schemaName"]) == ("protobuf", "foxglove.JointStates")
    schema = Schema(
        id=1, name="foxglove.JointStates", encoding="protobuf", data=base64.b64decode(view_channel["schema"])
    )
    view = DecoderFactory().decoder_for("protobuf", schema)(received["messages"]["era/foxglove/joint_states"])
    assert [j.name for j in view.joints] == [f"joint{i}" for i in range(1, 7)]
    body = json.loads(received["messages"]["era/tm/joint_states"])
    assert channels["era/tm/joint_states"]["schemaName"] == "P/tm/joint_states" and len(body["position"]) == 6


async def foxglove_client(port: int, topics: list[str], advertised: list[str], timeout_s: float = 30.0) -> dict:
    """Speak Foxglove's WebSocket protocol: read the advertised channels until ``topics`` and ``advertised``
    are there, subscribe to ``topics``, and return the first message of each (opcode 1: subscription id,
    log time, payload)."""
    channels: dict[str, dict] = {}
    messages: dict[str, bytes] = {}
    async with websockets.connect(
        f"ws://127.0.0.1:{port}", subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"], max_size=None
    ) as ws:
        assert ws.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
        server_info = json.loads(await asyncio.wait_for(ws.recv(), timeout_s))
        assert server_info["op"] == "serverInfo"
        async with asyncio.timeout(timeout_s):
            while not set(topics) | set(advertised) <= set(channels):
                frame = await ws.recv()
                if isinstance(frame, str) and json.loads(frame)["op"] == "advertise":
                    channels |= {c["topic"]: c for c in json.loads(frame)["channels"]}
            subscriptions = {i: channels[topic] for i, topic in enumerate(topics)}
            await ws.send(
                json.dumps(
                    {
                        "op": "subscribe",
                        "subscriptions": [{"id": i, "channelId": c["id"]} for i, c in subscriptions.items()],
                    }
                )
            )
            while len(messages) < len(topics):
                frame = await ws.recv()
                if isinstance(frame, str):
                    message = json.loads(frame)
                    if message["op"] == "advertise":
                        channels |= {c["topic"]: c for c in message["channels"]}
                    continue
                if frame[0] == 1:  # message data
                    subscription = int.from_bytes(frame[1:5], "little")
                    messages.setdefault(subscriptions[subscription]["topic"], frame[13:])
    return {"channels": channels, "messages": messages}


@pytest.mark.browser
@pytest.mark.realtime
def test_the_console_record_panel_records_through_the_consoles_session(tmp_path):
    import viser

    from console.record_panel import add_record_panel
    from tests.browser import chromium_page, require_chromium

    require_chromium()
    with running_server(LinkSettings(0.0, 0.0), cameras=False) as (_server, endpoint), client_for(endpoint) as client:
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
        try:
            folder = server.gui.add_folder("Flight recorder")
            panel = add_record_panel(server.gui, client, container=folder, directory=tmp_path / "recordings")
            with chromium_page(f"http://127.0.0.1:{server.get_port()}") as page:
                page.get_by_role("button", name="Record", exact=True).click(timeout=60_000)
                page.get_by_role("button", name="End recording", exact=True).wait_for(timeout=30_000)
                assert panel.recording
                t0 = time.time()
                client.wait_for(lambda c: c.state()["stamp"] > t0 + 1.5, timeout=10)
                seq = client.stop()  # a telecommand from the console's own session is recorded too
                client.wait_for_event("accepted", ref_seq=seq, timeout=10)
                page.get_by_role("button", name="End recording", exact=True).click(timeout=30_000)
                page.get_by_text("Saved").wait_for(timeout=30_000)
                assert not panel.recording
        finally:
            panel.close()
            server.stop()
    files = list((tmp_path / "recordings").glob("era-*.mcap"))
    assert files == [panel.path]
    summary, metadata, messages = read_all(panel.path)
    assert metadata["era.recording"] == metadata["era.recording"] | {"prefix": "era", "program": "era-console"}
    assert len(messages["era/tm/joint_states"]) > 20 and messages["era/sim/info"]
    assert [body["seq"] for _s, _m, body in messages["era/tc/stop"]] == [seq]
    assert any(body["code"] == "accepted" for _s, _m, body in messages["era/tm/events"])
    assert f"{summary.statistics.message_count} messages" in panel.status.content


@pytest.mark.realtime
def test_a_tool_pose_is_recorded_on_its_own_channel_with_its_schema(tmp_path):
    """The channels follow the telecommand registry: ``P/tc/tool_pose`` is recorded with no recorder change."""
    path = tmp_path / "tool_pose.mcap"
    with running_server(LinkSettings(0.0, 0.0), cameras=False) as (_server, endpoint), client_for(endpoint) as client:
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        sink = McapSink(path, {"program": "test"})
        with SessionTap(client.session, "era", [sink]):
            T = forward_kinematics([0.2, 0.3, -0.5, 0.4, 0.2, 0.1])
            seq = client.move_tool(T[:3, 3], matrix_to_wxyz(T[:3, :3]), path="line", speed=0.05)
            client.wait_for_event(("accepted", "rejected"), ref_seq=seq, timeout=PLANNED_ANSWER_TIMEOUT_S)
        sink.close()
    summary, _metadata, messages = read_all(path)
    (body,) = [body for _s, _m, body in messages["era/tc/tool_pose"]]
    assert body["seq"] == seq and body["path"] == "line" and body["speed"] == 0.05
    (channel,) = [c for c in summary.channels.values() if c.topic == "era/tc/tool_pose"]
    schema = summary.schemas[channel.schema_id]
    assert json.loads(schema.data)["title"] == "P/tc/tool_pose"
    assert schema_errors(body, json.loads(schema.data)) == []


@pytest.mark.realtime
def test_the_wrench_is_recorded_on_its_own_channel_with_its_schema_and_foxglove_has_its_frame(tmp_path):
    """The channels follow the telemetry registry: ``P/tm/wrench`` is recorded with no recorder change;
    ``P/foxglove/tf`` carries the sensor frame ``wrist_ft`` the wrench is given in, 0.260 m behind the tip."""
    path = tmp_path / "wrench.mcap"
    with running_server(LinkSettings(0.0, 0.0), cameras=False) as (_server, endpoint), client_for(endpoint) as client:
        client.wait_for(lambda c: c.latest("wrench") is not None and c.state() is not None, timeout=20)
        sink = McapSink(path, {"program": "test"})
        with SessionTap(client.session, "era", [sink]):
            first = client.latest("wrench")["seq"]
            client.wait_for(lambda c: c.latest("wrench")["seq"] >= first + 30, timeout=10)
        sink.close()
    summary, _metadata, messages = read_all(path)
    wrenches = messages["era/tm/wrench"]
    assert len(wrenches) >= 25 and "era/recorder/raw" not in messages
    seqs = [body["seq"] for _s, _m, body in wrenches]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # none lost, none recorded twice
    (channel,) = [c for c in summary.channels.values() if c.topic == "era/tm/wrench"]
    schema = json.loads(summary.schemas[channel.schema_id].data)
    assert schema["title"] == "P/tm/wrench"
    assert all(schema_errors(body, schema) == [] for _s, _m, body in wrenches)
    assert all(message.publish_time == round(body["stamp"] * 1e9) for _s, message, body in wrenches[:5])
    tf = messages["era/foxglove/tf"][-1][2]
    (wrist,) = [t for t in tf.transforms if t.child_frame_id == "wrist_ft"]
    assert wrist.parent_frame_id == "dh_6"
    np.testing.assert_allclose([wrist.translation.x, wrist.translation.y, wrist.translation.z], [0.26, 0, 0], atol=1e-9)
    assert wrist.rotation.w == pytest.approx(1.0)


@pytest.mark.realtime
def test_a_tool_change_is_recorded_its_command_and_the_tool_state_with_their_schemas(tmp_path):
    """``P/tc/tool`` and ``P/tm/tool`` (issue 24) follow the registries too: a change to the gripper, the tool
    box's states on the way, each body valid against its schema."""
    path = tmp_path / "tool.mcap"
    with (
        running_server(LinkSettings(0.0, 0.0), cameras=False, speed=8.0) as (_server, endpoint),
        client_for(endpoint) as client,
    ):
        client.wait_for(lambda c: c.latest("tool") is not None and c.state() is not None, timeout=20)
        sink = McapSink(path, {"program": "test"})
        with SessionTap(client.session, "era", [sink]):
            seq = client.change_tool("gripper")
            client.wait_for_event(("tool_change_done",), timeout=60)
        sink.close()
    summary, _metadata, messages = read_all(path)
    (command,) = [body for _s, _m, body in messages["era/tc/tool"]]
    assert command["seq"] == seq and (command["action"], command["tool"]) == ("change", "gripper")
    states = [body for _s, _m, body in messages["era/tm/tool"]]
    in_hand = [s["in_hand"] for s in states]
    assert in_hand[0] == "cutter" and in_hand[-1] == "gripper" and None in in_hand  # the flange empty between
    assert states[-1]["slots"] == {"slot1": "cutter", "slot2": None, "slot3": "inspector"}
    assert states[-1]["misalignment"]["tool"] == "gripper" and states[-1]["misalignment"]["within"]
    for topic, title in (("era/tm/tool", "P/tm/tool"), ("era/tc/tool", "P/tc/tool change")):
        (channel,) = [c for c in summary.channels.values() if c.topic == topic]
        schema = json.loads(summary.schemas[channel.schema_id].data)
        assert schema["title"] == title
        assert all(schema_errors(body, schema) == [] for _s, _m, body in messages[topic])
    assert "era/recorder/raw" not in messages
    # Foxglove's dh_6 is the gripper's tip once it is in hand, the wrist sensor its 0.30 m behind it.
    _s, last, tf = messages["era/foxglove/tf"][-1]
    (state,) = [body for _s, m, body in messages["era/tm/joint_states"] if m.sequence == last.sequence]
    length_m = tool_spec("gripper").length_m
    T = frame_transforms(state["position"], length_m)
    child = {t.child_frame_id: t for t in tf.transforms}
    p = child["dh_6"].translation
    np.testing.assert_allclose([p.x, p.y, p.z], np.linalg.solve(T[5], T[6])[:3, 3], atol=1e-9)
    wrist = child["wrist_ft"].translation
    np.testing.assert_allclose([wrist.x, wrist.y, wrist.z], [length_m, 0, 0], atol=1e-9)
    np.testing.assert_allclose(T[6][:3, 3], state["tool"]["position"], atol=2e-3)  # the sim's gripper tip


@pytest.mark.realtime
def test_the_holders_keys_from_sim_info_are_recorded_with_their_schemas_as_the_first_arms(tmp_path):
    """Issue 26: the second arm's telemetry and telecommands (``P/sim/info`` ``arms[].keys``) on their own keys,
    each with its kind's schema: the holder moved to the fixture and grappling it, nothing recorded raw."""
    from tests.test_two_arms import q_grasp

    path = tmp_path / "holder.mcap"
    with (
        running_server(LinkSettings(0.0, 0.0), cameras=False, speed=4.0) as (server, endpoint),
        client_for(endpoint) as client,
    ):
        client.wait_for(lambda c: c.state(arm="holder") is not None, timeout=20)
        keys = {k: v for arm in client.sim_info().arms if arm.name == "holder" for k, v in arm.keys.items()}
        sink = McapSink(path, recording_metadata("era", "test"))
        with SessionTap(client.session, "era", [sink]):
            goal = q_grasp()
            moved = client.move_joints(goal, arm="holder")
            assert client.wait_for_event(("accepted", "rejected"), ref_seq=moved, timeout=10)["code"] == "accepted"
            client.wait_for(
                lambda c: (
                    np.allclose(c.state(arm="holder")["position"], goal, atol=2e-4)
                    and max(map(abs, c.state(arm="holder")["velocity"])) < 1e-4
                ),
                timeout=40,
            )
            grappled = client.grapple("capture")
            event = client.wait_for_event(("accepted", "rejected"), ref_seq=grappled, timeout=10)
            assert event["code"] == "accepted", event
            client.wait_for(lambda c: c.state(arm="holder")["stamp"] > event["stamp"], timeout=10)
            client.wait_for(lambda c: c.grapple_state()["holding"], timeout=10)
            held = client.grapple_state()["stamp"]
            client.wait_for(lambda c: c.state(arm="holder")["stamp"] > held + 0.2, timeout=10)  # the tap past it
        sink.close()
        server.sim.holder.release()
    summary, _metadata, messages = read_all(path)
    assert "era/recorder/raw" not in messages
    states = messages[keys["joint_states"]]
    seqs = [body["seq"] for _s, _m, body in states]
    assert len(seqs) > 50 and seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # none lost, none twice
    assert max(np.abs(np.subtract(states[0][2]["position"], states[-1][2]["position"]))) > 0.5  # it moved
    np.testing.assert_allclose(states[-1][2]["position"], goal, atol=1e-3)
    (joints,) = [body for _s, _m, body in messages[keys["joints"]]]
    (grapple,) = [body for _s, _m, body in messages[keys["grapple"]]]
    assert (joints["seq"], grapple["seq"], grapple["action"]) == (moved, grappled, "capture")
    grapple_states = [body for _s, _m, body in messages[keys["grapple_state"]]]
    held = [body for body in grapple_states if body["holding"]]
    assert not grapple_states[0]["holding"] and held, grapple_states[-3:]  # free, then holding the client
    assert held[0]["misalignment"]["within"] and held[0]["last"]["within"]
    titles = {
        keys["joint_states"]: "P/tm/joint_states",
        keys["grapple_state"]: "P/tm/grapple",
        keys["joints"]: "P/tc/joints",
        keys["grapple"]: "P/tc/grapple",
    }
    for topic, title in titles.items():
        (channel,) = [c for c in summary.channels.values() if c.topic == topic]
        schema = json.loads(summary.schemas[channel.schema_id].data)
        assert schema["title"] == title
        assert all(schema_errors(body, schema) == [] for _s, _m, body in messages[topic])
    assert all(message.publish_time == round(body["stamp"] * 1e9) for _s, message, body in states[:5])
    # Foxglove: its joint states and its D-H frames, dh_0 at its base, dh_6 its probe's tip where the sim had it.
    (_s, last, tf) = messages["era/foxglove/arm/holder/tf"][-1]
    assert len(messages["era/foxglove/arm/holder/joint_states"]) == len(states)
    (state,) = [body for _s, m, body in states if m.sequence == last.sequence]
    chain = {t.child_frame_id: t for t in tf.transforms}
    assert chain["holder/dh_0"].parent_frame_id == "world"
    T = np.eye(4)
    for i in range(7):
        t = chain[f"holder/dh_{i}"]
        q, p = t.rotation, t.translation
        step = np.eye(4)
        step[:3, :3] = _rotation_of(q.w, q.x, q.y, q.z)
        step[:3, 3] = [p.x, p.y, p.z]
        T = T @ step
    np.testing.assert_allclose(T[:3, 3], state["tool"]["position"], atol=1e-6)
    # The replay plays the holder's telemetry under R/arm/, its commands for display, and names its keys under R.
    from recorder.replay import Recording, Replayer, ReplayOptions

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    replayer = Replayer(Recording(path), "replay", ReplayOptions(speed=4.0, paused=True))
    stop = threading.Event()
    with ZenohOptions(mode="peer", listen=[endpoint]).open() as replay_session:
        thread = threading.Thread(target=replayer.run, args=(replay_session, stop), daemon=True)
        thread.start()
        try:
            with client_for(endpoint, prefix="replay") as client:
                shown = []
                client.session.declare_subscriber("replay/replay/arm/**", lambda s: shown.append(str(s.key_expr)))
                wait_status(client, "paused")
                (holder,) = [arm for arm in client.sim_info().arms if arm.name == "holder"]
                assert holder.keys["joint_states"] == "replay/arm/holder/tm/joint_states"
                client.session.put("replay/replay/control", b'{"action": "resume"}')
                client.wait_for(lambda c: c.state(arm="holder") is not None, timeout=20)
                assert client.state(arm="holder")["stamp"] > client.state(arm="holder")["original_stamp"]
                deadline = time.monotonic() + 30
                while "replay/replay/arm/holder/tc/grapple" not in shown:
                    assert time.monotonic() < deadline, shown
                    time.sleep(0.05)
        finally:
            stop.set()
            thread.join(10)


@pytest.mark.unit
def test_an_arm_sample_before_the_first_sim_info_is_held_then_recorded_and_raw_if_none_comes():
    """The translator knows another arm's keys only from ``P/sim/info``: a sample before it waits for it."""
    from era_common.wire import JointStates, ToolPose, encode
    from recorder.translate import SampleTranslator, arm_channels

    holder = {
        "joint_states": "era/arm/holder/tm/joint_states",
        "grapple_state": "era/arm/holder/tm/grapple",
        "grapple": "era/arm/holder/tc/grapple",
    }
    info = {"arms": [{"keys": {"joint_states": "era/tm/joint_states"}}, {"keys": holder | {"x": "era/arm/h/tc/x"}}]}
    assert arm_channels(info, "era") == {
        "era/arm/holder/tm/joint_states": ("tm", "joint_states"),
        "era/arm/holder/tm/grapple": ("tm", "grapple"),
        "era/arm/holder/tc/grapple": ("tc", "grapple"),
    }
    state = JointStates(
        seq=4, stamp=1.8e9, sim_time_s=1.0, joint_names=tuple(f"joint{i}" for i in range(1, 7)),
        position_rad=(0.0,) * 6, velocity_rad_s=(0.0,) * 6, effort_nm=(0.0,) * 6, target_rad=(0.0,) * 6,
        tool=ToolPose(world_p_tool_m=(0.0, 0.0, 0.0), world_q_tool_wxyz=(1.0, 0.0, 0.0, 0.0)),
    )  # fmt: skip
    payload, key = encode(state), "era/arm/holder/tm/joint_states"
    for comes in (True, False):
        translator = SampleTranslator("era")
        held = translator.sample(key, payload, None, "", 5)
        assert (held.records, held.written) == ([], 0)  # held
        if comes:
            answered = translator.sim_info(json.dumps(info).encode(), 7)
            records = answered.records
            assert answered.written == 2  # the reply and the sample it held
            assert [r.channel.topic for r in records] == ["era/sim/info", key]
            assert records[1].log_time_ns == 5 and records[1].sequence == 4
            assert records[1].channel.schema_name == "P/tm/joint_states"
        else:
            (raw,) = translator.flush().records
            assert raw.channel.topic == "era/recorder/raw" and json.loads(raw.data)["key"] == key
    assert translator.sample("era/arm/other/tm/joint_states", payload, None, "", 9).records == []  # no info yet
    translator.sim_info(json.dumps(info).encode(), 10)
    (raw,) = translator.sample("era/arm/other/tm/joint_states", payload, None, "", 11).records
    assert "not a key of an arm P/sim/info lists" in json.loads(raw.data)["reason"]


def _rotation_of(w: float, x: float, y: float, z: float) -> np.ndarray:
    """The rotation matrix of a unit quaternion."""
    from era_common.arms import world_T_from

    return world_T_from((0.0, 0.0, 0.0), (w, x, y, z))[:3, :3]
