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
    """Stops the arm on contact with a satellite, and again if, still touching, it pushes deeper;
    and, with ``wrench`` settings, when the measured wrench goes over the limit.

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
        self._contact_depth_m: float | None = None  # penetration when the last safety stop latched
        self._wrench_over = False  # an excursion over the limit stopped the arm and has not ended

    def reset(self) -> None:
        """Forget the latched contact and excursion (after a sim reset)."""
        self._contact_depth_m = None
        self._wrench_over = False

    def check(self) -> str | None:
        """Check this tick's contacts; on a new stop, hold the arm and return what was hit (else None)."""
        contacts, depth_m = self.scene.forbidden_contact_depth(self.sim.data) if self.sim.data.ncon else ([], 0.0)
        if not contacts:
            if not self._all_holding():
                self._contact_depth_m = None  # clear of it under a new command: the next contact stops again
            return None  # (a held arm bouncing off and back after a stop is the same impact)
        latched = self._contact_depth_m
        if latched is not None and (self._all_holding() or depth_m <= latched + SAFETY_DEEPER_M):
            self._contact_depth_m = min(latched, depth_m)  # backing off lowers the bar
            return None
        self._contact_depth_m = depth_m
        self._hold_all()
        pairs = ", ".join(f"{a} with {b}" for a, b in sorted(set(contacts)))
        holder = self.sim.holder
        of_holder = holder is not None and any(holder.ids.spec.prefix in a + b for a, b in contacts)
        stopped = "arms stopped" if of_holder else "arm stopped"
        return f"contact of {pairs} ({1000 * depth_m:.1f} mm deep): {stopped}"

    def _all_holding(self) -> bool:
        """Every arm's setpoint stands still (a held arm bouncing off and back is the same impact)."""
        holder = self.sim.holder
        return self.sim.holding and (holder is None or not holder.moving)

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
