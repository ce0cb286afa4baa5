"""Checks of every telemetry sample (``P/tm/**``) before the ground client stores it.

The sim server is not the only program that may put on ``P/tm/**``: anyone on the Zenoh network
can. ``TeleopClient`` therefore stores a sample only when it has the shape docs/protocol.md gives
it, as far as the console and scripts read it: a UTF-8 JSON object (NaN and Infinity literals are
not JSON and are refused), with each field of the right type and length, numbers finite, strings
and lists within size caps. Anything else raises ``BadSample`` with a short reason that quotes
none of the sender's data unescaped (it is shown in the console).

One check per kind, taking the parsed body and returning nothing (``check_camera_frame`` returns
the attachment metadata). They check types, lengths and the few ranges that make a sample
unreadable (``seq``, ``stamp``, image sides, a unit quaternion); odd values otherwise pass (a joint
far beyond its limits, a cut far off the blanket, a progress of 1e300) and the console copes with
them. ``JSON_KINDS``, ``parse_json_sample`` and ``check_camera_frame`` are all the client uses.

The typed messages (``era_common.messages``) are the payloads' one definition: the caps of
names, texts, cuts, image sides, ``seq`` and ``stamp`` are theirs, ``JSON_KINDS`` is keyed by
their ``kind`` and names each kind's message, and the task's numbers are read off
``TaskStatus``'s fields. The checks stay here, by hand, for what a schema cannot say or say as
clearly: a reason that names the field, a unit quaternion, a total of points, a JPEG's markers.

Units are the contract's: rad, rad/s, N·m, m, s; positions in the world frame (= D-H frame 0);
quaternions ``wxyz``, scalar first; ``stamp`` Unix wall-clock seconds.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from era_common.codec import wire_fields
from era_common.kinematics import N_JOINTS
from era_common.messages import (
    MAX_CUT_POINTS,
    MAX_CUTS,
    MAX_IMAGE_SIDE_PX,
    MAX_NAME_CHARS,
    MAX_SEQ,
    MAX_STAMP_S,
    MAX_TEXT_CHARS,
    BlanketState,
    CameraAttachment,
    Event,
    JointStates,
    JointVector,
    Pixels,
    TaskStatus,
    Telemetry,
)
from era_common.protocol import shown

#: Longest JSON payload accepted per kind (bytes); longer ones are refused unparsed.
MAX_JOINT_STATES_BYTES = 16 * 1024
MAX_TASK_BYTES = 16 * 1024
MAX_EVENT_BYTES = 64 * 1024
MAX_BLANKET_BYTES = 2 * 1024 * 1024
#: Camera frames: the JPEG bytes and the attachment (the image sides' cap is the message's).
MAX_JPEG_BYTES = 8 * 1024 * 1024
MAX_ATTACHMENT_BYTES = 1024
#: A tool quaternion is a unit quaternion to within this.
UNIT_QUATERNION_TOL = 1e-3
#: Camera names: what a key chunk and the console's labels hold safely.
CAMERA_NAME = re.compile(r"[A-Za-z0-9_.-]{1,32}")

JPEG_SOI = b"\xff\xd8\xff"  # start of image, then the first marker's 0xFF
JPEG_EOI = b"\xff\xd9"  # end of image


class BadSample(ValueError):  # noqa: N818 - a sample, as the client counts them
    """A telemetry sample that is not stored; ``str(exc)`` is the reason (short, safe to show)."""


# --------------------------------------------------------------------------------------------
# JSON payloads and field helpers
# --------------------------------------------------------------------------------------------


def _refuse_constant(name: str):
    raise BadSample(f"payload holds {name}, which is not JSON")


def shown_key(key: str) -> str:
    """A key as logs and the console may show it: non-printable characters escaped, at most 120."""
    return shown(key, 120)


def decode_json_object(payload: bytes, max_bytes: int) -> dict[str, Any]:
    """A UTF-8 JSON object of at most ``max_bytes`` bytes, else ``BadSample``."""
    if len(payload) > max_bytes:
        raise BadSample(f"payload of {len(payload)} bytes exceeds the {max_bytes}-byte limit")
    try:
        obj = json.loads(payload.decode("utf-8"), parse_constant=_refuse_constant)
    except UnicodeDecodeError as exc:
        raise BadSample(f"payload is not UTF-8: {exc.reason} at byte {exc.start}") from None
    except RecursionError:
        raise BadSample("payload is not valid JSON: nested too deeply") from None
    except BadSample:
        raise
    except ValueError as exc:  # JSONDecodeError, and integers beyond Python's digit limit
        raise BadSample(f"payload is not valid JSON: {str(exc)[:120]}") from None
    if not isinstance(obj, dict):
        raise BadSample(f"payload must be a JSON object, got {_type(obj)}")
    return obj


def _type(value: Any) -> str:
    """The JSON name of a value's type, for reasons."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "a boolean"
    if isinstance(value, int | float):
        return "a number"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, list):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "an object"
    return type(value).__name__


def _number(value: Any, field: str, low: float = -math.inf, high: float = math.inf) -> float:
    """A JSON number (not a boolean) as a finite float within ``[low, high]``."""
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise BadSample(f"'{field}' must be a number, got {_type(value)}")
    try:
        number = float(value)
    except OverflowError:
        raise BadSample(f"'{field}' is an integer too large for a float") from None
    if not math.isfinite(number):
        raise BadSample(f"'{field}' is not finite")
    if not low <= number <= high:
        raise BadSample(f"'{field}' = {number:.4g} is outside {low:.4g}..{high:.4g}")
    return number


def _integer(value: Any, field: str, low: int, high: int) -> int:
    if not isinstance(value, int) or isinstance(value, bool):
        raise BadSample(f"'{field}' must be an integer, got {_type(value)}")
    if not low <= value <= high:
        raise BadSample(f"'{field}' is outside {low}..{high}")
    return value


def _text(value: Any, field: str, max_chars: int = MAX_NAME_CHARS, *, nullable: bool = False) -> None:
    """A string of at most ``max_chars`` characters (``None`` too when ``nullable``)."""
    if value is None and nullable:
        return
    if not isinstance(value, str):
        raise BadSample(f"'{field}' must be a string, got {_type(value)}")
    if len(value) > max_chars:
        raise BadSample(f"'{field}' is {len(value)} characters long, more than {max_chars}")


def _name(value: Any, field: str, *, nullable: bool = False) -> None:
    """A name: 1..``MAX_NAME_CHARS`` printable characters."""
    _text(value, field, nullable=nullable)
    if value is not None and (not value or not value.isprintable()):
        raise BadSample(f"'{field}' must be 1..{MAX_NAME_CHARS} printable characters")


def _vector(value: Any, field: str, length: int) -> None:
    """A list of ``length`` finite numbers."""
    if not isinstance(value, list) or len(value) != length:
        raise BadSample(f"'{field}' must be a list of {length} numbers, got {_type(value)}")
    for i, v in enumerate(value):
        _number(v, f"{field}[{i}]")


def _required(body: dict, field: str, prefix: str = "") -> Any:
    if field not in body:
        raise BadSample(f"missing field '{prefix}{field}'")
    return body[field]


def _optional(body: dict, field: str, check: Callable[[Any, str], Any], prefix: str = "") -> None:
    if field in body:
        check(body[field], prefix + field)


def _stamp(value: Any, field: str = "stamp") -> float:
    return _number(value, field, 0.0, MAX_STAMP_S)


def _header(body: dict) -> None:
    """``seq`` (an integer counting up from 0) and ``stamp`` (Unix s): every JSON sample has them."""
    _integer(_required(body, "seq"), "seq", 0, MAX_SEQ)
    _stamp(_required(body, "stamp"))


# --------------------------------------------------------------------------------------------
# One check per kind
# --------------------------------------------------------------------------------------------


#: ``P/tm/joint_states`` fields of one number per joint (``JointStates``'s ``JointVector`` fields).
JOINT_VECTORS = tuple(f.name for f in wire_fields(JointStates) if f.type == JointVector)
#: Camera attachment fields of a whole number of pixels (``CameraAttachment``'s ``Pixels`` fields).
IMAGE_SIDES = tuple(f.name for f in wire_fields(CameraAttachment) if f.type == Pixels)


def check_joint_states(body: dict) -> None:
    """``P/tm/joint_states``: the arm's state when it was sampled onboard.

    ``sim_time`` (s); ``name``: 6 joint names (D-H order); ``position`` (rad), ``velocity``
    (rad/s), ``effort`` (N·m), ``target`` (rad, where the arm is going): 6 finite numbers each;
    ``tool``: the blade tip in the world frame, ``position`` (m, 3) and ``wxyz`` (unit quaternion,
    scalar first, 4).
    """
    _header(body)
    _number(_required(body, "sim_time"), "sim_time")
    names = _required(body, "name")
    if not isinstance(names, list) or len(names) != N_JOINTS:
        raise BadSample(f"'name' must be a list of {N_JOINTS} joint names, got {_type(names)}")
    for i, name in enumerate(names):
        _name(name, f"name[{i}]")
    for field in JOINT_VECTORS:
        _vector(_required(body, field), field, N_JOINTS)
    tool = _required(body, "tool")
    if not isinstance(tool, dict):
        raise BadSample(f"'tool' must be an object, got {_type(tool)}")
    _vector(_required(tool, "position", "tool."), "tool.position", 3)
    wxyz = _required(tool, "wxyz", "tool.")
    _vector(wxyz, "tool.wxyz", 4)
    norm = math.hypot(*(float(v) for v in wxyz))  # no overflow on the way: 1e200 is not a unit norm either
    if abs(norm - 1.0) > UNIT_QUATERNION_TOL:
        raise BadSample(f"'tool.wxyz' must be a unit quaternion, its norm is {norm:.4g}")


#: ``P/tm/task`` numbers the contract always sends, and the extra ones checked when present
#: (``TaskStatus``'s number fields, required or not).
TASK_NUMBERS = tuple(f.name for f in wire_fields(TaskStatus) if f.type is float and f.required)
TASK_EXTRA_NUMBERS = tuple(f.name for f in wire_fields(TaskStatus) if f.type == float | None and not f.required)


def check_task(body: dict) -> None:
    """``P/tm/task``: the autonomous task's state.

    ``task`` and ``state`` names (``idle``, ``approach``, ``cutting``…: any name, so new states
    pass); ``message`` text (may be empty); finite numbers ``progress`` (0..1 by the contract:
    not enforced, the console clamps it), ``cut_length_m``, ``deviation_rms_m``,
    ``deviation_max_m`` (m); when present, the name ``phase`` and the numbers ``completion``
    (fraction), ``line_length_m``, ``depth_error_max_m`` (m), ``duration_s``,
    ``planned_duration_s`` (s).
    """
    _header(body)
    _name(_required(body, "task"), "task")
    _name(_required(body, "state"), "state")
    _text(_required(body, "message"), "message", MAX_TEXT_CHARS)
    for field in TASK_NUMBERS:
        _number(_required(body, field), field)
    _optional(body, "phase", _name)
    for field in TASK_EXTRA_NUMBERS:
        _optional(body, field, _number)


def check_blanket(body: dict) -> None:
    """``P/tm/blanket``: ``cuts``, every cut so far as polylines ``[[[x, y, z], …], …]``.

    Points are world frame (m), 3 finite numbers each; at most ``MAX_CUTS`` polylines and
    ``MAX_CUT_POINTS`` points in all. A polyline of one point (a puncture) or none passes.
    """
    _header(body)
    cuts = _required(body, "cuts")
    if not isinstance(cuts, list):
        raise BadSample(f"'cuts' must be a list of polylines, got {_type(cuts)}")
    if len(cuts) > MAX_CUTS:
        raise BadSample(f"'cuts' holds {len(cuts)} polylines, more than {MAX_CUTS}")
    points = 0
    for i, line in enumerate(cuts):
        if not isinstance(line, list):
            raise BadSample(f"'cuts[{i}]' must be a list of points, got {_type(line)}")
        points += len(line)
        if points > MAX_CUT_POINTS:
            raise BadSample(f"'cuts' holds more than {MAX_CUT_POINTS} points")
        for j, point in enumerate(line):
            _vector(point, f"cuts[{i}][{j}]", 3)


def _check_ref(ref: Any, field: str) -> None:
    """An event's ``ref``: null, or the answered telecommand's ``{"key", "seq", "operator"?}``."""
    if ref is None:
        return
    if not isinstance(ref, dict):
        raise BadSample(f"'{field}' must be an object or null, got {_type(ref)}")
    # The key is the sender's (P/tc/<any name>): any string, as long as the payload's cap allows.
    _optional(ref, "key", lambda v, f: _text(v, f, MAX_EVENT_BYTES), f"{field}.")
    _optional(ref, "seq", lambda v, f: v is None or _integer(v, f, 0, MAX_SEQ), f"{field}.")
    _optional(ref, "operator", lambda v, f: _name(v, f, nullable=True), f"{field}.")


def _check_authority(authority: Any, field: str) -> None:
    """``{"holder": operator id or null, "since": stamp or null}``."""
    if not isinstance(authority, dict):
        raise BadSample(f"'{field}' must be an object, got {_type(authority)}")
    _name(_required(authority, "holder", f"{field}."), f"{field}.holder", nullable=True)
    since = _required(authority, "since", f"{field}.")
    if since is not None:
        _stamp(since, f"{field}.since")


def check_event(body: dict) -> None:
    """``P/tm/events``: one event.

    ``level`` (``info``, ``warning``, ``error``: any name passes, the console colours the three),
    ``code`` (a name), ``message`` (text), ``ref`` (null or ``{"key", "seq"}``). Code-specific
    fields the console reads: ``authority`` ``{"holder", "since"}`` on ``authority`` events
    (required there); ``result``, when present, is an object.
    """
    _header(body)
    _name(_required(body, "level"), "level")
    _name(_required(body, "code"), "code")
    _text(_required(body, "message"), "message", MAX_TEXT_CHARS)
    _check_ref(body.get("ref"), "ref")
    if body["code"] == "authority":
        _check_authority(_required(body, "authority"), "authority")
    if "result" in body and not isinstance(body["result"], dict):
        raise BadSample(f"'result' must be an object, got {_type(body['result'])}")


def check_camera_frame(camera: str, jpeg: bytes, attachment: bytes | None) -> dict[str, Any]:
    """``P/tm/camera/<camera>``: one JPEG and its attachment; returns the attachment (metadata).

    ``camera``: ``CAMERA_NAME``; ``jpeg``: the bytes of one JPEG file (starts with SOI, ends with
    EOI), at most ``MAX_JPEG_BYTES``; the attachment: a JSON object with ``seq`` (integer),
    ``stamp`` (Unix s, when the rendered state was taken), ``width`` and ``height`` (integers,
    px, 1..``MAX_IMAGE_SIDE_PX``) and, when present, ``sim_time`` (s).
    """
    if not CAMERA_NAME.fullmatch(camera):
        raise BadSample("camera name must be 1..32 of A-Z a-z 0-9 _ . -")
    if len(jpeg) > MAX_JPEG_BYTES:
        raise BadSample(f"JPEG of {len(jpeg)} bytes exceeds the {MAX_JPEG_BYTES}-byte limit")
    if not (jpeg.startswith(JPEG_SOI) and jpeg.endswith(JPEG_EOI)):
        raise BadSample("payload is not a JPEG (no start-of-image or end-of-image marker)")
    if attachment is None:
        raise BadSample("camera frame without its attachment")
    meta = decode_json_object(attachment, MAX_ATTACHMENT_BYTES)
    _header(meta)
    for field in IMAGE_SIDES:
        _integer(_required(meta, field), field, 1, MAX_IMAGE_SIDE_PX)
    _optional(meta, "sim_time", _number)
    return meta


# --------------------------------------------------------------------------------------------
# The table the client uses
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class JsonKind:
    """How to check one JSON kind of telemetry: its size cap (bytes) and its check."""

    max_bytes: int
    check: Callable[[dict], None]
    message: type[Telemetry]  # the typed message a checked body reads into (``message.from_json``)


#: The JSON kinds of telemetry (key after ``P/tm/``). Camera frames are ``camera/<name>``.
JSON_KINDS: dict[str, JsonKind] = {
    message.kind: JsonKind(max_bytes, check, message)
    for message, max_bytes, check in (
        (JointStates, MAX_JOINT_STATES_BYTES, check_joint_states),
        (TaskStatus, MAX_TASK_BYTES, check_task),
        (BlanketState, MAX_BLANKET_BYTES, check_blanket),
        (Event, MAX_EVENT_BYTES, check_event),
    )
}


def parse_json_sample(kind: str, payload: bytes) -> dict[str, Any]:
    """Decode and check one JSON sample of a kind in ``JSON_KINDS``; ``BadSample`` otherwise."""
    spec = JSON_KINDS[kind]
    body = decode_json_object(payload, spec.max_bytes)
    spec.check(body)
    return body
