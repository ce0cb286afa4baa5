"""The one validator of era_common.wire: derived from the types, the same for both directions, and
used for query replies too (a real sim server's replies pass, hostile ones are refused with a reason)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from era_common.link_settings import LinkSettings
from era_common.wire import (
    JSON_KINDS,
    TELEMETRY,
    AuthorityReply,
    AuthorityState,
    BadReply,
    BadSample,
    Event,
    JointStates,
    Keys,
    Rejected,
    SimInfo,
    Wrench,
    WrenchInfo,
    WrenchReading,
    check,
    dumps,
    encode,
    parse_json_sample,
    parse_telecommand,
    read_reply,
    read_sample,
)
from era_common.wire.telemetry import SAMPLES, ToolPose
from era_common.wire.validate import first_non_finite
from era_common.wrench_settings import WrenchSettings
from tests.helpers import client_for, running_server

LOWER, UPPER = np.full(6, -np.pi / 2), np.full(6, np.pi / 2)
STAMP = 1.75e9


def joint_states(**fields) -> JointStates:
    return JointStates(
        seq=3,
        stamp=STAMP,
        sim_time_s=1.5,
        joint_names=tuple(f"joint{i}" for i in range(1, 7)),
        position_rad=(0.1, 0.2, -0.2, 0.3, 0.0, 0.0),
        velocity_rad_s=(0.0,) * 6,
        effort_nm=(1.5, -20.0, 3.0, 0.0, 0.0, 0.25),
        target_rad=(0.1, 0.2, -0.2, 0.3, 0.0, 0.0),
        tool=ToolPose(world_p_tool_m=(2.1, 0.4, 1.3), world_q_tool_wxyz=(0.5, 0.5, -0.5, 0.5)),
        **fields,
    )


# -- the validator reads the types ---------------------------------------------------------------


@pytest.mark.unit
def test_a_sample_round_trips_through_encode_and_read():
    sample = joint_states()
    back = read_sample("joint_states", encode(sample))
    assert back == sample


@pytest.mark.unit
@pytest.mark.parametrize(
    ("path", "value", "reason"),
    [
        (("tool", "position", 1), "x", "'tool.position[1]' must be a number, got a string"),
        (("tool", "position"), [1.0, 2.0], "'tool.position' must be a list of 3 numbers, got a list of 2"),
        (("name", 2), "", "'name[2]' must be 1..64 printable characters"),
        (("stamp",), -1.0, "'stamp' = -1 is outside 0..2.534e+11"),
        (("tool",), None, "'tool' must be an object, got null"),
    ],
)
def test_reasons_name_the_field_path(path, value, reason):
    body = json.loads(encode(joint_states()))
    parent = body
    for step in path[:-1]:
        parent = parent[step]
    parent[path[-1]] = value
    with pytest.raises(BadSample) as exc:
        check(JointStates, body, SAMPLES)
    assert str(exc.value) == reason


@pytest.mark.unit
def test_nan_is_found_anywhere_in_a_value():
    assert first_non_finite({"a": [1.0, {"b": [0.0, math.nan]}]}) == "a[1].b[1]"
    assert first_non_finite({"a": [1.0, {"b": math.inf}], "c": -math.inf}) == "a[1].b"
    assert first_non_finite({"a": [1, "NaN", None, True, 1e308]}) is None


# -- both directions refuse NaN and infinity, unknown fields included ---------------------------------


@pytest.mark.unit
@pytest.mark.parametrize(
    ("payload", "reason"),
    [
        (b'{"seq": 5, "position": [0, 0, 0, 0, 0, 0], "extra": NaN}', "'extra' holds NaN or infinity"),
        (b'{"seq": 5, "position": [0, 0, 0, 0, 0, 0], "x": {"y": [1, Infinity]}}', "'x.y[1]' holds NaN or infinity"),
        (b'{"seq": 5, "position": [0, 0, 0, 0, 0, 0], "x": [-Infinity]}', "'x[0]' holds NaN or infinity"),
        (b'{"seq": 5, "position": [0, 0, 0, 0, 0, 0], "x": 1e999}', "'x' holds NaN or infinity"),
    ],
)
def test_the_sim_rejects_a_telecommand_with_nan_in_an_unknown_field_and_names_its_seq(payload, reason):
    with pytest.raises(Rejected) as exc:
        parse_telecommand("joints", payload, LOWER, UPPER)
    assert str(exc.value) == reason and exc.value.seq == 5
    fine = payload.replace(b"NaN", b"0").replace(b"-Infinity", b"0").replace(b"Infinity", b"0").replace(b"1e999", b"0")
    assert parse_telecommand("joints", fine, LOWER, UPPER).seq == 5  # the same command without it passes


@pytest.mark.unit
@pytest.mark.parametrize(
    ("extra", "reason"),
    [
        (b'"extra": NaN', "payload holds NaN, which is not JSON"),
        (b'"x": {"y": [1, Infinity]}', "payload holds Infinity, which is not JSON"),
        (b'"x": 1e999', "'x' is not finite"),
        (b'"x": {"y": [1, -1e999]}', "'x.y[1]' is not finite"),
        (b'"result": {"y": 1e999}', "'result.y' is not finite"),
    ],
)
def test_the_ground_drops_a_sample_with_nan_in_an_unknown_field(extra, reason):
    hostile = encode(joint_states())[:-1] + b"," + extra + b"}"
    with pytest.raises(BadSample) as exc:
        parse_json_sample("joint_states", hostile)
    assert str(exc.value) == reason


# -- query replies ----------------------------------------------------------------------------------


@pytest.mark.realtime
def test_real_replies_of_a_real_sim_server_are_read_typed():
    with running_server(cameras=False) as (_server, endpoint), client_for(endpoint) as client:
        raw = client.info()
        info = read_reply(SimInfo, raw)
        assert isinstance(info, SimInfo) and len(info.joints) == 6 and info.joints[0].name == "joint1"
        assert info.joints[0].lower_rad < 0 < info.joints[0].upper_rad
        assert isinstance(info.link, LinkSettings) and info.link.up_delay_s == 0.0
        assert read_reply(SimInfo, dumps(raw)) == info  # from the reply's bytes alike
        state = read_reply(AuthorityState, client.authority())
        assert (state.holder, state.since) == (None, None) and [a.holder for a in state.arms] == [None, None]
        assert read_reply(LinkSettings, client.link()) == LinkSettings(0.0, 0.0)
        reply = read_reply(AuthorityReply, client.claim_authority())
        assert reply.granted and reply.holder == client.operator
        captured = client.info()
    hostile = [
        (("joints", 2, "lower"), float("nan"), "reply holds NaN, which is not JSON"),
        (("joints", 2, "lower"), 10**400, "'joints[2].lower' is an integer too large for a float"),
        (("joints",), captured["joints"][:5], "'joints' must be a list of 6 objects, got a list of 5"),
        (("dh", 0, "a"), "1", "'dh[0].a' must be a number, got a string"),
        (("cameras",), [{"name": "tool"}], "missing field 'cameras[0].fovy'"),
        (("link", "loss"), 3, "'loss' must be within 0..1, got 3"),
        (("prefix",), "", "'prefix' must be 1..64 printable characters"),
        (("state_rate",), None, "'state_rate' must be a number, got null"),
    ]
    for path, value, reason in hostile:
        body = json.loads(json.dumps(captured))
        parent = body
        for step in path[:-1]:
            parent = parent[step]
        parent[path[-1]] = value
        payload = json.dumps(body).encode()  # NaN written as the literal a hostile replier would send
        with pytest.raises(BadReply) as exc:
            read_reply(SimInfo, payload)
        assert str(exc.value) == reason, path
    for payload, reason in [
        (b"[]", "reply must be a JSON object, got a list of 0"),
        (b"\xff", "reply is not UTF-8"),
        (b'{"holder": null, "since": -Infinity}', "reply holds -Infinity, which is not JSON"),
        (b'{"holder": 5, "since": null}', "'holder' must be a string, got a number"),
    ]:
        with pytest.raises(BadReply, match=reason):
            read_reply(AuthorityState, payload)


# -- the recipe of docs/extending.md: a new telemetry message is checked from its types alone -------


@pytest.mark.unit
def test_a_new_message_is_checked_from_its_types_as_docs_extending_says():
    """``P/tm/wrench``, the worked example of docs/extending.md, now a message of the contract."""
    msg = Wrench(seq=1, stamp=STAMP, sim_time_s=2.0, frame="wrist_ft", force_n=(1.0, 2.0, 3.0), torque_nm=(0.0,) * 3)
    assert read_sample("wrench", encode(msg)) == msg
    assert TELEMETRY["wrench"] is Wrench and "wrench" in JSON_KINDS
    body = json.loads(encode(msg))
    assert set(body) == {"seq", "stamp", "sim_time", "frame", "force", "torque"}
    assert Keys("arm2").tm(Wrench.kind) == "arm2/tm/wrench"
    for field, value, reason in [
        ("force", [1, 2], "'force' must be a list of 3 numbers, got a list of 2"),
        ("force", None, "'force' must be a list of 3 numbers, got null"),
        ("frame", "", "'frame' must be 1..64 printable characters"),
        ("frame", "wrist\n", "'frame' must be 1..64 printable characters"),
        ("torque", [0, 0, 1e999], "'torque[2]' is not finite"),
        ("torque", [0, "0", 0], "'torque[1]' must be a number, got a string"),
        ("sim_time", "now", "'sim_time' must be a number, got a string"),
        ("seq", -1, "'seq' is outside 0..9223372036854775807"),
    ]:
        with pytest.raises(BadSample) as exc:
            check(Wrench, body | {field: value}, SAMPLES)
        assert str(exc.value) == reason
    for missing in ("force", "torque", "frame", "sim_time"):
        with pytest.raises(BadSample, match=f"missing field '{missing}'"):
            check(Wrench, {k: v for k, v in body.items() if k != missing}, SAMPLES)
    with pytest.raises(BadSample, match="exceeds the 4096-byte limit"):
        parse_json_sample("wrench", encode(msg)[:-1] + b', "pad": "' + b"x" * 4096 + b'"}')
    with pytest.raises(BadSample, match="payload holds NaN"):
        parse_json_sample("wrench", b'{"seq": 1, "stamp": 2, "sim_time": 0, "frame": "f", "force": [NaN, 0, 0], '
                                    b'"torque": [0, 0, 0]}')  # fmt: skip


@pytest.mark.unit
def test_a_safety_stop_event_carries_the_wrench_typed_and_checked():
    reading = WrenchReading(frame="wrist_ft", force_n=(0.0, 0.0, 41.0), torque_nm=(0.1, 0.0, 0.0))
    event = Event(seq=4, stamp=STAMP, level="error", code="safety_stop", message="over", wrench=reading)
    assert read_sample("events", encode(event)) == event
    body = json.loads(encode(event))
    with pytest.raises(BadSample, match=r"'wrench.force' must be a list of 3 numbers, got a list of 1"):
        check(Event, body | {"wrench": body["wrench"] | {"force": [1.0]}}, SAMPLES)
    assert "wrench" not in json.loads(encode(Event(level="info", code="reset", message="")))  # absent, not null


@pytest.mark.unit
def test_sim_info_reads_its_wrench_or_none_and_checks_its_ranges(scene):
    from sim_server.server import ServerConfig, SimServer

    info = SimServer(ServerConfig(cameras=False), scene=scene).info()
    assert info["wrench"] == {
        "frame": "wrist_ft",
        "rate": 100.0,
        "noise_force_n": 0.02,
        "noise_torque_nm": 0.001,
        "limit_force_n": 40.0,
        "limit_torque_nm": 8.0,
    }
    assert read_reply(SimInfo, info).wrench == WrenchInfo(frame="wrist_ft", **WrenchSettings().to_json())
    assert read_reply(SimInfo, {k: v for k, v in info.items() if k != "wrench"}).wrench is None  # older servers
    assert "wrench" not in SimServer(ServerConfig(cameras=False, wrench=None), scene=scene).info()
    for field, value, reason in [
        ("rate", 0, "'wrench.rate' = 0 is outside 1..500"),
        ("noise_force_n", -0.1, "'wrench.noise_force_n' = -0.1 is outside 0..10"),
        ("limit_torque_nm", 1e6, "'wrench.limit_torque_nm' = 1e+06 is outside 0.1..200"),
        ("frame", "", "'wrench.frame' must be 1..64 printable characters"),
    ]:
        with pytest.raises(BadReply) as exc:
            read_reply(SimInfo, info | {"wrench": info["wrench"] | {field: value}})
        assert str(exc.value) == reason
