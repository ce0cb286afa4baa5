"""The flaps in MuJoCo: slots pre-allocated in the model, placed through the model's fields when a flap forms.

``scene.xml`` holds ``FLAP_SLOTS`` slots (``era_common/assets/README.md`` says why slots and not a
recompile): slot ``k`` is a body ``flap<k>`` on a hinge ``flap<k>_hinge`` (its local x) with a thin box
``flap<k>`` and a site ``flap<k>_edge`` on its free edge, a dark box ``flap<k>_opening`` on the blanket's
face where the flap lies, a joint equality ``flap<k>_lock`` that holds the hinge at ``eq_data[0]`` (rad)
and a connect ``flap<k>_grasp`` that pins the blanket tool's tip (site ``gripper_tip``) to the edge site.
Until a flap forms, a slot is a 0.2 mm speck inside the blanket.

``FlapSlots.place(model, blanket, flap)`` puts the flap with id ``k`` into slot ``k`` of ``model`` (the sim's,
and every renderer's own copy: the sim's cameras and the console's predicted view apply the same call,
``era_common.render_process``), from ``era_common.flaps.Flap`` and the blanket alone; its angle is the
hinge's ``qpos``, which every renderer gets with the rest of the state. ``clear`` puts a slot back.

The flap's frame (``world_T_hinge``): origin on the hinge's midpoint ``FLAP_LIFT_M`` above the blanket's
outer face, x along the hinge (``Flap.hinge``'s direction), y from the hinge towards the free edge in
the blanket's plane, z the blanket's normal; a positive angle turns the free edge out, towards the arm.
World frame, m, rad, kg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from era_common.flaps import Flap

if TYPE_CHECKING:
    from era_common.model import Blanket

#: The slots in the model (``scene.xml``): at most this many flaps form on the blanket.
FLAP_SLOTS = 4
#: The hinge's axis above the blanket's outer face (m), and the flap's box (half its thickness, m): the
#: flap lying at 0 degrees shows just above the blanket and the opening patch beneath it. Chosen here.
FLAP_LIFT_M = 0.001
FLAP_HALF_THICKNESS_M = 0.0015
#: The opening patch: its centre above the outer face and half its thickness (m), under the flap at 0.
OPENING_LIFT_M = 0.0005
OPENING_HALF_THICKNESS_M = 0.00025
#: MLI's areal density (kg/m^2): 20 layers of 25 um Kapton (~35 g/m^2 each) with their netting and cover,
#: about 1 kg/m^2; the flap's mass and inertia follow from its area as a thin plate.
MLI_AREAL_DENSITY_KGPM2 = 1.0


@dataclass(frozen=True)
class FlapSlotIds:
    """The model's ids of one slot: its body, hinge (``qpos``/``qvel`` addresses), boxes, edge site, welds."""

    body: int
    joint: int
    qpos_adr: int
    dof_adr: int
    geom: int
    opening_geom: int
    edge_site: int
    lock_eq: int
    grasp_eq: int


def world_T_hinge(blanket: Blanket, flap: Flap) -> np.ndarray:
    """The flap's frame at angle 0 (4x4, world; module docstring)."""
    h0, h1 = (np.asarray(p, float) for p in flap.hinge)
    along = (h1 - h0) / np.linalg.norm(h1 - h0)
    out = flap.edge_dir()
    world_T = np.eye(4)
    world_T[:3, 0] = along[0] * blanket.u + along[1] * blanket.v
    world_T[:3, 1] = out[0] * blanket.u + out[1] * blanket.v
    world_T[:3, 2] = blanket.normal
    mid = (h0 + h1) / 2
    world_T[:3, 3] = blanket.from_plane(np.array([mid[0], mid[1], blanket.thickness / 2 + FLAP_LIFT_M]))
    return world_T


def edge_local(flap: Flap) -> np.ndarray:
    """The free edge's midpoint in the flap's frame (m): where the grasp pins the tool's tip."""
    return np.array([0.0, flap.width_m, FLAP_HALF_THICKNESS_M])


def world_T_flap(blanket: Blanket, flap: Flap, angle_rad: float) -> np.ndarray:
    """The flap's frame turned by ``angle_rad`` about its hinge (4x4, world)."""
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    turn = np.eye(4)
    turn[1:3, 1:3] = [[c, -s], [s, c]]
    return world_T_hinge(blanket, flap) @ turn


def edge_point(blanket: Blanket, flap: Flap, angle_rad: float) -> np.ndarray:
    """The free edge's midpoint (world, m) with the flap at ``angle_rad``."""
    world_T = world_T_flap(blanket, flap, angle_rad)
    return world_T[:3, :3] @ edge_local(flap) + world_T[:3, 3]


class FlapSlots:
    """The slots of a compiled scene (``SceneModel.flap_slots``): their ids and the compiled values a
    ``clear`` puts back.

    Args:
        model: the compiled scene; ``FLAP_SLOTS`` slots or none (a model without flaps: ``slots`` empty).
    """

    def __init__(self, model: mujoco.MjModel):
        def id_of(kind, name: str) -> int:
            return mujoco.mj_name2id(model, kind, name)

        slots = []
        for k in range(FLAP_SLOTS):
            body = id_of(mujoco.mjtObj.mjOBJ_BODY, f"flap{k}")
            if body < 0:
                break
            joint = id_of(mujoco.mjtObj.mjOBJ_JOINT, f"flap{k}_hinge")
            slots.append(
                FlapSlotIds(
                    body=body,
                    joint=joint,
                    qpos_adr=int(model.jnt_qposadr[joint]),
                    dof_adr=int(model.jnt_dofadr[joint]),
                    geom=id_of(mujoco.mjtObj.mjOBJ_GEOM, f"flap{k}"),
                    opening_geom=id_of(mujoco.mjtObj.mjOBJ_GEOM, f"flap{k}_opening"),
                    edge_site=id_of(mujoco.mjtObj.mjOBJ_SITE, f"flap{k}_edge"),
                    lock_eq=id_of(mujoco.mjtObj.mjOBJ_EQUALITY, f"flap{k}_lock"),
                    grasp_eq=id_of(mujoco.mjtObj.mjOBJ_EQUALITY, f"flap{k}_grasp"),
                )
            )
        self.slots: tuple[FlapSlotIds, ...] = tuple(slots)
        self._compiled = [self._read(model, ids) for ids in self.slots]

    @staticmethod
    def _read(model: mujoco.MjModel, ids: FlapSlotIds) -> dict:
        return {
            "body_pos": model.body_pos[ids.body].copy(),
            "body_quat": model.body_quat[ids.body].copy(),
            "body_mass": model.body_mass[ids.body].copy(),
            "body_ipos": model.body_ipos[ids.body].copy(),
            "body_inertia": model.body_inertia[ids.body].copy(),
            "geom_size": model.geom_size[[ids.geom, ids.opening_geom]].copy(),
            "geom_pos": model.geom_pos[[ids.geom, ids.opening_geom]].copy(),
            "geom_quat": model.geom_quat[[ids.geom, ids.opening_geom]].copy(),
            "site_pos": model.site_pos[ids.edge_site].copy(),
        }

    def slot(self, flap_id: int) -> FlapSlotIds:
        """The slot of the flap with id ``flap_id`` (ValueError beyond the slots)."""
        if not 0 <= flap_id < len(self.slots):
            raise ValueError(
                f"flap {flap_id} has no slot: the model holds {len(self.slots)} (ids 0..{len(self.slots) - 1})"
            )
        return self.slots[flap_id]

    def place(self, model: mujoco.MjModel, blanket: Blanket, flap: Flap) -> FlapSlotIds:
        """Put ``flap`` into its slot of ``model`` (the slot ``flap.id``): the hinge's pose, the boxes, the
        edge site, the mass of a plate of MLI. Its angle stays the hinge's ``qpos``."""
        ids = self.slot(flap.id)
        world_T = world_T_hinge(blanket, flap)
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, world_T[:3, :3].ravel())
        # The slots are the world's children: the body's pose in its parent's frame is its world pose.
        model.body_pos[ids.body] = world_T[:3, 3]
        model.body_quat[ids.body] = quat
        length, width = flap.length_m, flap.width_m
        mass = MLI_AREAL_DENSITY_KGPM2 * length * width
        model.body_mass[ids.body] = mass
        model.body_ipos[ids.body] = [0.0, width / 2, FLAP_HALF_THICKNESS_M]
        model.body_inertia[ids.body] = [mass * width**2 / 12, mass * length**2 / 12, mass * (length**2 + width**2) / 12]
        model.geom_size[ids.geom] = [length / 2, width / 2, FLAP_HALF_THICKNESS_M]
        model.geom_pos[ids.geom] = [0.0, width / 2, FLAP_HALF_THICKNESS_M]
        model.site_pos[ids.edge_site] = edge_local(flap)
        (u0, v0), (u1, v1), (u2, v2), (u3, v3) = flap.outline
        centre = blanket.from_plane(
            np.array([(u0 + u1 + u2 + u3) / 4, (v0 + v1 + v2 + v3) / 4, blanket.thickness / 2 + OPENING_LIFT_M])
        )
        model.geom_size[ids.opening_geom] = [length / 2, width / 2, OPENING_HALF_THICKNESS_M]
        model.geom_pos[ids.opening_geom] = centre
        model.geom_quat[ids.opening_geom] = quat
        return ids

    def clear(self, model: mujoco.MjModel, flap_id: int) -> None:
        """Put slot ``flap_id`` of ``model`` back as compiled (a speck inside the blanket)."""
        ids, values = self.slot(flap_id), self._compiled[flap_id]
        model.body_pos[ids.body] = values["body_pos"]
        model.body_quat[ids.body] = values["body_quat"]
        model.body_mass[ids.body] = values["body_mass"]
        model.body_ipos[ids.body] = values["body_ipos"]
        model.body_inertia[ids.body] = values["body_inertia"]
        both = [ids.geom, ids.opening_geom]
        model.geom_size[both] = values["geom_size"]
        model.geom_pos[both] = values["geom_pos"]
        model.geom_quat[both] = values["geom_quat"]
        model.site_pos[ids.edge_site] = values["site_pos"]

    def show(self, model: mujoco.MjModel, blanket: Blanket, flaps) -> None:
        """``model``'s slots as ``flaps`` say (a renderer's copy): each flap placed, every other slot cleared."""
        placed = set()
        for flap in flaps:
            self.place(model, blanket, flap)
            placed.add(flap.id)
        for k in range(len(self.slots)):
            if k not in placed:
                self.clear(model, k)

    def angles_rad(self, data: mujoco.MjData) -> list[float]:
        """Every slot's hinge angle in ``data`` (rad)."""
        return [float(data.qpos[ids.qpos_adr]) for ids in self.slots]
