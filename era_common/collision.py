"""Clearance checks of arm configurations against the spacecraft, on a private copy of the model.

The checker never touches the simulation's ``MjData``: it owns a copy of the ``MjModel`` whose arm
collision geoms get a contact margin, so MuJoCo also reports near misses (with their signed
distance), and its own ``MjData``. Only ``mj_kinematics`` + ``mj_collision`` run per configuration
(a few microseconds). One checker is not thread-safe; make one per planning call.

Units: rad, metres. Positions in the world frame (= arm base frame).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import mujoco
import numpy as np

from era_common.model import SceneModel
from era_common.tools import DEFAULT_TOOL

#: Required clearance (m) of the cutter body (blade, motor block) from the spacecraft near the cut
#: (plunge, line, retract). The blade tip works 3 mm above the hull at the cut depth (blanket
#: mid-plane), so this must stay below 3 mm.
CUTTER_CLEARANCE_M = 0.001
#: Required clearance (m) of every arm geom (cutter included) on free moves such as the approach.
LINK_CLEARANCE_M = 0.01
#: Contacts are reported (geom margin) up to this distance (m); larger clearances cannot be asked for.
REPORT_MARGIN_M = 0.03


@dataclass(frozen=True)
class Clash:
    """A clearance violation: arm geom, spacecraft geom (names) and their signed distance (m)."""

    arm_geom: str
    other_geom: str
    distance_m: float

    def __str__(self) -> str:
        return f"{self.arm_geom} within {self.distance_m * 1000:.1f} mm of {self.other_geom}"


class ClearanceChecker:
    """Tests joint configurations for arm-vs-spacecraft clearance.

    Args:
        scene: the scene whose model is copied.
        cutter_clearance_m: default required distance of the cutter's geoms from the spacecraft (m).
        link_clearance_m: required distance of all other arm geoms (m).
        tool_in_hand: the tool carried on the flange in every configuration checked (None: none; the
            others stay in their slots), as ``SceneModel.set_joint_positions`` places it.
    """

    def __init__(
        self,
        scene: SceneModel,
        cutter_clearance_m: float = CUTTER_CLEARANCE_M,
        link_clearance_m: float = LINK_CLEARANCE_M,
        tool_in_hand: str | None = DEFAULT_TOOL,
    ):
        if max(cutter_clearance_m, link_clearance_m) > REPORT_MARGIN_M:
            raise ValueError(f"clearances above {REPORT_MARGIN_M} m are not reported by the checker")
        self.scene = scene
        self.model = copy.copy(scene.model)
        self.data = mujoco.MjData(self.model)
        m = self.model
        cutter_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "cutter")
        body_of = m.geom_bodyid
        self._is_arm = np.isin(body_of, list(scene.arm_body_ids))
        self._is_spacecraft = np.isin(body_of, list(scene.spacecraft_body_ids))
        self._is_cutter = body_of == cutter_body
        self.link_clearance_m = link_clearance_m
        self._required_m = np.where(self._is_cutter, cutter_clearance_m, link_clearance_m)
        # The margin makes MuJoCo report pairs closer than it (with their distance).
        m.geom_margin[self._is_arm] = REPORT_MARGIN_M
        self.qpos_adr = scene.qpos_adr
        self.tool_in_hand = tool_in_hand

    def required_clearance(self, cutter_clearance_m: float) -> None:
        """Set the cutter's required clearance (m) for the following checks (links keep theirs)."""
        self._required_m = np.where(self._is_cutter, cutter_clearance_m, self.link_clearance_m)

    def clashes(self, q) -> list[Clash]:
        """Clearance violations at joint configuration ``q`` (rad); empty when clear."""
        self.scene.set_joint_positions(self.data, q, self.tool_in_hand)
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)
        if self.data.ncon == 0:
            return []
        contact = self.data.contact
        found = []
        for g1, g2, dist in zip(contact.geom1.tolist(), contact.geom2.tolist(), contact.dist.tolist(), strict=True):
            if self._is_spacecraft[g1] and self._is_arm[g2]:
                g1, g2 = g2, g1
            if self._is_arm[g1] and self._is_spacecraft[g2] and dist < self._required_m[g1]:
                found.append(Clash(self.scene.geom_label(g1), self.scene.geom_label(g2), dist))
        return found

    def first_clash_on_path(self, q_path: np.ndarray) -> tuple[int, list[Clash]] | None:
        """The first configuration of a sampled path (n, 6) that violates the clearance, or None."""
        for k, q in enumerate(q_path):
            found = self.clashes(q)
            if found:
                return k, found
        return None

    def first_clash_on_segment(self, q_from, q_to, max_step_rad: float = 0.0015) -> tuple[float, list[Clash]] | None:
        """Check the joint-space straight segment ``q_from -> q_to``, sampled so that the summed
        joint change between samples is at most ``max_step_rad`` (at most ~7.5 mm of motion
        anywhere on a 5 m arm). Returns (fraction along the segment, clashes) of the first violation, or None.
        """
        q_from, q_to = np.asarray(q_from, float), np.asarray(q_to, float)
        n = max(1, int(np.ceil(np.abs(q_to - q_from).sum() / max_step_rad)))
        for k in range(n + 1):
            s = k / n
            found = self.clashes(q_from + s * (q_to - q_from))
            if found:
                return s, found
        return None
