"""The arm's frame tree as ROS sees it (URDF links, ``/tf``), read from the MJCF model.

Frames (all right-handed, metres; names get ``--frame-prefix`` in front):

* ``base_link``: the arm base, D-H frame 0 (MJCF site ``arm_base``), which is the sim's world frame:
  z up, the client satellite along -x.
* ``link1`` … ``link6``: the MJCF bodies. ``link<i>`` has its origin at D-H frame ``i-1``'s origin and
  turns with joint ``i`` about its own z axis: at ``q_i = 0`` it is D-H frame ``i-1``. Joint ``i`` (a
  URDF ``revolute`` joint, axis z) links ``link<i-1>`` (``base_link`` for i = 1) to ``link<i>``; its
  fixed origin is D-H row ``i-1`` at zero angle.
* ``wrist_ft``: the wrist force/torque sensor's frame (MJCF site ``wrist_ft``), fixed to ``link6`` on the
  tool flange, axes those of ``tool_tip``: the ``frame_id`` of ``/wrench``.
* ``cutter``, ``gripper``, ``inspector`` (``era_common.tools``): each tool's mount frame (its MJCF body),
  a child of ``link6`` through a URDF ``floating`` joint, on ``/tf``: the tool in hand on the flange
  (``wrist_ft``'s pose), a stowed one where its slot of the tool box holds it (the registry's nominal
  slot, expressed from ``link6``), as ``P/tm/tool`` ``in_hand`` says.
* each tool's tip, fixed to the tool (MJCF site: ``tool_tip`` for the cutter, the blade tip, D-H frame n
  with the cutter in hand; ``gripper_tip``, ``inspector_tip``), the tip's axes those of the flange.
* ``<camera>_camera``: each MJCF camera (``tool``, ``base``): MuJoCo's convention, x right, y up,
  looking along -z. ``<camera>_camera_optical_frame``: the same camera in ROS's optical convention
  (x right, y down, z forward), the ``frame_id`` of its images.

``/tf`` carries the six joint transforms, computed from the telemetered joint angles with the D-H
forward kinematics (``era_common.kinematics``), and the tools' (``tool_transforms``); ``/tf_static`` the
fixed ones, from the MJCF. The
URDF (``ros2_bridge.urdf``) is written from the same tree, so RViz2 poses the model with these frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from era_common.kinematics import DEFAULT_VELOCITY_LIMIT_RADPS, JOINT_NAMES, N_JOINTS, frame_transforms
from era_common.model import WRIST_SITE, SceneModel
from era_common.tools import TOOLS

BASE_FRAME = "base_link"
#: Camera frames: MuJoCo's camera frame -> ROS's optical frame (a half turn about x).
CAMERA_T_OPTICAL = np.diag([1.0, -1.0, -1.0, 1.0])


@dataclass(frozen=True)
class FrameJoint:
    """One edge of the tree: ``child`` hangs from ``parent`` at ``parent_T_origin`` (4x4, fixed), turned
    about the origin's z axis by the revolute joint ``joint`` when it has one."""

    child: str
    parent: str
    parent_T_origin: np.ndarray
    joint: str | None = None
    lower_rad: float = 0.0
    upper_rad: float = 0.0
    effort_nm: float = 0.0
    velocity_rad_s: float = 0.0
    floating: bool = False  # a tool's mount: its pose on /tf as the tool in hand says (parent_T_origin: in hand)

    @property
    def name(self) -> str:
        """The URDF joint's name: the arm's joint names, ``<child>_joint`` for the fixed ones."""
        return self.joint or f"{self.child}_joint"


def pose(pos, quat_wxyz) -> np.ndarray:
    """4x4 homogeneous transform of a position and a unit quaternion (w, x, y, z)."""
    T = np.eye(4)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(quat_wxyz, dtype=float))
    T[:3, :3] = rot.reshape(3, 3)
    T[:3, 3] = pos
    return T


def fixed_pose(m: mujoco.MjModel, body: int, ancestor: int) -> np.ndarray:
    """``ancestor_T_body`` (4x4) through the joint-less bodies between them (the wrist sensor's, between
    ``link6`` and ``cutter``); ValueError if a joint lies on the way."""
    T = np.eye(4)
    while body != ancestor:
        if m.body_jntnum[body] or body == 0:
            raise ValueError(f"body {body} is not fixed to body {ancestor}")
        T = pose(m.body_pos[body], m.body_quat[body]) @ T
        body = int(m.body_parentid[body])
    return T


def rot_z(angle_rad: float) -> np.ndarray:
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    return T


class ArmFrames:
    """The frame tree of the arm in ``scene`` (its MJCF model), parents before children.

    Args:
        scene: the model (default: the packaged one).
        prefix: put in front of every frame name (several arms on one ``/tf``), e.g. ``arm2/``.
    """

    def __init__(self, scene: SceneModel | None = None, prefix: str = ""):
        self.scene = scene or SceneModel()
        self.prefix = prefix
        m = self.scene.model
        self.base = prefix + BASE_FRAME
        body = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)  # noqa: E731
        self.link_bodies = {f"link{i}": body(f"link{i}") for i in range(1, N_JOINTS + 1)}
        #: Each tool's MJCF body, by its wire name (its frame's name without the prefix).
        self.tool_bodies = {tool.name: body(tool.name) for tool in TOOLS}
        site = self.scene.base_site
        world_T_base = pose(m.site_pos[site], m.site_quat[site])
        edges: list[FrameJoint] = []
        parent = self.base
        for i, name in enumerate(JOINT_NAMES):
            b = self.link_bodies[f"link{i + 1}"]
            jnt = self.scene.joint_ids[i]
            if not np.allclose(m.jnt_axis[jnt], [0, 0, 1]) or not np.allclose(m.jnt_pos[jnt], 0):
                raise ValueError(f"{name} must turn about its body's z axis through its origin, as D-H joints do")
            origin = pose(m.body_pos[b], m.body_quat[b])
            if i == 0:
                origin = np.linalg.inv(world_T_base) @ origin
            edges.append(
                FrameJoint(
                    child=prefix + f"link{i + 1}",
                    parent=parent,
                    parent_T_origin=origin,
                    joint=name,
                    lower_rad=float(self.scene.joint_lower_rad[i]),
                    upper_rad=float(self.scene.joint_upper_rad[i]),
                    effort_nm=float(self.scene.torque_limit_nm[i]),
                    velocity_rad_s=float(DEFAULT_VELOCITY_LIMIT_RADPS[i]),
                )
            )
            parent = prefix + f"link{i + 1}"
        link6 = self.link_bodies["link6"]
        wrist = self.scene.wrist_site
        link6_T_wrist = fixed_pose(m, int(m.site_bodyid[wrist]), link6) @ pose(m.site_pos[wrist], m.site_quat[wrist])
        edges.append(FrameJoint(self.wrench_frame, parent, link6_T_wrist))
        # Each tool is a body of its own, welded to the flange or to its slot (era_common.tools): held, its
        # mount frame is the wrist sensor's; stowed, its slot's, where the model as loaded puts it.
        self._link6_T_in_hand = link6_T_wrist
        data = mujoco.MjData(m)
        mujoco.mj_kinematics(m, data)
        base_T_world = np.linalg.inv(world_T_base)
        self._base_T_stowed = {}
        for tool in TOOLS:
            edges.append(FrameJoint(prefix + tool.name, parent, link6_T_wrist, floating=True))
            tip = self.scene.tools[tool.name].tip_site
            tool_T_tip = pose(m.site_pos[tip], m.site_quat[tip])
            edges.append(FrameJoint(prefix + tool.tip_site, prefix + tool.name, tool_T_tip))
            b = self.tool_bodies[tool.name]
            self._base_T_stowed[tool.name] = base_T_world @ pose(data.xpos[b], data.xquat[b])
        for camera in self.scene.cameras:
            cam = self.scene.camera_ids[camera.name]
            cam_parent = self.body_frame(int(m.cam_bodyid[cam]))
            frame = self.camera_frame(camera.name, optical=False)
            edges.append(FrameJoint(frame, cam_parent, pose(m.cam_pos[cam], m.cam_quat[cam])))
            edges.append(FrameJoint(self.camera_frame(camera.name), frame, CAMERA_T_OPTICAL))
        self.edges: tuple[FrameJoint, ...] = tuple(edges)

    @property
    def wrench_frame(self) -> str:
        """The wrist sensor's frame (``/wrench``'s ``frame_id``)."""
        return self.prefix + WRIST_SITE

    def body_frame(self, body_id: int) -> str:
        for name, b in (self.link_bodies | self.tool_bodies).items():
            if b == body_id:
                return self.prefix + name
        raise ValueError(f"body {body_id} is not a body of the arm")

    def camera_frame(self, camera: str, optical: bool = True) -> str:
        """``<camera>_camera_optical_frame`` (``optical``) or ``<camera>_camera``."""
        return f"{self.prefix}{camera}_camera" + ("_optical_frame" if optical else "")

    @property
    def frame_names(self) -> tuple[str, ...]:
        return (self.base, *(e.child for e in self.edges))

    @property
    def joints(self) -> tuple[FrameJoint, ...]:
        """The six revolute edges, in D-H order."""
        return tuple(e for e in self.edges if e.joint is not None)

    @property
    def fixed(self) -> tuple[FrameJoint, ...]:
        return tuple(e for e in self.edges if e.joint is None and not e.floating)

    @property
    def tools(self) -> tuple[FrameJoint, ...]:
        """The tools' mount frames (floating edges from ``link6``), in ``era_common.tools.TOOLS`` order."""
        return tuple(e for e in self.edges if e.floating)

    def static_transforms(self) -> list[tuple[str, str, np.ndarray]]:
        """``(parent, child, parent_T_child)`` of every fixed edge (``/tf_static``)."""
        return [(e.parent, e.child, e.parent_T_origin) for e in self.fixed]

    def tool_transforms(self, q_rad, in_hand: str | None) -> list[tuple[str, str, np.ndarray]]:
        """``(link6, tool, link6_T_tool)`` of every tool at joint angles ``q_rad`` (``/tf``): ``in_hand`` (a
        tool's wire name, None: none, as ``P/tm/tool`` says) on the flange, every other one in its slot."""
        q = np.asarray(q_rad, dtype=float)
        base_T_link6 = frame_transforms(q)[N_JOINTS - 1] @ rot_z(q[N_JOINTS - 1])
        out = []
        for tool, edge in zip(TOOLS, self.tools, strict=True):
            if tool.name == in_hand:
                out.append((edge.parent, edge.child, self._link6_T_in_hand))
            else:
                out.append((edge.parent, edge.child, np.linalg.solve(base_T_link6, self._base_T_stowed[tool.name])))
        return out

    def joint_transforms(self, q_rad) -> list[tuple[str, str, np.ndarray]]:
        """``(parent, child, parent_T_child)`` of the six joints at angles ``q_rad`` (``/tf``), from the
        D-H forward kinematics: ``base_T_link<i> = base_T_<D-H frame i-1> · Rz(q_i)``."""
        return dh_joint_transforms(self.joints, q_rad)


def dh_joint_transforms(joints, q_rad) -> list[tuple[str, str, np.ndarray]]:
    """``(parent, child, parent_T_child)`` of an arm's six revolute edges (``joints``, D-H order, the first's
    parent its base: D-H frame 0) at angles ``q_rad``: ``base_T_link<i> = base_T_<D-H frame i-1> · Rz(q_i)``."""
    q = np.asarray(q_rad, dtype=float)
    dh = frame_transforms(q)
    base_T_parent = np.eye(4)
    out = []
    for i, edge in enumerate(joints):
        base_T_child = dh[i] @ rot_z(q[i])
        out.append((edge.parent, edge.child, np.linalg.solve(base_T_parent, base_T_child)))
        base_T_parent = base_T_child
    return out
