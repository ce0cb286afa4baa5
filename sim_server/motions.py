"""Setpoint motions used by the cut task (each has ``step(dt_s) -> (q_setpoint, qdot_setpoint)``).

* ``JointPathMotion``: joint-space polyline through waypoints; each segment is a straight line in
  joint space, time-parameterised by one trapezoidal profile shared by all joints (so the path
  driven is exactly the path that was collision-checked) within per-joint velocity and
  acceleration limits. Built on ``SetpointShaper``.
* ``RetractMotion``: resolved-rate blade-tip motion that brakes the tip's in-plane velocity and
  rises along a direction (the blanket normal), holding the blade orientation.
* ``BrakeMotion``: resolved-rate blade-tip motion that brakes the tip to rest along its current
  (straight-line) velocity, holding the blade orientation (aborting a Cartesian approach move).

Units: rad, rad/s, rad/s^2, m, m/s, s. Positions and directions in the base (= world) frame.
"""

from __future__ import annotations

import numpy as np

from era_common.trajectory import segment_limits
from sim_server.control import LineMotion, SetpointShaper, TipMotion


class JointPathMotion:
    """Joint-space straight segments through ``waypoints`` (rad), stopping at each waypoint.

    Every joint follows the same normalised trapezoidal profile on a segment: the per-joint limits
    of the ``SetpointShaper`` are scaled by each joint's share of the segment, so the joints stay
    in step and the setpoint never leaves the joint-space line between the waypoints.

    Args:
        waypoints: sequence of joint vectors (rad); the first is the start setpoint.
        velocity_limit_radps, accel_limit_radps2: per-joint limits (rad/s, rad/s^2).
    """

    def __init__(self, waypoints, velocity_limit_radps, accel_limit_radps2):
        self.waypoints = [np.asarray(w, dtype=float).copy() for w in waypoints]
        if len(self.waypoints) < 1:
            raise ValueError("a joint path needs at least one waypoint")
        self.velocity_limit_radps = np.asarray(velocity_limit_radps, dtype=float)
        self.accel_limit_radps2 = np.asarray(accel_limit_radps2, dtype=float)
        self.shaper = SetpointShaper(self.velocity_limit_radps.copy(), self.accel_limit_radps2.copy())
        self.shaper.reset(self.waypoints[0])
        self._target = 0
        self._stopping = False
        self._advance()

    def _advance(self) -> None:
        """Aim the shaper at the next waypoint that differs from the setpoint, if any."""
        while self._target + 1 < len(self.waypoints):
            self._target += 1
            goal = self.waypoints[self._target]
            delta = goal - self.shaper.position
            v_s, a_s = segment_limits(delta, self.velocity_limit_radps, self.accel_limit_radps2)
            if np.isfinite(v_s):
                span = np.abs(delta)
                self.shaper.velocity_limit_radps = v_s * span
                self.shaper.accel_limit_radps2 = a_s * span
                self.shaper.goal = goal.copy()
                return
        self.shaper.goal = self.shaper.position.copy()

    @property
    def done(self) -> bool:
        return self.shaper.settled and (self._stopping or self._target + 1 >= len(self.waypoints))

    @property
    def position(self) -> np.ndarray:
        """Current setpoint (rad)."""
        return self.shaper.position.copy()

    def stop(self) -> None:
        """Brake to rest on the current segment within the limits (no new waypoints afterwards)."""
        self._stopping = True
        v, a = self.shaper.velocity, self.shaper.accel_limit_radps2
        stop_offset = np.where(a > 0, np.sign(v) * v**2 / (2.0 * np.where(a > 0, a, 1.0)), 0.0)
        self.shaper.goal = self.shaper.position + stop_offset

    def step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``dt_s``; return (setpoint q, setpoint qdot)."""
        q, qdot = self.shaper.step(dt_s)
        if self.shaper.settled and not self._stopping:
            self._advance()
        return q, qdot


def braking_profile(t_s: float, brake_s: float) -> tuple[float, float]:
    """Constant deceleration to rest over ``brake_s``: (g, dg/dt), with ``p = p0 + v0 g`` (g in s)."""
    if t_s >= brake_s:
        return brake_s / 2.0, 0.0
    return t_s - t_s**2 / (2.0 * brake_s), 1.0 - t_s / brake_s


class RetractMotion(TipMotion):
    """Brake the blade tip's sideways velocity and rise along ``direction`` by ``rise_m``.

    The reference is ``p0 + v0_side * g(t) + direction * r(t)``: ``g`` brakes the part of the
    initial tip velocity ``v0_mps`` that is perpendicular to ``direction`` at ``brake_mps2``
    (its component along ``direction``, e.g. a plunge, is dropped at once: it is small), and
    ``r`` is the half-cosine-ramped profile of ``LineMotion`` at ``speed_mps``. Tracking is
    resolved-rate on the setpoint (``TipMotion``), exactly as ``LineMotion``; the orientation is held.

    Args:
        p0_m: tip position (base frame, m) of the setpoint ``q_start`` (rad).
        v0_mps: tip velocity (base frame, m/s) at the start.
        direction: unit rise direction (base frame).
        rise_m: distance to rise (m, > 0).
        speed_mps: rise speed.
        base_R_tool: orientation to hold.
        brake_mps2: sideways deceleration.

    The tracking gains are ``TipMotion``'s (``TRACKING_GAIN_PER_S``).
    """

    def __init__(
        self,
        p0_m,
        v0_mps,
        direction,
        rise_m: float,
        speed_mps: float,
        base_R_tool: np.ndarray,
        q_start,
        brake_mps2: float = 0.5,
    ):
        super().__init__(p0_m, base_R_tool, q_start)
        self.direction = np.asarray(direction, dtype=float)
        v0 = np.asarray(v0_mps, dtype=float)
        self.v0_side_mps = v0 - (v0 @ self.direction) * self.direction
        self.brake_s = float(np.linalg.norm(self.v0_side_mps)) / brake_mps2
        rise_m = max(float(rise_m), 1e-6)
        self._rise = LineMotion(self.p0_m, self.p0_m + rise_m * self.direction, speed_mps, self.base_R_tool, q_start)
        self.duration_s = max(self.brake_s, self._rise.duration_s)
        self.end_m = self.p0_m + self.v0_side_mps * self.brake_s / 2.0 + rise_m * self.direction

    def tip_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(tip position (m), tip velocity (m/s)) of the reference at ``t_s``."""
        g, g_dot = braking_profile(t_s, self.brake_s)
        r, r_dot = self._rise.path_distance(t_s)
        p = self.p0_m + self.v0_side_mps * g + self.direction * r
        return p, self.v0_side_mps * g_dot + self.direction * r_dot


class BrakeMotion(TipMotion):
    """Brake the blade tip from velocity ``v0_mps`` to rest on its line at ``brake_mps2``, holding the orientation.

    The reference is ``p0 + v0 * g(t)`` with ``g`` the constant-deceleration profile (it stops
    ``|v0|^2 / (2 brake_mps2)`` further on). Tracking is resolved-rate on the setpoint, as ``LineMotion``.

    Args:
        p0_m: tip position (base frame, m) of the setpoint ``q_start`` (rad).
        v0_mps: tip velocity (base frame, m/s) at the start.
        base_R_tool: orientation to hold.
        brake_mps2: deceleration (m/s^2).

    The tracking gains are ``TipMotion``'s (``TRACKING_GAIN_PER_S``).
    """

    def __init__(
        self,
        p0_m,
        v0_mps,
        base_R_tool: np.ndarray,
        q_start,
        brake_mps2: float = 0.5,
    ):
        super().__init__(p0_m, base_R_tool, q_start)
        self.v0_mps = np.asarray(v0_mps, dtype=float)
        self.brake_s = float(np.linalg.norm(self.v0_mps)) / brake_mps2
        self.duration_s = self.brake_s
        self.end_m = self.p0_m + self.v0_mps * self.brake_s / 2.0

    def tip_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(tip position (m), tip velocity (m/s)) of the reference at ``t_s``."""
        if t_s >= self.brake_s:
            return self.end_m.copy(), np.zeros(3)
        g, g_dot = braking_profile(t_s, self.brake_s)
        return self.p0_m + self.v0_mps * g, self.v0_mps * g_dot
