"""Timing of the arm's setpoint motions, shared by the planner (durations) and the motions (profiles).

Units: rad, rad/s, rad/s^2, m, m/s, s.
"""

from __future__ import annotations

import itertools
from typing import NamedTuple

import numpy as np

#: Duration (s) of the half-cosine speed ramp at each end of a ``LineMotion`` (shorter on short lines).
LINE_RAMP_S = 1.0


class LineTiming(NamedTuple):
    """The timing of a ``LineMotion``: its ramp at each end and its total duration (s)."""

    ramp_s: float
    duration_s: float


def line_timing(length_m: float, speed_mps: float, ramp_s: float = LINE_RAMP_S) -> LineTiming:
    """Timing of a ``LineMotion`` of ``length_m`` at ``speed_mps`` (zero for no line, ``length_m <= 0``).

    The ramp is ``ramp_s``, or the cruise time ``length_m / speed_mps`` when that is shorter. A ramp
    covers half the distance of a cruise as long, so the duration is the cruise time plus one ramp.
    """
    if length_m <= 0.0:
        return LineTiming(0.0, 0.0)
    cruise_s = length_m / speed_mps
    ramp_s = min(ramp_s, cruise_s)
    return LineTiming(ramp_s, cruise_s + ramp_s)


def segment_limits(delta_rad: np.ndarray, velocity_limit_radps, accel_limit_radps2) -> tuple[float, float]:
    """Speed and acceleration limits (1/s, 1/s^2) of the path parameter s in [0, 1] along ``delta_rad``."""
    span = np.abs(delta_rad)
    moving = span > 1e-12
    if not moving.any():
        return np.inf, np.inf
    v_s = float(np.min(np.asarray(velocity_limit_radps)[moving] / span[moving]))
    a_s = float(np.min(np.asarray(accel_limit_radps2)[moving] / span[moving]))
    return v_s, a_s


def trapezoid_duration_s(distance: float, speed_limit: float, accel_limit: float) -> float:
    """Rest-to-rest time (s) over ``distance`` under a trapezoidal (or triangular) velocity profile."""
    if distance <= 0.0 or not np.isfinite(speed_limit):
        return 0.0
    if distance >= speed_limit**2 / accel_limit:
        return distance / speed_limit + speed_limit / accel_limit
    return 2.0 * np.sqrt(distance / accel_limit)


def joint_path_duration_s(waypoints, velocity_limit_radps, accel_limit_radps2) -> float:
    """Planned duration (s) of a ``JointPathMotion`` through ``waypoints`` (rest at every waypoint)."""
    total = 0.0
    for q_a, q_b in itertools.pairwise(waypoints):
        v_s, a_s = segment_limits(np.asarray(q_b) - np.asarray(q_a), velocity_limit_radps, accel_limit_radps2)
        total += trapezoid_duration_s(1.0, v_s, a_s)
    return total
