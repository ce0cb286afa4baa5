"""Typed messages: the schema files are the code's, and every message a real sim server sends (and
every telecommand the client sends) fits its schema; the telecommand registry drives parsing."""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

import numpy as np
import pytest

from era_common import schemas
from era_common.wire import (
    TELECOMMANDS,
    CutAbortCommand,
    JointStates,
    Keys,
    Rejected,
    SimInfo,
    TelecommandMessage,
    ToolPose,
    parse_telecommand,
    wire,
)
from era_common.wire.telecommands import CUT_ACTIONS
from era_common.zenoh_session import ZenohOptions
from tests.helpers import client_for, eventually, running_server

SCHEMA_DIR = Path(__file__).resolve().parents[1] / "docs" / "schemas"
LOWER, UPPER = np.full(6, -3.0), np.full(6, 3.0)
JSON_TYPES = {
    "object": dict,
    "array": list,
    "string": str,
    "boolean": bool,
    "null": type(None),
    "integer": int,
    "number": (int, float),
}


def schema_errors(value, schema: dict, where: str = "$") -> list[str]:
    """Check ``value`` against the JSON Schema subset ``era_common.wire.codec`` writes (``jsonschema`` is not
    a dependency): type, enum, anyOf, properties/required, items, min/maxItems, min/maxLength, minimum/maximum."""
    if "anyOf" in schema:
        options = [schema_errors(value, option, where) for option in schema["anyOf"]]
        return [] if any(not o for o in options) else [f"{where}: fits no anyOf option: {options}"]
    if "enum" in schema and value not in schema["enum"]:
        return [f"{where}: {value!r} not in {schema['enum']}"]
    kind = schema.get("type")
    if kind is not None:
        is_bool = isinstance(value, bool)
        if not isinstance(value, JSON_TYPES[kind]) or (is_bool and kind in ("integer", "number")):
            return [f"{where}: {type(value).__name__} is not {kind}"]
    errors = []
    if isinstance(value, dict):
        errors += [f"{where}: missing '{name}'" for name in schema.get("required", []) if name not in value]
        for name, sub in schema.get("properties", {}).items():
            if name in value:
                errors += schema_errors(value[name], sub, f"{where}.{name}")
    if isinstance(value, list):
        if not schema.get("minItems", 0) <= len(value) <= schema.get("maxItems", len(value)):
            errors.append(f"{where}: {len(value)} items")
        for i, item in enumerate(value):
            errors += schema_errors(item, schema.get("items", {}), f"{where}[{i}]")
    if isinstance(value, str) and not schema.get("minLength", 0) <= len(value) <= schema.get("maxLength", len(value)):
        errors.append(f"{where}: {len(value)} characters")
    is_number = isinstance(value, int | float) and not isinstance(value, bool)
    if is_number and not schema.get("minimum", value) <= value <= schema.get("maximum", value):
        errors.append(f"{where}: {value} out of range")
    return errors


def load(name: str) -> dict:
    return json.loads((SCHEMA_DIR / name).read_text(encoding="utf-8"))


# -- schema files ------------------------------------------------------------------------------


@pytest.mark.unit
def test_schema_files_are_generated_from_the_code():
    assert schemas.stale(SCHEMA_DIR) == [], "run: python -m era_common.schemas --write docs/schemas"
    names = {p.name for p in SCHEMA_DIR.glob("*.json")}
    assert {"tm.joint_states.json", "tm.events.json", "tc.joints.json", "tc.cut.start.json", "sim.link.json"} <= names


@pytest.mark.unit
def test_a_stale_or_stray_schema_file_is_found(tmp_path):
    schemas.write(tmp_path)
    assert schemas.stale(tmp_path) == []
    (tmp_path / "tm.task.json").write_text("{}\n")
    (tmp_path / "tm.old.json").write_text("{}\n")
    (tmp_path / "tc.stop.json").unlink()
    assert schemas.stale(tmp_path) == [
        "tc.stop.json: missing",
        "tm.old.json: not generated from the code",
        "tm.task.json: out of date",
    ]


@pytest.mark.unit
def test_schemas_say_the_contract_wire_names_lengths_and_ranges():
    joint_states = load("tm.joint_states.json")
    assert joint_states["required"] == [
        "seq", "stamp", "sim_time", "name", "position", "velocity", "effort", "target", "tool",
    ]  # fmt: skip
    assert joint_states["properties"]["position"]["minItems"] == joint_states["properties"]["position"]["maxItems"] == 6
    assert joint_states["properties"]["tool"]["properties"]["wxyz"]["maxItems"] == 4
    assert load("tm.events.json")["properties"]["level"]["enum"] == ["info", "warning", "error"]
    assert load("tc.cut.start.json")["required"] == ["action", "start", "end"]  # speed has a default
    assert load("sim.link.json")["properties"]["loss"] | {} == {
        "description": "fraction of messages dropped", "type": "number", "maximum": 1.0, "minimum": 0.0,
    }  # fmt: skip


@pytest.mark.unit
def test_the_checker_catches_what_the_schemas_forbid():
    schema = load("tm.joint_states.json")
    good = JointStates(
        seq=3,
        stamp=1.5e9,
        sim_time_s=1.0,
        joint_names=tuple(f"joint{i}" for i in range(1, 7)),
        position_rad=(0.0,) * 6,
        velocity_rad_s=(0.0,) * 6,
        effort_nm=(0.0,) * 6,
        target_rad=(0.0,) * 6,
        tool=ToolPose(world_p_tool_m=(1.0, 2.0, 3.0), world_q_tool_wxyz=(1.0, 0.0, 0.0, 0.0)),
    ).to_json()
    assert schema_errors(good, schema) == []
    assert JointStates.from_json(good).tool.world_p_tool_m == (1.0, 2.0, 3.0)
    for bad in (
        good | {"position": [0.0] * 5},
        good | {"seq": -1},
        good | {"seq": True},
        good | {"tool": {"position": [0, 0, 0]}},
        {k: v for k, v in good.items() if k != "stamp"},
    ):
        assert schema_errors(bad, schema), bad


# -- a real run ---------------------------------------------------------------------------------


@pytest.mark.process
@pytest.mark.realtime
def test_every_message_of_a_real_run_fits_its_schema(scene):
    """Joint states, task (idle and a cut's), blanket, wrench, events (accepted, rejected, authority, cut),
    camera attachments (cameras on at 64x48 when the machine renders), replies, sent telecommands."""
    tm_schemas = {kind: load(f"tm.{kind}.json") for kind in ("joint_states", "task", "blanket", "events", "wrench")}
    attachment_schema = load("tm.camera.attachment.json")
    seen: dict[str, list] = {}
    lock = threading.Lock()
    config = {"camera_width": 64, "camera_height": 48, "camera_fps": 10}
    with running_server(**config) as (server, endpoint), client_for(endpoint) as client:
        keys = Keys()
        with ZenohOptions(mode="peer", connect=[endpoint]).open() as session:

            def record(sample):
                kind = str(sample.key_expr)[len("era/tm/") :]
                attachment = None if sample.attachment is None else sample.attachment.to_bytes()
                with lock:
                    seen.setdefault(kind, []).append((sample.payload.to_bytes(), attachment))

            subscriber = session.declare_subscriber(keys.telemetry, record)
            client.wait_for(lambda c: c.state() is not None and c.task() is not None, timeout=20)
            # The events below are one-shot: send them once this session hears the telemetry itself.
            eventually(lambda: "joint_states" in seen, 20, "the subscriber hearing telemetry")
            reply = client.claim_authority()
            assert schema_errors(reply, load("sim.authority.reply.json")) == []
            assert schema_errors(client.authority(), load("sim.authority.json")) == []
            assert schema_errors(client.link(), load("sim.link.json")) == []
            info = client.info()
            assert schema_errors(info, load("sim.info.json")) == []
            assert SimInfo.from_json(info).to_json() == info  # typed both ways, nothing lost
            accepted = client.move_joints([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
            rejected = client.abort_cut()  # no cut runs
            b = scene.blanket
            cut = client.start_cut(b.from_plane([-0.1, 0.0, 0.0]), b.from_plane([0.1, 0.0, 0.0]))
            client.set_link(loss=2.0)  # a rejected control-plane put
            for seq, code in ((accepted, "accepted"), (rejected, "rejected")):
                assert client.wait_for_event(ref_seq=seq, timeout=20)["code"] == code
            assert client.wait_for_event(ref_seq=cut, timeout=30)["code"] == "accepted"
            client.wait_for_event("cut_started", timeout=30)
            client.wait_for(lambda c: c.task()["state"] != "idle" and "phase" in c.task(), timeout=20)
            stop = client.stop()  # cancels the cut
            assert client.wait_for_event(ref_seq=stop, timeout=20)["code"] == "accepted"
            client.wait_for(lambda c: any(e["code"] == "rejected" for e in c.events() if e["ref"]
                                          and e["ref"]["key"] == keys.sim_link), timeout=20)  # fmt: skip
            client.wait_for(lambda c: c.rate_hz("blanket") > 0, timeout=20)
            subscriber.undeclare()
        sent = client.sent_commands()
        cameras = server.cameras_active

    problems = []
    for kind, schema in tm_schemas.items():
        assert seen.get(kind), f"no {kind} sample"
        for payload, _ in seen[kind]:
            problems += [f"{kind}: {e}" for e in schema_errors(json.loads(payload), schema)]
    frames = [(k, a) for k, items in seen.items() if k.startswith("camera/") for _, a in items]
    if cameras:
        assert {k for k, _ in frames} == {"camera/tool", "camera/base"}
    for kind, attachment in frames:
        problems += [f"{kind}: {e}" for e in schema_errors(json.loads(attachment), attachment_schema)]
    events = [json.loads(p) for p, _ in seen["events"]]
    assert {"accepted", "rejected", "authority", "cut_started"} <= {e["code"] for e in events}
    assert any("phase" in json.loads(p) for p, _ in seen["task"]), "no task sample of a cut"
    for command in sent:
        name = command.key.rsplit("/", 1)[1]
        action = command.payload.get("action")
        problems += [f"{command.key}: {e}" for e in schema_errors(command.payload, load(
            f"tc.{name}{'.' + action if action else ''}.json"))]  # fmt: skip
    assert problems == []


# -- the telecommand registry -------------------------------------------------------------------


@pytest.fixture()
def with_ping():
    """A copy of the registry with a throwaway telecommand ``tc/ping`` (``payload``: a string)."""

    @dataclass(frozen=True, kw_only=True)
    class PingCommand(TelecommandMessage):
        key: ClassVar[str] = "ping"

        payload: str = wire(doc="echoed")

        @classmethod
        def parse(cls, obj, header, limits):
            if not isinstance(obj.get("payload"), str):
                raise Rejected("'payload' must be a string")
            return cls(**header, payload=obj["payload"])

    registry = TELECOMMANDS.copy()
    registry.register(PingCommand)
    return registry, PingCommand


@pytest.mark.unit
def test_the_registry_lists_keys_actions_and_parses_through_each_class(with_ping):
    registry, ping = with_ping
    contract = ("joints", "cut", "stop", "tool_pose", "heartbeat", "tool", "fold", "grapple", "procedure")
    assert TELECOMMANDS.names == contract and registry.names == (*contract, "ping")
    assert CUT_ACTIONS == ("start", "abort", "resume")
    cmd = parse_telecommand("ping", b'{"seq": 4, "payload": "hi"}', LOWER, UPPER, registry)
    assert isinstance(cmd, ping) and cmd.seq == 4 and cmd.payload == "hi"
    assert cmd.to_json() == {"seq": 4, "payload": "hi"}
    valid = "tc/joints, tc/cut, tc/stop, tc/tool_pose, tc/heartbeat, tc/tool, tc/fold, tc/grapple, tc/procedure"
    with pytest.raises(Rejected, match=rf"'tc/ping'; valid: {valid}$"):
        parse_telecommand("ping", b"{}", LOWER, UPPER)  # the contract's registry does not know it
    with pytest.raises(Rejected, match=rf"valid: {valid}, tc/ping$"):
        parse_telecommand("pong", b"{}", LOWER, UPPER, registry)
    with pytest.raises(Rejected, match=r"unknown cut action 'zap'; valid: start, abort, resume$"):
        parse_telecommand("cut", b'{"action": "zap"}', LOWER, UPPER, registry)
    with pytest.raises(ValueError, match="registered already"):
        registry.register(ping)
    assert Keys("arm2").tc("cut") == "arm2/tc/cut" == Keys("arm2").tc(CutAbortCommand)
    with pytest.raises(ValueError, match="unknown telecommand 'ping'; valid: joints, cut, stop, tool_pose"):
        Keys().tc("ping")


@pytest.mark.realtime
def test_a_registered_command_the_server_does_not_handle_is_rejected_as_unhandled(with_ping):
    registry, _ping = with_ping
    with running_server(cameras=False) as (server, endpoint), client_for(endpoint) as client:
        server.telecommands = registry
        client.wait_for(lambda c: c.state() is not None, timeout=20)
        client.send_raw("ping", b'{"seq": 77, "payload": "hi"}')
        client.send_raw("ping", b'{"seq": 78, "payload": 5}')
        unhandled = client.wait_for_event(ref_seq=77, timeout=20)
        bad = client.wait_for_event(ref_seq=78, timeout=20)
        seq = client.move_joints([0.0] * 6)
        assert client.wait_for_event(ref_seq=seq, timeout=20)["code"] == "accepted"  # the server runs on
    assert unhandled["code"] == "rejected"
    assert unhandled["message"] == (
        "tc/ping rejected: unhandled telecommand tc/ping (PingCommand): this server does not handle it"
    )
    assert unhandled["ref"] == {"key": "era/tc/ping", "seq": 77, "operator": None}
    assert bad["code"] == "rejected" and bad["message"] == "tc/ping rejected: 'payload' must be a string"
