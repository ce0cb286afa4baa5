"""The wire contract of docs/protocol.md in one place: keys, typed messages, codec, and their one validator.

* ``keys``: every key under a prefix ``P`` (``Keys``);
* ``codec``: frozen dataclasses to and from JSON, their JSON Schemas, ``Bounds`` on field types;
* ``common``: the value types every message shares (``Seq``, ``Stamp``, ``Name``, vectors);
* ``validate``: the one validator, derived from the field types (``check``, ``read``);
* ``telemetry``: ``P/tm/**`` messages and the checks a receiver runs (``parse_json_sample``);
* ``telecommands``: ``P/tc/**`` messages, their registry and the sim's parsing (``parse_telecommand``);
* ``control``: ``P/sim/**`` payloads and replies (``SimInfo``, authority, link; ``read_reply``).
"""

from era_common.link_settings import LinkSettings
from era_common.wire.codec import Bounds, Message, Noun, dumps, encode, from_json, json_schema, to_json, wire
from era_common.wire.control import (
    AuthorityReply,
    AuthorityRequest,
    AuthorityState,
    BadReply,
    CameraInfo,
    DHRow,
    JointInfo,
    RenderInfo,
    SimInfo,
    WrenchInfo,
    parse_authority_request,
    parse_link_update,
    read_reply,
)
from era_common.wire.keys import PROTOCOL_VERSION, Keys
from era_common.wire.telecommands import (
    TELECOMMANDS,
    CutAbortCommand,
    CutResumeCommand,
    CutStartCommand,
    JointsCommand,
    Rejected,
    StopCommand,
    TelecommandMessage,
    TelecommandRegistry,
    ToolPoseCommand,
    parse_telecommand,
)
from era_common.wire.telemetry import (
    JSON_KINDS,
    TELEMETRY,
    BadSample,
    BlanketState,
    CameraAttachment,
    CutHold,
    Event,
    EventRef,
    JointStates,
    TaskStatus,
    Telemetry,
    ToolPose,
    Wrench,
    WrenchReading,
    check_camera_frame,
    parse_json_sample,
    read_sample,
)
from era_common.wire.validate import Invalid, check, read

__all__ = [
    "JSON_KINDS",
    "PROTOCOL_VERSION",
    "TELECOMMANDS",
    "TELEMETRY",
    "AuthorityReply",
    "AuthorityRequest",
    "AuthorityState",
    "BadReply",
    "BadSample",
    "BlanketState",
    "Bounds",
    "CameraAttachment",
    "CameraInfo",
    "CutAbortCommand",
    "CutHold",
    "CutResumeCommand",
    "CutStartCommand",
    "DHRow",
    "Event",
    "EventRef",
    "Invalid",
    "JointInfo",
    "JointStates",
    "JointsCommand",
    "Keys",
    "LinkSettings",
    "Message",
    "Noun",
    "Rejected",
    "RenderInfo",
    "SimInfo",
    "StopCommand",
    "TaskStatus",
    "TelecommandMessage",
    "TelecommandRegistry",
    "Telemetry",
    "ToolPose",
    "ToolPoseCommand",
    "Wrench",
    "WrenchInfo",
    "WrenchReading",
    "check",
    "check_camera_frame",
    "dumps",
    "encode",
    "from_json",
    "json_schema",
    "parse_authority_request",
    "parse_json_sample",
    "parse_link_update",
    "parse_telecommand",
    "read",
    "read_reply",
    "read_sample",
    "to_json",
    "wire",
]
