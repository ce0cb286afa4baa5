"""One arm's ids in a compiled scene (``ArmIds``), read by its registry entry (``era_common.arms.ArmSpec``).

The first arm's are those ``SceneModel`` has always had (``joint_ids``, ``qpos_index``, …); an attached arm's
(``era_common.arm_mount``) carry its name prefix. ``read_arm`` returns None for an arm the model lacks (a
scene compiled from ``scene.xml`` alone has the first arm only).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from era_common.arms import ArmSpec


def index_of(ids) -> slice | np.ndarray:
    """Indices ``ids`` as a ``slice`` when they are consecutive and ascending, else as an array: either
    selects the same elements, the slice as a view and several times cheaper (per-tick reads and writes)."""
    ids = np.asarray(ids, dtype=int)
    if ids.size and np.array_equal(ids, np.arange(ids[0], ids[0] + ids.size)):
        return slice(int(ids[0]), int(ids[0]) + ids.size)
    return ids


@dataclass(frozen=True, eq=False)
class GrappleIds:
    """The model's ids of an arm's grapple: the probe's body and tip site, the fixture's body and site on the
    client, the capture weld (probe body to fixture body)."""

    probe_body: int
    tip_site: int
    fixture_body: int
    fixture_site: int
    weld_eq: int


@dataclass(frozen=True, eq=False)
class ArmIds:
    """One arm's ids: its joints' ``qpos``, ``qvel`` and ``ctrl`` indices (slices where consecutive), limits,
    its base site, its bodies (the links and what is fixed to them), its brakes (joint equalities; empty for
    the first arm) and its grapple (None without one)."""

    spec: ArmSpec
    joint_ids: np.ndarray
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    actuator_ids: np.ndarray
    qpos_index: slice | np.ndarray
    dof_index: slice | np.ndarray
    actuator_index: slice | np.ndarray
    joint_lower_rad: np.ndarray
    joint_upper_rad: np.ndarray
    torque_limit_nm: np.ndarray
    base_site: int
    body_ids: frozenset[int]
    brake_eqs: np.ndarray
    grapple: GrappleIds | None
    world_T_base: np.ndarray

    @property
    def name(self) -> str:
        return self.spec.name


def read_arm(model: mujoco.MjModel, spec: ArmSpec) -> ArmIds | None:
    """``spec``'s ids in ``model``, or None when the model lacks its joints. ValueError for a model that has
    its joints but not the rest (its actuators, its base site, its grapple)."""

    def id_of(kind, name: str, required: bool = True) -> int:
        found = mujoco.mj_name2id(model, kind, name)
        if found < 0 and required:
            raise ValueError(f"model lacks {kind.name} {name!r} of arm {spec.name!r} (era_common/arm_mount.py)")
        return found

    joints = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in spec.mjcf_joint_names]
    if min(joints) < 0:
        return None
    joint_ids = np.array(joints)
    actuators = np.array([id_of(mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in spec.mjcf_joint_names])
    qpos_adr, dof_adr = model.jnt_qposadr[joint_ids], model.jnt_dofadr[joint_ids]
    root = model.jnt_bodyid[joint_ids[0]]
    # The arm's bodies: its first link and every body below it (links, the wrist, a fixed end-effector).
    bodies = frozenset(int(b) for b in range(model.nbody) if _descends(model, b, root))
    brakes = [id_of(mujoco.mjtObj.mjOBJ_EQUALITY, spec.mjcf(f"brake_{j}"), required=False) for j in spec.joint_names]
    grapple = None
    if spec.grapple is not None:
        g = spec.grapple
        grapple = GrappleIds(
            probe_body=id_of(mujoco.mjtObj.mjOBJ_BODY, spec.mjcf(g.body)),
            tip_site=id_of(mujoco.mjtObj.mjOBJ_SITE, spec.mjcf(g.tip_site)),
            fixture_body=id_of(mujoco.mjtObj.mjOBJ_BODY, g.fixture_body),
            fixture_site=id_of(mujoco.mjtObj.mjOBJ_SITE, g.fixture_site),
            weld_eq=id_of(mujoco.mjtObj.mjOBJ_EQUALITY, spec.mjcf(g.weld)),
        )
    return ArmIds(
        spec=spec,
        joint_ids=joint_ids,
        qpos_adr=qpos_adr,
        dof_adr=dof_adr,
        actuator_ids=actuators,
        qpos_index=index_of(qpos_adr),
        dof_index=index_of(dof_adr),
        actuator_index=index_of(actuators),
        joint_lower_rad=model.jnt_range[joint_ids, 0].copy(),
        joint_upper_rad=model.jnt_range[joint_ids, 1].copy(),
        torque_limit_nm=model.actuator_ctrlrange[actuators, 1].copy(),
        base_site=id_of(mujoco.mjtObj.mjOBJ_SITE, spec.mjcf("arm_base")),
        body_ids=bodies,
        brake_eqs=np.array([b for b in brakes if b >= 0], dtype=int),
        grapple=grapple,
        world_T_base=spec.world_T_base(),
    )


def _descends(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False
