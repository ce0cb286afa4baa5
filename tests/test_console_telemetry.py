"""Telemetry checks on the ground: a malformed or hostile sample is dropped, counted per key, and
never breaks the client, its listeners, the console's refresh loop or its scene."""

from __future__ import annotations

import contextlib
import copy
import json
import logging
import re
import threading
import time

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.app import DEGREES, RADIANS, ConsoleApp, joint_table
from console.client import MAX_BAD_KEYS, MAX_CAMERAS, OTHER_KEYS
from console.scene import drawable_segments, polylines_to_segments
from console.text import task_markdown
from era_common.link_settings import LinkSettings
from era_common.wire import BadSample, check_camera_frame, parse_json_sample, telemetry
from era_common.wire.common import MAX_IMAGE_SIDE_PX, MAX_NAME_CHARS, MAX_SEQ, MAX_STAMP_S, MAX_TEXT_CHARS
from era_common.wire.telemetry import MAX_ATTACHMENT_BYTES, MAX_CUT_POINTS, MAX_CUTS, MAX_JPEG_BYTES
from era_common.zenoh_session import ZenohOptions
from tests.helpers import client_for, console_frame, free_port, running_server
from tests.helpers import eventually as wait_until  # the one wait (tests/helpers.py), by its old name here

#: Waits on the clock but bounds no time a loaded machine misses and drives no browser: beside the clock group.
pytestmark = [pytest.mark.beside_clock]

STAMP = 1.75e9
JPEG = cv2.imencode(".jpg", np.full((12, 16, 3), 128, np.uint8))[1].tobytes()


def good(kind: str) -> dict:
    """A sample of each kind as the sim server sends it."""
    header = {"seq": 3, "stamp": STAMP}
    if kind == "joint_states":
        return header | {
            "sim_time": 12.5,
            "name": [f"joint{i}" for i in range(1, 7)],
            "position": [0.1, 0.2, -0.2, 0.3, 0.0, 0.0],
            "velocity": [0.0] * 6,
            "effort": [1.5, -20.0, 3.0, 0.0, 0.0, 0.25],
            "target": [0.1, 0.2, -0.2, 0.3, 0.0, 0.0],
            "tool": {"position": [2.1, 0.4, 1.3], "wxyz": [0.5, 0.5, -0.5, 0.5]},
        }
    if kind == "task":
        return header | {
            "task": "cut",
            "state": "cutting",
            "progress": 0.4,
            "cut_length_m": 0.12,
            "deviation_rms_m": 0.0004,
            "deviation_max_m": 0.001,
            "message": "cutting along the line",
            "phase": "cutting",
            "completion": 0.3,
            "line_length_m": 0.4,
            "depth_error_max_m": 0.0002,
            "duration_s": 20.0,
            "planned_duration_s": 50.0,
        }
    if kind == "blanket":
        return header | {"cuts": [[[3.0, -0.2, 0.6], [3.0, -0.1, 0.6], [3.0, 0.0, 0.6]], [[3.0, 0.1, 0.7]]]}
    if kind == "events":
        ref = {"key": "era/tc/joints", "seq": 41, "operator": "ann@ground:12/ab12"}
        return header | {"level": "info", "code": "accepted", "message": "tc/joints accepted", "ref": ref}
    if kind == "wrench":
        force, torque = [0.01, -0.02, 0.05], [0.0, 0.002, 0.0]
        return header | {"sim_time": 12.5, "frame": "wrist_ft", "force": force, "torque": torque}
    if kind == "procedure":
        step = {"kind": "wait", "what": "wait", "state": "held", "gated": True, "planned_s": 0.0, "actual_s": None}
        hold = {"hold": 4, "reason": "gate", "proposal": "go", "since": STAMP, "message": "gate before step 0"}
        return header | {
            "name": "flap",
            "state": "held",
            "autonomy": "contact",
            "step": 0,
            "steps": [step],
            "hold": hold,
            "message": "held",
        }
    if kind == "tool":
        slots = {"slot_cutter": None, "slot_gripper": "gripper", "slot_inspector": "inspector"}
        return header | {"in_hand": "cutter", "slots": slots, "misalignment": None}
    if kind == "grapple":
        off = {"position_m": 0.759, "angle_deg": 18.3, "within": False}
        return header | {"holding": False, "misalignment": off, "last": dict(off), "approach": "pregrasp"}
    if kind == "camera":
        return {"seq": 7, "stamp": STAMP, "sim_time": 12.5, "width": 16, "height": 12}
    raise KeyError(kind)


def authority_event() -> dict:
    return good("events") | {
        "code": "authority",
        "ref": None,
        "message": "'ann' holds command authority",
        "authority": {"holder": "ann@ground:12/ab12", "since": STAMP - 5},
    }


DELETE = object()


def changed(body: dict, path: tuple, value) -> dict:
    """A deep copy of ``body`` with the field at ``path`` set to ``value`` (or deleted)."""
    body = copy.deepcopy(body)
    parent = body
    for step in path[:-1]:
        parent = parent[step]
    if value is DELETE:
        del parent[path[-1]]
    else:
        parent[path[-1]] = value
    return body


def encode(body) -> bytes:
    return json.dumps(body).encode()


def check(kind: str, body: dict) -> None:
    """Check a body through the client's own path: encoded, decoded and checked."""
    parse_json_sample(kind, encode(body))


# --------------------------------------------------------------------------------------------
# The checks, kind by kind
# --------------------------------------------------------------------------------------------

#: Bodies that pass, at the edges of what passes.
ACCEPTED = [
    ("joint_states", good("joint_states")),
    ("joint_states", changed(good("joint_states"), ("seq",), 0)),
    ("joint_states", changed(good("joint_states"), ("seq",), MAX_SEQ)),
    ("joint_states", changed(good("joint_states"), ("stamp",), 0)),
    ("joint_states", changed(good("joint_states"), ("stamp",), MAX_STAMP_S)),
    ("joint_states", changed(good("joint_states"), ("position",), [0, 1, -1, 0, 0, 2])),  # integers are numbers
    ("joint_states", changed(good("joint_states"), ("position",), [1e308, -1e308, 0, 0, 0, 0])),  # odd, finite
    ("joint_states", changed(good("joint_states"), ("name", 0), "j" * MAX_NAME_CHARS)),
    ("joint_states", changed(good("joint_states"), ("tool", "wxyz"), [1.0009, 0, 0, 0])),
    ("joint_states", good("joint_states") | {"extra": {"anything": [None, "goes"]}}),  # the contract grows
    ("task", {k: v for k, v in good("task").items() if k not in (*telemetry.TASK_EXTRA_NUMBERS, "phase")}),
    ("task", changed(good("task"), ("message",), "")),
    ("events", changed(good("events"), ("message",), "m" * MAX_TEXT_CHARS)),
    ("events", changed(good("events"), ("ref", "key"), "era/tc/" + "x" * 20_000)),  # echoes the sender's key
    ("task", changed(good("task"), ("state",), "a_state_from_a_newer_server")),
    ("task", changed(good("task"), ("progress",), 1e300)),
    ("blanket", changed(good("blanket"), ("cuts",), [])),
    ("blanket", changed(good("blanket"), ("cuts",), [[]])),
    ("blanket", changed(good("blanket"), ("cuts",), [[[0, 0, 0]]] * MAX_CUTS)),
    ("blanket", changed(good("blanket"), ("cuts",), [[[0, 0, 0]] * (MAX_CUT_POINTS // 2)] * 2)),
    ("events", good("events")),
    ("events", changed(good("events"), ("ref",), None)),
    ("events", changed(good("events"), ("ref",), {})),
    ("events", changed(good("events"), ("level",), "debug")),
    ("events", authority_event()),
    ("events", changed(authority_event(), ("authority",), {"holder": None, "since": None})),
    ("events", good("events") | {"code": "cut_done", "result": {"cut_length_m": 0.4}}),
]


@pytest.mark.unit
@pytest.mark.parametrize(("kind", "body"), ACCEPTED)
def test_good_samples_pass(kind, body):
    check(kind, body)


#: (kind, path, value, fragment of the reason)
REFUSED = [
    ("joint_states", ("seq",), DELETE, "missing field 'seq'"),
    ("joint_states", ("seq",), "1", "'seq' must be an integer, got a string"),
    ("joint_states", ("seq",), True, "'seq' must be an integer, got a boolean"),
    ("joint_states", ("seq",), 1.0, "'seq' must be an integer, got a number"),
    ("joint_states", ("seq",), -1, "'seq' is outside 0.."),
    ("joint_states", ("seq",), MAX_SEQ + 1, "'seq' is outside 0.."),
    ("joint_states", ("stamp",), "now", "'stamp' must be a number, got a string"),
    ("joint_states", ("stamp",), -0.5, "'stamp' = -0.5 is outside 0.."),
    ("joint_states", ("stamp",), MAX_STAMP_S * 1.001, "'stamp' = 2.537e+11 is outside"),
    ("joint_states", ("stamp",), 10**400, "'stamp' is an integer too large for a float"),
    ("joint_states", ("sim_time",), None, "'sim_time' must be a number, got null"),
    ("joint_states", ("position",), [0.0] * 5, "'position' must be a list of 6 numbers, got a list of 5"),
    ("joint_states", ("position",), [0.0] * 7, "got a list of 7"),
    ("joint_states", ("position",), [0.0] * 1000, "got a list of 1000"),
    ("joint_states", ("position",), [0.0] * 100_000, "bytes exceeds the 16384-byte limit"),
    ("joint_states", ("position",), "fast", "'position' must be a list of 6 numbers, got a string"),
    ("joint_states", ("position", 2), "0.1", "'position[2]' must be a number, got a string"),
    ("joint_states", ("velocity", 0), True, "'velocity[0]' must be a number, got a boolean"),
    ("joint_states", ("effort",), {"joint1": 0}, "'effort' must be a list of 6 numbers, got an object"),
    ("joint_states", ("target", 5), [0.1], "'target[5]' must be a number, got a list of 1"),
    ("joint_states", ("target",), DELETE, "missing field 'target'"),
    ("joint_states", ("name",), ["joint1"] * 5, "'name' must be a list of 6 joint names"),
    ("joint_states", ("name", 3), 4, "'name[3]' must be a string, got a number"),
    ("joint_states", ("name", 3), "", "'name[3]' must be 1..64 printable characters"),
    ("joint_states", ("name", 3), "joint\n4", "'name[3]' must be 1..64 printable characters"),
    ("joint_states", ("name", 3), "j" * (MAX_NAME_CHARS + 1), "'name[3]' is 65 characters long, more than 64"),
    ("joint_states", ("tool",), [2.1, 0.4, 1.3], "'tool' must be an object, got a list of 3"),
    ("joint_states", ("tool", "position"), [2.1, 0.4], "'tool.position' must be a list of 3 numbers"),
    ("joint_states", ("tool", "wxyz"), DELETE, "missing field 'tool.wxyz'"),
    ("joint_states", ("tool", "wxyz"), [0, 0, 0, 0], "'tool.wxyz' must be a unit quaternion, its norm is 0"),
    ("joint_states", ("tool", "wxyz"), [1.0011, 0, 0, 0], "must be a unit quaternion"),
    ("task", ("state",), DELETE, "missing field 'state'"),
    ("task", ("state",), 3, "'state' must be a string"),
    ("task", ("task",), None, "'task' must be a string, got null"),
    ("task", ("progress",), "40 %", "'progress' must be a number, got a string"),
    ("task", ("deviation_max_m",), DELETE, "missing field 'deviation_max_m'"),
    ("task", ("message",), None, "'message' must be a string, got null"),
    ("task", ("message",), "m" * 17_000, "bytes exceeds the 16384-byte limit"),
    ("events", ("message",), "m" * (MAX_TEXT_CHARS + 1), "'message' is 16385 characters long, more than 16384"),
    ("task", ("completion",), [0.3], "'completion' must be a number, got a list of 1"),
    ("task", ("phase",), 1, "'phase' must be a string"),
    ("blanket", ("cuts",), DELETE, "missing field 'cuts'"),
    ("blanket", ("cuts",), {"0": []}, "'cuts' must be a list of polylines, got an object"),
    ("blanket", ("cuts",), [5], "'cuts[0]' must be a list of points, got a number"),
    ("blanket", ("cuts", 0, 1), [3.0, -0.1], "'cuts[0][1]' must be a list of 3 numbers, got a list of 2"),
    ("blanket", ("cuts", 0, 1, 2), "0.6", "'cuts[0][1][2]' must be a number, got a string"),
    ("blanket", ("cuts",), [[[0, 0, 0]]] * (MAX_CUTS + 1), "'cuts' holds 1001 polylines, more than 1000"),
    ("blanket", ("cuts",), [[[0, 0, 0]] * (MAX_CUT_POINTS + 1)], "'cuts' holds more than 20000 points"),
    ("events", ("code",), None, "'code' must be a string, got null"),
    ("events", ("code",), DELETE, "missing field 'code'"),
    ("events", ("level",), ["info"], "'level' must be a string, got a list of 1"),
    ("events", ("message",), 42, "'message' must be a string, got a number"),
    ("events", ("ref",), "era/tc/joints", "'ref' must be an object or null, got a string"),
    ("events", ("ref", "seq"), [41], "'ref.seq' must be an integer, got a list of 1"),
    ("events", ("ref", "key"), 5, "'ref.key' must be a string"),
    ("events", ("ref", "operator"), "", "'ref.operator' must be 1..64 printable characters"),
    ("events", ("result",), [], "'result' must be an object, got a list of 0"),
    ("events", ("wrench",), [0, 0, 41], "'wrench' must be an object, got a list of 3"),
    ("wrench", ("force",), [0.0, 0.0], "'force' must be a list of 3 numbers, got a list of 2"),
    ("wrench", ("torque", 1), "0.002", "'torque[1]' must be a number, got a string"),
    ("wrench", ("frame",), DELETE, "missing field 'frame'"),
    ("wrench", ("frame",), "wrist\x00ft", "'frame' must be 1..64 printable characters"),
    ("wrench", ("force",), [0.0] * 1000, "bytes exceeds the 4096-byte limit"),
]


@pytest.mark.unit
@pytest.mark.parametrize(("kind", "path", "value", "reason"), REFUSED)
def test_malformed_fields_are_refused_with_a_reason(kind, path, value, reason):
    with pytest.raises(BadSample) as exc:
        check(kind, changed(good(kind), path, value))
    assert reason in str(exc.value)


@pytest.mark.unit
@pytest.mark.parametrize(
    ("path", "value", "reason"),
    [
        (("authority",), DELETE, "missing field 'authority'"),
        (("authority",), "ann", "'authority' must be an object, got a string"),
        (("authority", "holder"), 5, "'authority.holder' must be a string, got a number"),
        (("authority", "holder"), "a\x00b", "'authority.holder' must be 1..64 printable characters"),
        (("authority", "since"), "noon", "'authority.since' must be a number"),
        (("authority", "since"), DELETE, "missing field 'authority.since'"),
    ],
)
def test_an_authority_event_needs_its_holder(path, value, reason):
    with pytest.raises(BadSample) as exc:
        check("events", changed(authority_event(), path, value))
    assert reason in str(exc.value)


def _with_extra(body: dict, size: int) -> bytes:
    """``body`` encoded to exactly ``size`` bytes, padded in an extra field."""
    bare = len(encode(body | {"pad": ""}))
    return encode(body | {"pad": "x" * (size - bare)})


@pytest.mark.unit
@pytest.mark.parametrize(
    ("kind", "payload", "reason"),
    [
        ("joint_states", b'{"seq": 1, "stamp": NaN}', "payload holds NaN, which is not JSON"),
        ("task", b'{"seq": 1, "stamp": Infinity}', "payload holds Infinity"),
        ("events", b'{"seq": 1, "stamp": -Infinity}', "payload holds -Infinity"),
        ("joint_states", b'{"seq": 1, "stamp": 1e999}', "'stamp' is not finite"),
        ("blanket", b"\xff\xfe{}", "payload is not UTF-8: invalid start byte at byte 0"),
        ("events", '{"message": "é"}'.encode("latin-1"), "payload is not UTF-8"),
        ("task", b"not json", "payload is not valid JSON"),
        ("task", b"", "payload is not valid JSON"),
        ("events", b"[" * 30_000, "nested too deeply"),
        ("events", b'{"seq": 1' + b"0" * 5000 + b"}", "payload is not valid JSON: Exceeds the limit"),
        ("joint_states", b"[0, 0, 0, 0, 0, 0]", "payload must be a JSON object, got a list of 6"),
        ("blanket", b'"cuts"', "payload must be a JSON object, got a string"),
        ("joint_states", b"null", "payload must be a JSON object, got null"),
        ("joint_states", _with_extra(good("joint_states"), telemetry.MAX_JOINT_STATES_BYTES + 1), "-byte limit"),
        ("events", _with_extra(good("events"), telemetry.MAX_EVENT_BYTES + 1), "exceeds the 65536-byte limit"),
    ],
)
def test_payloads_that_are_no_json_object_are_refused(kind, payload, reason):
    with pytest.raises(BadSample) as exc:
        parse_json_sample(kind, payload)
    assert reason in str(exc.value)


@pytest.mark.unit
@pytest.mark.parametrize("kind", sorted(telemetry.JSON_KINDS))
def test_a_payload_at_the_size_cap_passes(kind):
    cap = telemetry.JSON_KINDS[kind].max_bytes
    assert parse_json_sample(kind, _with_extra(good(kind), cap))["seq"] == 3
    with pytest.raises(BadSample, match="limit"):
        parse_json_sample(kind, _with_extra(good(kind), cap + 1))


def attachment(**fields) -> bytes:
    return encode({k: v for k, v in (good("camera") | fields).items() if v is not DELETE})


@pytest.mark.unit
def test_camera_frames_pass_at_the_edges():
    assert check_camera_frame("tool", JPEG, attachment()) == good("camera")
    for side in (1, MAX_IMAGE_SIDE_PX):
        check_camera_frame("base", JPEG, attachment(width=side, height=side))
    check_camera_frame("x" * 32, JPEG, attachment(sim_time=DELETE))
    check_camera_frame("cam_2.left-A", b"\xff\xd8\xff" + b"\x00" * (MAX_JPEG_BYTES - 5) + b"\xff\xd9", attachment())


@pytest.mark.unit
@pytest.mark.parametrize(
    ("camera", "jpeg", "meta", "reason"),
    [
        ("tool", b"\x89PNG\r\n\x1a\n" + JPEG, attachment(), "payload is not a JPEG"),
        ("tool", JPEG[:-10], attachment(), "payload is not a JPEG"),  # truncated: no end-of-image
        ("tool", b"", attachment(), "payload is not a JPEG"),
        ("tool", b"not a jpeg", attachment(), "payload is not a JPEG"),
        ("tool", b"\xff\xd8\xff" + b"\x00" * (MAX_JPEG_BYTES - 4) + b"\xff\xd9", attachment(), "-byte limit"),
        ("tool", JPEG, None, "camera frame without its attachment"),
        ("tool", JPEG, b"\xff", "payload is not UTF-8"),
        ("tool", JPEG, b'{"seq": 1, "stamp": NaN, "width": 16, "height": 12}', "payload holds NaN"),
        ("tool", JPEG, b"[16, 12]", "payload must be a JSON object"),
        ("tool", JPEG, _with_extra(good("camera"), MAX_ATTACHMENT_BYTES + 1), "exceeds the 1024-byte limit"),
        ("tool", JPEG, attachment(seq=DELETE), "missing field 'seq'"),
        ("tool", JPEG, attachment(seq="7"), "'seq' must be an integer"),
        ("tool", JPEG, attachment(stamp=-1), "'stamp' = -1 is outside"),
        ("tool", JPEG, attachment(width="640"), "'width' must be an integer, got a string"),
        ("tool", JPEG, attachment(height=480.0), "'height' must be an integer, got a number"),
        ("tool", JPEG, attachment(width=0), "'width' is outside 1..8192"),
        ("tool", JPEG, attachment(height=MAX_IMAGE_SIDE_PX + 1), "'height' is outside 1..8192"),
        ("tool", JPEG, attachment(sim_time="soon"), "'sim_time' must be a number"),
        ("", JPEG, attachment(), "camera name must be"),
        ("tool/left", JPEG, attachment(), "camera name must be"),
        ("x" * 33, JPEG, attachment(), "camera name must be"),
        ("<b>", JPEG, attachment(), "camera name must be"),
    ],
)
def test_malformed_camera_frames_are_refused(camera, jpeg, meta, reason):
    with pytest.raises(BadSample) as exc:
        check_camera_frame(camera, jpeg, meta)
    assert reason in str(exc.value)


#: Any JSON value: what a stranger may put in a field.
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda children: st.lists(children, max_size=8) | st.dictionaries(st.text(max_size=6), children, max_size=6),
    max_leaves=30,
)


def _paths(value, prefix=()):
    """Every path into a body (object fields and list items)."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield (*prefix, key)
            yield from _paths(item, (*prefix, key))
    elif isinstance(value, list):
        for i, item in enumerate(value[:3]):
            yield (*prefix, i)
            yield from _paths(item, (*prefix, i))


BODIES = [(kind, good(kind)) for kind in telemetry.JSON_KINDS] + [("events", authority_event())]
MUTATIONS = [(kind, body, path) for kind, body in BODIES for path in _paths(body)]


@pytest.mark.unit
@settings(max_examples=200, deadline=None)
@given(st.sampled_from(MUTATIONS), JSON_VALUES)
def test_whatever_a_field_holds_the_sample_is_refused_or_the_console_can_show_it(mutation, value):
    kind, body, path = mutation
    body = changed(body, path, value)
    try:
        telemetry.JSON_KINDS[kind].check(body)
    except BadSample as exc:
        assert str(exc)
        return
    # It passed: what the console does with it must work.
    if kind == "joint_states":
        joint_table(body, DEGREES)
        joint_table(body, RADIANS)
        np.clip(np.array(body["position"]), -1.0, 1.0)
    elif kind == "task":
        task_markdown(body)
    elif kind == "blanket":
        drawable_segments(polylines_to_segments([np.array(line) for line in body["cuts"] if len(line) >= 2]))


@pytest.mark.unit
@settings(max_examples=200, deadline=None)
@given(st.sampled_from(sorted(telemetry.JSON_KINDS)), st.binary(max_size=300))
def test_any_bytes_are_refused_with_a_reason_or_parsed(kind, payload):
    try:
        assert isinstance(parse_json_sample(kind, payload), dict)
    except BadSample as exc:
        assert str(exc)


# --------------------------------------------------------------------------------------------
# Real Zenoh on loopback
# --------------------------------------------------------------------------------------------


class Publisher:
    """A Zenoh session that puts whatever it is given on ``era/tm/...``."""

    def __init__(self, options: ZenohOptions):
        self.session = options.open()

    def put(self, kind: str, payload, attachment: bytes | None = None) -> None:
        data = payload if isinstance(payload, bytes) else encode(payload)
        self.session.put(f"era/tm/{kind}", data, attachment=attachment)

    def close(self) -> None:
        self.session.close()


@contextlib.contextmanager
def loopback_pair():
    """A publisher listening on a loopback port and a ``TeleopClient`` connected to it, subscribed."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    publisher = Publisher(ZenohOptions(mode="peer", listen=[endpoint]))
    client = client_for(endpoint)
    try:
        # Until the client's subscription reached the publisher, puts go nowhere.
        deadline = time.monotonic() + 10
        while client.state() is None:
            assert time.monotonic() < deadline, "the client never received telemetry"
            publisher.put("joint_states", good("joint_states"))
            time.sleep(0.05)
        yield publisher, client
    finally:
        client.close()
        publisher.close()


@pytest.mark.realtime
def test_the_client_drops_counts_and_logs_bad_samples_once_per_key_and_survives_its_listeners(caplog, monkeypatch):
    caplog.set_level(logging.INFO, logger="era.console")
    with loopback_pair() as (pub, client):
        stored: list[tuple[str, dict]] = []
        client.add_listener(lambda kind, body: 1 / 0)  # a buggy script
        client.add_listener(lambda kind, body: stored.append((kind, body)))
        for i in range(20):
            pub.put("joint_states", b'{"seq": 1, "stamp": NaN}')
            pub.put("task", changed(good("task"), ("progress",), "half"))
            pub.put("camera/tool", b"GIF89a", attachment=attachment())
            pub.put("events", changed(good("events"), ("ref", "seq"), [i]))  # unhashable: broke the client before
            pub.put("whatever/new", b"\xff not even json")  # not in the contract: ignored
        pub.put("joint_states", changed(good("joint_states"), ("seq",), 99))
        pub.put("task", changed(good("task"), ("seq",), 99))
        pub.put("camera/tool", JPEG, attachment=attachment(seq=99))
        pub.put("events", changed(good("events"), ("seq",), 99))
        wait_until(
            lambda: (
                client.state()["seq"] == 99
                and client.task() is not None
                and client.latest_frame("tool") is not None
                and client.events()[-1:] != []
            ),
            10,
            "the good samples after the bad ones",
        )
        bad = client.bad_samples()
        assert sorted(bad) == ["era/tm/camera/tool", "era/tm/events", "era/tm/joint_states", "era/tm/task"]
        assert all(entry.count == 20 for entry in bad.values()), bad
        assert bad["era/tm/joint_states"].last_reason == "payload holds NaN, which is not JSON"
        assert bad["era/tm/task"].last_reason == "'progress' must be a number, got a string"
        assert bad["era/tm/camera/tool"].last_reason.startswith("payload is not a JPEG")
        assert bad["era/tm/events"].last_reason == "'ref.seq' must be an integer, got a list of 1"
        assert client.latest("whatever/new") is None
        # Nothing bad was stored or handed to listeners; the good samples all were, past the buggy listener.
        assert client.task()["seq"] == 99 and client.latest_frame("tool").meta["seq"] == 99
        assert [e["seq"] for e in client.events()] == [99]
        assert {kind for kind, _ in stored} == {"joint_states", "task", "camera/tool", "events"}
        assert all(body["seq"] in (3, 99) for _, body in stored)
        # Logged once per key, and the failing listener once.
        warnings = [r for r in caplog.records if r.name == "era.console.client" and r.levelno == logging.WARNING]
        assert sorted(r.getMessage().split(":")[0] for r in warnings) == sorted(
            f"dropped a bad telemetry sample on {key}" for key in bad
        )
        failures = [r for r in caplog.records if "listener" in r.getMessage()]
        assert len(failures) == 1 and failures[0].exc_info[0] is ZeroDivisionError
        # Once the minute has passed, the next bad sample on a key is logged with how many came since.
        monkeypatch.setattr("era_client.client.LOG_EVERY_S", 0.0)
        caplog.clear()
        pub.put("task", b"[]")
        pub.put("task", changed(good("task"), ("seq",), 98))
        wait_until(lambda: client.task()["seq"] == 98, 10, "the next task sample")
        assert [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING] == [
            "dropped 20 more bad telemetry samples on era/tm/task (21 in all), the last: "
            "payload must be a JSON object, got a list of 0"
        ]
        monkeypatch.undo()

        # A stranger inventing keys cannot grow the client's tables without bound.
        for i in range(MAX_CAMERAS + 5):
            pub.put(f"camera/cam{i}", JPEG, attachment=attachment())
        for i in range(MAX_BAD_KEYS + 10):
            pub.put(f"camera/bad/{i}", JPEG, attachment=attachment())
        pub.put("joint_states", changed(good("joint_states"), ("seq",), 100))
        wait_until(lambda: client.state()["seq"] == 100, 10, "the samples on invented keys")
        assert client.latest_frame(f"cam{MAX_CAMERAS - 2}") is not None  # 'tool' took one place
        assert client.latest_frame(f"cam{MAX_CAMERAS - 1}") is None
        bad = client.bad_samples()
        assert len(bad) == MAX_BAD_KEYS + 1
        assert bad[f"era/tm/camera/cam{MAX_CAMERAS - 1}"].last_reason == f"more than {MAX_CAMERAS} cameras"
        assert bad[OTHER_KEYS].count > 0


@pytest.mark.realtime
def test_hostile_wrench_samples_from_a_stranger_are_dropped_counted_and_the_good_one_kept():
    with loopback_pair() as (pub, client):
        pub.put("wrench", good("wrench"))
        wait_until(lambda: client.latest("wrench") is not None, 10, "a good wrench sample")
        hostile = [
            b'{"seq": 4, "stamp": 2, "sim_time": 1, "frame": "f", "force": [Infinity, 0, 0], "torque": [0, 0, 0]}',
            encode(changed(good("wrench"), ("force",), [1, 2])),
            encode(changed(good("wrench"), ("torque",), {"x": 1})),
            encode(changed(good("wrench"), ("frame",), "")),
            encode(changed(good("wrench"), ("seq",), -5)),
            encode(changed(good("wrench"), ("sim_time",), DELETE)),
            b"\xff" * 64,
            encode(changed(good("wrench"), ("force",), [0.0] * 2000)),  # over the 4 KiB cap
        ]
        for payload in hostile:
            pub.put("wrench", payload)
        pub.put("wrench", changed(good("wrench"), ("seq",), 99))
        wait_until(lambda: client.latest("wrench")["seq"] == 99, 10, "the good sample after the hostile ones")
        bad = client.bad_samples()["era/tm/wrench"]
        assert bad.count == len(hostile)
        assert bad.last_reason == "payload of 10112 bytes exceeds the limit"
        assert client.latest("wrench") == changed(good("wrench"), ("seq",), 99)  # nothing hostile was kept


def _console_log(caplog) -> list[logging.LogRecord]:
    """What went wrong in the console: errors and exceptions under ``era.console``."""
    return [
        r for r in caplog.records if r.name.startswith("era.console") and (r.levelno >= logging.ERROR or r.exc_info)
    ]


@pytest.mark.realtime
@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # ±1e308 differences: inf, as meant
def test_odd_values_that_pass_the_checks_do_not_break_the_console(caplog):
    caplog.set_level(logging.INFO, logger="era.console")
    with loopback_pair() as (pub, client):
        app = ConsoleApp(client, port=0)
        try:
            huge = [1e308, -1e308, 1e308, -1e308, 5e15, -5e15]
            sliders = [(s.min, s.max) for s in app.sliders]
            for seq in range(10, 30):  # sign flips: drawn-pose differences overflow to infinity
                sign = 1 if seq % 2 else -1
                pub.put(
                    "joint_states",
                    changed(changed(good("joint_states"), ("seq",), seq), ("position",), [sign * v for v in huge])
                    | {"target": huge, "velocity": huge, "effort": huge, "name": ["<b>j</b>", *"23456"]},
                )
                time.sleep(0.02)
            pub.put("task", good("task") | {"progress": 1e308, "cut_length_m": 1e308, "completion": -1e308})
            far = [[1e308, 1e308, 1e308], [-1e308, 0, 0], [3e38, 0, 0], [1e6, 0, 0]]
            pub.put("blanket", good("blanket") | {"cuts": [good("blanket")["cuts"][0], far, [[1e308, 0, 0]] * 5]})
            pub.put("events", good("events") | {"stamp": MAX_STAMP_S, "message": "<script>alert(1)</script>"})
            holder = "<img src=x onerror=alert(1)>"
            pub.put("events", changed(authority_event(), ("authority", "holder"), holder) | {"seq": 4})
            pub.put("camera/tool", JPEG, attachment=attachment(width=MAX_IMAGE_SIDE_PX, stamp=0))
            wait_until(lambda: app.task_progress.value == 100.0, 10, "the task panel")
            wait_until(lambda: "+inf" in app.joint_readout.content, 10, "the joint readout (1e308 rad in degrees)")
            wait_until(lambda: app.scene.cuts_handle is not None, 10, "the cuts drawn")
            wait_until(lambda: "&lt;img" in app.authority_status.content, 10, "the authority panel")
            wait_until(lambda: "&lt;script&gt;" in app.event_log.content, 10, "the event log")
            header, jpeg = console_frame(app.url, lambda h: h["camera"] == "tool" and h["seq"] == 7)
            assert jpeg == JPEG and header["width"] == MAX_IMAGE_SIDE_PX
            # Only the sane polyline is drawn: 2 segments, on the blanket.
            points = app.scene.cuts_handle.points
            assert points.shape == (2, 2, 3) and np.all(np.isfinite(points)) and np.abs(points).max() < 10
            assert "&lt;b&gt;j&lt;/b&gt;" in app.joint_readout.content
            assert np.all(np.isfinite(app.scene.arm_q))
            # The sliders and the ghost stay within the joint limits; the planner still answers.
            assert all(lo <= s.value <= hi for s, (lo, hi) in zip(app.sliders, sliders, strict=True))
            app.gizmo.set_uv("start", (-0.1, 0.0))
            start = tuple(app.gizmo.point("start"))
            wait_until(lambda: app.gizmo.result.start_m == start, 60, "the planner's answer")
            assert app.gizmo.checker_alive
            time.sleep(0.5)  # a few more refreshes over it all
            assert app.is_running
            assert _console_log(caplog) == []
        finally:
            app.close()


#: (key after ``era/tm/``, payload, attachment): what a hostile publisher puts.
JS, TASK, EVENT = good("joint_states"), good("task"), good("events")
HOSTILE = [
    ("joint_states", b'{"seq": 0, "stamp": NaN, "position": [NaN, 0, 0, 0, 0, 0]}', None),
    ("joint_states", encode(changed(JS, ("position",), ["0"] * 6)), None),
    ("joint_states", encode(changed(JS, ("position",), [0.0] * 200_000)), None),  # a huge array
    ("joint_states", b"\xc3\x28" + encode(JS), None),  # not UTF-8
    ("joint_states", encode([JS]), None),
    ("camera/tool", b"\x00" * 5000, attachment()),
    ("camera/tool", JPEG[: len(JPEG) // 2], attachment()),  # a truncated JPEG
    ("camera/tool", JPEG, None),
    ("camera/tool", JPEG, b'{"seq": 1, "stamp": NaN, "width": 16, "height": 12}'),
    ("camera/tool", JPEG, attachment(width="wide")),
    ("task", encode(changed(TASK, ("state",), {"evil": True})), None),
    ("task", b'{"seq": 1, "stamp": 2, "progress": Infinity}', None),
    ("task", b"\xff" * 100, None),
    ("blanket", encode(changed(good("blanket"), ("cuts",), [[[0.0, 0.0, 0.0]] * (MAX_CUT_POINTS + 1)])), None),
    ("blanket", b'{"seq": 5, "stamp": 2, "cuts": [[[NaN, 0, 0]]]}', None),
    ("blanket", encode(changed(good("blanket"), ("cuts",), "all of them")), None),
    ("events", encode(changed(EVENT, ("ref", "seq"), {"x": 1})), None),
    ("events", encode(changed(authority_event(), ("authority",), DELETE)), None),
    ("events", encode(changed(EVENT, ("message",), "m" * 20_000)), None),
    ("events", b'{"seq": 9, "stamp": NaN, "code": "x", "level": "info", "message": ""}', None),
    ("wrench", encode(changed(good("wrench"), ("force",), [1e3, "1e3", 0])), None),
    ("wrench", b'{"seq": 2, "stamp": 2, "sim_time": 1, "frame": "f", "force": [NaN, 0, 0], "torque": [0, 0, 0]}', None),
]
HOSTILE_KEYS = sorted({f"era/tm/{kind}" for kind, _, _ in HOSTILE})


@pytest.mark.process
@pytest.mark.realtime
def test_a_hostile_publisher_beside_a_real_sim_server_never_breaks_the_console(caplog):
    caplog.set_level(logging.INFO, logger="era.console")
    with (
        running_server(LinkSettings(0.0, 0.0), camera_fps=5.0, camera_width=160, camera_height=120) as (_server, ep),
        client_for(ep) as console_client,
    ):
        hostile = Publisher(ZenohOptions(mode="peer", connect=[ep]))
        stored: list[tuple[str, dict]] = []
        console_client.add_listener(lambda kind, body: stored.append((kind, copy.deepcopy(body))))
        app = ConsoleApp(console_client, port=0)
        stop = threading.Event()
        sent = dict.fromkeys(HOSTILE_KEYS, 0)

        def flood():
            while not stop.is_set():
                for kind, payload, meta in HOSTILE:
                    sent[f"era/tm/{kind}"] += 1  # counted before it goes: the client may count it first
                    hostile.put(kind, payload, attachment=meta)
                stop.wait(0.2)

        flooder = threading.Thread(target=flood, daemon=True)
        try:
            wait_until(lambda: console_client.state() is not None, 20, "telemetry")
            wait_until(lambda: console_client.latest_frame("tool") is not None, 30, "a tool camera frame")
            # More frames and states: nothing the sim server sends is refused.
            states, frames = console_client.state()["seq"], console_client.latest_frame("tool").meta["seq"]
            wait_until(
                lambda: console_client.state()["seq"] >= states + 20
                and console_client.latest_frame("tool").meta["seq"] >= frames + 3,
                30,
                "20 more joint states and 3 more tool frames",
            )
            assert console_client.bad_samples() == {}
            assert not app.rejected_log.visible
            flooder.start()
            wait_until(lambda: sorted(console_client.bad_samples()) == HOSTILE_KEYS, 20, "the hostile samples")
            # While the flood goes on, the console follows the real arm.
            goal = [0.3, 0.2, -0.2, 0.1, 0.0, 0.0]
            seq = console_client.move_joints(goal)
            assert console_client.wait_for_event(ref_seq=seq, timeout=10)["code"] == "accepted"
            target_row = re.compile(r"\| joint1 \| [+-]\d+\.\d{2} \| \+17\.19 \|")  # 0.3 rad, in degrees
            wait_until(lambda: target_row.search(app.joint_readout.content), 30, "the new target shown")
            wait_until(lambda: np.abs(app.scene.arm_q - goal).max() < 2e-3, 30, "the arm drawn where it went")
            seq_before, frame_before = console_client.state()["seq"], console_client.latest_frame("tool").meta["seq"]
            wait_until(lambda: console_client.state()["seq"] > seq_before, 10, "joint states during the flood")
            assert "data-state='live'" in app.banner.content
            _header, shown = console_frame(app.url, lambda h: h["camera"] == "tool" and h["seq"] > frame_before)
            assert shown.startswith(b"\xff\xd8\xff") and shown.endswith(b"\xff\xd9")
            # One line per key that had bad samples, with its count.
            wait_until(lambda: app.rejected_log.content.count("era-rejected-key") == len(HOSTILE_KEYS), 5, "lines")
            assert app.rejected_log.visible and "Telemetry rejected" in app.rejected_log.content
            counts = console_client.bad_samples()
            off = {k: (counts[k].count, sent[k]) for k in HOSTILE_KEYS if not 2 <= counts[k].count <= sent[k]}
            assert not off, f"(counted, sent) out of 2..sent: {off}"
            for key in HOSTILE_KEYS:
                assert f"{key}: " in app.rejected_log.content
        finally:
            stop.set()
            if flooder.is_alive():
                flooder.join(5)
            app.close()
            hostile.close()
    # Nothing hostile was stored: every sample the client kept is one the sim server sent.
    assert stored
    for kind, body in stored:
        if kind.startswith("camera/"):
            assert {"seq", "stamp", "sim_time", "width", "height"} <= set(body) and body["width"] == 160
        else:
            telemetry.JSON_KINDS[kind.rsplit("/", 1)[-1]].check(body)  # another arm's: arm/<arm>/<kind>
            assert body.get("message") != "m" * 20_000 and body.get("position") != ["0"] * 6
    assert {kind for kind, _ in stored} >= {"joint_states", "task", "blanket", "events", "camera/tool"}
    # The refresh loop logged no exception, and each key's bad samples were logged once.
    assert _console_log(caplog) == []
    warnings = [r.getMessage() for r in caplog.records if r.name == "era.console.client"]
    assert len(warnings) == len(HOSTILE_KEYS), warnings
