"""``Ros2Bridge``: the arm's telemetry as ROS 2 topics, and ROS 2 joint commands as telecommands.

It is one ground client of the contract among many: a ``TeleopClient`` (``era_client``) on
the bridge's Zenoh session takes and checks the telemetry (malformed samples are dropped there) and
sends the telecommands, so ROS commands go through the same uplink, validation, command authority
and events as the console's. On the same session a ``Ros2Node`` speaks rmw_zenoh's wire format.

Topics, relative to the node's namespace (``--namespace``; all of them, ``tf`` included, so two arms
in two namespaces do not mix; ``--frame-prefix`` names their frames apart):

* ``joint_states`` (``sensor_msgs/msg/JointState``, reliable, depth 10): ``P/tm/joint_states``,
  header stamp = the onboard ``stamp``;
* ``tf`` (``tf2_msgs/msg/TFMessage``, depth 100): the six joint frames, from the telemetered angles
  by the D-H forward kinematics, same stamp, and, once ``P/tm/tool`` told which tool is in hand, every
  tool's mount frame (child of ``link6``: the tool in hand on the flange, the others in their slots;
  ``ros2_bridge.frames``); ``tf_static`` (transient local, depth 1): the fixed
  frames of the MJCF model (``ros2_bridge.frames``);
* ``robot_description`` (``std_msgs/msg/String``, transient local, depth 1): the URDF written from
  the MJCF model (``ros2_bridge.urdf``);
* ``camera/<name>/image_raw/compressed`` (``sensor_msgs/msg/CompressedImage``, depth 10): each
  ``P/tm/camera/<name>`` JPEG as it came, stamp = its attachment's ``stamp``; and
  ``camera/<name>/camera_info`` (``sensor_msgs/msg/CameraInfo``) from ``P/sim/info``'s size and
  field of view;
* ``wrench`` (``geometry_msgs/msg/WrenchStamped``, depth 10): ``P/tm/wrench``, the wrist sensor's force
  and torque as they came, ``frame_id`` the sensor frame ``wrist_ft`` (on ``/tf_static``), header stamp =
  the onboard ``stamp``;
* ``era/task``, ``era/procedure``, ``era/tool`` (``P/tm/tool``: the tool in hand and the tool box's
  slots) and ``era/events`` (``std_msgs/msg/String``, the JSON bodies; events depth 100);
* ``joint_command``, a subscription (``sensor_msgs/msg/JointState``): to ``P/tc/joints``;
* ``tool_pose_command``, a subscription (``geometry_msgs/msg/PoseStamped``): the pose of the tip of
  the tool in hand (the cutter's blade tip, ``tool_tip``, by default) in the base frame
  (``header.frame_id`` = the ``/tf`` root, ``base_link`` with ``--frame-prefix``), to
  ``P/tc/tool_pose`` with ``path: "joint"`` (IK onboard, from the arm's target). Joint path only: a
  line needs a speed a ``PoseStamped`` cannot carry, and this bridge serves no ROS parameters (it
  writes rmw_zenoh's topics, not its services); lines are for ``TeleopClient.move_tool``.

**The other arms** (the holder, ``era_common.arms``; those the model has), each in a namespace of its own, the
arm's name under the bridge's (``/holder``), as a node of its own (``holder_<node name>``: the first arm's node
and its topics stay exactly as they were):

* ``<arm>/joint_states`` (``sensor_msgs/msg/JointState``): ``P/arm/<arm>/tm/joint_states``, its joints named as
  in the URDF (``holder/joint1`` …), header stamp = the onboard ``stamp``;
* on the first arm's ``tf``, with each of its joint states: its frames (``ros2_bridge.arm_frames``), in two
  messages: its six joints (``holder/link1`` …), and its fixed frames: its base ``holder/base_link`` under
  ``base_link`` at the registry's base pose, the grapple probe ``holder/grapple`` and its tip
  ``holder/grapple_tip``. Its fixed frames go there, not on ``tf_static``: that topic is one latched message
  (depth 1), the first arm's, and a second latched publisher would hand a late subscriber two messages where it
  had one;
* its links in the one ``robot_description`` (prefixed, ``ros2_bridge.urdf``), so RViz2 shows both arms.

No commands to the other arms from ROS (``TeleopClient.move_joints(arm=)`` and ``grapple`` do it).

Cameras are those the sim announces in ``P/sim/info`` (asked again when a frame of another comes).
A ``joint_command`` gives ``position`` for all six joints (by ``name``, or in D-H order when
``name`` is empty); the latest command of either kind goes up at most ``command_rate_hz`` times a
second, since a ROS publisher may stream targets (and onboard each supersedes the one before).
Its answer (``accepted``/``rejected``, e.g. when another operator
holds command authority) comes back on ``era/events`` and in the bridge's log.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from era_client import TeleopClient
from era_common.wire import JointStates, Keys, Wrench, dumps
from era_common.wire.telecommands import operator_id
from era_common.zenoh_session import DEFAULT_ENDPOINT, ZenohOptions
from ros2_bridge import ros_messages
from ros2_bridge.arm_frames import OtherArmFrames, other_arm_frames
from ros2_bridge.frames import ArmFrames
from ros2_bridge.node import Ros2Node, Ros2Publisher
from ros2_bridge.rmw_zenoh import QoS, check_domain_id, check_namespace, check_node_name, qualified_topic
from ros2_bridge.urdf import robot_description

log = logging.getLogger("era.ros2")

#: The groups of topics ``--topics`` chooses from.
TOPIC_GROUPS = (
    "joint_states",
    "tf",
    "robot_description",
    "cameras",
    "wrench",
    "task",
    "procedure",
    "tool",
    "events",
    "joint_command",
    "tool_pose_command",
)
#: The groups that take commands (a pacer thread sends the latest of them).
COMMAND_GROUPS = ("joint_command", "tool_pose_command")
DEFAULT_OPERATOR = "ros2-bridge"
DEFAULT_NODE_NAME = "era_ros2_bridge"
#: How often the latest ``joint_command`` may go up (Hz): the console's live mode sends 5 per second.
DEFAULT_COMMAND_RATE_HZ = 5.0
#: ``P/sim/info`` is asked at most this often while cameras are unknown (s).
INFO_RETRY_S = 2.0

#: The tool in hand before a first ``P/tm/tool``: the tools' frames are not on ``/tf`` until it comes.
_UNKNOWN = object()

RELIABLE = QoS()
TF_QOS = QoS(depth=100)
EVENTS_QOS = QoS(depth=100)
LATCHED = QoS(durability="transient_local", depth=1)


@dataclass
class BridgeConfig:
    """What the bridge mirrors, and as which ROS 2 node. Checked at construction (``ValueError``)."""

    prefix: str = "era"
    domain_id: int = 0
    namespace: str = "/"
    node_name: str = DEFAULT_NODE_NAME
    operator: str = DEFAULT_OPERATOR
    topics: frozenset[str] = frozenset(TOPIC_GROUPS)
    frame_prefix: str = ""
    command_rate_hz: float = DEFAULT_COMMAND_RATE_HZ
    zenoh: ZenohOptions = field(default_factory=lambda: ZenohOptions(mode="peer", connect=[DEFAULT_ENDPOINT]))

    def __post_init__(self):
        Keys(self.prefix)
        check_domain_id(self.domain_id)
        check_namespace(self.namespace)
        check_node_name(self.node_name)
        operator_id(self.operator)
        unknown = sorted(set(self.topics) - set(TOPIC_GROUPS))
        if unknown:
            raise ValueError(f"unknown topic group(s) {', '.join(unknown)}; valid: {', '.join(TOPIC_GROUPS)}")
        if not (math.isfinite(self.command_rate_hz) and 0 < self.command_rate_hz <= 100):
            raise ValueError(f"the command rate must be within (0, 100] Hz, got {self.command_rate_hz:g}")


@dataclass(frozen=True)
class PendingCommand:
    """A command from ROS waiting for the pacer: its topic, its telecommand key, how to send it (returns
    the seq) and its values for the log."""

    topic: str
    key: str
    send: Callable[[], int]
    values: list[float]


def open_session(options: ZenohOptions) -> zenoh.Session:
    """The bridge's Zenoh session: ``options`` with timestamping on, as rmw_zenoh's session config has it
    (advanced publishers' caches and subscribers' ordering use the timestamps)."""
    config = options.to_config()
    config.insert_json5("timestamping/enabled", "true")
    return zenoh.open(config)


class Ros2Bridge:
    """The bridge on ``session`` (default: opened from ``config.zenoh``, and closed by ``close()``)."""

    def __init__(self, config: BridgeConfig, session: zenoh.Session | None = None, frames: ArmFrames | None = None):
        self.config = config
        self._own_session = session is None
        self._session = session if session is not None else open_session(config.zenoh)
        self.frames = frames or ArmFrames(prefix=config.frame_prefix)
        #: The other arms' frames, by arm name (``ros2_bridge.arm_frames``).
        self.other_frames: dict[str, OtherArmFrames] = {
            f.arm.name: f for f in other_arm_frames(self.frames.scene, self.frames.base, config.frame_prefix)
        }
        self._arms: dict[str, OtherArm] = {}
        self._lock = threading.Lock()
        self._cameras: dict[str, tuple[Ros2Publisher, Ros2Publisher, dict]] = {}
        self._camera_seq: dict[str, int] = {}
        self._info_due_s = 0.0
        self._stop = threading.Event()
        self._in_hand: object = _UNKNOWN  # the tool in hand as P/tm/tool last said (None: none)
        try:
            self.client = TeleopClient(session=self._session, prefix=config.prefix, operator=config.operator)
            self.node = Ros2Node(self._session, config.node_name, config.namespace, config.domain_id)
            self._declare()
        except BaseException:
            self._close_session()
            raise
        self._pacer = None
        if set(COMMAND_GROUPS) & set(config.topics):
            self._pacer = threading.Thread(target=self._send_commands, name="ros2-commands", daemon=True)
            self._pacer.start()
        self.client.add_listener(self._on_telemetry)

    # -- set-up --------------------------------------------------------------------------------
    def _declare(self) -> None:
        topics, node = self.config.topics, self.node
        self._joint_states = None
        if "joint_states" in topics:
            self._joint_states = node.publisher("joint_states", ros_messages.JOINT_STATE)
        self._tf = None
        if "tf" in topics:
            self._tf = node.publisher("tf", ros_messages.TF_MESSAGE, TF_QOS)
            node.publisher("tf_static", ros_messages.TF_MESSAGE, LATCHED).publish(
                ros_messages.tf_message(self.frames.static_transforms(), time.time())
            )
        if "robot_description" in topics:
            urdf = robot_description(self.frames, list(self.other_frames.values()))
            node.publisher("robot_description", ros_messages.STRING, LATCHED).publish(ros_messages.string(urdf))
        self._wrench = node.publisher("wrench", ros_messages.WRENCH_STAMPED) if "wrench" in topics else None
        self._task = node.publisher("era/task", ros_messages.STRING) if "task" in topics else None
        self._procedure = node.publisher("era/procedure", ros_messages.STRING) if "procedure" in topics else None
        self._tool = node.publisher("era/tool", ros_messages.STRING) if "tool" in topics else None
        self._events = node.publisher("era/events", ros_messages.STRING, EVENTS_QOS) if "events" in topics else None
        self._command_cond = threading.Condition()
        self._pending_command: PendingCommand | None = None
        if "joint_command" in topics:
            node.subscription("joint_command", ros_messages.JOINT_STATE, self._on_joint_command)
        if "tool_pose_command" in topics:
            node.subscription("tool_pose_command", ros_messages.POSE_STAMPED, self._on_tool_pose_command)
        if {"joint_states", "tf"} & set(topics):
            for name, frames in self.other_frames.items():
                self._arms[name] = OtherArm(node, frames, topics, node.resolve("tf"))

    @property
    def nodes(self) -> list[Ros2Node]:
        """Its ROS 2 nodes: the first arm's, then one per other arm."""
        return [self.node, *(arm.node for arm in self._arms.values())]

    @property
    def topic_names(self) -> list[str]:
        """The fully qualified names of the topics it publishes and takes now (cameras once known), every node's."""
        return list(dict.fromkeys(entity.topic for node in self.nodes for entity in node.entities))

    def poll(self) -> None:
        """Periodic work for the main loop: ask ``P/sim/info`` for the cameras until it answers."""
        if "cameras" not in self.config.topics or time.monotonic() < self._info_due_s:
            return
        self._info_due_s = time.monotonic() + INFO_RETRY_S
        try:
            info = self.client.info(timeout=INFO_RETRY_S)
        except (TimeoutError, ValueError) as exc:
            log.debug("no P/sim/info yet: %s", exc)
            return
        with self._lock:
            for camera in info.get("cameras") or []:
                name = camera.get("name")
                if isinstance(name, str) and name not in self._cameras:
                    image = self.node.publisher(f"camera/{name}/image_raw/compressed", ros_messages.COMPRESSED_IMAGE)
                    camera_info = self.node.publisher(f"camera/{name}/camera_info", ros_messages.CAMERA_INFO)
                    self._cameras[name] = (image, camera_info, camera)
                    log.info("camera %r: %s", name, image.topic)
            if self._cameras:
                self._info_due_s = math.inf  # asked again when a frame of another camera comes

    # -- telemetry -> ROS ----------------------------------------------------------------------
    def _on_telemetry(self, kind: str, body: dict) -> None:
        if kind.startswith("arm/") and kind.endswith("/joint_states"):
            arm = self._arms.get(kind.split("/")[1])
            if arm is not None:
                arm.publish(JointStates.from_json(body))
        elif kind == "joint_states":
            self._publish_joint_states(JointStates.from_json(body))
        elif kind.startswith("camera/"):
            self._publish_camera(kind[len("camera/") :])
        elif kind == "wrench" and self._wrench is not None:
            self._wrench.publish(ros_messages.wrench_stamped(Wrench.from_json(body), self.frames.wrench_frame))
        elif kind == "task" and self._task is not None:
            self._task.publish(ros_messages.string(dumps(body).decode()))
        elif kind == "procedure" and self._procedure is not None:
            self._procedure.publish(ros_messages.string(dumps(body).decode()))
        elif kind == "tool":
            self._in_hand = body.get("in_hand")
            if self._tool is not None:
                self._tool.publish(ros_messages.string(dumps(body).decode()))
        elif kind == "events":
            if self._events is not None:
                self._events.publish(ros_messages.string(dumps(body).decode()))
            self._log_answer(body)

    def _publish_joint_states(self, state: JointStates) -> None:
        if self._joint_states is not None:
            self._joint_states.publish(ros_messages.joint_state(state))
        if self._tf is not None:
            transforms = self.frames.joint_transforms(state.position_rad)
            in_hand = self._in_hand
            if in_hand is not _UNKNOWN and (in_hand is None or in_hand in self.frames.tool_bodies):
                transforms += self.frames.tool_transforms(state.position_rad, in_hand)
            self._tf.publish(ros_messages.tf_message(transforms, state.stamp))

    def _publish_camera(self, name: str) -> None:
        if "cameras" not in self.config.topics:
            return
        with self._lock:
            publishers = self._cameras.get(name)
            if publishers is None:
                if self._info_due_s == math.inf:
                    self._info_due_s = 0.0  # a camera P/sim/info did not list: ask it again
                return
            frame = self.client.latest_frame(name)
            if frame is None:
                return
            meta = frame.attachment
            if meta.seq <= self._camera_seq.get(name, -1):
                return  # another callback published this frame (or a newer one) already
            self._camera_seq[name] = meta.seq
        image, camera_info, announced = publishers
        frame_id = self.frames.camera_frame(name)
        image.publish(ros_messages.compressed_image(frame.jpeg, meta.stamp, frame_id))
        fovy = announced.get("fovy")
        if isinstance(fovy, int | float):
            camera_info.publish(ros_messages.camera_info(meta.width_px, meta.height_px, fovy, meta.stamp, frame_id))

    # -- ROS -> telecommands -------------------------------------------------------------------
    def _on_joint_command(self, message, _attachment) -> None:
        try:
            targets = ros_messages.joint_targets(message)
        except ValueError as exc:
            log.warning("joint_command dropped: %s", exc)
            return
        if not all(math.isfinite(v) for v in targets):
            log.warning("joint_command dropped: 'position' holds NaN or infinity")
            return
        send = lambda: self.client.move_joints(targets)  # noqa: E731
        self._queue_command(PendingCommand("joint_command", "joints", send, targets))

    def _on_tool_pose_command(self, message, _attachment) -> None:
        try:
            position, wxyz = ros_messages.tool_pose_target(message, self.frames.base)
        except ValueError as exc:
            log.warning("tool_pose_command dropped: %s", exc)
            return
        if not all(math.isfinite(v) for v in (*position, *wxyz)):
            log.warning("tool_pose_command dropped: the pose holds NaN or infinity")
            return
        send = lambda: self.client.move_tool(position, wxyz, path="joint")  # noqa: E731
        self._queue_command(PendingCommand("tool_pose_command", "tool_pose", send, [*position, *wxyz]))

    def _queue_command(self, command: PendingCommand) -> None:
        with self._command_cond:
            self._pending_command = command
            self._command_cond.notify()

    def _send_commands(self) -> None:
        """The pacer thread: the latest pending command, at most ``command_rate_hz`` per second."""
        period_s = 1.0 / self.config.command_rate_hz
        next_s = 0.0
        while not self._stop.is_set():
            with self._command_cond:
                while self._pending_command is None and not self._stop.is_set():
                    self._command_cond.wait(0.5)
            if self._stop.wait(max(0.0, next_s - time.monotonic())):
                return
            with self._command_cond:
                command, self._pending_command = self._pending_command, None
            if command is None:
                continue
            next_s = time.monotonic() + period_s
            try:
                seq = command.send()
            except zenoh.ZError as exc:
                log.warning("%s not sent: %s", command.topic, exc)
                continue
            key = self.client.keys.tc(command.key)
            log.info("%s -> %s seq %d: %s", command.topic, key, seq, _fmt(command.values))

    def _log_answer(self, body: dict) -> None:
        ref = body.get("ref") or {}
        if body.get("code") not in ("accepted", "rejected") or ref.get("operator") != self.config.operator:
            return
        level = logging.INFO if body["code"] == "accepted" else logging.WARNING
        log.log(level, "%s seq %s %s: %s", ref.get("key"), ref.get("seq"), body["code"], body.get("message"))

    # -- lifecycle -----------------------------------------------------------------------------
    def close(self) -> None:
        """Stop: the ROS node's tokens and entities go, then the client, then the session (if its own)."""
        if self._stop.is_set():
            return
        self._stop.set()
        with self._command_cond:
            self._command_cond.notify_all()
        if self._pacer is not None:
            self._pacer.join(timeout=2)
        self.client.remove_listener(self._on_telemetry)
        for arm in self._arms.values():
            arm.node.close()
        self.node.close()
        self.client.close()
        self._close_session()

    def _close_session(self) -> None:
        if self._own_session:
            self._session.close()

    def __enter__(self) -> Ros2Bridge:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class OtherArm:
    """The ROS side of an arm other than the first: a node of its own in the namespace ``<ns>/<arm>`` named
    ``<arm>_<first node's name>``, its ``joint_states`` there and its frames on the first arm's ``tf``
    (``tf_topic``: fully qualified). Publishes what ``topics`` (``BridgeConfig.topics``) chooses."""

    def __init__(self, first: Ros2Node, frames: OtherArmFrames, topics, tf_topic: str):
        self.frames = frames
        name = frames.arm.name
        self.node = first.sibling(f"{name}_{first.info.name}", qualified_topic(first.info.namespace, name))
        self._joint_states = None
        if "joint_states" in topics:
            self._joint_states = self.node.publisher("joint_states", ros_messages.JOINT_STATE)
        self._tf = self.node.publisher(tf_topic, ros_messages.TF_MESSAGE, TF_QOS) if "tf" in topics else None

    def publish(self, state: JointStates) -> None:
        """One ``P/arm/<arm>/tm/joint_states`` sample: its joint states (URDF joint names) and its frames."""
        if self._joint_states is not None:
            named = dataclasses.replace(state, joint_names=self.frames.joint_names)
            self._joint_states.publish(ros_messages.joint_state(named))
        if self._tf is not None:  # two messages: its six joints, and its fixed frames (a subscriber may tell them
            # from the first arm's by their frames, not by their number: the first arm's has 6, or 9 with the tools)
            self._tf.publish(ros_messages.tf_message(self.frames.joint_transforms(state.position_rad), state.stamp))
            self._tf.publish(ros_messages.tf_message(self.frames.fixed_transforms(), state.stamp))


def _fmt(values) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in values) + "]"
