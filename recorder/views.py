"""Foxglove messages derived on the ground from the wire's (built with foxglove-sdk's own message types).

Frames (Foxglove's 3D panel): ``world`` is the scene's world frame; ``dh_0`` … ``dh_6`` are the seven
D-H frames of the telemetered arm (``era_common.kinematics``: ``dh_0`` the arm base, ``dh_6`` the tip of
the tool in hand as the last ``P/tm/tool`` said, the cutter's blade tip until one comes, whose blade points
along -x), each a child of the one before, ``dh_0`` of ``world``; ``wrist_ft`` (a child of ``dh_6``, its
+x axis the tool's length along: 0.260 m for the cutter, same axes) is the wrist force/torque sensor's frame, the one
``P/tm/wrench`` is given in (Foxglove's Plot panel reads that channel's ``force`` and ``torque`` as they
are); ``<name>_camera``
(a child of ``world``) is each camera in the optical convention Foxglove's image panels use (+z along
the view, +x right, +y down in the image), posed from the MJCF model at the telemetered joints.
Stamps are the samples' onboard ``stamp`` (Unix s).

Another arm (issue 26's holder) has its D-H frames ``<arm>/dh_0`` … ``<arm>/dh_6`` (``arm_frame_transforms``):
``<arm>/dh_0`` its base, a child of ``world`` at the base pose ``P/sim/info`` ``arms[].base`` gives,
``<arm>/dh_6`` its end-effector's tip (the grapple probe's, ``arms[].grapple.length_m`` beyond the flange).
"""

from __future__ import annotations

from collections.abc import Sequence

import foxglove.messages as fg
import mujoco
import numpy as np

from era_common.kinematics import CUTTER_LENGTH_M, frame_transforms
from era_common.model import WRIST_SITE, Blanket, SceneModel
from era_common.tools import DEFAULT_TOOL, tool_length_m

WORLD_FRAME = "world"
#: MuJoCo's camera frame (looking along -z, y up) to the optical frame (+z forward, y down).
CAMERA_R_OPTICAL = np.diag([1.0, -1.0, -1.0])
BLANKET_RGBA = (0.85, 0.65, 0.13, 0.6)
CUT_RGBA = (0.8, 0.05, 0.05, 1.0)
CUT_LINE_WIDTH_M = 0.006
LOG_LEVELS = {"info": fg.LogLevel.Info, "warning": fg.LogLevel.Warning, "error": fg.LogLevel.Error}


def dh_frame(i: int) -> str:
    """The name of D-H frame ``i`` (0 = arm base, 6 = blade tip)."""
    return f"dh_{i}"


def camera_frame(name: str) -> str:
    return f"{name}_camera"


def timestamp(stamp_s: float) -> fg.Timestamp:
    sec, nsec = divmod(round(stamp_s * 1e9), 1_000_000_000)
    return fg.Timestamp(sec=max(0, sec), nsec=nsec if sec >= 0 else 0)


def _quaternion(R: np.ndarray) -> fg.Quaternion:
    wxyz = np.empty(4)
    mujoco.mju_mat2Quat(wxyz, np.ascontiguousarray(R, dtype=float).ravel())
    return fg.Quaternion(x=wxyz[1], y=wxyz[2], z=wxyz[3], w=wxyz[0])


def _vector(p) -> fg.Vector3:
    return fg.Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _transform(stamp: fg.Timestamp, parent: str, child: str, parent_T_child: np.ndarray) -> fg.FrameTransform:
    return fg.FrameTransform(
        timestamp=stamp,
        parent_frame_id=parent,
        child_frame_id=child,
        translation=_vector(parent_T_child[:3, 3]),
        rotation=_quaternion(parent_T_child[:3, :3]),
    )


def _color(rgba) -> fg.Color:
    return fg.Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


class FoxgloveViews:
    """Builds the Foxglove messages; the scene model gives the arm base and the cameras' mounts.

    Args:
        scene_model: the MJCF scene (default: the packaged one, compiled on first use).
    """

    def __init__(self, scene_model: SceneModel | None = None):
        self._scene = scene_model
        self._data: mujoco.MjData | None = None
        self._world_T_base: np.ndarray | None = None
        self._tip_T_wrist: np.ndarray | None = None
        #: The tool in hand (``P/tm/tool`` ``in_hand``; None: none): whose tip ``dh_6`` is.
        self.tool_in_hand: str | None = DEFAULT_TOOL

    def _model(self) -> tuple[SceneModel, mujoco.MjData]:
        if self._scene is None:
            self._scene = SceneModel()
        if self._data is None:
            self._data = mujoco.MjData(self._scene.model)
            self._scene.set_joint_positions(self._data, self._scene.home_qpos)  # the cutter on the flange
            mujoco.mj_kinematics(self._scene.model, self._data)
            site = self._scene.base_site
            self._world_T_base = np.eye(4)
            self._world_T_base[:3, :3] = self._data.site_xmat[site].reshape(3, 3)
            self._world_T_base[:3, 3] = self._data.site_xpos[site]
            poses = {}
            for name, site in (("tip", self._scene.tool_site), ("wrist", self._scene.wrist_site)):
                poses[name] = np.eye(4)
                poses[name][:3, :3] = self._data.site_xmat[site].reshape(3, 3)
                poses[name][:3, 3] = self._data.site_xpos[site]
            self._tip_T_wrist = np.linalg.solve(poses["tip"], poses["wrist"])
        return self._scene, self._data

    def joint_states(self, body: dict) -> fg.JointStates:
        """``foxglove.JointStates`` of a checked ``P/tm/joint_states`` body (rad, rad/s, N·m)."""
        joints = [
            fg.JointState(name=name, position=float(q), velocity=float(qd), effort=float(tau))
            for name, q, qd, tau in zip(body["name"], body["position"], body["velocity"], body["effort"], strict=True)
        ]
        return fg.JointStates(timestamp=timestamp(body["stamp"]), joints=joints)

    def frame_transforms(self, body: dict) -> fg.FrameTransforms:
        """The D-H frames, the wrist sensor's and the cameras at the telemetered joints of a joint-states body."""
        scene, data = self._model()
        stamp = timestamp(body["stamp"])
        length_m = tool_length_m(self.tool_in_hand)
        base_T = frame_transforms(body["position"], length_m)
        out = [_transform(stamp, WORLD_FRAME, dh_frame(0), self._world_T_base)]
        out += [
            _transform(stamp, dh_frame(i - 1), dh_frame(i), np.linalg.solve(base_T[i - 1], base_T[i]))
            for i in range(1, len(base_T))
        ]
        tip_T_wrist = self._tip_T_wrist.copy()  # the cutter's; another tool's tip is nearer or further along -x
        tip_T_wrist[:3, 3] += (length_m - CUTTER_LENGTH_M) * tip_T_wrist[:3, 0]
        out.append(_transform(stamp, dh_frame(len(base_T) - 1), WRIST_SITE, tip_T_wrist))
        # The tool in hand on the flange (a tool's camera rides on it), the others in their slots.
        data.qpos[:] = scene.qpos_for(np.asarray(body["position"], dtype=float), self.tool_in_hand)
        mujoco.mj_kinematics(scene.model, data)
        mujoco.mj_camlight(scene.model, data)  # the cameras' poses (mj_kinematics leaves them)
        for name, cam_id in scene.camera_ids.items():
            world_T_camera = np.eye(4)
            world_T_camera[:3, :3] = data.cam_xmat[cam_id].reshape(3, 3) @ CAMERA_R_OPTICAL
            world_T_camera[:3, 3] = data.cam_xpos[cam_id]
            out.append(_transform(stamp, WORLD_FRAME, camera_frame(name), world_T_camera))
        return fg.FrameTransforms(transforms=out)

    @staticmethod
    def arm_frame_transforms(arm: str, body: dict, world_T_base: np.ndarray, tool_length: float) -> fg.FrameTransforms:
        """Another arm's D-H frames (module docstring) at the telemetered joints of its joint-states ``body``:
        ``arm`` its name, ``world_T_base`` its base (4x4), ``tool_length`` its tip beyond the flange (m)."""
        stamp = timestamp(body["stamp"])
        base_T = frame_transforms(body["position"], tool_length)
        out = [_transform(stamp, WORLD_FRAME, f"{arm}/{dh_frame(0)}", world_T_base)]
        out += [
            _transform(
                stamp, f"{arm}/{dh_frame(i - 1)}", f"{arm}/{dh_frame(i)}", np.linalg.solve(base_T[i - 1], base_T[i])
            )
            for i in range(1, len(base_T))
        ]
        return fg.FrameTransforms(transforms=out)

    @staticmethod
    def compressed_image(camera: str, jpeg: bytes, stamp_s: float) -> fg.CompressedImage:
        """The frame as ``foxglove.CompressedImage``: the JPEG bytes as they came, not re-encoded."""
        return fg.CompressedImage(timestamp=timestamp(stamp_s), frame_id=camera_frame(camera), data=jpeg, format="jpeg")

    @staticmethod
    def scene_update(cuts_world_m: Sequence, stamp_s: float, blanket: Blanket | None) -> fg.SceneUpdate:
        """The blanket (a translucent gold box, when its geometry is known) and its cuts (red polylines)."""
        stamp = timestamp(stamp_s)
        entities = []
        if blanket is not None:
            R = np.column_stack([blanket.normal, blanket.u, blanket.v])  # the box is thinnest along its normal
            cube = fg.CubePrimitive(
                pose=fg.Pose(position=_vector(blanket.center), orientation=_quaternion(R)),
                size=fg.Vector3(x=blanket.thickness, y=blanket.size[0], z=blanket.size[1]),
                color=_color(BLANKET_RGBA),
            )
            entities.append(fg.SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="blanket", cubes=[cube]))
        lines = [
            fg.LinePrimitive(
                type=fg.LinePrimitiveLineType.LineStrip,
                thickness=CUT_LINE_WIDTH_M,
                points=[fg.Point3(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in line],
                color=_color(CUT_RGBA),
            )
            for line in cuts_world_m
            if len(line) >= 2
        ]
        entities.append(fg.SceneEntity(timestamp=stamp, frame_id=WORLD_FRAME, id="cuts", lines=lines))
        return fg.SceneUpdate(entities=entities)

    @staticmethod
    def log(event: dict) -> fg.Log:
        """An event as ``foxglove.Log``: its level, ``code: message``, named by its code."""
        return fg.Log(
            timestamp=timestamp(event["stamp"]),
            level=LOG_LEVELS.get(event["level"], fg.LogLevel.Unknown),
            message=f"{event['code']}: {event['message']}",
            name=event["code"],
        )
