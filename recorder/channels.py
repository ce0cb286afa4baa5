"""The recorder's channel layout: what each key under ``P`` becomes in MCAP and on Foxglove's WebSocket.

Wire samples keep their key as the topic and their payload bytes as they came; views derived on the
ground for Foxglove's panels live under ``P/foxglove/``:

| topic | message encoding | schema |
|---|---|---|
| ``P/tm/<kind>``, every JSON kind: joint_states, task, blanket, events, wrench, tool | json | its JSON Schema |
| ``P/tm/camera/<name>`` | protobuf | ``foxglove.CompressedImage``: the JPEG untouched, frame ``<name>_camera`` |
| ``P/tm/camera/<name>/attachment`` | json | the frame's Zenoh attachment (``CameraAttachment``), as it came |
| ``P/tc/<name>`` | json | the telecommand's JSON Schema (``P/tc/cut``: start or abort) |
| ``P/arm/<arm>/tm/<kind>``, ``…/tc/<name>`` | json | the first arm's schema of it (the keys ``P/sim/info`` lists) |
| ``P/sim/info`` | json | the ``P/sim/info`` reply, at start and after every reset, authority or link change |
| ``P/sim/link``, ``P/sim/reset`` | json | a put seen on the key (link: the update; reset: its size) |
| ``P/foxglove/joint_states`` | protobuf | ``foxglove.JointStates`` |
| ``P/foxglove/arm/<arm>/joint_states``, ``…/tf`` | protobuf | another arm's joints, its D-H frames ``<arm>/dh_i`` |
| ``P/foxglove/tf`` | protobuf | ``foxglove.FrameTransforms``: the D-H frames and the cameras, by forward kinematics |
| ``P/foxglove/scene`` | protobuf | ``foxglove.SceneUpdate``: the blanket and its cuts |
| ``P/foxglove/log`` | protobuf | ``foxglove.Log``: the events |
| ``P/recorder/raw`` | json | ``era.raw_sample``: a sample on another key, or not what its key says: key, bytes, why |

Times: log time = when the ground received the sample (Unix ns); publish time = its onboard ``stamp``
(telemetry) or its sent ``stamp`` (telecommands), the receive time where it has none; ``sequence`` =
its ``seq`` modulo 2^32 (MCAP's field is 32-bit; the JSON keeps the whole ``seq``).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from typing import Any

import foxglove.messages as fg

from era_common.schemas import schemas
from era_common.wire import TELECOMMANDS, Keys
from era_common.wire.codec import SCHEMA_DIALECT

JSON = "json"
PROTOBUF = "protobuf"
#: Name of the MCAP metadata record that says what was recorded (prefix, program, start time).
RECORDING_METADATA = "era.recording"
#: Schema of a sample recorded as bytes: another key, or not what its key promises.
RAW_SCHEMA_NAME = "era.raw_sample"


@dataclass(frozen=True)
class ChannelSpec:
    """One channel: its topic, how its messages are encoded, and its schema (name, encoding, bytes)."""

    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes


@dataclass(frozen=True)
class Record:
    """One message for a sink: its channel, its bytes, its times (Unix ns) and its sequence number."""

    channel: ChannelSpec
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int = 0


@functools.cache
def wire_schemas() -> dict[str, dict[str, Any]]:
    """The contract's JSON Schemas by title (``P/tm/joint_states``, ``P/tc/cut start``, ``P/sim/link``, ...)."""
    return {schema["title"]: schema for schema in schemas().values()}


def _without_dialect(schema: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in schema.items() if k != "$schema"}


def telecommand_schema(name: str) -> dict[str, Any]:
    """The JSON Schema of what ``P/tc/<name>`` carries: the command's, or one of several (``cut``)."""
    titles = [f"P/tc/{c.key}" + (f" {c.action}" if c.action else "") for c in TELECOMMANDS.commands if c.key == name]
    if len(titles) == 1:
        return wire_schemas()[titles[0]]
    return {
        "$schema": SCHEMA_DIALECT,
        "title": f"P/tc/{name}",
        "description": f"one of: {', '.join(titles)}",
        "type": "object",
        "anyOf": [_without_dialect(wire_schemas()[t]) for t in titles],
    }


def sim_info_schema() -> dict[str, Any]:
    """The ``P/sim/info`` reply's schema (the contract's, ``SimInfo``), saying when the recorder records it."""
    schema = wire_schemas()["P/sim/info"]
    when = "Recorded at start and after every reset, authority or link change."
    return schema | {"description": f"{schema['description']} {when}"}


SIM_RESET_SCHEMA = {
    "$schema": SCHEMA_DIALECT,
    "title": "P/sim/reset",
    "description": "A put seen on P/sim/reset (any payload asks for a reset).",
    "type": "object",
    "properties": {"payload_bytes": {"type": "integer", "minimum": 0, "description": "the put's size"}},
    "required": ["payload_bytes"],
}

RAW_SCHEMA = {
    "$schema": SCHEMA_DIALECT,
    "title": RAW_SCHEMA_NAME,
    "description": "A sample recorded as bytes: on a key outside the contract, or not what its key promises.",
    "type": "object",
    "properties": {
        "key": {"type": "string", "description": "the Zenoh key it came on"},
        "reason": {"type": "string", "description": "why it is recorded raw"},
        "encoding": {"type": "string", "description": "its Zenoh encoding"},
        "payload_base64": {"type": "string"},
        "attachment_base64": {"anyOf": [{"type": "string"}, {"type": "null"}]},
    },
    "required": ["key", "reason", "encoding", "payload_base64", "attachment_base64"],
}


def json_channel(topic: str, schema: dict[str, Any]) -> ChannelSpec:
    """A JSON channel whose schema is ``schema`` (named by its title)."""
    data = json.dumps(schema, separators=(",", ":")).encode("utf-8")
    return ChannelSpec(topic, JSON, schema["title"], "jsonschema", data)


def foxglove_channel(topic: str, message_type: type) -> ChannelSpec:
    """A protobuf channel of a ``foxglove.messages`` type (its schema as foxglove-sdk gives it)."""
    schema = message_type.get_schema()
    return ChannelSpec(topic, PROTOBUF, schema.name, schema.encoding, bytes(schema.data))


class ChannelLayout:
    """The channels of one prefix ``P`` (cached: one ``ChannelSpec`` per topic)."""

    def __init__(self, prefix: str):
        self.keys = Keys(prefix)
        self._cache: dict[str, ChannelSpec] = {}

    def _spec(self, topic: str, make) -> ChannelSpec:
        spec = self._cache.get(topic)
        if spec is None:
            spec = self._cache[topic] = make()
        return spec

    def telemetry(self, kind: str) -> ChannelSpec:
        """``P/tm/<kind>`` for the JSON kinds (``joint_states``, ``task``, ``blanket``, ``events``)."""
        topic = f"{self.keys.prefix}/tm/{kind}"
        return self._spec(topic, lambda: json_channel(topic, wire_schemas()[f"P/tm/{kind}"]))

    def camera(self, name: str) -> ChannelSpec:
        return self._spec(self.keys.camera(name), lambda: foxglove_channel(self.keys.camera(name), fg.CompressedImage))

    def camera_attachment(self, name: str) -> ChannelSpec:
        topic = self.keys.camera(name) + "/attachment"
        return self._spec(topic, lambda: json_channel(topic, wire_schemas()["P/tm/camera/<name> attachment"]))

    def telecommand(self, name: str) -> ChannelSpec:
        """``P/tc/<name>`` of a registered telecommand."""
        topic = self.keys.tc(name)
        return self._spec(topic, lambda: json_channel(topic, telecommand_schema(name)))

    def arm_telemetry(self, key: str, kind: str) -> ChannelSpec:
        """Another arm's telemetry on its full ``key`` (``P/arm/holder/tm/joint_states``): ``P/tm/<kind>``'s schema."""
        return self._spec(key, lambda: json_channel(key, wire_schemas()[f"P/tm/{kind}"]))

    def arm_telecommand(self, key: str, name: str) -> ChannelSpec:
        """Another arm's telecommand on its full ``key`` (``P/arm/holder/tc/grapple``): ``P/tc/<name>``'s schema."""
        return self._spec(key, lambda: json_channel(key, telecommand_schema(name)))

    def sim_info(self) -> ChannelSpec:
        return self._spec(self.keys.sim_info, lambda: json_channel(self.keys.sim_info, sim_info_schema()))

    def sim_link(self) -> ChannelSpec:
        """Puts on ``P/sim/link``: any subset of the link settings."""
        schema = wire_schemas()["P/sim/link"] | {"title": "P/sim/link put", "required": []}
        return self._spec(self.keys.sim_link, lambda: json_channel(self.keys.sim_link, schema))

    def sim_reset(self) -> ChannelSpec:
        return self._spec(self.keys.sim_reset, lambda: json_channel(self.keys.sim_reset, SIM_RESET_SCHEMA))

    def foxglove(self, view: str, message_type: type) -> ChannelSpec:
        """``P/foxglove/<view>``: a Foxglove message derived on the ground."""
        topic = f"{self.keys.prefix}/foxglove/{view}"
        return self._spec(topic, lambda: foxglove_channel(topic, message_type))

    def raw(self) -> ChannelSpec:
        """``P/recorder/raw``: the samples recorded as bytes, whatever their key (``era.raw_sample``)."""
        topic = f"{self.keys.prefix}/recorder/raw"
        return self._spec(topic, lambda: json_channel(topic, RAW_SCHEMA))
