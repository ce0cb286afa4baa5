"""The client satellite in the model: its docking latch's six joints, its pose, and the blanket where it is now.

The client is held to the servicer by its docking latch, a stiff 6-DOF spring-damper (``scene.xml``; the
numbers and their reasoning: ``era_common/assets/README.md``, *The client satellite*): three slides and
three hinges at the latch (site ``client_dock``), at rest all at 0, where the latch's preload balances the
client's weight. Cutting forces push the blanket, so the client, and its blanket, move a little.

Frames. ``world_T_client``: the client body's frame in the world (= the arm base, D-H frame 0) now; the
*rest* pose is the same at every dock joint 0 (the model's ``qpos0``). The blanket is fixed in the client,
so a point of the blanket has one set of **rest coordinates**: the world coordinates it has with the client
at rest, the frame ``P/sim/info``'s ``blanket`` is given in. ``to_rest`` turns a world point of now into
them (the blanket's own frame, as world coordinates at rest); ``blanket_at`` is the blanket where it is now.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

if TYPE_CHECKING:
    from era_common.model import Blanket

#: The client satellite's body, and the blanket's (a child of it, joint-less).
CLIENT_BODY = "client"
BLANKET_BODY = "blanket"
#: The docking latch's joints, in the order of their ``qpos`` (slides x, y, z, then hinges about x, y, z;
#: client frame, at the latch point), and its site.
DOCK_JOINTS = ("client_dock_x", "client_dock_y", "client_dock_z", "client_dock_rx", "client_dock_ry", "client_dock_rz")
DOCK_SITE = "client_dock"


def pose_matrix(position, xmat) -> np.ndarray:
    """A 4x4 transform from a position (3) and a rotation (3x3, or MuJoCo's 9 row-major)."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(xmat, float).reshape(3, 3)
    T[:3, 3] = position
    return T


def pose_from_wxyz(position, wxyz) -> np.ndarray:
    """A 4x4 transform from a position (3) and a unit quaternion (``wxyz``, scalar first)."""
    xmat = np.zeros(9)
    mujoco.mju_quat2Mat(xmat, np.asarray(wxyz, float))
    return pose_matrix(position, xmat)


class ClientBody:
    """The client satellite's ids in a compiled scene and what is read from them.

    Args:
        model: the compiled scene.
        blanket_rest: the blanket with the client at rest (``SceneModel.blanket``), world frame.

    Raises:
        ValueError: the model lacks the client's body, the blanket's, or a dock joint (an old scene).
    """

    def __init__(self, model: mujoco.MjModel, blanket_rest: Blanket):
        def id_of(kind, name: str) -> int:
            found = mujoco.mj_name2id(model, kind, name)
            if found < 0:
                raise ValueError(f"model lacks {kind.name} {name!r} of the client satellite (assets/scene.xml)")
            return found

        self.body = id_of(mujoco.mjtObj.mjOBJ_BODY, CLIENT_BODY)
        self.blanket_body = id_of(mujoco.mjtObj.mjOBJ_BODY, BLANKET_BODY)
        self.dock_site = id_of(mujoco.mjtObj.mjOBJ_SITE, DOCK_SITE)
        joints = [id_of(mujoco.mjtObj.mjOBJ_JOINT, n) for n in DOCK_JOINTS]
        self.qpos_adr = np.asarray(model.jnt_qposadr[joints])
        self.dof_adr = np.asarray(model.jnt_dofadr[joints])
        #: Stiffness (N/m x3, then N·m/rad x3) and damping (N·s/m, N·m·s/rad) of the latch, as the model has them.
        self.stiffness = np.asarray(model.jnt_stiffness[joints], float).copy()
        self.damping = np.asarray(model.dof_damping[self.dof_adr], float).copy()
        self.mass_kg = float(model.body_subtreemass[self.body])
        self.blanket_rest = blanket_rest
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        #: The client's pose at rest (every dock joint 0), world frame.
        self.world_T_client_rest = pose_matrix(data.xpos[self.body], data.xmat[self.body])
        self._rest_p = self.world_T_client_rest[:3, 3].copy()
        self._rest_R = self.world_T_client_rest[:3, :3].copy()
        self._rest_origin = tuple(self._rest_p.tolist())
        self._rest_rows = tuple(tuple(row) for row in self._rest_R.tolist())

    def world_T_client(self, data: mujoco.MjData) -> np.ndarray:
        """The client's pose now (4x4, world), as MuJoCo computed it last."""
        return pose_matrix(data.xpos[self.body], data.xmat[self.body])

    def pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """The client's pose now: (position (m), ``wxyz``), world frame (``P/tm/joint_states.client``)."""
        return data.xpos[self.body].copy(), data.xquat[self.body].copy()

    def moved_from_rest(self, world_T_client) -> np.ndarray:
        """The rigid motion (4x4, world) that takes the client at rest to ``world_T_client``."""
        return np.asarray(world_T_client, float) @ np.linalg.inv(self.world_T_client_rest)

    def blanket_at_pose(self, world_T_client) -> Blanket:
        """The blanket where a client at ``world_T_client`` (4x4, world) holds it."""
        return self.blanket_rest.transformed(self.moved_from_rest(world_T_client))

    def blanket_at(self, data: mujoco.MjData) -> Blanket:
        """The blanket where it is now (world frame): what a cut is planned against."""
        return self.blanket_at_pose(self.world_T_client(data))

    def to_rest(self, data: mujoco.MjData, p_world) -> np.ndarray:
        """A world point of now (m) in rest coordinates: where it is on the client (and its blanket), as
        the world coordinates it has with the client at rest. Cheap: called every physics tick."""
        return np.array(self._to_rest(data.xmat[self.body].tolist(), data.xpos[self.body].tolist(), p_world))

    def _to_rest(self, r: list, x: list, p_world) -> tuple[float, float, float]:
        """``to_rest`` in plain Python floats (``r``: the client's ``xmat``, row-major; ``x``: its ``xpos``): a few
        microseconds, where the same in small numpy arrays takes several times that."""
        px, py, pz = p_world.tolist() if isinstance(p_world, np.ndarray) else p_world
        dx, dy, dz = px - x[0], py - x[1], pz - x[2]
        lx = r[0] * dx + r[3] * dy + r[6] * dz  # R^T d: the point in the client's frame
        ly = r[1] * dx + r[4] * dy + r[7] * dz
        lz = r[2] * dx + r[5] * dy + r[8] * dz
        (a, b, c), (d, e, f), (g, h, i) = self._rest_rows
        ox, oy, oz = self._rest_origin
        return ox + a * lx + b * ly + c * lz, oy + d * lx + e * ly + f * lz, oz + g * lx + h * ly + i * lz

    def vector_to_rest(self, data: mujoco.MjData, w_world) -> np.ndarray:
        """A world vector of now (a velocity, an axis) in rest coordinates."""
        return self._rest_R @ (data.xmat[self.body].reshape(3, 3).T @ np.asarray(w_world, float))

    def vector_from_rest(self, data: mujoco.MjData, w_rest) -> np.ndarray:
        """A vector in rest coordinates as a world vector of now."""
        return data.xmat[self.body].reshape(3, 3) @ (self._rest_R.T @ np.asarray(w_rest, float))

    def dock_displacement(self, data: mujoco.MjData) -> np.ndarray:
        """The dock joints' positions now: slides (m) x, y, z, then hinges (rad) about x, y, z."""
        return data.qpos[self.qpos_adr].copy()
