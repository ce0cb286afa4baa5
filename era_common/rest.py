"""When an arm is at rest: one bound for the onboard checks and for the console's gates.

A command that starts from rest (a straight line, a tool change, a fold) is refused onboard when a joint
turns faster than ``AT_REST_RADPS`` as it lands (``sim_server.tool_pose``). The console offers such a
command only once the telemetry has shown the arm still for ``REST_HOLD_S`` of sim time
(``RestWatch``): one still sample is not rest. The seed's soft PID settles in a slow oscillation, so a
settling joint passes through zero speed, and a command sent on that sample lands while it turns again
(a fresh-clone suite run beside a busy loop: 0.0012 rad/s, the tool change refused).
"""

from __future__ import annotations

import threading

import numpy as np

#: A joint turning faster than this (rad/s) is moving. A settled arm's PID leaves ~1e-5 rad/s; chosen
#: here, well above that and well below any commanded motion.
AT_REST_RADPS = 1e-3
#: A joint this far (rad) from its telemetered target is on its way there: not at rest either.
GOING_RAD = 2e-3
#: How long (s of sim time) the telemetry must show every joint still before the arm counts as at rest.
#: Chosen here: long beside a pass through zero speed (one sample), short beside an operator's wait.
REST_HOLD_S = 1.0


def sample_moving(state: dict) -> bool:
    """Whether one ``P/tm/joint_states`` body shows the arm moving: a joint faster than ``AT_REST_RADPS``
    or farther than ``GOING_RAD`` from its target."""
    rate_radps = float(np.abs(np.asarray(state["velocity"], dtype=float)).max())
    going_rad = float(np.abs(np.subtract(state["target"], state["position"])).max())
    return rate_radps > AT_REST_RADPS or going_rad > GOING_RAD


class RestWatch:
    """Follows one arm's joint states (``observe`` each, from any thread) and says whether the arm has been
    still over the last ``hold_s`` of sim time. A reset (sim time going back) starts the watch again."""

    def __init__(self, hold_s: float = REST_HOLD_S):
        self.hold_s = hold_s
        self._lock = threading.Lock()
        self._since_s: float | None = None  # sim time of the first still sample of the current run of them
        self._last_s: float | None = None  # sim time of the last sample observed

    def observe(self, state: dict) -> None:
        """Take one ``P/tm/joint_states`` body (checked: ``era_common.wire.telemetry``)."""
        t_s = float(state["sim_time"])
        moving = sample_moving(state)
        with self._lock:
            if moving:
                self._since_s = None
            elif self._since_s is None or self._last_s is None or t_s < self._last_s:
                self._since_s = t_s
            self._last_s = t_s

    def still_s(self) -> float:
        """How long (s of sim time) every joint state observed has shown the arm still, up to the last one;
        0 when the last one showed it moving or none has come."""
        with self._lock:
            if self._since_s is None or self._last_s is None:
                return 0.0
            return self._last_s - self._since_s

    def at_rest(self) -> bool:
        """Still for ``hold_s`` of sim time, up to the last joint state observed."""
        return self.still_s() >= self.hold_s
