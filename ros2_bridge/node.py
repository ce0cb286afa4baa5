"""A ROS 2 node on a Zenoh session, as rmw_zenoh makes one: its liveliness token, publishers, subscriptions.

``Ros2Node`` declares the node's ``NN`` token; ``publisher`` and ``subscription`` declare the Zenoh
publisher or subscriber on the topic's data key and the ``MP``/``MS`` token that ``ros2 topic list``
finds. Entity ids count up per node from the node's own (rmw_zenoh counts per context). Wire details:
``ros2_bridge.rmw_zenoh``. Close the node (or use it as a context manager): its tokens go, and
``ros2 node list`` no longer shows it.

Publishers follow rmw_zenoh's ``rmw_publisher_data.cpp``: reliable QoS is Zenoh's reliable channel
with congestion control *drop* (a slow subscriber loses samples rather than stalling the
publisher); transient local is a Zenoh advanced publisher with a cache of ``depth`` samples,
publisher detection and sporadic heartbeats (every 0.5 s) so late-joining subscribers get the last
samples. Subscriptions drop, count and log (once a minute) samples without a valid attachment or
with bytes that are not the topic's type, as rmw_zenoh drops samples without an attachment.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import zenoh
import zenoh.ext

from ros2_bridge import ros_messages
from ros2_bridge.rmw_zenoh import (
    PUBLISHER,
    SUBSCRIPTION,
    Attachment,
    NodeInfo,
    QoS,
    check_domain_id,
    check_namespace,
    check_node_name,
    gid_of,
    qualified_topic,
    topic_key,
)

log = logging.getLogger("era.ros2.node")

#: rmw_zenoh's heartbeat period for reliable transient-local publishers (s).
HEARTBEAT_PERIOD_S = 0.5
#: A subscription logs its dropped samples at most once per this many seconds.
LOG_EVERY_S = 60.0


class Ros2Node:
    """A ROS 2 node ``namespace/name`` in ROS domain ``domain_id`` on an open Zenoh ``session``.

    Args:
        type_hashes: the type hash of each ROS type it may use (default: Jazzy's,
            ``ros_messages.JAZZY_TYPE_HASHES``).
        ids: where its node id and its entities' ids are drawn from (default: its own count from 0). Nodes on
            one session share one count (``sibling``), as rmw_zenoh's nodes in one context do: ids are unique
            per session in the liveliness tokens and the publishers' cache keys.
    """

    def __init__(
        self,
        session: zenoh.Session,
        name: str,
        namespace: str = "/",
        domain_id: int = 0,
        type_hashes: dict[str, str] | None = None,
        ids: Iterator[int] | None = None,
    ):
        self._session = session
        self._ids = ids if ids is not None else itertools.count()
        self._type_hashes = type_hashes or ros_messages.JAZZY_TYPE_HASHES
        self.info = NodeInfo(
            domain_id=check_domain_id(domain_id),
            zid=str(session.info.zid()),
            node_id=next(self._ids),
            name=check_node_name(name),
            namespace=check_namespace(namespace),
        )
        self._entities: list[Ros2Publisher | Ros2Subscription] = []
        self._token = session.liveliness().declare_token(self.info.token())
        self._closed = False

    @property
    def session(self) -> zenoh.Session:
        return self._session

    def sibling(self, name: str, namespace: str) -> Ros2Node:
        """Another node on the same session and in the same domain, its ids drawn from this one's count."""
        return Ros2Node(self._session, name, namespace, self.info.domain_id, self._type_hashes, self._ids)

    @property
    def fully_qualified_name(self) -> str:
        return qualified_topic(self.info.namespace, self.info.name)

    def resolve(self, topic: str) -> str:
        """A topic name as this node resolves it: relative names go under its namespace."""
        return qualified_topic(self.info.namespace, topic)

    @property
    def entities(self) -> tuple[Ros2Publisher | Ros2Subscription, ...]:
        """Its publishers and subscriptions, in the order they were declared."""
        return tuple(self._entities)

    def type_hash(self, ros_type: str) -> str:
        try:
            return self._type_hashes[ros_type]
        except KeyError:
            raise ValueError(f"no type hash for {ros_type}; known: {', '.join(self._type_hashes)}") from None

    def next_entity_id(self) -> int:
        return next(self._ids)

    def publisher(self, topic: str, ros_type: str, qos: QoS | None = None) -> Ros2Publisher:
        pub = Ros2Publisher(self, self.resolve(topic), ros_type, qos or QoS())
        self._entities.append(pub)
        return pub

    def subscription(
        self, topic: str, ros_type: str, callback: Callable[[Any, Attachment], None], qos: QoS | None = None
    ) -> Ros2Subscription:
        """Call ``callback(message, attachment)`` (from Zenoh's thread) for every valid sample on ``topic``."""
        sub = Ros2Subscription(self, self.resolve(topic), ros_type, qos or QoS(), callback)
        self._entities.append(sub)
        return sub

    def close(self) -> None:
        """Undeclare every entity, then the node's token."""
        if self._closed:
            return
        self._closed = True
        for entity in reversed(self._entities):
            entity.close()
        self._token.undeclare()

    def __enter__(self) -> Ros2Node:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Entity:
    """What a publisher and a subscription share: the topic, its key, the entity's token and GID."""

    kind: str

    def __init__(self, node: Ros2Node, topic: str, ros_type: str, qos: QoS):
        self.node, self.topic, self.ros_type, self.qos = node, topic, ros_type, qos
        type_hash = node.type_hash(ros_type)
        self.key = topic_key(node.info.domain_id, topic, ros_type, type_hash)
        self.token = node.info.endpoint_token(node.next_entity_id(), self.kind, topic, ros_type, type_hash, qos)
        self.gid = gid_of(self.token)


class Ros2Publisher(_Entity):
    """A ROS 2 publisher: CDR samples with rmw_zenoh's attachment on the topic's data key."""

    kind = PUBLISHER

    def __init__(self, node: Ros2Node, topic: str, ros_type: str, qos: QoS):
        super().__init__(node, topic, ros_type, qos)
        session = node.session
        reliability = zenoh.Reliability.RELIABLE if qos.reliability == "reliable" else zenoh.Reliability.BEST_EFFORT
        if qos.transient_local:
            heartbeat = None
            if qos.reliability == "reliable":
                heartbeat = zenoh.ext.MissDetectionConfig(sporadic_heartbeat=HEARTBEAT_PERIOD_S)
            self._publisher = zenoh.ext.declare_advanced_publisher(
                session,
                self.key,
                congestion_control=zenoh.CongestionControl.DROP,
                reliability=reliability,
                cache=zenoh.ext.CacheConfig(max_samples=qos.depth),
                publisher_detection=True,
                sample_miss_detection=heartbeat,
            )
        else:
            self._publisher = session.declare_publisher(
                self.key, congestion_control=zenoh.CongestionControl.DROP, reliability=reliability
            )
        self._token = session.liveliness().declare_token(self.token)
        self._lock = threading.Lock()
        self._sequence_number = 0
        self._closed = False

    def publish(self, message: Any) -> None:
        """Serialize ``message`` (a ``rosbags`` message of this publisher's type) and publish it."""
        self.publish_cdr(ros_messages.serialize(message, self.ros_type))

    def publish_cdr(self, cdr: bytes) -> None:
        """Publish an already serialized message (CDR with its encapsulation header)."""
        with self._lock:  # sequence numbers go out in order
            if self._closed:
                return
            self._sequence_number += 1
            attachment = Attachment.now(self._sequence_number, self.gid).to_bytes()
            self._publisher.put(cdr, attachment=attachment)

    @property
    def published(self) -> int:
        """How many samples went out."""
        return self._sequence_number

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._token.undeclare()
        self._publisher.undeclare()


class Ros2Subscription(_Entity):
    """A ROS 2 subscription: samples on the topic's data key, their attachment read and their CDR decoded."""

    kind = SUBSCRIPTION

    def __init__(
        self, node: Ros2Node, topic: str, ros_type: str, qos: QoS, callback: Callable[[Any, Attachment], None]
    ):
        super().__init__(node, topic, ros_type, qos)
        self._callback = callback
        self.dropped = 0
        self._logged_s = -LOG_EVERY_S
        self._subscriber = node.session.declare_subscriber(self.key, self._on_sample)
        self._token = node.session.liveliness().declare_token(self.token)
        self._closed = False

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Zenoh's callback thread: nothing may escape from here.
        try:
            if sample.attachment is None:
                raise ValueError("a sample without an attachment (rmw_zenoh publishers always send one)")
            attachment = Attachment.from_bytes(sample.attachment.to_bytes())
            message = ros_messages.deserialize(sample.payload.to_bytes(), self.ros_type)
        except ValueError as exc:
            self._drop(str(exc))
            return
        try:
            self._callback(message, attachment)
        except Exception:
            log.exception("handling a %s sample on %s failed", self.ros_type, self.topic)

    def _drop(self, reason: str) -> None:
        self.dropped += 1
        now = time.monotonic()
        if now - self._logged_s >= LOG_EVERY_S:
            self._logged_s = now
            log.warning("%s: dropped %d bad sample(s) so far, the last: %s", self.topic, self.dropped, reason)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._token.undeclare()
        self._subscriber.undeclare()
