"""The safety monitor: stops the arm on contact with a satellite, once per impact (called every tick)."""

from __future__ import annotations

from era_common.model import SceneModel
from sim_server.arm import ArmSimulation

#: Still in contact after a stop: pushing this much deeper (m) stops the arm again.
SAFETY_DEEPER_M = 0.001


class SafetyMonitor:
    """Stops the arm on contact with a satellite, and again if, still touching, it pushes deeper.

    Backing off a contact is allowed (that is how the operator gets clear after a stop).

    Args:
        scene: the scene model (which bodies are arm, which spacecraft).
        sim: the arm simulation it watches and holds.
    """

    def __init__(self, scene: SceneModel, sim: ArmSimulation):
        self.scene = scene
        self.sim = sim
        self._contact_depth_m: float | None = None  # penetration when the last safety stop latched

    def reset(self) -> None:
        """Forget the latched contact (after a sim reset)."""
        self._contact_depth_m = None

    def check(self) -> str | None:
        """Check this tick's contacts; on a new stop, hold the arm and return what was hit (else None)."""
        contacts, depth_m = self.scene.forbidden_contact_depth(self.sim.data) if self.sim.data.ncon else ([], 0.0)
        if not contacts:
            if not self.sim.holding:
                self._contact_depth_m = None  # clear of it under a new command: the next contact stops again
            return None  # (a held arm bouncing off and back after a stop is the same impact)
        latched = self._contact_depth_m
        if latched is not None and (self.sim.holding or depth_m <= latched + SAFETY_DEEPER_M):
            self._contact_depth_m = min(latched, depth_m)  # backing off lowers the bar
            return None
        self._contact_depth_m = depth_m
        self.sim.hold()
        pairs = ", ".join(f"{a} with {b}" for a, b in sorted(set(contacts)))
        return f"contact of {pairs} ({1000 * depth_m:.1f} mm deep): arm stopped"
