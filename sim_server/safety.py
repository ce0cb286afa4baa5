"""The safety monitor: stops the arms on contact of an arm with a satellite or with the other arm, once per
impact, and when the wrist sensor's measured wrench exceeds its limit, once per excursion (called every tick).
A stop holds every arm (``ArmSimulation.holder`` too); contacts are ``SceneModel.forbidden_contacts``'s."""

from __future__ import annotations

import numpy as np

from era_common.model import SceneModel
from era_common.wrench_settings import WrenchSettings
from sim_server.arm import ArmSimulation

#: Still in contact after a stop: pushing this much deeper (m) stops the arm again.
SAFETY_DEEPER_M = 0.001
#: After a wrench stop, the next excursion starts once the load fell below this fraction of its limit
#: (force and torque both): noise at the limit does not make a stream of stops.
WRENCH_REARM_FRACTION = 0.9


class SafetyMonitor:
    """Stops the arm on contact with a satellite, and again if, still touching, it pushes deeper or the
    other arm (clear at the stop) touches something; and, with ``wrench`` settings, when the measured wrench
    goes over the limit.

    Backing off a contact is allowed (that is how the operator gets clear after a stop), and so is
    moving while the wrench is still over its limit after a stop: a stop comes once per excursion,
    the next once the wrench fell under ``WRENCH_REARM_FRACTION`` of its limits and rose over them again.

    Args:
        scene: the scene model (which bodies are arm, which spacecraft).
        sim: the arm simulation it watches and holds.
        wrench: the limits (N, N·m) on the measured wrench; None: no wrench limit.
    """

    def __init__(self, scene: SceneModel, sim: ArmSimulation, wrench: WrenchSettings | None = None):
        self.scene = scene
        self.sim = sim
        self.wrench = wrench
        #: per arm (``first``, ``holder``), its penetration (m) when the last safety stop latched with it touching
        self._latched_m: dict[str, float] = {}
        self._wrench_over = False  # an excursion over the limit stopped the arm and has not ended

    def reset(self) -> None:
        """Forget the latched contact and excursion (after a sim reset)."""
        self._latched_m.clear()
        self._wrench_over = False

    def check(self) -> str | None:
        """Check this tick's contacts; on a new stop, hold every arm and return what was hit (else None).

        Each arm has its own latch: the stop's impact, for an arm that touched then. An arm whose setpoint
        stands (held) may bounce off and back; one under a new command may back off, but a contact of its
        deeper than ``SAFETY_DEEPER_M`` past its latch, or any of an arm with no latch (clear at the stop, or
        since, under a new command), is a new impact."""
        contacts = self.scene.forbidden_contact_depths(self.sim.data) if self.sim.data.ncon else []
        depth_by_arm: dict[str, float] = {}
        for a, b, depth_m in contacts:
            for arm in self._arms_in(a, b):
                depth_by_arm[arm] = max(depth_by_arm.get(arm, 0.0), depth_m)
        for arm in tuple(self._latched_m):
            if arm not in depth_by_arm and not self._arm_holding(arm):
                del self._latched_m[arm]  # clear of it under a new command: its next contact stops again
        new = False
        for arm, depth_m in depth_by_arm.items():
            latched = self._latched_m.get(arm)
            if latched is not None and (self._arm_holding(arm) or depth_m <= latched + SAFETY_DEEPER_M):
                self._latched_m[arm] = min(latched, depth_m)  # backing off lowers the bar
            else:
                new = True
        if not new:
            return None
        self._latched_m.update(depth_by_arm)
        self._hold_all()
        pairs = ", ".join(f"{a} with {b}" for a, b in sorted({(a, b) for a, b, _d in contacts}))
        stopped = "arms stopped" if "holder" in depth_by_arm else "arm stopped"
        return f"contact of {pairs} ({1000 * max(depth_by_arm.values()):.1f} mm deep): {stopped}"

    def _arms_in(self, a: str, b: str) -> tuple[str, ...]:
        """The arms in a contact of geoms ``a`` and ``b`` (``a`` the first arm's geom or the other arm's, as
        ``SceneModel.forbidden_contact_depths`` orders them): ``first`` and/or ``holder``."""
        holder = self.sim.holder
        if holder is None:
            return ("first",)
        prefix = holder.ids.spec.prefix
        if a.startswith(prefix):
            return ("holder",)
        return ("first", "holder") if b.startswith(prefix) else ("first",)

    def _arm_holding(self, arm: str) -> bool:
        """The arm's setpoint stands still (a held arm bouncing off and back is the same impact)."""
        return self.sim.holding if arm == "first" else not self.sim.holder.moving

    def _hold_all(self) -> None:
        """A safety stop holds every arm (the second one too: an arm–arm contact is either's)."""
        self.sim.hold()
        if self.sim.holder is not None:
            self.sim.holder.hold()

    def check_wrench(self, force_n: np.ndarray, torque_nm: np.ndarray) -> str | None:
        """Check this tick's measured wrench (sensor frame); on a new excursion over the limit, hold the
        arm and return what was over (else None). The limit is on the norms of the measured force and
        torque: the tool's weight and inertial load and the noise are in them."""
        if self.wrench is None:
            return None
        f2, t2 = float(force_n @ force_n), float(torque_nm @ torque_nm)  # squared norms: cheap, every tick
        limit_f, limit_t = self.wrench.limit_force_n, self.wrench.limit_torque_nm
        if self._wrench_over:
            rearm = WRENCH_REARM_FRACTION**2
            if f2 < rearm * limit_f**2 and t2 < rearm * limit_t**2:
                self._wrench_over = False
            return None
        if f2 <= limit_f**2 and t2 <= limit_t**2:
            return None
        f, t = np.sqrt(f2), np.sqrt(t2)
        over = [f"force {f:.1f} N > {limit_f:g} N"] if f > limit_f else []
        over += [f"torque {t:.2f} N·m > {limit_t:g} N·m"] if t > limit_t else []
        self._wrench_over = True
        self._hold_all()
        return f"wrist wrench over its limit: {' and '.join(over)}: arm stopped"
