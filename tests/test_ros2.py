"""era-ros2 as a ROS 2 user meets it, checked with zenoh-ros2-sdk (an implementation of rmw_zenoh's wire
format that we did not write) on a real Zenoh router, a real sim and the real ``era-ros2`` process.

The topology is ROS 2's: a Zenoh session in ``router`` mode stands in for ``rmw_zenohd``; the sim
server, ``era-ros2`` and the SDK are peers connected to it. ROS domain 7; command authority decided
by the sim, as for every telecommand.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
import xml.etree.ElementTree as ET

import cv2
import numpy as np
import pytest
import zenoh
from zenoh_ros2_sdk import ROS2Publisher, ROS2Subscriber, ZenohSession, get_topic_info, get_topic_names_and_types
from zenoh_ros2_sdk.qos import QosDurability, QosProfile

from console.client import TeleopClient
from era_common.kinematics import JOINT_NAMES, forward_kinematics
from era_common.link_settings import LinkSettings
from era_common.rotations import matrix_to_wxyz
from era_common.zenoh_session import ZenohOptions
from ros2_bridge import ros_messages
from ros2_bridge.rmw_zenoh import topic_key
from ros2_bridge.ros_messages import JAZZY_TYPE_HASHES
from sim_server.server import ServerConfig, SimServer
from tests.helpers import NotWithinError, Program, eventually, free_port
from tests.ros2_sdk import sdk_session

pytestmark = [pytest.mark.process, pytest.mark.realtime]

DOMAIN = 7
OPERATOR = "ros2-test-bridge"
CAMERA_W, CAMERA_H = 160, 120
TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/robot_description": "std_msgs/msg/String",
    "/camera/tool/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/base/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
    "/camera/tool/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/base/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/inspector/image_raw/compressed": "sensor_msgs/msg/CompressedImage",  # only while the inspector is held
    "/camera/inspector/camera_info": "sensor_msgs/msg/CameraInfo",
    "/wrench": "geometry_msgs/msg/WrenchStamped",
    "/era/task": "std_msgs/msg/String",
    "/era/procedure": "std_msgs/msg/String",
    "/era/tool": "std_msgs/msg/String",
    "/era/events": "std_msgs/msg/String",
    "/joint_command": "sensor_msgs/msg/JointState",
    "/tool_pose_command": "geometry_msgs/msg/PoseStamped",
}
LATCHED = QosProfile(durability=QosDurability.TRANSIENT_LOCAL, history_depth=1)


class Received:
    """What an SDK subscriber got: messages with their arrival time."""

    def __init__(self):
        self.messages: list = []

    def __call__(self, message) -> None:
        self.messages.append(message)


def _router_config(endpoint: str) -> zenoh.Config:
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


@pytest.fixture(scope="module")
def ros(scene):
    """Router + sim (peer) + ``era-ros2`` (process) + the SDK's session + a watching TeleopClient."""
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    sim_config = ServerConfig(
        link=LinkSettings(0.0, 0.0),
        camera_width=CAMERA_W,
        camera_height=CAMERA_H,
        camera_fps=10,
        zenoh=ZenohOptions(mode="peer", connect=[endpoint]),
    )
    with zenoh.open(_router_config(endpoint)) as _router:
        server = SimServer(sim_config, scene=scene)
        server.start()
        server.serve_in_thread()
        try:
            command = [sys.executable, "-m", "ros2_bridge", "--connect", endpoint, "--domain-id", str(DOMAIN)]
            command += ["--operator", OPERATOR, "--command-rate", "10"]
            proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            with (
                Program(proc, "era-ros2") as bridge,
                ZenohOptions(mode="peer", connect=[endpoint]).open() as session,
                TeleopClient(session=session, operator="test-watcher") as watcher,
                sdk_session(port),
            ):
                bridge.wait_line("era-ros2 ready")
                watcher.wait_for(lambda c: c.state() is not None, timeout=30)
                yield {"port": port, "bridge": bridge, "watcher": watcher, "session": session}
        finally:
            server.stop()


def subscribe(ros, topic: str, qos=None) -> tuple[ROS2Subscriber, Received]:
    received = Received()
    sub = ROS2Subscriber(topic, TOPICS[topic], received, domain_id=DOMAIN, router_port=ros["port"], qos=qos)
    return sub, received


def test_discovery_lists_the_node_and_its_topics_with_their_types_and_qos(ros):
    def listed():
        found = dict(get_topic_names_and_types(domain_id=DOMAIN, router_port=ros["port"], timeout=2.0))
        return found if all(found.get(t) == [ty] for t, ty in TOPICS.items()) else None

    # The SDK's wildcard liveliness queries now and then come back short on this Zenoh: ask until complete.
    eventually(listed, 30, "every topic listed with its type", interval_s=0.1)
    info = eventually(lambda: _topic_info("/robot_description", ros), 30, "/robot_description's info", interval_s=0.1)
    (publisher,) = info.publishers
    assert (publisher.node_name, publisher.node_namespace) == ("era_ros2_bridge", "/")
    qos = QosProfile.decode(publisher.qos)
    assert (qos.durability, qos.history_depth) == (QosDurability.TRANSIENT_LOCAL, 1)
    command = eventually(lambda: _topic_info("/joint_command", ros), 30, "/joint_command's info", interval_s=0.1)
    assert (command.subscriber_count, command.publisher_count) == (1, 0)
    assert command.subscribers[0].node_name == "era_ros2_bridge"


def _topic_info(topic: str, ros):
    return get_topic_info(topic, domain_id=DOMAIN, router_port=ros["port"], timeout=2.0, verbose=True)


def _bridge_tokens() -> list[str]:
    """The liveliness tokens of domain DOMAIN that name the bridge's node (one plain query of the SDK's session)."""
    session = ZenohSession.get_instance().session
    replies = session.liveliness().get(f"@ros2_lv/{DOMAIN}/**", timeout=2.0)
    return [str(r.ok.key_expr) for r in replies if r.ok is not None and "/era_ros2_bridge" in str(r.ok.key_expr)]


def test_joint_states_arrive_with_the_telemetered_names_positions_and_onboard_stamps(ros):
    telemetry: dict[float, dict] = {}
    watcher = ros["watcher"]
    listener = lambda kind, body: telemetry.__setitem__(body["stamp"], body) if kind == "joint_states" else None  # noqa: E731
    watcher.add_listener(listener)
    sub, received = subscribe(ros, "/joint_states")
    try:
        eventually(lambda: len(received.messages) >= 20, 30, "20 joint states")
    finally:
        sub.close()
        watcher.remove_listener(listener)
    matched = 0
    for msg in received.messages:
        # A float Unix time holds about 0.2 µs; samples are 20 ms apart.
        body = next((b for s, b in telemetry.items() if abs(s - _stamp(msg)) < 1e-6), None)
        if body is None:
            continue
        matched += 1
        assert list(msg.name) == list(JOINT_NAMES)
        assert msg.position.tolist() == body["position"] and msg.velocity.tolist() == body["velocity"]
        assert msg.effort.tolist() == body["effort"]
    assert matched >= 10, f"only {matched} of {len(received.messages)} matched a telemetry stamp"
    rate = (len(received.messages) - 1) / (_stamp(received.messages[-1]) - _stamp(received.messages[0]))
    assert 40 < rate < 60  # the sim's 50 Hz


def _stamp(msg) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def test_compressed_images_decode_and_camera_info_matches_them(ros):
    image_sub, images = subscribe(ros, "/camera/tool/image_raw/compressed")
    info_sub, infos = subscribe(ros, "/camera/tool/camera_info")
    try:
        eventually(lambda: images.messages and infos.messages, 30, "a tool camera frame and its camera_info")
    finally:
        image_sub.close()
        info_sub.close()
    msg = images.messages[0]
    assert msg.format == "jpeg" and msg.header.frame_id == "tool_camera_optical_frame"
    picture = cv2.imdecode(np.asarray(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
    assert picture is not None and picture.shape == (CAMERA_H, CAMERA_W, 3)
    assert picture.std() > 1.0  # a rendered scene, not a blank frame
    info = infos.messages[0]
    assert (info.width, info.height, info.header.frame_id) == (CAMERA_W, CAMERA_H, "tool_camera_optical_frame")
    assert info.k[2] == (CAMERA_W - 1) / 2 and info.k[0] == info.k[4] > 0


def latched(ros, topic: str, attempts: int = 5) -> Received:
    """Subscribe to a transient-local topic as a late joiner: the SDK finds the publisher by one wildcard
    liveliness query, then asks its cache; that query sometimes comes back short (see the discovery test),
    so a fresh subscriber tries again."""
    for _ in range(attempts):
        sub, received = subscribe(ros, topic, LATCHED)
        try:
            eventually(lambda: received.messages, 3, f"{topic}'s cached sample")  # noqa: B023
            return received
        except NotWithinError:
            continue
        finally:
            sub.close()
    raise TimeoutError(f"no late subscriber got {topic}'s cached sample in {attempts} attempts")


def test_the_wrench_arrives_as_telemetered_in_the_sensor_frame_with_onboard_stamps(ros):
    telemetry: dict[float, dict] = {}
    watcher = ros["watcher"]
    watcher.add_listener(lambda kind, body: telemetry.__setitem__(body["stamp"], body) if kind == "wrench" else None)
    sub, received = subscribe(ros, "/wrench")
    try:

        def matched():
            for message in list(received.messages):
                body = telemetry.get(ros_messages.stamp_s(message.header.stamp))
                if body is not None:
                    return message, body
            return None

        message, body = eventually(matched, 30, "a /wrench message matching a P/tm/wrench sample")
    finally:
        sub.close()
    assert message.header.frame_id == "wrist_ft"
    f, t = message.wrench.force, message.wrench.torque
    assert [f.x, f.y, f.z] == body["force"] and [t.x, t.y, t.z] == body["torque"]
    assert np.linalg.norm(body["force"]) == pytest.approx(0.048, abs=0.2)  # the cutter's weight, held up


def test_a_late_subscriber_gets_the_urdf_and_the_static_frames(ros):
    urdfs, statics = latched(ros, "/robot_description"), latched(ros, "/tf_static")
    robot = ET.fromstring(urdfs.messages[0].data)
    links = {link.get("name") for link in robot.iter("link")}
    assert {"base_link", "link6", "cutter", "gripper", "tool_tip", "gripper_tip", "tool_camera_optical_frame"} <= links
    static_children = {t.child_frame_id for t in statics.messages[0].transforms}
    cameras = {f"{name}_camera{end}" for name in ("tool", "base", "inspector") for end in ("", "_optical_frame")}
    # The tools' tips are fixed to their tools; the tools themselves are on /tf (in hand or stowed).
    assert static_children == {"tool_tip", "gripper_tip", "inspector_tip", "wrist_ft", *cameras}
    assert static_children <= links


def test_the_tool_state_arrives_as_telemetered_and_tf_hangs_every_tool_from_link6(ros):
    tool_sub, tools = subscribe(ros, "/era/tool")
    tf_sub, tfs = subscribe(ros, "/tf")
    try:
        eventually(lambda: tools.messages and tfs.messages, 30, "/era/tool (1 Hz) and /tf")
        eventually(lambda: any(len(m.transforms) == 9 for m in tfs.messages), 10, "a /tf with the tools")
    finally:
        tool_sub.close()
        tf_sub.close()
    body = json.loads(tools.messages[-1].data)
    assert body["in_hand"] == "cutter" and body["slots"] == {"slot1": None, "slot2": "gripper", "slot3": "inspector"}
    watched = ros["watcher"].latest("tool")
    assert {k: watched[k] for k in ("in_hand", "slots")} == {k: body[k] for k in ("in_hand", "slots")}
    tf = next(m for m in tfs.messages if len(m.transforms) == 9)
    parents = {t.child_frame_id: t.header.frame_id for t in tf.transforms}
    assert {parents[name] for name in ("cutter", "gripper", "inspector")} == {"link6"}


def _publish_until(publisher: ROS2Publisher, header_cls, q, events: Received, code: str, timeout_s: float) -> dict:
    """Publish a joint_command every 0.5 s until ``events`` has a ``code`` event for the bridge's operator."""
    deadline = time.monotonic() + timeout_s
    seen = len(events.messages)
    while time.monotonic() < deadline:
        publisher.publish(
            header=header_cls(stamp=_time_now(publisher), frame_id=""),
            name=list(JOINT_NAMES),
            position=np.array(q, dtype=np.float64),
            velocity=np.array([], dtype=np.float64),
            effort=np.array([], dtype=np.float64),
        )
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            for message in events.messages[seen:]:
                event = json.loads(message.data)
                ref = event.get("ref") or {}
                if event["code"] == code and ref.get("operator") == OPERATOR and ref.get("key") == "era/tc/joints":
                    return event
            time.sleep(0.05)
    raise TimeoutError(f"no {code} event for {OPERATOR} within {timeout_s} s")


def _time_now(publisher: ROS2Publisher):
    now = time.time_ns()
    return publisher.session_mgr.store.types["builtin_interfaces/msg/Time"](
        sec=now // 1_000_000_000, nanosec=now % 1_000_000_000
    )


def test_a_joint_command_from_ros_moves_the_arm_when_the_bridge_holds_authority_and_tf_follows(ros):
    watcher = ros["watcher"]
    with TeleopClient(session=ros["session"], operator=OPERATOR) as as_bridge:
        assert as_bridge.claim_authority(force=True)["granted"]
    events_sub, events = subscribe(ros, "/era/events")
    tf_sub, tfs = subscribe(ros, "/tf")
    statics = latched(ros, "/tf_static")
    publisher = ROS2Publisher("/joint_command", TOPICS["/joint_command"], domain_id=DOMAIN, router_port=ros["port"])
    header_cls = publisher.session_mgr.store.types["std_msgs/msg/Header"]
    target = [0.15, 0.1, -0.1, 0.1, 0.15, -0.2]
    try:
        event = _publish_until(publisher, header_cls, target, events, "accepted", 30)
        assert f"(sent by '{OPERATOR}')" in event["message"]
        watcher.wait_for(lambda c: np.allclose(c.state()["position"], target, atol=2e-3), timeout=30)
        # Settled: MuJoCo's site pose (the telemetered tool pose) is one 2 ms step behind the joint angles.
        watcher.wait_for(lambda c: np.abs(c.state()["velocity"]).max() < 1e-4, timeout=30)
        states: list[dict] = []
        listener = lambda kind, body: states.append(body) if kind == "joint_states" else None  # noqa: E731
        watcher.add_listener(listener)
        tfs.messages.clear()

        def matched():
            """The first /tf since the clear whose stamp is one of the states heard since the listener."""
            heard = list(states)
            for tf in list(tfs.messages):
                stamp = _stamp(tf.transforms[0])
                for body in heard:
                    if abs(body["stamp"] - stamp) < 1e-6:
                        return tf, body
            return None

        # A /tf already on its way through the bridge when the listener was added has no state here.
        eventually(lambda: matched() is not None, 30, "a /tf message matching a joint state")
        watcher.remove_listener(listener)
        tf, state = matched()
    finally:
        publisher.close()
        events_sub.close()
        tf_sub.close()
    # The blade tip from /tf and /tf_static, as tf2 composes it, against the sim's (MuJoCo's site) at that stamp.
    chain = {
        t.child_frame_id: (t.header.frame_id, _matrix(t.transform))
        for t in [*statics.messages[0].transforms, *tf.transforms]
    }
    base_T_tip = _compose(chain, "tool_tip")
    assert np.allclose(base_T_tip[:3, 3], state["tool"]["position"], atol=1e-6)
    assert np.allclose(base_T_tip[:3, :3], _rotation(*state["tool"]["wxyz"]), atol=1e-6)


def test_a_joint_command_from_ros_is_rejected_when_another_operator_holds_authority(ros):
    watcher = ros["watcher"]
    with TeleopClient(session=ros["session"], operator="console-operator") as console:
        assert console.claim_authority(force=True)["granted"]
        events_sub, events = subscribe(ros, "/era/events")
        publisher = ROS2Publisher("/joint_command", TOPICS["/joint_command"], domain_id=DOMAIN, router_port=ros["port"])
        header_cls = publisher.session_mgr.store.types["std_msgs/msg/Header"]
        before = list(watcher.state()["target"])
        try:
            event = _publish_until(publisher, header_cls, [-0.2, 0, 0, 0, 0, 0], events, "rejected", 30)
            assert "console-operator" in event["message"]
            # A fence: a joint state sent after the rejection shows the target the sim holds.
            watcher.wait_for(lambda c: c.state()["stamp"] > event["stamp"], timeout=10)
            assert watcher.state()["target"] == before  # nothing moved
        finally:
            publisher.close()
            events_sub.close()
            console.release_authority()


def test_a_tool_pose_from_ros_in_the_base_frame_moves_the_tip_there_and_another_frame_is_dropped(ros):
    watcher = ros["watcher"]
    with TeleopClient(session=ros["session"], operator=OPERATOR) as as_bridge:
        assert as_bridge.claim_authority(force=True)["granted"]
    events_sub, events = subscribe(ros, "/era/events")
    publisher = ROS2Publisher(
        "/tool_pose_command", TOPICS["/tool_pose_command"], domain_id=DOMAIN, router_port=ros["port"]
    )
    types = publisher.session_mgr.store.types
    goal = forward_kinematics(np.add(watcher.state()["target"], [0.05, 0.05, -0.05, 0.05, 0.05, 0.05]))
    qw, qx, qy, qz = matrix_to_wxyz(goal[:3, :3])
    x, y, z = goal[:3, 3]

    def publish(frame_id: str) -> None:
        pose = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=x, y=y, z=z),
            orientation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )
        header = types["std_msgs/msg/Header"](stamp=_time_now(publisher), frame_id=frame_id)
        publisher.publish(header=header, pose=pose)

    try:
        mark = len(ros["bridge"].lines)
        publish("tool_tip")
        ros["bridge"].wait_line("tool_pose_command dropped: header.frame_id must be 'base_link'", 10)
        assert "tool_pose_command ->" not in ros["bridge"].output(mark)
        event = _until_event(lambda: publish("base_link"), events, "accepted", "era/tc/tool_pose", 30)
        assert "joint path to" in event["message"] and f"(sent by '{OPERATOR}')" in event["message"]
        watcher.wait_for(lambda c: np.linalg.norm(np.subtract(c.state()["tool"]["position"], goal[:3, 3])) < 1e-3, 30)
    finally:
        publisher.close()
        events_sub.close()


def _until_event(publish, events: Received, code: str, key: str, timeout_s: float) -> dict:
    """Call ``publish`` every 0.5 s until ``events`` has a ``code`` event on ``key`` for the bridge's operator."""
    deadline = time.monotonic() + timeout_s
    seen = len(events.messages)
    while time.monotonic() < deadline:
        publish()
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            for message in events.messages[seen:]:
                event = json.loads(message.data)
                ref = event.get("ref") or {}
                if event["code"] == code and ref.get("operator") == OPERATOR and ref.get("key") == key:
                    return event
            time.sleep(0.05)
    raise TimeoutError(f"no {code} event on {key} for {OPERATOR} within {timeout_s} s")


def test_a_command_without_rmw_zenohs_attachment_is_dropped_and_logged(ros):
    """As rmw_zenoh subscribers do: a sample without the attachment is no ROS message."""
    watcher = ros["watcher"]
    key = topic_key(DOMAIN, "/joint_command", TOPICS["/joint_command"], JAZZY_TYPE_HASHES[TOPICS["/joint_command"]])
    message = ros_messages.message_class(ros_messages.JOINT_STATE)(
        header=ros_messages.header(time.time()),
        name=[],
        position=np.full(6, 0.05),
        velocity=np.array([], dtype=np.float64),
        effort=np.array([], dtype=np.float64),
    )
    before = list(watcher.state()["target"])
    mark = len(ros["bridge"].lines)
    ros["session"].put(key, ros_messages.serialize(message, ros_messages.JOINT_STATE))
    ros["bridge"].wait_line("dropped 1 bad sample(s) so far, the last: a sample without an attachment", 10)
    assert "joint_command ->" not in ros["bridge"].output(mark)
    assert watcher.state()["target"] == before


#: The second arm's topics (issue 26): a node of its own in the namespace /holder, its frames on /tf.
HOLDER_TOPICS = {"/holder/joint_states": "sensor_msgs/msg/JointState"}


def test_the_holder_has_its_own_namespace_its_joint_states_and_its_frames_on_tf_and_in_the_urdf(ros):
    """The holder's joint states on /holder/joint_states (its URDF joint names), its base under base_link at the
    registry's base pose and its links and grapple tip on /tf as its telemetry says, its links in the URDF."""
    from era_common.arms import GRAPPLE, HOLDER

    topic, kind = next(iter(HOLDER_TOPICS.items()))
    found = eventually(
        lambda: dict(get_topic_names_and_types(domain_id=DOMAIN, router_port=ros["port"], timeout=2.0)).get(topic),
        30,
        f"{topic} listed",
        interval_s=0.1,
    )
    assert found == [kind]
    info = eventually(lambda: _topic_info(topic, ros), 30, f"{topic}'s info", interval_s=0.1)
    (publisher,) = info.publishers
    assert (publisher.node_name, publisher.node_namespace) == ("holder_era_ros2_bridge", "/holder")
    telemetry: dict[float, dict] = {}
    watcher = ros["watcher"]
    listener = lambda k, body: telemetry.__setitem__(body["stamp"], body) if k == "arm/holder/joint_states" else None  # noqa: E731
    watcher.add_listener(listener)
    received = Received()
    sub = ROS2Subscriber(topic, kind, received, domain_id=DOMAIN, router_port=ros["port"])
    tf_sub, tfs = subscribe(ros, "/tf")
    try:
        eventually(lambda: len(received.messages) >= 10, 30, "10 holder joint states")
        eventually(lambda: _holder_tf(tfs, "holder/link1") and _holder_tf(tfs, "holder/base_link"), 10, "its /tf")
    finally:
        sub.close()
        tf_sub.close()
        watcher.remove_listener(listener)

    def heard(stamp: float) -> dict | None:
        return next((b for s, b in list(telemetry.items()) if abs(s - stamp) < 1e-6), None)

    matched = [(m, heard(_stamp(m))) for m in received.messages if heard(_stamp(m)) is not None]
    assert matched, "no /holder/joint_states matched a P/arm/holder/tm/joint_states stamp"
    for message, body in matched:
        assert list(message.name) == [f"holder/{n}" for n in JOINT_NAMES]
        assert message.position.tolist() == body["position"] and message.effort.tolist() == body["effort"]
    joints = _holder_tf(tfs, "holder/link1")
    tf, body = next((t, heard(_stamp(t.transforms[0]))) for t in joints if heard(_stamp(t.transforms[0])))
    fixed = _holder_tf(tfs, "holder/base_link")[0]
    assert {len(tf.transforms), len(fixed.transforms)} == {6, 3}
    chain = {t.child_frame_id: (t.header.frame_id, _matrix(t.transform)) for t in [*tf.transforms, *fixed.transforms]}
    assert chain["holder/base_link"][0] == "base_link"
    np.testing.assert_allclose(_compose(chain, "holder/base_link"), HOLDER.world_T_base(), atol=1e-9)
    tip = _compose(chain, "holder/grapple_tip")
    W = HOLDER.world_T_base()
    np.testing.assert_allclose(tip, forward_kinematics(body["position"], GRAPPLE.length_m, world_T_base=W), atol=1e-9)
    np.testing.assert_allclose(tip[:3, 3], body["tool"]["position"], atol=1e-6)  # the sim's probe tip
    robot = ET.fromstring(latched(ros, "/robot_description").messages[0].data)
    links = {link.get("name") for link in robot.iter("link")}
    assert {"base_link", "link6", "holder/base_link", "holder/link6", "holder/grapple_tip"} <= links


def _holder_tf(tfs: Received, frame: str) -> list:
    """The /tf messages received that carry ``frame``."""
    return [t for t in list(tfs.messages) if any(x.child_frame_id == frame for x in t.transforms)]


def test_sigterm_stops_the_bridge_and_its_node_leaves_the_graph(ros):
    tokens = eventually(_bridge_tokens, 10, "the bridge's liveliness tokens", interval_s=0.1)
    subscriptions = {"/joint_command", "/tool_pose_command"}
    assert sum("/NN/" in t for t in tokens) == 1
    assert sum("/MP/" in t for t in tokens) == len(TOPICS) - len(subscriptions)
    assert sum("/MS/" in t for t in tokens) == len(subscriptions)
    exit_s, code, output = ros["bridge"].terminate()
    assert code == 0 and exit_s < 10, output
    assert "Traceback" not in output
    absent = []
    eventually(
        lambda: absent.append(not _bridge_tokens()) or absent[-3:] == [True] * 3, 15, "its tokens to go", interval_s=0.1
    )


def _rotation(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def _matrix(transform) -> np.ndarray:
    q, t = transform.rotation, transform.translation
    T = np.eye(4)
    T[:3, :3] = _rotation(q.w, q.x, q.y, q.z)
    T[:3, 3] = [t.x, t.y, t.z]
    return T


def _compose(chain: dict, frame: str) -> np.ndarray:
    if frame == "base_link":
        return np.eye(4)
    parent, T = chain[frame]
    return _compose(chain, parent) @ T
