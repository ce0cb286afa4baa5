"""An arm other than the first in the console's 3D scene: its telemetered bodies and its ghost (issue 26).

The first arm (``era``) is ``console.scene.ConsoleScene``'s own (``ArmPoser``: its links and its tools).
Every other arm of the registry (``era_common.arms``; the holder: the same arm description attached under
its prefix, ``era_common.arm_mount``) gets one ``ArmFigure``: each of its bodies that has visual geoms (its
links, its grapple probe) as one mesh node, and the same again as its ghost (the translucent amber shell
of the first arm's, ``SceneStyle``), both posed from forward kinematics of a private ``MjData`` of the
console's own model: the arm's joints at the angles given, every other joint at rest. The model holds the
arm on its base pose (``ArmSpec.base_position_m``, ``base_wxyz``), so the nodes are in the world frame with
no transform of the console's own; an update sends only the poses of its bodies (one per link and the
probe), and only when it is asked to (the caller sends only what changed).

Conventions: world frame (m), joint angles in rad, quaternions ``wxyz`` (scalar first), as ``console.scene``.
Node names: ``OTHER_ARMS_ROOT/<body>``, ``OTHER_GHOSTS_ROOT/<body>``, the body's MJCF name with its prefix
(``/arms/holder/link1``, ``/ghosts/holder/link1``).
"""

from __future__ import annotations

import threading

import mujoco
import numpy as np
import viser

from era_common.arm_model import ArmIds
from era_common.model import SceneModel

#: Scene-tree roots of the other arms' bodies and of their ghosts.
OTHER_ARMS_ROOT = "/arms"
OTHER_GHOSTS_ROOT = "/ghosts"


class ArmPoserOf:
    """World poses of one arm's bodies for its joint angles, from a private ``MjData`` (every other joint at
    rest: ``SceneModel.rest_qpos``).

    Args:
        scene_model: the compiled scene.
        ids: the arm's ids in it (``SceneModel.arms[name]``).
        body_ids: the bodies to pose (default: every body of the arm).
    """

    def __init__(self, scene_model: SceneModel, ids: ArmIds, body_ids=None):
        self._model = scene_model.model
        self._data = mujoco.MjData(self._model)
        self._data.qpos[:] = scene_model.rest_qpos
        self.ids = ids
        self.body_ids = np.array(sorted(ids.body_ids if body_ids is None else body_ids), dtype=int)
        self.body_names = tuple(mujoco.mj_id2name(self._model, mujoco.mjtObj.mjOBJ_BODY, int(b)) for b in self.body_ids)

    def body_poses(self, q_rad) -> tuple[np.ndarray, np.ndarray]:
        """``(positions (k, 3) m, wxyz (k, 4))`` of ``body_ids`` in the world with the arm's joints at ``q_rad``."""
        self._data.qpos[self.ids.qpos_index] = np.asarray(q_rad, dtype=float)
        mujoco.mj_kinematics(self._model, self._data)
        return self._data.xpos[self.body_ids].copy(), self._data.xquat[self.body_ids].copy()


class ArmFigure:
    """One other arm's telemetered bodies and its ghost in a viser scene (module docstring).

    Args:
        server: the viser server.
        scene_model: the compiled scene.
        ids: the arm's ids (``SceneModel.arms[name]``).
        meshes: ``{body id: trimesh}`` of its bodies with visual geoms (``console.scene.body_mesh``).
        ghost_rgb, ghost_opacity, ghost_inflate_m: the ghost's look (``console.scene.SceneStyle``'s).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        scene_model: SceneModel,
        ids: ArmIds,
        meshes: dict,
        ghost_rgb: tuple[int, int, int],
        ghost_opacity: float,
        ghost_inflate_m: float,
    ):
        self.server = server
        self.name = ids.name
        self._lock = threading.Lock()
        self._poser = ArmPoserOf(scene_model, ids, meshes.keys())
        self.home_rad = np.asarray(ids.spec.home_rad, dtype=float)
        self._arm_q = self.home_rad.copy()
        self._ghost_q = self.home_rad.copy()
        self._ghost_visible = False
        self.arm_handles: dict[str, viser.GlbHandle] = {}
        self.ghost_handles: dict[str, viser.MeshHandle] = {}
        with server.atomic():
            for body_id, name in zip(self._poser.body_ids, self._poser.body_names, strict=True):
                mesh = meshes[int(body_id)]
                self.arm_handles[name] = server.scene.add_mesh_trimesh(f"{OTHER_ARMS_ROOT}/{name}", mesh)
                self.ghost_handles[name] = server.scene.add_mesh_simple(
                    f"{OTHER_GHOSTS_ROOT}/{name}",
                    mesh.vertices + ghost_inflate_m * mesh.vertex_normals,
                    mesh.faces,
                    color=ghost_rgb,
                    opacity=ghost_opacity,
                    cast_shadow=False,
                    receive_shadow=False,
                    visible=False,
                )
        self.set_arm(self._arm_q)
        self.set_ghost(self._ghost_q)

    @property
    def body_names(self) -> tuple[str, ...]:
        """Its drawn bodies' MJCF names (prefix included)."""
        return self._poser.body_names

    @property
    def arm_q(self) -> np.ndarray:
        """The telemetered joint angles drawn (rad)."""
        with self._lock:
            return self._arm_q.copy()

    @property
    def ghost_q(self) -> np.ndarray:
        """The ghost's joint angles drawn (rad)."""
        with self._lock:
            return self._ghost_q.copy()

    @property
    def ghost_visible(self) -> bool:
        return self._ghost_visible

    def _pose(self, handles: dict, q_rad: np.ndarray) -> None:
        positions, quats = self._poser.body_poses(q_rad)
        for name, position, wxyz in zip(self._poser.body_names, positions, quats, strict=True):
            handles[name].position = position
            handles[name].wxyz = wxyz

    def set_arm(self, q_rad) -> None:
        """Pose its telemetered bodies at joint angles ``q_rad`` (rad: its ``P/arm/<arm>/tm/joint_states``)."""
        q = np.asarray(q_rad, dtype=float).copy()
        with self._lock, self.server.atomic():
            self._arm_q = q
            self._pose(self.arm_handles, q)

    def set_ghost(self, q_rad) -> None:
        """Pose its ghost at joint angles ``q_rad`` (rad: its commanded target, or the sliders' edit)."""
        q = np.asarray(q_rad, dtype=float).copy()
        with self._lock, self.server.atomic():
            self._ghost_q = q
            self._pose(self.ghost_handles, q)

    def set_ghost_visible(self, visible: bool) -> None:
        """Show or hide its ghost (it keeps following ``set_ghost`` while hidden); sends only a change."""
        visible = bool(visible)
        with self._lock, self.server.atomic():
            if visible == self._ghost_visible:
                return
            self._ghost_visible = visible
            for handle in self.ghost_handles.values():
                handle.visible = visible
