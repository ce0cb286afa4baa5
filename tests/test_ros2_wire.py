"""The ROS 2 bridge's parts without a network: type hashes, rmw_zenoh's keys, tokens, QoS and
attachments (read back by zenoh-ros2-sdk, an independent implementation), the frames and the URDF
(against MuJoCo and the D-H kinematics), joint commands, and the CLI's flag errors."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from zenoh_ros2_sdk.attachment import Attachment as SdkAttachment
from zenoh_ros2_sdk.discovery import _parse_liveliness_keyexpr
from zenoh_ros2_sdk.qos import QosDurability, QosProfile, QosReliability
from zenoh_ros2_sdk.utils import get_type_hash

from era_common.kinematics import JOINT_NAMES, forward_kinematics
from era_common.tools import TOOL_NAMES, TOOLS, tool_length_m, tool_spec
from era_common.wire import Wrench
from ros2_bridge import ros_messages
from ros2_bridge.cli import main
from ros2_bridge.frames import ArmFrames, rot_z
from ros2_bridge.rmw_zenoh import Attachment, NodeInfo, QoS, gid_of, topic_key
from ros2_bridge.urdf import robot_description
from tests.ros2_sdk import MSG_DIR, msg_files

pytestmark = [pytest.mark.unit]

#: The hash rmw_zenoh on ROS 2 Jazzy puts in the keys of sensor_msgs/msg/JointState.
JOINT_STATE_JAZZY = "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e"


def test_pinned_type_hashes_are_jazzys_as_rosbags_and_the_sdk_compute_them():
    assert ros_messages.JAZZY_TYPE_HASHES[ros_messages.JOINT_STATE] == JOINT_STATE_JAZZY
    definitions = {name: path.read_text() for name, path in _shipped_definitions().items()}
    for ros_type, pinned in ros_messages.JAZZY_TYPE_HASHES.items():
        assert ros_messages.typestore().hash_rihs01(ros_type) == pinned, ros_type
        nested = {name: text for name, text in definitions.items() if name != ros_type}
        assert get_type_hash(ros_type, definitions[ros_type], nested) == pinned, ros_type


def _shipped_definitions() -> dict:
    return {"/".join(p.relative_to(MSG_DIR).with_suffix("").parts): p for p in MSG_DIR.rglob("*.msg")}


def test_shipped_msg_files_are_what_rosbags_writes():
    shipped = {p.relative_to(MSG_DIR): p.read_text() for p in MSG_DIR.rglob("*.msg")}
    assert shipped == msg_files(), "stale: run python -m tests.ros2_sdk"


def test_data_keys_and_liveliness_tokens_are_rmw_zenohs():
    assert topic_key(0, "/joint_states", ros_messages.JOINT_STATE, JOINT_STATE_JAZZY) == (
        f"0/joint_states/sensor_msgs::msg::dds_::JointState_/{JOINT_STATE_JAZZY}"
    )
    assert topic_key(3, "/arm2/camera/tool/image_raw/compressed", ros_messages.COMPRESSED_IMAGE, "H") == (
        "3/arm2/camera/tool/image_raw/compressed/sensor_msgs::msg::dds_::CompressedImage_/H"
    )
    node = NodeInfo(domain_id=3, zid="1a2b3c", node_id=0, name="era_ros2_bridge", namespace="/arm2")
    assert node.token() == "@ros2_lv/3/1a2b3c/0/0/NN/%/%arm2/era_ros2_bridge"
    token = node.endpoint_token(
        4, "MP", "/arm2/robot_description", ros_messages.STRING, "RIHS01_x", QoS(durability="transient_local", depth=1)
    )
    assert token == (
        "@ros2_lv/3/1a2b3c/0/4/MP/%/%arm2/era_ros2_bridge/%arm2%robot_description/"
        "std_msgs::msg::dds_::String_/RIHS01_x/:1:,1:,:,:,,"
    )
    parsed = _parse_liveliness_keyexpr(token)  # the SDK's reading, as `ros2 topic info -v` shows it
    assert (parsed["domain_id"], parsed["session_id"], parsed["node_id"], parsed["entity_id"]) == (3, "1a2b3c", 0, 4)
    assert (parsed["namespace"], parsed["node_name"], parsed["qualified_name"]) == (
        "/arm2",
        "era_ros2_bridge",
        "/arm2/robot_description",
    )
    qos = QosProfile.decode(parsed["qos"])
    assert (qos.durability, qos.reliability, qos.history_depth) == (
        QosDurability.TRANSIENT_LOCAL,
        QosReliability.RELIABLE,
        1,
    )
    assert QoS().token() == "::,10:,:,:,,"  # what rclcpp's default (reliable, volatile, 10) is in rmw_zenoh
    assert QosProfile.decode(QoS(reliability="best_effort", depth=5).token()).reliability == QosReliability.BEST_EFFORT
    assert QoS(depth=42).token() == "::,:,:,:,,"  # rmw_zenoh's default depth is left out
    assert gid_of(token) != gid_of(node.token()) and len(gid_of(token)) == 16


def test_the_attachment_is_rmw_zenohs_33_bytes_and_the_sdk_reads_it():
    gid = bytes(range(16))
    data = Attachment(sequence_number=7, source_timestamp_ns=1_700_000_000_123_456_789, gid=gid).to_bytes()
    assert len(data) == 33 and data[16] == 16  # int64, int64, then the GID with its length
    sdk = SdkAttachment.from_bytes(data)
    assert (sdk.sequence_id, sdk.timestamp_ns, sdk.gid) == (7, 1_700_000_000_123_456_789, gid)
    assert Attachment.from_bytes(data) == Attachment(7, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ValueError, match="not an rmw_zenoh attachment"):
        Attachment.from_bytes(data[:20])


def test_cdr_payloads_have_the_little_endian_encapsulation_header():
    msg = ros_messages.string("hello")
    cdr = ros_messages.serialize(msg, ros_messages.STRING)
    assert cdr[:4] == b"\x00\x01\x00\x00"
    assert ros_messages.deserialize(cdr, ros_messages.STRING).data == "hello"
    with pytest.raises(ValueError, match="not a CDR"):
        ros_messages.deserialize(b"\x00\x01\x00\x00\xff", ros_messages.JOINT_STATE)
    t = ros_messages.ros_time(1_700_000_000.25)
    assert (t.sec, t.nanosec) == (1_700_000_000, 250_000_000)


def _urdf_chain(urdf: str) -> dict[str, tuple[str, np.ndarray, str | None]]:
    """``{child link: (parent link, parent_T_origin, revolute joint name or None)}`` read from URDF text."""
    out = {}
    for joint in ET.fromstring(urdf).iter("joint"):
        origin = joint.find("origin")
        roll, pitch, yaw = (float(v) for v in origin.get("rpy").split())
        T = np.eye(4)
        T[:3, :3] = _rz(yaw) @ _ry(pitch) @ _rx(roll)
        T[:3, 3] = [float(v) for v in origin.get("xyz").split()]
        revolute = joint.get("name") if joint.get("type") == "revolute" else None
        if revolute:
            assert joint.find("axis").get("xyz") == "0 0 1"
        out[joint.find("child").get("link")] = (joint.find("parent").get("link"), T, revolute)
    return out


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def _base_T(chain, link: str, q) -> np.ndarray:
    if link not in chain:
        return np.eye(4)
    parent, T, joint = chain[link]
    if joint:
        T = T @ rot_z(q[JOINT_NAMES.index(joint)])
    return _base_T(chain, parent, q) @ T


def _world_pose(pos, xmat) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(xmat).reshape(3, 3)
    T[:3, 3] = pos
    return T


def test_the_urdf_and_the_tf_from_kinematics_pose_every_frame_where_mujoco_does(scene):
    frames = ArmFrames(scene)
    urdf = robot_description(frames)
    chain = _urdf_chain(urdf)
    links = {link.get("name") for link in ET.fromstring(urdf).iter("link")}
    # base and 6 links, 3 cameras and their optical frames, the wrist, 3 tools and their tips
    assert links == set(frames.frame_names) and len(links) == 20
    m, data = scene.model, mujoco.MjData(scene.model)
    rng = np.random.default_rng(14)
    for q in [np.zeros(6), *rng.uniform(scene.joint_lower_rad, scene.joint_upper_rad, (4, 6))]:
        scene.set_joint_positions(data, q)
        mujoco.mj_kinematics(m, data)
        mujoco.mj_camlight(m, data)
        for name, body in frames.link_bodies.items():
            assert np.allclose(_base_T(chain, name, q), _world_pose(data.xpos[body], data.xmat[body]), atol=1e-9), name
        tip = _world_pose(data.site_xpos[scene.tool_site], data.site_xmat[scene.tool_site])
        assert np.allclose(_base_T(chain, "tool_tip", q), tip, atol=1e-9)
        wrist = _world_pose(data.site_xpos[scene.wrist_site], data.site_xmat[scene.wrist_site])
        assert np.allclose(_base_T(chain, frames.wrench_frame, q), wrist, atol=1e-9)
        assert np.allclose(forward_kinematics(q), tip, atol=1e-9)
        for camera in (c for c in scene.cameras if c.tool is None):  # a tool's camera rides on its tool (below)
            cam = scene.camera_ids[camera.name]
            world_T_cam = _world_pose(data.cam_xpos[cam], data.cam_xmat[cam])
            assert np.allclose(_base_T(chain, f"{camera.name}_camera", q), world_T_cam, atol=1e-9)
            optical = _base_T(chain, frames.camera_frame(camera.name), q)
            assert np.allclose(optical[:3, 2], -data.cam_xmat[cam].reshape(3, 3)[:, 2], atol=1e-9)  # z looks ahead
        # /tf: the six joint transforms from the D-H forward kinematics, the same as the URDF's chain.
        for parent, child, parent_T_child in frames.joint_transforms(q):
            urdf_parent, origin, joint = chain[child]
            assert urdf_parent == parent
            assert np.allclose(parent_T_child, origin @ rot_z(q[JOINT_NAMES.index(joint)]), atol=1e-9)
    limits = {j.get("name"): j.find("limit") for j in ET.fromstring(urdf).iter("joint") if j.get("type") == "revolute"}
    assert list(limits) == list(JOINT_NAMES)
    assert [float(limits[n].get("upper")) for n in JOINT_NAMES] == pytest.approx(scene.joint_upper_rad)
    assert [float(limits[n].get("effort")) for n in JOINT_NAMES] == pytest.approx(scene.torque_limit_nm)
    assert sum(1 for _ in ET.fromstring(urdf).iter("visual")) >= 6 * 3  # every link is drawn


def _composed(tf: dict[str, tuple[str, np.ndarray]], frame: str) -> np.ndarray:
    """``base_link_T_frame`` through ``{child: (parent, parent_T_child)}``."""
    return np.eye(4) if frame == "base_link" else _composed(tf, tf[frame][0]) @ tf[frame][1]


def test_the_tool_in_hand_is_on_the_flange_on_tf_and_the_others_in_their_slots_where_mujoco_holds_them(scene):
    frames = ArmFrames(scene)
    urdf = robot_description(frames)
    chain = _urdf_chain(urdf)
    kinds = {j.find("child").get("link"): j.get("type") for j in ET.fromstring(urdf).iter("joint")}
    assert {kinds[t.name] for t in TOOLS} == {"floating"} and {chain[t.name][0] for t in TOOLS} == {"link6"}
    assert {kinds[t.tip_site] for t in TOOLS} == {"fixed"}
    assert {c for _p, c, _T in frames.static_transforms()}.isdisjoint(t.name for t in TOOLS)  # not static
    m = scene.model
    rng = np.random.default_rng(24)
    for in_hand in (*TOOL_NAMES, None):
        q = rng.uniform(scene.joint_lower_rad, scene.joint_upper_rad) * 0.8
        data = mujoco.MjData(m)  # every tool in its slot, as loaded
        scene.set_joint_positions(data, q, in_hand)
        mujoco.mj_kinematics(m, data)
        tf = {
            child: (parent, T) for parent, child, T in frames.joint_transforms(q) + frames.tool_transforms(q, in_hand)
        }
        tf |= {child: (parent, T) for parent, child, T in frames.static_transforms()}
        base_T = lambda frame, tf=tf: _composed(tf, frame)  # noqa: E731
        for tool in TOOLS:
            ids = scene.tools[tool.name]
            body = _world_pose(data.xpos[ids.body], data.xmat[ids.body])
            assert np.allclose(base_T(tool.name), body, atol=1e-9), (tool.name, in_hand)
            tip = _world_pose(data.site_xpos[ids.tip_site], data.site_xmat[ids.tip_site])
            assert np.allclose(base_T(tool.tip_site), tip, atol=1e-9), (tool.tip_site, in_hand)
        mujoco.mj_camlight(m, data)
        for camera in (c for c in scene.cameras if c.tool is not None):  # on its tool, wherever that is
            cam = scene.camera_ids[camera.name]
            world_T_cam = _world_pose(data.cam_xpos[cam], data.cam_xmat[cam])
            assert np.allclose(base_T(f"{camera.name}_camera"), world_T_cam, atol=1e-9), (camera.name, in_hand)
        if in_hand is not None:  # the tip in hand is D-H frame n of that tool's length
            assert np.allclose(base_T(tool_spec(in_hand).tip_site), forward_kinematics(q, tool_length_m(in_hand)))


def test_a_wrench_sample_becomes_a_wrench_stamped_in_the_sensor_frame_as_it_came():
    sample = Wrench(seq=2, stamp=1.75e9 + 0.25, sim_time_s=3.0, frame="wrist_ft", force_n=(0.1, -0.2, 41.0),
                    torque_nm=(0.0, 0.003, -1.5))  # fmt: skip
    message = ros_messages.wrench_stamped(sample, "arm2/wrist_ft")
    kind = ros_messages.WRENCH_STAMPED
    back = ros_messages.deserialize(ros_messages.serialize(message, kind), kind)
    assert back.header.frame_id == "arm2/wrist_ft"
    assert ros_messages.stamp_s(back.header.stamp) == pytest.approx(sample.stamp)
    f, t = back.wrench.force, back.wrench.torque
    assert (f.x, f.y, f.z, t.x, t.y, t.z) == (*sample.force_n, *sample.torque_nm)
    assert ArmFrames(prefix="arm2/").wrench_frame == "arm2/wrist_ft"


def test_frame_prefix_names_every_frame(scene):
    frames = ArmFrames(scene, prefix="arm2/")
    assert all(name.startswith("arm2/") for name in frames.frame_names)
    assert {p for p, _c, _T in frames.joint_transforms(np.zeros(6))} <= set(frames.frame_names)


def test_joint_commands_name_every_joint_once():
    command = ros_messages.message_class(ros_messages.JOINT_STATE)
    empty = np.array([], dtype=np.float64)

    def msg(names, positions):
        header = ros_messages.header(0.0)
        return command(header=header, name=names, position=np.array(positions, float), velocity=empty, effort=empty)

    assert ros_messages.joint_targets(msg([], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])) == [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    reordered = msg(list(reversed(JOINT_NAMES)), [6, 5, 4, 3, 2, 1])
    assert ros_messages.joint_targets(reordered) == [1, 2, 3, 4, 5, 6]
    with pytest.raises(ValueError, match="give 6"):
        ros_messages.joint_targets(msg([], [0.1]))
    with pytest.raises(ValueError, match="must list each of joint1"):
        ros_messages.joint_targets(msg(["joint1", "joint1", "joint3", "joint4", "joint5", "joint6"], [0] * 6))
    with pytest.raises(ValueError, match="'name' has 2 entries but 'position' 1"):
        ros_messages.joint_targets(msg(["joint1", "joint2"], [0.0]))


def test_tool_pose_commands_are_in_the_base_frame_and_their_quaternion_becomes_wxyz():
    types = ros_messages.typestore().types
    pose = types["geometry_msgs/msg/Pose"](
        position=types["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
        orientation=types["geometry_msgs/msg/Quaternion"](x=0.1, y=0.2, z=0.3, w=0.9),
    )
    command = types[ros_messages.POSE_STAMPED](header=ros_messages.header(0.0, "arm2/base_link"), pose=pose)
    cdr = ros_messages.serialize(command, ros_messages.POSE_STAMPED)
    wire = ros_messages.deserialize(cdr, ros_messages.POSE_STAMPED)
    assert ros_messages.tool_pose_target(wire, "arm2/base_link") == ([1.0, 2.0, 3.0], [0.9, 0.1, 0.2, 0.3])
    with pytest.raises(ValueError, match=r"header\.frame_id must be 'base_link' .* got 'arm2/base_link'"):
        ros_messages.tool_pose_target(wire, "base_link")


def test_camera_info_is_the_pinhole_mujoco_renders():
    info = ros_messages.camera_info(160, 120, 60.0, 1.0, "tool_camera_optical_frame")
    fx, _, cx, _, fy, cy, *_ = info.k
    assert fx == fy and (cx, cy) == (79.5, 59.5)
    # A ray at half the vertical field of view hits the bottom edge of the image (pixel centres at integers).
    assert fy * math.tan(math.radians(30.0)) + cy == pytest.approx(119.5)
    assert (info.width, info.height, info.header.frame_id) == (160, 120, "tool_camera_optical_frame")


@pytest.mark.parametrize(
    ("flags", "named"),
    [
        (["--domain-id", "300"], "--domain-id"),
        (["--namespace", "era/"], "--namespace"),
        (["--node-name", "9lives"], "--node-name"),
        (["--topics", "joint_states,odometry"], "--topics"),
        (["--operator", ""], "--operator"),
        (["--command-rate", "0"], "--command-rate"),
    ],
)
def test_bad_flags_are_errors_naming_the_flag(flags, named, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(flags)
    assert exit_info.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert named in error and "Traceback" not in error, error


def test_a_bad_prefix_is_a_one_line_error(capsys):
    assert main(["--prefix", "era/*"]) == 2
    assert capsys.readouterr().err.strip() == (
        "era-ros2: --prefix: invalid key prefix 'era/*': use a plain key like 'era' or 'fleet/arm1'"
    )


def test_the_holder_is_in_the_urdf_and_on_tf_where_mujoco_has_it(scene):
    """Issue 26: the second arm's frames (``ros2_bridge.arm_frames``) under the first arm's base at the registry's
    base pose, in one URDF with unique names, and its links and probe tip where MuJoCo has them."""
    from era_common.arms import GRAPPLE, HOLDER
    from ros2_bridge.arm_frames import other_arm_frames

    frames = ArmFrames(scene)
    (holder,) = other_arm_frames(scene)
    urdf = robot_description(frames, [holder])
    root = ET.fromstring(urdf)
    links = [link.get("name") for link in root.iter("link")]
    joints = [joint.get("name") for joint in root.iter("joint")]
    assert len(set(links)) == len(links) == 20 + 9 and len(set(joints)) == len(joints)
    assert set(links) == set(frames.frame_names) | set(holder.frame_names)
    assert [j.get("name") for j in root.iter("joint") if j.get("type") == "revolute"] == [
        *JOINT_NAMES,
        *(f"holder/{n}" for n in JOINT_NAMES),
    ]
    assert holder.joint_names == HOLDER.mjcf_joint_names and holder.grapple_tip == "holder/grapple_tip"
    chain = _urdf_chain(urdf)
    ids = scene.arms["holder"]
    m, data = scene.model, mujoco.MjData(scene.model)
    rng = np.random.default_rng(26)
    for q in [np.zeros(6), np.asarray(HOLDER.home_rad), *rng.uniform(ids.joint_lower_rad, ids.joint_upper_rad, (4, 6))]:
        data.qpos[ids.qpos_index] = q
        mujoco.mj_kinematics(m, data)
        tf = {child: (parent, T) for parent, child, T in holder.transforms(q)}

        def from_tf(frame, tf=tf):
            return np.eye(4) if frame == "base_link" else from_tf(tf[frame][0]) @ tf[frame][1]

        def from_urdf(frame, q=q):
            if frame == "base_link":
                return np.eye(4)
            parent, T, joint = chain[frame]
            if joint:
                T = T @ rot_z(q[holder.joint_names.index(joint)])
            return from_urdf(parent) @ T

        for frame, body in holder.bodies.items():
            world_T_body = _world_pose(data.xpos[body], data.xmat[body])
            assert np.allclose(from_tf(frame), world_T_body, atol=1e-9), frame
            assert np.allclose(from_urdf(frame), world_T_body, atol=1e-9), frame
        tip = _world_pose(data.site_xpos[ids.grapple.tip_site], data.site_xmat[ids.grapple.tip_site])
        assert np.allclose(from_tf("holder/grapple_tip"), tip, atol=1e-9)
        assert np.allclose(from_urdf("holder/grapple_tip"), tip, atol=1e-9)
        world_T_base = HOLDER.world_T_base()
        assert np.allclose(forward_kinematics(q, tool_length_m=GRAPPLE.length_m, world_T_base=world_T_base), tip)
    assert np.allclose(from_tf("holder/base_link"), HOLDER.world_T_base(), atol=1e-12)
    assert tf["holder/base_link"][0] == "base_link"
    prefixed = other_arm_frames(scene, "arm2/base_link", "arm2/")[0]
    assert all(name.startswith("arm2/holder/") for name in prefixed.frame_names)


def test_the_printed_urdf_carries_both_arms_unless_asked_for_the_first_alone(capsys):
    from ros2_bridge import urdf

    assert urdf.main([]) == 0
    both = {link.get("name") for link in ET.fromstring(capsys.readouterr().out.split("\n", 1)[1]).iter("link")}
    assert urdf.main(["--first-arm-only"]) == 0
    first = {link.get("name") for link in ET.fromstring(capsys.readouterr().out.split("\n", 1)[1]).iter("link")}
    assert len(first) == 20 and first < both and {"holder/base_link", "holder/grapple_tip"} <= both - first
