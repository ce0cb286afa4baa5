"""The MuJoCo model of the servicing scene and the facts read from it (one source of truth).

The model lives in ``era_common/assets/``; this module loads it and reads the names, limits, camera
placement and blanket geometry that the rest of the code needs, so none of them is repeated.
All positions are in the world frame (= the arm-base D-H frame 0), metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import mujoco
import numpy as np

from era_common.arm_model import ArmIds, index_of, read_arm
from era_common.arm_mount import apply_home, assemble
from era_common.arms import ARMS, FIRST_ARM
from era_common.assets import SCENE_XML
from era_common.cameras import CAMERAS, CameraSpec, mounted_names
from era_common.client import ClientBody
from era_common.flap_slots import FlapSlots
from era_common.kinematics import JOINT_NAMES, forward_kinematics
from era_common.tools import DEFAULT_TOOL, TOOL_NAMES, TOOLS

#: Bodies of the arm: joints 1..6, then the tools (``era_common.tools``; free bodies, each welded to the
#: flange or to its slot, so a stowed tool counts as the arm's: it moves with the arm once taken).
ARM_BODIES = (*(f"link{i}" for i in range(1, 7)), *TOOL_NAMES)
#: Bodies of the two spacecraft (the blanket belongs to the client, the tool box and the docking probe, drawn
#: only, to the servicer).
SPACECRAFT_BODIES = ("servicer", "client", "blanket", "tool_box", "docking_probe")
#: The wrist force/torque sensor (``era_common/assets/build.py`` writes it): a joint-less, massless
#: body between link 6 and the cutter, its site on the tool flange (the sensor frame: origin on the
#: flange, axes those of D-H frame n, the blade tip 0.260 m along its -x), and MuJoCo's ``force``
#: and ``torque`` sensors on that site. The site's name is the frame's name on the wire.
WRIST_BODY = "wrist_ft"
WRIST_SITE = "wrist_ft"
WRIST_FORCE_SENSOR = "wrist_force"
WRIST_TORQUE_SENSOR = "wrist_torque"


@dataclass(frozen=True)
class Blanket:
    """The MLI blanket panel in the world frame.

    ``center`` is the mid-plane's centre; ``normal`` points out of the client satellite, towards
    the arm; ``thickness`` is the full thickness of the material. Two regions, on purpose:

    * ``on_blanket``: where a cut request may put its points (the wire contract,
      ``docs/protocol.md``): ``|dot(p - center, normal)| <= thickness`` and the ``(u, v)``
      coordinates within half of ``size``. The band is twice the material's: it takes points on
      either face and up to half a thickness beyond it (the planner projects them onto the
      mid-plane anyway).
    * ``inside_material``: where the blade tip cuts: ``|n| <= thickness / 2`` and within the outline.
    """

    center: np.ndarray
    normal: np.ndarray
    u: np.ndarray
    v: np.ndarray
    size: tuple[float, float]
    thickness: float

    def to_plane(self, p_world) -> np.ndarray:
        """(u, v, n) coordinates (m) of world points, shape (..., 3)."""
        d = np.asarray(p_world, dtype=float) - self.center
        return np.stack([d @ self.u, d @ self.v, d @ self.normal], axis=-1)

    def from_plane(self, uvn) -> np.ndarray:
        """World points from (u, v, n) coordinates, shape (..., 3)."""
        uvn = np.asarray(uvn, dtype=float)
        return self.center + uvn[..., :1] * self.u + uvn[..., 1:2] * self.v + uvn[..., 2:3] * self.normal

    def on_blanket(self, p_world) -> bool:
        """True when a world point (m) is on the blanket as a cut request's point: within ``thickness``
        of the mid-plane and inside the outline."""
        u, v, n = self.plane_point(p_world)
        return abs(n) <= self.thickness and self.in_outline(u, v)

    def inside_material(self, p_world) -> bool:
        """True when a world point (m) is inside the blanket material: within ``thickness / 2`` of the
        mid-plane and inside the outline. Cheap: called every physics tick."""
        return self.inside_material_uvn(*self.plane_point(p_world))

    def inside_material_uvn(self, u_m: float, v_m: float, n_m: float) -> bool:
        """``inside_material`` of a point given by its ``plane_point`` coordinates (m)."""
        half_u, half_v, half_n = self._material_half_extent_m
        return abs(u_m) <= half_u and abs(v_m) <= half_v and abs(n_m) <= half_n

    def in_outline(self, u_m: float, v_m: float) -> bool:
        """True when blanket coordinates (m, from the centre along ``u`` and ``v``) are within the outline."""
        return abs(u_m) <= self.size[0] / 2 and abs(v_m) <= self.size[1] / 2

    def plane_point(self, p_world) -> tuple[float, float, float]:
        """(u, v, n) coordinates (m) of one world point, as Python floats: ``to_plane`` for one point,
        several times cheaper (the physics tick calls it)."""
        px, py, pz = np.asarray(p_world, dtype=float).tolist()
        cx, cy, cz = self._center_m
        return self.plane_vector((px - cx, py - cy, pz - cz))

    def plane_vector(self, w_world) -> tuple[float, float, float]:
        """(u, v, n) components of one world vector (a velocity, an axis; an array or three floats), as
        Python floats."""
        x, y, z = w_world.tolist() if isinstance(w_world, np.ndarray) else w_world
        (ux, uy, uz), (vx, vy, vz), (nx, ny, nz) = self._plane_rows
        return ux * x + uy * y + uz * z, vx * x + vy * y + vz * z, nx * x + ny * y + nz * z

    @cached_property
    def _plane_rows(self) -> tuple[tuple[float, float, float], ...]:
        """World -> (u, v, n): the blanket axes, as rows of Python floats."""
        return tuple(tuple(np.asarray(a, dtype=float).tolist()) for a in (self.u, self.v, self.normal))

    @cached_property
    def _center_m(self) -> tuple[float, float, float]:
        return tuple(np.asarray(self.center, dtype=float).tolist())

    @cached_property
    def _material_half_extent_m(self) -> tuple[float, float, float]:
        return self.size[0] / 2, self.size[1] / 2, self.thickness / 2

    def transformed(self, world_T_moved) -> Blanket:
        """This blanket moved rigidly by ``world_T_moved`` (4x4, world frame): the same panel elsewhere."""
        T = np.asarray(world_T_moved, dtype=float)
        R, t = T[:3, :3], T[:3, 3]
        return Blanket(R @ self.center + t, R @ self.normal, R @ self.u, R @ self.v, self.size, self.thickness)

    def world_T_plane(self) -> np.ndarray:
        """The blanket's own frame (4x4, world): origin ``center``, axes ``u``, ``v``, ``normal`` (right-handed)."""
        T = np.eye(4)
        T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = self.u, self.v, self.normal, self.center
        return T

    @classmethod
    def from_json(cls, obj: dict) -> Blanket:
        """The blanket of a ``P/sim/info`` reply (its ``blanket`` field)."""
        return cls(
            np.array(obj["center"], float),
            np.array(obj["normal"], float),
            np.array(obj["u"], float),
            np.array(obj["v"], float),
            (float(obj["size"][0]), float(obj["size"][1])),
            float(obj["thickness"]),
        )

    def to_json(self) -> dict:
        return {
            "center": self.center.tolist(),
            "normal": self.normal.tolist(),
            "u": self.u.tolist(),
            "v": self.v.tolist(),
            "size": list(self.size),
            "thickness": self.thickness,
        }


@dataclass(frozen=True)
class ToolIds:
    """The model's ids of one tool (``era_common.tools.ToolSpec``): its body, its free joint's ``qpos``
    (7: position, then ``wxyz``) and ``qvel`` (6) addresses, its mount and tip sites, its two welds
    (``hold``: on the flange, ``stow``: in its slot) and its slot's site."""

    body: int
    qpos_adr: int
    dof_adr: int
    mount_site: int
    tip_site: int
    hold_eq: int
    stow_eq: int
    slot_site: int


def load_model(path: Path | str = SCENE_XML) -> mujoco.MjModel:
    """Compile the scene (default the packaged ``scene.xml``) with every arm of the registry: the first arm as
    the file has it, the others attached (``era_common.arm_mount``), each at home in the ``home`` keyframe."""
    model = assemble(path).compile()
    apply_home(model)
    return model


class SceneModel:
    """A compiled scene plus the indices and facts read from it.

    Args:
        model: the compiled scene (default: the packaged one).
        cameras: the cameras it carries (default: the registry, ``era_common.cameras.CAMERAS``).
    """

    def __init__(self, model: mujoco.MjModel | None = None, cameras: Sequence[CameraSpec] = CAMERAS):
        self.model = model if model is not None else load_model()
        m = self.model
        self.joint_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES])
        if np.any(self.joint_ids < 0):
            raise ValueError(f"model lacks one of the joints {JOINT_NAMES}")
        self.qpos_adr = m.jnt_qposadr[self.joint_ids]
        self.dof_adr = m.jnt_dofadr[self.joint_ids]
        self.actuator_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in JOINT_NAMES])
        #: The same three for indexing ``qpos``; ``qvel``, ``qacc`` and ``qfrc_*``; ``ctrl``: slices where they
        #: are consecutive (the packaged scene: 0..5), as the simulation reads and writes them every tick.
        self.qpos_index = index_of(self.qpos_adr)
        self.dof_index = index_of(self.dof_adr)
        self.actuator_index = index_of(self.actuator_ids)
        self.joint_lower_rad = m.jnt_range[self.joint_ids, 0].copy()
        self.joint_upper_rad = m.jnt_range[self.joint_ids, 1].copy()
        self.torque_limit_nm = m.actuator_ctrlrange[self.actuator_ids, 1].copy()
        self.tool_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tool_tip")
        self.base_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "arm_base")
        #: The cameras, in order, and the MJCF camera id of each wire name (a tool's camera included:
        #: ``mounted_cameras`` says which are on the arm with a given tool in hand).
        self.cameras = tuple(cameras)
        self.camera_ids = {c.name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, c.mjcf_name) for c in self.cameras}
        missing = [c.mjcf_name for c in self.cameras if self.camera_ids[c.name] < 0]
        if missing:
            raise ValueError(f"model lacks the cameras {missing}; it has {self._mjcf_camera_names()}")
        self.arm_body_ids = frozenset(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ARM_BODIES)
        self.spacecraft_body_ids = frozenset(
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in SPACECRAFT_BODIES
        )
        self.wrist_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, WRIST_SITE)
        force, torque = (
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, n) for n in (WRIST_FORCE_SENSOR, WRIST_TORQUE_SENSOR)
        )
        #: ``sensordata`` slices of the wrist sensor's force (N) and torque (N·m); None without the sensor.
        self.wrist_force_index = None if force < 0 else slice(m.sensor_adr[force], m.sensor_adr[force] + 3)
        self.wrist_torque_index = None if torque < 0 else slice(m.sensor_adr[torque], m.sensor_adr[torque] + 3)
        #: Every tool's ids (``ToolIds``), by wire name.
        self.tools = {t.name: self._tool_ids(t) for t in TOOLS}
        self.home_qpos = m.key_qpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_KEY, "home")][self.qpos_adr].copy()
        #: The blanket with the client satellite at rest (every dock joint 0), world frame: ``P/sim/info``'s.
        self.blanket = self._read_blanket()
        #: The client satellite (``era_common.client``): its dock joints, its pose, the blanket where it is now.
        self.client = ClientBody(m, self.blanket)
        #: The flap slots (``era_common.flap_slots``): where flaps the cuts free go in the model.
        self.flap_slots = FlapSlots(m)
        #: Every arm of the registry (``era_common.arms``) the model has, by name, the first first: its ids
        #: (``era_common.arm_model.ArmIds``). A scene compiled from ``scene.xml`` alone has the first arm only.
        self.arms: dict[str, ArmIds] = {}
        for spec in ARMS:
            ids = read_arm(m, spec)
            if ids is not None:
                self.arms[spec.name] = ids
        #: The bodies of the arms other than the first: they collide with the first arm's and the satellites
        #: (``forbidden_contacts``), and the first arm's planners keep clear of them.
        self.other_arm_body_ids = frozenset().union(*(a.body_ids for n, a in self.arms.items() if n != FIRST_ARM))
        #: ``qpos0`` with every arm but the first at its home (``ArmSpec.home_rad``): where a reset and a ground
        #: view put them (``qpos0`` itself has them straight up: ``era_common.arm_mount``).
        self.rest_qpos = m.qpos0.copy()
        for name, arm in self.arms.items():
            if name != FIRST_ARM:
                self.rest_qpos[arm.qpos_index] = arm.spec.home_rad

    def _tool_ids(self, tool) -> ToolIds:
        m = self.model

        def id_of(kind, name: str) -> int:
            found = mujoco.mj_name2id(m, kind, name)
            if found < 0:
                raise ValueError(f"model lacks {kind.name} {name!r} of tool {tool.name!r} (era_common/assets/build.py)")
            return found

        body = id_of(mujoco.mjtObj.mjOBJ_BODY, tool.name)
        joint = int(m.body_jntadr[body])
        return ToolIds(
            body=body,
            qpos_adr=int(m.jnt_qposadr[joint]),
            dof_adr=int(m.jnt_dofadr[joint]),
            mount_site=id_of(mujoco.mjtObj.mjOBJ_SITE, tool.mount_site),
            tip_site=id_of(mujoco.mjtObj.mjOBJ_SITE, tool.tip_site),
            hold_eq=id_of(mujoco.mjtObj.mjOBJ_EQUALITY, tool.hold_weld),
            stow_eq=id_of(mujoco.mjtObj.mjOBJ_EQUALITY, tool.stow_weld),
            slot_site=id_of(mujoco.mjtObj.mjOBJ_SITE, tool.slot),
        )

    def place_tools(
        self, data: mujoco.MjData, in_hand: str | None = DEFAULT_TOOL, model: mujoco.MjModel | None = None
    ) -> None:
        """Put the tools where their welds hold them, at rest, for ``data``'s joint positions: ``in_hand``
        (None: none) on the flange, every other tool in its slot, and switch the welds to match; ends
        with ``mj_kinematics``. For a model a weld holds exactly (a reset, a checker, a ground view):
        the tool's mount frame on its site's. ``model``: the one ``data`` belongs to (default: this
        scene's; the sim's own copy when its slots are moved on purpose)."""
        m = self.model if model is None else model
        mujoco.mj_kinematics(m, data)
        quat = np.zeros(4)
        for name, ids in self.tools.items():
            held = name == in_hand
            site = self.wrist_site if held else ids.slot_site
            mujoco.mju_mat2Quat(quat, data.site_xmat[site])
            data.qpos[ids.qpos_adr : ids.qpos_adr + 3] = data.site_xpos[site]
            data.qpos[ids.qpos_adr + 3 : ids.qpos_adr + 7] = quat
            data.qvel[ids.dof_adr : ids.dof_adr + 6] = 0.0
            data.eq_active[ids.hold_eq] = held
            data.eq_active[ids.stow_eq] = not held
        mujoco.mj_kinematics(m, data)

    def _read_blanket(self) -> Blanket:
        m = self.model
        data = mujoco.MjData(m)
        mujoco.mj_kinematics(m, data)
        gid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "blanket")
        half = m.geom_size[gid]
        rot = data.geom_xmat[gid].reshape(3, 3)
        # The blanket box is thinnest along its local x: that axis is the normal.
        return Blanket(
            center=data.geom_xpos[gid].copy(),
            normal=rot[:, 0].copy(),
            u=rot[:, 1].copy(),
            v=rot[:, 2].copy(),
            size=(float(2 * half[1]), float(2 * half[2])),
            thickness=float(2 * half[0]),
        )

    def joint_positions(self, data: mujoco.MjData) -> np.ndarray:
        return data.qpos[self.qpos_index].copy()

    def joint_velocities(self, data: mujoco.MjData) -> np.ndarray:
        return data.qvel[self.dof_index].copy()

    def set_joint_positions(self, data: mujoco.MjData, q, tool_in_hand: str | None = DEFAULT_TOOL) -> None:
        """The joints at ``q`` (rad, the links' angles), and ``tool_in_hand`` (None: none) carried on the
        flange as its weld holds it (its free joint's ``qpos`` set to the flange's pose by forward
        kinematics: the arm base is the world origin); the other tools' ``qpos`` is left as it is (in
        their slots, for a model as loaded). Call ``mj_kinematics`` after, as before tools existed."""
        data.qpos[self.qpos_index] = q
        if tool_in_hand is not None:
            adr = self.tools[tool_in_hand].qpos_adr
            data.qpos[adr : adr + 7] = self.flange_qpos(q)

    def qpos_for(self, q, tool_in_hand: str | None = DEFAULT_TOOL) -> np.ndarray:
        """A full ``qpos`` (``rest_qpos``: every tool in its slot, every other arm at home) with the joints at ``q`` and
        ``tool_in_hand`` on the flange: what a ground view renders for joint angles alone."""
        qpos = self.rest_qpos.copy()
        qpos[self.qpos_index] = q
        if tool_in_hand is not None:
            adr = self.tools[tool_in_hand].qpos_adr
            qpos[adr : adr + 7] = self.flange_qpos(q)
        return qpos

    @staticmethod
    def flange_qpos(q) -> np.ndarray:
        """A free joint's ``qpos`` (position, ``wxyz``) that puts a tool's mount frame on the flange for
        joints ``q`` (rad): D-H frame n with no tool beyond the flange."""
        world_T_flange = forward_kinematics(q, tool_length_m=0.0)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, world_T_flange[:3, :3].ravel())
        return np.concatenate([world_T_flange[:3, 3], quat])

    def wrist_wrench(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """The wrist sensor's reading after a step or ``mj_forward``: (force (N), torque (N·m)), noise-free.

        MuJoCo's convention, which the wire keeps (``P/tm/wrench``, docs/protocol.md): the wrench the
        arm side (link 6) exerts on the tool side (the cutter and all beyond it), in the sensor site's
        frame, the torque about the site's origin. At rest it holds the tool up: the tool's weight
        reversed (+m·|g| upwards in the world); an external force f pushing on the tool reads -f.
        """
        return data.sensordata[self.wrist_force_index].copy(), data.sensordata[self.wrist_torque_index].copy()

    def _mjcf_camera_names(self) -> list[str]:
        return [mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(self.model.ncam)]

    def mounted_cameras(self, in_hand: str | None) -> tuple[str, ...]:
        """The wire names of the cameras on the arm with ``in_hand`` (a tool's name, None: none) held, in
        order: the fixed ones and that tool's (``era_common.cameras.CameraSpec.tool``)."""
        return mounted_names(self.cameras, in_hand)

    def camera_tool(self, name: str) -> str | None:
        """The tool that carries camera ``name``, or None for one fixed on link 6."""
        return next(c.tool for c in self.cameras if c.name == name)

    def camera_fovy_deg(self, name: str) -> float:
        """The vertical field of view of a wire camera (deg, as MJCF)."""
        return float(self.model.cam_fovy[self.camera_ids[name]])

    def forbidden_contacts(self, data: mujoco.MjData) -> list[tuple[str, str]]:
        """Active contacts between an arm body and a spacecraft body, as (arm geom, other geom) names.

        The blade-blanket pair is excluded in the model itself, so it never appears here.
        """
        return self.forbidden_contact_depth(data)[0]

    def forbidden_contact_depth(self, data: mujoco.MjData) -> tuple[list[tuple[str, str]], float]:
        """``forbidden_contacts`` and the deepest penetration among them (m, >= 0; 0 without contact)."""
        found = self.forbidden_contact_depths(data)
        return [(a, b) for a, b, _d in found], max((d for _a, _b, d in found), default=0.0)

    def forbidden_contact_depths(self, data: mujoco.MjData) -> list[tuple[str, str, float]]:
        """The forbidden contacts with each one's penetration (m, >= 0).

        Forbidden: an arm body (the first arm's, its tools, another arm's) with a spacecraft body, and the
        first arm's with another arm's; each as (the first arm's or the arm's geom, the other geom, depth)."""
        m = self.model
        found = []
        arm, others, spacecraft = self.arm_body_ids, self.other_arm_body_ids, self.spacecraft_body_ids
        for c in data.contact[: data.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if b1 in arm and (b2 in spacecraft or b2 in others):
                pair = (c.geom1, c.geom2)
            elif b2 in arm and (b1 in spacecraft or b1 in others):
                pair = (c.geom2, c.geom1)
            elif b1 in others and b2 in spacecraft:
                pair = (c.geom1, c.geom2)
            elif b2 in others and b1 in spacecraft:
                pair = (c.geom2, c.geom1)
            else:
                continue
            found.append((self.geom_label(pair[0]), self.geom_label(pair[1]), max(0.0, -float(c.dist))))
        return found

    def geom_label(self, geom_id: int) -> str:
        name = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, geom_id)
        body = mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, self.model.geom_bodyid[geom_id])
        return name or f"{body}/geom{geom_id}"
