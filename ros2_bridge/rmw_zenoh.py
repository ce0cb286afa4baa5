"""rmw_zenoh's wire format (ROS 2 Jazzy and later), as pure functions: keys, liveliness tokens, QoS, attachments.

What a ROS 2 node using ``rmw_zenoh_cpp`` puts on Zenoh, after ``ros2/rmw_zenoh`` ``docs/design.md``
and its sources (``liveliness_utils.cpp``, ``qos.cpp``, ``attachment_helpers.cpp``,
``rmw_publisher_data.cpp``):

* **Data key** of a topic: ``<domain_id>/<topic without its outer slashes>/<DDS type>/<type hash>``,
  e.g. ``0/joint_states/sensor_msgs::msg::dds_::JointState_/RIHS01_a13e…``. Payloads are CDR,
  little-endian, with the 4-byte encapsulation header (``00 01 00 00``).
* **Liveliness tokens** (discovery: ``ros2 node list``, ``ros2 topic list``):
  ``@ros2_lv/<domain>/<session zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node name>``
  for a node (kind ``NN``, entity id = node id), followed by
  ``/<topic>/<DDS type>/<type hash>/<QoS>`` for a publisher (``MP``) or a subscription (``MS``). Names
  are "mangled": every ``/`` becomes ``%`` (the root namespace ``/`` is ``%``, ``/joint_states`` is
  ``%joint_states``).
* **QoS string** ``<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:
  <liveliness>,<lease s>,<ns>``, each value left empty when it equals rmw_zenoh's default (reliable,
  volatile, keep-last, depth 42, infinite durations, automatic liveliness).
* **Attachment** of every sample (subscribers drop samples without one): Zenoh's serializer of
  ``int64 sequence_number`` (from 1, per publisher), ``int64 source_timestamp`` (ns since the Unix
  epoch) and ``uint8[16] source_gid`` (a length-prefixed sequence): 33 bytes.
* **Transient local** publishers are Zenoh *advanced publishers* with a cache of ``depth`` samples,
  publisher detection and sporadic heartbeats for missed-sample detection; late subscribers query that
  cache (``ros2_bridge.node``).

Humble's rmw_zenoh writes no type hash (``TypeHashNotSupported``) and an older attachment, so it
does not meet these keys: Jazzy and later only.
"""

from __future__ import annotations

import hashlib
import re
import time
from dataclasses import dataclass
from typing import Literal

import zenoh
import zenoh.ext

ADMIN_SPACE = "@ros2_lv"
#: Liveliness entity kinds.
NODE, PUBLISHER, SUBSCRIPTION = "NN", "MP", "MS"
#: rmw_zenoh's GID size (bytes): RMW_GID_STORAGE_SIZE.
GID_BYTES = 16
#: ROS 2's "infinite" duration (RMW_DURATION_INFINITE): (seconds, nanoseconds).
DURATION_INFINITE = (9_223_372_036, 854_775_807)
#: rmw_zenoh's default history depth (qos.cpp): left out of tokens.
RMW_ZENOH_DEFAULT_DEPTH = 42
#: The largest ROS domain id (ROS 2's documentation: 0..232 for every middleware).
MAX_DOMAIN_ID = 232

_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/JointState`` -> ``sensor_msgs::msg::dds_::JointState_`` (the name in keys and tokens)."""
    package, kind, name = check_ros_type(ros_type)
    return f"{package}::{kind}::dds_::{name}_"


def check_ros_type(ros_type: str) -> tuple[str, str, str]:
    parts = ros_type.split("/")
    if len(parts) != 3 or not all(_NAME_TOKEN.fullmatch(p) for p in parts):
        raise ValueError(f"{ros_type!r} is not a ROS 2 type name like 'sensor_msgs/msg/JointState'")
    return parts[0], parts[1], parts[2]


def check_namespace(namespace: str) -> str:
    """A ROS 2 node namespace: ``/`` or ``/a/b`` (tokens of letters, digits, ``_``; no trailing ``/``)."""
    if namespace == "/":
        return namespace
    tokens = namespace.split("/")
    if not namespace.startswith("/") or not all(_NAME_TOKEN.fullmatch(t) for t in tokens[1:]):
        raise ValueError(
            f"{namespace!r} is not a ROS 2 namespace: '/' or '/name/...' (letters, digits, '_'; no trailing '/')"
        )
    return namespace


def check_node_name(name: str) -> str:
    """A ROS 2 node name: one token of letters, digits and ``_``, not starting with a digit."""
    if not _NAME_TOKEN.fullmatch(name):
        raise ValueError(f"{name!r} is not a ROS 2 node name: letters, digits and '_', not starting with a digit")
    return name


def check_domain_id(domain_id: int) -> int:
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f"a ROS domain id is within 0..{MAX_DOMAIN_ID}, got {domain_id}")
    return domain_id


def qualified_topic(namespace: str, topic: str) -> str:
    """The fully qualified name of ``topic`` for a node in ``namespace``: ``/era`` + ``joint_states`` ->
    ``/era/joint_states``; an absolute ``topic`` (``/tf``) stays as it is."""
    if topic.startswith("/"):
        return topic
    return f"{namespace.rstrip('/')}/{topic}"


def mangle(name: str) -> str:
    """A name as liveliness tokens carry it: every ``/`` becomes ``%``."""
    return name.replace("/", "%")


def topic_key(domain_id: int, topic: str, ros_type: str, type_hash: str) -> str:
    """The data key of a fully qualified ``topic`` (``/joint_states``)."""
    return f"{domain_id}/{topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


@dataclass(frozen=True)
class QoS:
    """A topic's QoS as rmw_zenoh encodes it in liveliness tokens (ROS 2's enum values)."""

    reliability: Literal["reliable", "best_effort"] = "reliable"
    durability: Literal["volatile", "transient_local"] = "volatile"
    depth: int = 10  # keep-last history of this depth

    def token(self) -> str:
        """The QoS segment of a liveliness token, with rmw_zenoh's defaults left empty."""
        reliability = "" if self.reliability == "reliable" else "2"  # RMW_QOS_POLICY_RELIABILITY_BEST_EFFORT
        durability = "" if self.durability == "volatile" else "1"  # RMW_QOS_POLICY_DURABILITY_TRANSIENT_LOCAL
        depth = "" if self.depth == RMW_ZENOH_DEFAULT_DEPTH else str(self.depth)
        # history keep-last (default), deadline, lifespan infinite, liveliness automatic: all defaults.
        return f"{reliability}:{durability}:,{depth}:,:,:,,"

    @property
    def transient_local(self) -> bool:
        return self.durability == "transient_local"



@dataclass(frozen=True)
class NodeInfo:
    """One ROS 2 node of a Zenoh session: what its liveliness tokens carry."""

    domain_id: int
    zid: str  # the session's Zenoh id, as Zenoh prints it
    node_id: int
    name: str
    namespace: str = "/"
    enclave: str = "/"

    def token(self) -> str:
        """The node's liveliness token (kind ``NN``)."""
        return self._head(self.node_id, NODE)

    def _head(self, entity_id: int, kind: str) -> str:
        return (
            f"{ADMIN_SPACE}/{self.domain_id}/{self.zid}/{self.node_id}/{entity_id}/{kind}/"
            f"{mangle(self.enclave)}/{mangle(self.namespace)}/{mangle(self.name)}"
        )

    def endpoint_token(
        self, entity_id: int, kind: str, topic: str, ros_type: str, type_hash: str, qos: QoS
    ) -> str:
        """The liveliness token of a publisher (``MP``) or subscription (``MS``) on fully qualified ``topic``."""
        return (
            f"{self._head(entity_id, kind)}/{mangle(topic)}/{dds_type_name(ros_type)}/"
            f"{mangle(type_hash)}/{qos.token()}"
        )


def gid_of(token: str) -> bytes:
    """A 16-byte GID for the entity with this liveliness token (stable per token, unique per entity).

    rmw_zenoh hashes the token with XXH3-128; this takes BLAKE2b-128 of it. Subscribers only keep and
    compare GIDs (message info, lost-message counting), so any unique value serves.
    """
    return hashlib.blake2b(token.encode(), digest_size=GID_BYTES).digest()


@dataclass(frozen=True)
class Attachment:
    """The attachment of one sample: ``sequence_number``, ``source_timestamp_ns``, ``gid``."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def to_bytes(self) -> bytes:
        """Zenoh's serializer of (int64, int64, a sequence of 16 uint8): 33 bytes."""
        if len(self.gid) != GID_BYTES:
            raise ValueError(f"a GID has {GID_BYTES} bytes, got {len(self.gid)}")
        serialized = zenoh.ext.z_serialize(
            (zenoh.ext.Int64(self.sequence_number), zenoh.ext.Int64(self.source_timestamp_ns), self.gid)
        )
        return serialized.to_bytes()

    @classmethod
    def from_bytes(cls, data: bytes) -> Attachment:
        """Read an attachment (later rmw_zenoh releases may append fields: they are ignored);
        ``ValueError`` when it is not one."""
        try:
            seq, stamp, gid = zenoh.ext.z_deserialize(_ATTACHMENT_TYPE, zenoh.ZBytes(data))
        except zenoh.ext.ZDeserializeError:
            raise ValueError(f"not an rmw_zenoh attachment ({len(data)} bytes)") from None
        if len(gid) != GID_BYTES:
            raise ValueError(f"not an rmw_zenoh attachment: a GID of {len(gid)} bytes")
        return cls(int(seq), int(stamp), bytes(gid))

    @classmethod
    def now(cls, sequence_number: int, gid: bytes) -> Attachment:
        return cls(sequence_number, time.time_ns(), gid)


_ATTACHMENT_TYPE = tuple[zenoh.ext.Int64, zenoh.ext.Int64, bytes]
