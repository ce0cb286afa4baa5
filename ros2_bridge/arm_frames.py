"""The frame tree of an arm other than the first (the holder, ``era_common.arms``), as ROS sees it.

Frames (right-handed, metres), each named with the arm's MJCF prefix after ``--frame-prefix``
(``holder/link1``; ``arm2/holder/link1`` with ``--frame-prefix arm2/``):

* ``holder/base_link``: its base, D-H frame 0 (MJCF site ``holder/arm_base``), a child of the first arm's
  ``base_link`` (the sim's world frame) at the registry's base pose (``ArmSpec.base_position_m``,
  ``base_wxyz``), fixed;
* ``holder/link1`` … ``holder/link6``: its MJCF bodies, each turned by its revolute joint ``holder/joint1`` …
  ``holder/joint6`` about its z axis, as the first arm's (``ros2_bridge.frames``): at ``q_i = 0`` link ``i``
  is D-H frame ``i-1`` of the holder;
* ``holder/grapple``: the grapple probe's body, fixed to ``holder/link6`` on the flange; ``holder/grapple_tip``:
  the probe's tip (D-H frame n of the holder, ``GrappleSpec.length_m`` beyond the flange, the flange's axes),
  fixed to the probe, the frame that meets the client's fixture at a capture.

Joint names are the MJCF's (``holder/joint1``): unique beside the first arm's ``joint1`` in one URDF, and
what the bridge's ``/holder/joint_states`` names. For ``/tf``: ``joint_transforms(q)``, the joints at angles
``q`` (rad) from the D-H forward kinematics on its own base, and ``fixed_transforms()``, the fixed edges as the
model has them (``transforms(q)``: both).
"""

from __future__ import annotations

import mujoco
import numpy as np

from era_common.arms import ERA, ArmSpec
from era_common.kinematics import DEFAULT_VELOCITY_LIMIT_RADPS, N_JOINTS
from era_common.model import SceneModel
from ros2_bridge.frames import BASE_FRAME, FrameJoint, dh_joint_transforms, fixed_pose, pose


class OtherArmFrames:
    """The frames of ``arm`` (not the first) in ``scene``, hung from the first arm's base frame ``parent``.

    Args:
        scene: the compiled scene with the arm attached (``era_common.arm_mount``).
        arm: its registry entry.
        parent: the first arm's base frame (``ArmFrames.base``: ``base_link`` with the frame prefix).
        frame_prefix: ``--frame-prefix`` (put in front of the arm's own prefix).
    """

    def __init__(self, scene: SceneModel, arm: ArmSpec, parent: str = BASE_FRAME, frame_prefix: str = ""):
        if arm.name not in scene.arms:
            raise ValueError(f"the scene has no arm {arm.name!r}")
        ids = scene.arms[arm.name]
        m = scene.model
        self.arm, self.scene = arm, scene
        self.prefix = frame_prefix + arm.prefix
        self.base = self.prefix + BASE_FRAME
        body = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, arm.mjcf(name))  # noqa: E731
        #: Each frame drawn from an MJCF body, by frame name (the URDF's geometry).
        self.bodies: dict[str, int] = {f"{self.prefix}link{i}": body(f"link{i}") for i in range(1, N_JOINTS + 1)}
        first_base_T_base = np.linalg.solve(ERA.world_T_base(), arm.world_T_base())
        edges = [FrameJoint(self.base, parent, first_base_T_base)]
        world_T_base = arm.world_T_base()
        link_parent = self.base
        for i, joint in enumerate(ids.joint_ids):
            child = f"{self.prefix}link{i + 1}"
            b = self.bodies[child]
            if not np.allclose(m.jnt_axis[joint], [0, 0, 1]) or not np.allclose(m.jnt_pos[joint], 0):
                raise ValueError(f"{arm.mjcf_joint_names[i]} must turn about its body's z axis through its origin")
            origin = pose(m.body_pos[b], m.body_quat[b])
            if i == 0:  # attached on a frame of the world body: its pose is the world's
                origin = np.linalg.solve(world_T_base, origin)
            edges.append(
                FrameJoint(
                    child=child,
                    parent=link_parent,
                    parent_T_origin=origin,
                    joint=arm.mjcf_joint_names[i],
                    lower_rad=float(ids.joint_lower_rad[i]),
                    upper_rad=float(ids.joint_upper_rad[i]),
                    effort_nm=float(ids.torque_limit_nm[i]),
                    velocity_rad_s=float(DEFAULT_VELOCITY_LIMIT_RADPS[i]),
                )
            )
            link_parent = child
        if ids.grapple is not None:
            g, link6 = ids.grapple, self.bodies[f"{self.prefix}link6"]
            probe = self.prefix + arm.grapple.body
            self.bodies[probe] = g.probe_body
            edges.append(FrameJoint(probe, link_parent, fixed_pose(m, g.probe_body, link6)))
            tip = pose(m.site_pos[g.tip_site], m.site_quat[g.tip_site])
            edges.append(FrameJoint(self.grapple_tip, probe, tip))
        self.edges: tuple[FrameJoint, ...] = tuple(edges)

    @property
    def grapple_tip(self) -> str | None:
        """The grapple probe's tip frame (None: the arm has no grapple)."""
        return None if self.arm.grapple is None else self.prefix + self.arm.grapple.tip_site

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Its joints' names, D-H order, as the URDF and ``/<arm>/joint_states`` give them."""
        return self.arm.mjcf_joint_names

    @property
    def joints(self) -> tuple[FrameJoint, ...]:
        return tuple(e for e in self.edges if e.joint is not None)

    @property
    def fixed(self) -> tuple[FrameJoint, ...]:
        return tuple(e for e in self.edges if e.joint is None)

    @property
    def frame_names(self) -> tuple[str, ...]:
        return tuple(e.child for e in self.edges)

    def joint_transforms(self, q_rad) -> list[tuple[str, str, np.ndarray]]:
        """``(parent, child, parent_T_child)`` of its six joints at angles ``q_rad`` (rad), D-H forward kinematics."""
        return dh_joint_transforms(self.joints, q_rad)

    def fixed_transforms(self) -> list[tuple[str, str, np.ndarray]]:
        """``(parent, child, parent_T_child)`` of its fixed edges: the base, the probe, its tip."""
        return [(e.parent, e.child, e.parent_T_origin) for e in self.fixed]

    def transforms(self, q_rad) -> list[tuple[str, str, np.ndarray]]:
        """Every edge at its joints' angles ``q_rad`` (rad): the fixed ones, then the joints."""
        return self.fixed_transforms() + self.joint_transforms(q_rad)


def other_arm_frames(scene: SceneModel, parent: str = BASE_FRAME, frame_prefix: str = "") -> list[OtherArmFrames]:
    """The frames of every arm of the scene after the first (``scene.arms``, in the registry's order)."""
    return [OtherArmFrames(scene, ids.spec, parent, frame_prefix) for ids in list(scene.arms.values())[1:]]
