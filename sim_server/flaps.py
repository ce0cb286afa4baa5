"""The blanket's flaps onboard: formed from the cuts as they end, placed in the sim's model, grasped,
folded and released.

``update`` (physics thread, whenever a cut polyline has ended) runs ``era_common.flaps.find_flaps`` on
every cut so far in blanket coordinates; a flap not formed yet takes the next id and its slot
(``era_common.flap_slots``), its hinge locked at 0. At most ``FLAP_SLOTS`` flaps form; cuts that would
free more are left as cuts (logged). The flap with id ``k`` is in slot ``k``. ``grasp`` pins the blanket
tool's tip to a flap's free edge (the connect on, the lock off), ``release`` locks the hinge where it
is (an MLI flap stays where it is let go) and lets go. ``reset`` clears every slot.

Used on the physics thread; ``formed`` (a tuple, replaced whole) may be read from any thread.
"""

from __future__ import annotations

import logging
import math

import mujoco
import numpy as np

from era_common.flap_slots import FLAP_SLOTS
from era_common.flaps import Flap, find_flaps
from era_common.model import SceneModel
from era_common.wire import FlapState
from sim_server.blanket import BlanketCuts

log = logging.getLogger("era.sim")


class BlanketFlaps:
    """The flaps formed on the blanket of ``model``/``data`` (the sim's), their slots and welds."""

    def __init__(self, scene: SceneModel, model: mujoco.MjModel, data: mujoco.MjData):
        self.scene, self.model, self.data = scene, model, data
        self.slots = scene.flap_slots
        self.formed: tuple[Flap, ...] = ()
        self.grasped: int | None = None
        #: Counts every formation and reset (the renderers place the flaps again when it moves).
        self.version = 0
        self._cuts_seen = -1

    def reset(self) -> None:
        """No flaps (the blanket uncut): every slot as compiled, its hinge at 0 and locked, no grasp."""
        for k in range(len(self.slots.slots)):
            self.slots.clear(self.model, k)
            self._lock(k, 0.0)
        self.formed, self.grasped = (), None
        self._cuts_seen = -1
        self.version += 1

    def _lock(self, flap_id: int, angle_rad: float) -> None:
        ids = self.slots.slot(flap_id)
        self.model.eq_data[ids.lock_eq][0] = angle_rad
        self.data.eq_active[ids.lock_eq] = 1
        self.data.eq_active[ids.grasp_eq] = 0

    def update(self, cuts: BlanketCuts) -> list[Flap]:
        """Form the flaps the cuts free, once a cut has ended (``cuts`` not cutting, its version new); the new ones."""
        if cuts.cutting or cuts.version == self._cuts_seen or not self.slots.slots:
            return []
        self._cuts_seen = cuts.version
        blanket = self.scene.blanket
        uvn = [blanket.to_plane(line) for line in cuts.polylines()]
        new = []
        for flap in find_flaps(uvn, blanket.size):
            if any(_same(flap, f) for f in self.formed):
                continue
            flap_id = len(self.formed)
            if flap_id >= len(self.slots.slots):
                log.warning("a flap was cut free but all %d flap slots are taken: left as cuts", FLAP_SLOTS)
                break
            flap = Flap(flap_id, flap.outline)
            self.slots.place(self.model, blanket, flap)
            self.data.qpos[self.slots.slot(flap_id).qpos_adr] = 0.0
            self._lock(flap_id, 0.0)
            self.formed = (*self.formed, flap)
            new.append(flap)
        if new:
            self.version += 1
            mujoco.mj_kinematics(self.model, self.data)
        return new

    def flap(self, flap_id: int) -> Flap:
        """The flap with id ``flap_id`` (ValueError naming the ids there are)."""
        for flap in self.formed:
            if flap.id == flap_id:
                return flap
        there = ", ".join(str(f.id) for f in self.formed) or "none"
        raise ValueError(f"no flap {flap_id} on the blanket (flaps: {there})")

    def matching(self, edge) -> Flap:
        """The flap whose free edge is ``edge`` (ValueError listing the free edges there are)."""
        for flap in self.formed:
            if flap.matches_edge(edge):
                return flap
        there = "; ".join(f"flap {f.id} {_edge_text(f.edge)}" for f in self.formed) or "no flaps"
        raise ValueError(f"no flap's free edge is {_edge_text(edge)} (within 10 mm; {there})")

    def angle_rad(self, flap_id: int) -> float:
        return float(self.data.qpos[self.slots.slot(flap_id).qpos_adr])

    def grasp(self, flap_id: int) -> None:
        """Pin the blanket tool's tip to the flap's free edge: its grasp on, its lock off."""
        ids = self.slots.slot(flap_id)
        self.data.eq_active[ids.grasp_eq] = 1
        self.data.eq_active[ids.lock_eq] = 0
        self.grasped = flap_id

    def release(self) -> None:
        """Let go of the flap grasped (if any): its hinge locked at the angle it has now."""
        if self.grasped is None:
            return
        flap_id, self.grasped = self.grasped, None
        self.data.qvel[self.slots.slot(flap_id).dof_adr] = 0.0
        self._lock(flap_id, self.angle_rad(flap_id))

    def telemetry(self) -> list[FlapState]:
        """``P/tm/blanket``'s ``flaps`` now (blanket coordinates, m; angles in degrees)."""
        return [
            FlapState(
                id=f.id,
                outline=[list(p) for p in f.outline],
                hinge=[list(p) for p in f.hinge],
                edge=[list(p) for p in f.edge],
                angle_deg=round(math.degrees(self.angle_rad(f.id)), 3),
            )
            for f in self.formed
        ]

    def angles_deg(self) -> tuple[float, ...]:
        return tuple(math.degrees(self.angle_rad(f.id)) for f in self.formed)


def _same(a: Flap, b: Flap, tol_m: float = 0.005) -> bool:
    return float(np.max(np.abs(np.subtract(a.outline, b.outline)))) <= tol_m


def _edge_text(edge) -> str:
    (u0, v0), (u1, v1) = edge
    return f"[[{u0:.3f}, {v0:.3f}], [{u1:.3f}, {v1:.3f}]]"
