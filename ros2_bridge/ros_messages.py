"""The ROS 2 messages the bridge speaks: their pinned Jazzy type hashes, CDR through ``rosbags``, and
conversions from and to the contract's telemetry and telecommands.

``rosbags``' Jazzy typestore has the message definitions and serializes CDR (little-endian, with the
encapsulation header). The type hashes (REP-2011 ``RIHS01``) are pinned here, as ROS 2 Jazzy's
``rosidl`` generates them; ``tests/test_ros2_wire.py`` checks that ``rosbags`` and an independent
implementation (``zenoh-ros2-sdk``) compute the same.

Conventions: ROS time is (``sec``, ``nanosec``) since the Unix epoch, from the contract's ``stamp``
(Unix s, float); joint order is D-H order (``era_common.kinematics.JOINT_NAMES``); transforms are
``parent_T_child`` (``header.frame_id`` = parent, ``child_frame_id`` = child), translation in m,
rotation a unit quaternion (ROS order x, y, z, w).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from functools import cache
from typing import Any

import mujoco
import numpy as np
from rosbags.typesys import Stores, get_typestore

from era_common.kinematics import JOINT_NAMES, N_JOINTS
from era_common.wire import JointStates, Wrench

JOINT_STATE = "sensor_msgs/msg/JointState"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
STRING = "std_msgs/msg/String"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"

#: ROS 2 Jazzy's type hashes of the messages the bridge publishes or takes (Kilted and Rolling
#: have the same definitions of these, so the same hashes).
JAZZY_TYPE_HASHES: dict[str, str] = {
    JOINT_STATE: "RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e",
    COMPRESSED_IMAGE: "RIHS01_15640771531571185e2efc8a100baf923961a4d15d5569652e6cb6691e8e371a",
    CAMERA_INFO: "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
    TF_MESSAGE: "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087",
    STRING: "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    POSE_STAMPED: "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8",
    WRENCH_STAMPED: "RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77",
}


@cache
def typestore():
    """``rosbags``' ROS 2 Jazzy typestore (message classes, CDR)."""
    return get_typestore(Stores.ROS2_JAZZY)


def message_class(ros_type: str):
    return typestore().types[ros_type]


def serialize(message: Any, ros_type: str) -> bytes:
    """CDR little-endian with the encapsulation header."""
    return bytes(typestore().serialize_cdr(message, ros_type))


def deserialize(data: bytes, ros_type: str) -> Any:
    """A message from CDR; ``ValueError`` when ``data`` is not one of ``ros_type``."""
    try:
        return typestore().deserialize_cdr(data, ros_type)
    except Exception as exc:  # rosbags raises struct.error, IndexError, its own errors... on bad bytes
        raise ValueError(f"not a CDR {ros_type}: {type(exc).__name__}: {exc}") from None


def ros_time(stamp_s: float):
    """``builtin_interfaces/msg/Time`` of a Unix time in seconds (the fraction rounded to the ns)."""
    sec = math.floor(stamp_s)
    nanosec = round((stamp_s - sec) * 1e9)  # the subtraction is exact: no precision lost to the large sec
    if nanosec >= 1_000_000_000:
        sec, nanosec = sec + 1, nanosec - 1_000_000_000
    return message_class("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def stamp_s(time_msg) -> float:
    """Unix seconds of a ``builtin_interfaces/msg/Time``."""
    return time_msg.sec + time_msg.nanosec * 1e-9


def header(stamp: float, frame_id: str = ""):
    return message_class("std_msgs/msg/Header")(stamp=ros_time(stamp), frame_id=frame_id)


def joint_state(state: JointStates, frame_id: str = ""):
    """``sensor_msgs/msg/JointState`` of a ``P/tm/joint_states`` sample; header stamp = its onboard ``stamp``."""
    return message_class(JOINT_STATE)(
        header=header(state.stamp, frame_id),
        name=list(state.joint_names),
        position=np.asarray(state.position_rad, dtype=np.float64),
        velocity=np.asarray(state.velocity_rad_s, dtype=np.float64),
        effort=np.asarray(state.effort_nm, dtype=np.float64),
    )


def wrench_stamped(wrench: Wrench, frame_id: str):
    """``geometry_msgs/msg/WrenchStamped`` of a ``P/tm/wrench`` sample: force (N) and torque (N·m) as they
    came, in ``frame_id`` (the sensor frame, ``wrist_ft``); header stamp = its onboard ``stamp``. The
    sign is the contract's: what the arm side exerts on the tool (docs/protocol.md)."""
    types = typestore().types
    vector = lambda v: types["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))  # noqa: E731
    body = types["geometry_msgs/msg/Wrench"](force=vector(wrench.force_n), torque=vector(wrench.torque_nm))
    return message_class(WRENCH_STAMPED)(header=header(wrench.stamp, frame_id), wrench=body)


def compressed_image(jpeg: bytes, stamp: float, frame_id: str):
    """``sensor_msgs/msg/CompressedImage`` holding the JPEG bytes as they came (``format`` ``jpeg``)."""
    return message_class(COMPRESSED_IMAGE)(
        header=header(stamp, frame_id), format="jpeg", data=np.frombuffer(jpeg, dtype=np.uint8)
    )


def camera_info(width_px: int, height_px: int, fovy_deg: float, stamp: float, frame_id: str):
    """``sensor_msgs/msg/CameraInfo`` of an ideal pinhole camera as MuJoCo renders it: square pixels,
    vertical field of view ``fovy_deg``, principal point at the image centre, no distortion.

    ``fy = (height / 2) / tan(fovy / 2) = fx``; ``cx = (width - 1) / 2``, ``cy = (height - 1) / 2``
    (ROS puts pixel centres on integer coordinates). ``P = [K | 0]``: a monocular camera.
    """
    f = (height_px / 2) / math.tan(math.radians(fovy_deg) / 2)
    cx, cy = (width_px - 1) / 2, (height_px - 1) / 2
    k = np.array([f, 0, cx, 0, f, cy, 0, 0, 1], dtype=np.float64)
    p = np.array([f, 0, cx, 0, 0, f, cy, 0, 0, 0, 1, 0], dtype=np.float64)
    roi = message_class("sensor_msgs/msg/RegionOfInterest")(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return message_class(CAMERA_INFO)(
        header=header(stamp, frame_id),
        height=height_px,
        width=width_px,
        distortion_model="plumb_bob",
        d=np.zeros(5),
        k=k,
        r=np.eye(3).ravel(),
        p=p,
        binning_x=0,
        binning_y=0,
        roi=roi,
    )


def transform_stamped(parent_T_child: np.ndarray, parent: str, child: str, stamp: float):
    """``geometry_msgs/msg/TransformStamped`` of a 4x4 homogeneous ``parent_T_child`` (m)."""
    types = typestore().types
    x, y, z = (float(v) for v in parent_T_child[:3, 3])
    qw, qx, qy, qz = quaternion_wxyz(parent_T_child[:3, :3])
    transform = types["geometry_msgs/msg/Transform"](
        translation=types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z),
        rotation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
    )
    return types["geometry_msgs/msg/TransformStamped"](
        header=header(stamp, parent), child_frame_id=child, transform=transform
    )


def tf_message(transforms: Iterable[tuple[str, str, np.ndarray]], stamp: float):
    """``tf2_msgs/msg/TFMessage`` of ``(parent, child, parent_T_child)`` triples, all at ``stamp``."""
    return message_class(TF_MESSAGE)(
        transforms=[transform_stamped(T, parent, child, stamp) for parent, child, T in transforms]
    )


def string(text: str):
    return message_class(STRING)(data=text)


def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a 3x3 rotation matrix (MuJoCo's conversion)."""
    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, np.ascontiguousarray(R, dtype=float).reshape(9))
    return wxyz


def joint_targets(command, joint_names: Sequence[str] = JOINT_NAMES) -> list[float]:
    """The joint targets (rad, D-H order) a ``sensor_msgs/msg/JointState`` command asks for.

    ``position`` holds one target per joint: in D-H order when ``name`` is empty, else in the order
    of ``name``, which must list every joint once. Only the count and the names are checked here;
    the values (finite, within the limits) are checked onboard, as for every telecommand.

    Raises:
        ValueError: with the reason, when the message does not name the joints so.
    """
    names = list(command.name)
    positions = [float(p) for p in command.position]
    if not names:
        if len(positions) != N_JOINTS:
            raise ValueError(f"'position' holds {len(positions)} values and 'name' is empty: give {N_JOINTS}")
        return positions
    if len(names) != len(positions):
        raise ValueError(f"'name' has {len(names)} entries but 'position' {len(positions)}")
    if sorted(names) != sorted(joint_names):
        raise ValueError(f"'name' must list each of {', '.join(joint_names)} once, got {', '.join(names)}")
    by_name: Mapping[str, float] = dict(zip(names, positions, strict=True))
    return [by_name[name] for name in joint_names]


def tool_pose_target(command, base_frame: str) -> tuple[list[float], list[float]]:
    """(``position`` (m), ``wxyz``) of a ``geometry_msgs/msg/PoseStamped`` tool pose command, for
    ``P/tc/tool_pose``: the tip of the tool in hand (``tool_tip``, ``gripper_tip``, ...) in ``base_frame``,
    the arm base the bridge's ``/tf`` starts from, which is the contract's world frame. ROS's quaternion
    (x, y, z, w) becomes ``wxyz``; it is sent as it came (the unit-norm check, like every other, is onboard).

    Raises:
        ValueError: when ``header.frame_id`` is not ``base_frame`` (no other frame is transformed here).
    """
    frame_id = command.header.frame_id
    if frame_id != base_frame:
        raise ValueError(f"header.frame_id must be '{base_frame}' (the arm base, the world frame), got '{frame_id}'")
    p, q = command.pose.position, command.pose.orientation
    return [float(p.x), float(p.y), float(p.z)], [float(q.w), float(q.x), float(q.y), float(q.z)]
