"""Joint control: PID position controllers driving the effort actuators, a joint setpoint shaper,
and Cartesian resolved-rate motion of the blade tip (``TipMotion``, its straight line ``LineMotion``;
``sim_server.tool_pose.ToolLineMotion`` turns the tool on the way too).

Units: rad, rad/s, N m, m, m/s, s. Vectors are ordered joint1..joint6.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from era_common.kinematics import (
    CUTTER_LENGTH_M,
    N_JOINTS,
    AdaptiveDamping,
    adaptive_damping,
    damped_pinv_solve,
    forward_kinematics_and_jacobian,
    rotation_error,
)
from era_common.trajectory import LINE_RAMP_S, line_timing

#: Gain (1/s) of the resolved-rate loop on the tip's position and orientation errors (k_p, k_r of seed
#: eq. 3.21-3.22, which gives no value): picked by hand, not tuned further; every tip motion uses it.
TRACKING_GAIN_PER_S = 20.0


@dataclass(frozen=True)
class PidGains:
    """Per-joint PID gains; the defaults are the seed's Table 4.1 (tuned in Gazebo under 9.8 m/s^2)."""

    kp: tuple[float, ...] = (1000.0, 100000.0, 8000.0, 8000.0, 8000.0, 4000.0)
    ki: tuple[float, ...] = (120.0, 520.0, 220.0, 220.0, 220.0, 40.0)
    kd: tuple[float, ...] = (220.0, 1020.0, 320.0, 320.0, 320.0, 100.0)


@dataclass
class JointPid:
    """PID joint position control with integral anti-windup, torque limits and bias feed-forward.

    ``tau = kp e + ki integral(e) + kd (qdot_target - qdot) + feedforward``, clipped to the torque limits.
    The derivative acts on the velocity error (the target velocity comes from the setpoint shaper
    or the resolved-rate motion), so a moving target is tracked without lag and a step target
    causes no derivative kick. ``feedforward`` is the model's torque for the target motion
    (``M qddot_target`` plus gravity and Coriolis, from MuJoCo): a departure from the seed's
    pure PID, needed because joint 1's gain (1000 N m/rad) is soft for a 5 m arm.
    Anti-windup: the integral is clamped so ``ki * integral`` stays within ``integral_share`` of
    the torque limit, and it does not grow while the output saturates in the error's direction.
    """

    torque_limit_nm: np.ndarray
    gains: PidGains = field(default_factory=PidGains)
    integral_share: float = 0.3
    integral: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))

    def __post_init__(self):
        self.kp = np.asarray(self.gains.kp, dtype=float)
        self.ki = np.asarray(self.gains.ki, dtype=float)
        self.kd = np.asarray(self.gains.kd, dtype=float)
        self.torque_limit_nm = np.asarray(self.torque_limit_nm, dtype=float)
        self._integral_max = np.where(
            self.ki > 0, self.integral_share * self.torque_limit_nm / np.maximum(self.ki, 1e-12), 0.0
        )
        # The lower bounds, once: ``compute`` runs every physics tick.
        self._integral_min, self._torque_min_nm = -self._integral_max, -self.torque_limit_nm

    def reset(self) -> None:
        self.integral[:] = 0.0

    def compute(self, q, qdot, q_target, qdot_target, dt_s: float, feedforward_nm=None) -> np.ndarray:
        """Joint torques (N m) for one control step of ``dt_s``."""
        error = q_target - q
        tau_unsat = self.kp * error + self.ki * self.integral + self.kd * (qdot_target - qdot)
        if feedforward_nm is not None:
            tau_unsat = tau_unsat + feedforward_nm
        saturated_same_way = (np.abs(tau_unsat) >= self.torque_limit_nm) & (np.sign(tau_unsat) == np.sign(error))
        integral = np.where(saturated_same_way, self.integral, self.integral + error * dt_s)
        # np.minimum(np.maximum(...)) is np.clip without its wrapper's cost (the same values, NaN included).
        self.integral = np.minimum(np.maximum(integral, self._integral_min), self._integral_max)
        return np.minimum(np.maximum(tau_unsat, self._torque_min_nm), self.torque_limit_nm)


@dataclass
class SetpointShaper:
    """Moves the controller setpoint towards a goal within per-joint velocity and acceleration limits.

    Each joint follows a trapezoidal velocity profile (the velocity is the largest that still stops
    at the goal under ``accel_limit``), so a jump in the commanded goal never becomes a jump in
    the PID's target.
    """

    velocity_limit_radps: np.ndarray
    accel_limit_radps2: np.ndarray
    position: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))
    goal: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS))

    def reset(self, q) -> None:
        self.position = np.array(q, dtype=float)
        self.goal = self.position.copy()
        self.velocity = np.zeros(N_JOINTS)

    def hold(self, q) -> None:
        """Stop dead where the setpoint is now: the goal becomes the current setpoint, velocity zero."""
        self.reset(q)

    def decelerate(self, q, qdot) -> None:
        """Brake from setpoint ``(q, qdot)`` at the acceleration limit: the goal becomes the stopping point."""
        self.position = np.array(q, dtype=float)
        self.velocity = np.array(qdot, dtype=float)
        self.goal = self.position + np.sign(self.velocity) * self.velocity**2 / (2.0 * self.accel_limit_radps2)

    def step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``dt_s``; return (setpoint position, setpoint velocity)."""
        err = self.goal - self.position
        a = self.accel_limit_radps2
        v_stop = np.sqrt(2.0 * a * np.abs(err))
        v_des = np.sign(err) * np.minimum(self.velocity_limit_radps, v_stop)
        # Land exactly on the goal instead of chattering around it.
        v_des = np.where(np.abs(err) <= np.abs(v_des) * dt_s, err / dt_s, v_des)
        self.velocity = np.minimum(np.maximum(v_des, self.velocity - a * dt_s), self.velocity + a * dt_s)  # = np.clip
        self.position = self.position + self.velocity * dt_s
        return self.position.copy(), self.velocity.copy()

    @property
    def settled(self) -> bool:
        """At the goal and at rest (within 1e-9 rad, rad/s). Asked every tick of a joint path and of an idle
        arm: compared as Python floats, ~4x cheaper for six joints than two ``np.all``."""
        return all(abs(e) < 1e-9 for e in (self.goal - self.position).tolist()) and all(
            abs(v) < 1e-9 for v in self.velocity.tolist()
        )


class TipMotion:
    """A blade-tip motion tracked by resolved rate on the controller setpoint (``resolved_rate_step``).

    A subclass sets ``duration_s`` and says where the tip should be (``tip_reference``); each
    ``step`` advances the setpoint ``q`` towards that reference, holding ``base_R_tool``.

    Args:
        p0_m: the tip position (base frame, m) of ``q_start``.
        base_R_tool: orientation held (base frame).
        q_start: the setpoint at the start (rad).
        position_gain_per_s, rotation_gain_per_s: the tracking gains.
        tool_length_m: where the tracked tip is, beyond the flange (m; default the cutter's blade tip).
    """

    duration_s: float

    def __init__(
        self,
        p0_m,
        base_R_tool,
        q_start,
        position_gain_per_s: float = TRACKING_GAIN_PER_S,
        rotation_gain_per_s: float = TRACKING_GAIN_PER_S,
        tool_length_m: float = CUTTER_LENGTH_M,
    ):
        self.p0_m = np.asarray(p0_m, dtype=float)
        self.tool_length_m = tool_length_m
        self.base_R_tool = np.asarray(base_R_tool, dtype=float)
        self.position_gain_per_s = position_gain_per_s
        self.rotation_gain_per_s = rotation_gain_per_s
        self.q = np.array(q_start, dtype=float)
        self.elapsed_s = 0.0
        self._damping = AdaptiveDamping()

    @property
    def done(self) -> bool:
        return self.elapsed_s >= self.duration_s

    def tip_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(tip position (m), tip velocity (m/s)) of the reference ``t_s`` into the motion (base frame)."""
        raise NotImplementedError

    def orientation_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray | None]:
        """(``base_R_tool``, angular velocity (rad/s, base frame) or None for none) of the reference at
        ``t_s``: ``base_R_tool`` held still, unless a subclass turns the tool (``ToolLineMotion``)."""
        return self.base_R_tool, None

    def step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance by ``dt_s``; return (setpoint q, setpoint qdot)."""
        self.elapsed_s += dt_s
        p_ref, v_ref = self.tip_reference(self.elapsed_s)
        base_R_ref, w_ref = self.orientation_reference(self.elapsed_s)
        self.q, qdot = resolved_rate_step(
            self.q,
            p_ref,
            v_ref,
            base_R_ref,
            dt_s,
            self.position_gain_per_s,
            self.rotation_gain_per_s,
            damping=self._damping,
            w_ref_radps=w_ref,
            tool_length_m=self.tool_length_m,
        )
        return self.q.copy(), qdot


@dataclass
class LineMotion(TipMotion):
    """Resolved-rate motion of the blade tip along a straight line at constant speed (seed eq. 3.21-3.22).

    Each step: ``qdot = J(q)^-1 xdot`` with ``xdot = [v_line + k_p (p_ref - p); k_r rot_err]``, damped
    near singularities, and ``q += qdot dt``. It integrates the controller *setpoint* (as the
    seed did), closing the loop on the setpoint's own forward kinematics so it does not drift;
    the blade's orientation is held at ``base_R_tool``.

    Args:
        start_m, end_m: line end points in the base frame (m).
        speed_mps: blade-tip speed along the line.
        base_R_tool: orientation held along the line.
        q_start: setpoint at ``start_m`` (rad).
        ramp_s: the speed rises and falls along a half-cosine over ``ramp_s`` at each end (no
            acceleration step for the PID to chase); the cruise is at ``speed_mps``. See ``line_timing``.
        tool_length_m: where the tip on the line is, beyond the flange (m; default the blade tip).
    """

    start_m: np.ndarray
    end_m: np.ndarray
    speed_mps: float
    base_R_tool: np.ndarray
    q_start: np.ndarray
    position_gain_per_s: float = TRACKING_GAIN_PER_S
    rotation_gain_per_s: float = TRACKING_GAIN_PER_S
    ramp_s: float = LINE_RAMP_S
    elapsed_s: float = 0.0
    tool_length_m: float = CUTTER_LENGTH_M

    def __post_init__(self):
        self.start_m = np.asarray(self.start_m, dtype=float)
        self.end_m = np.asarray(self.end_m, dtype=float)
        delta = self.end_m - self.start_m
        self.length_m = float(np.linalg.norm(delta))
        if self.length_m <= 0 or self.speed_mps <= 0:
            raise ValueError("a line motion needs a positive length and speed")
        self.direction = delta / self.length_m
        self.ramp_s, self.duration_s = line_timing(self.length_m, self.speed_mps, self.ramp_s)
        self.q = np.array(self.q_start, dtype=float)
        self._damping = AdaptiveDamping()

    @property
    def progress(self) -> float:
        return min(1.0, self.elapsed_s / self.duration_s)

    def _ramp_distance(self, t_s: float) -> float:
        """Distance covered ``t_s`` into the half-cosine speed ramp."""
        tr = self.ramp_s
        return 0.5 * self.speed_mps * (t_s - tr / np.pi * np.sin(np.pi * t_s / tr))

    def path_distance(self, t_s: float) -> tuple[float, float]:
        """(distance along the line (m), speed (m/s)) at time ``t_s`` into the motion."""
        t = min(max(t_s, 0.0), self.duration_s)
        tr, v = self.ramp_s, self.speed_mps
        if t < tr:
            return self._ramp_distance(t), 0.5 * v * (1 - np.cos(np.pi * t / tr))
        if t > self.duration_s - tr:
            rest = self.duration_s - t
            return self.length_m - self._ramp_distance(rest), 0.5 * v * (1 - np.cos(np.pi * rest / tr))
        return 0.5 * v * tr + v * (t - tr), v

    def reference(self, t_s: float) -> np.ndarray:
        """Blade-tip reference point (base frame, m) at time ``t_s`` into the motion."""
        return self.start_m + self.direction * self.path_distance(t_s)[0]

    def tip_reference(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        distance_m, speed_mps = self.path_distance(t_s)
        return self.start_m + self.direction * distance_m, self.direction * speed_mps


def resolved_rate_step(
    q,
    p_ref_m,
    v_ref_mps,
    base_R_tool,
    dt_s: float,
    position_gain_per_s: float = TRACKING_GAIN_PER_S,
    rotation_gain_per_s: float = TRACKING_GAIN_PER_S,
    *,
    damping: Callable[[np.ndarray], float] = adaptive_damping,
    w_ref_radps: np.ndarray | None = None,
    tool_length_m: float = CUTTER_LENGTH_M,
) -> tuple[np.ndarray, np.ndarray]:
    """One closed-loop resolved-rate step of the setpoint ``q`` (seed eq. 3.21-3.22).

    ``qdot = J(q)^-1 [v_ref + k_p (p_ref - p(q)); w_ref + k_r rot_err(base_R_tool, R(q))]``, damped near
    singularities, then ``q + qdot dt``. Base frame, m, m/s, rad, rad/s. ``damping`` gives the damping of a
    Jacobian (``adaptive_damping``; a motion passes its own ``AdaptiveDamping``, the same values cheaper);
    ``w_ref_radps`` the reference's angular velocity (None: an orientation held still, ``w_ref = 0``);
    ``tool_length_m`` where the tip tracked is, beyond the flange (default the cutter's blade tip).

    Returns:
        (new q, qdot).
    """
    base_T_tool, jac = forward_kinematics_and_jacobian(q, tool_length_m)
    v = v_ref_mps + position_gain_per_s * (p_ref_m - base_T_tool[:3, 3])
    w = rotation_gain_per_s * rotation_error(base_R_tool, base_T_tool[:3, :3])
    if w_ref_radps is not None:
        w = w + w_ref_radps
    qdot = damped_pinv_solve(jac, np.concatenate([v, w]), damping(jac))
    return q + qdot * dt_s, qdot
