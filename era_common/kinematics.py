"""Kinematics of the 6-joint ERA arm from the seed report's standard D-H table (numpy only).

Conventions:
    * Standard (Spong) Denavit-Hartenberg: ``i-1_T_i = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``
      with ``theta_i = q_i + theta_offset_i``; joint i turns about ``z_{i-1}``.
    * Frame 0 is the arm base (site ``arm_base``), frame n the tip of the tool in hand: by default the
      cutter's blade tip (site ``tool_tip``; the blade points along ``-x_n``). Every tool's tip lies on
      the tool flange's axis with the flange's axes (``era_common.tools``), so a tool changes only how
      far frame n lies beyond the flange: ``tool_length_m`` (m, flange to tip along ``-x_n``; default
      ``CUTTER_LENGTH_M``, today's numbers exactly). ``tool_length_m=0`` puts frame n on the flange.
    * Angles in radians, lengths in metres, transforms are 4x4 homogeneous matrices named
      ``<to>_T_<from>`` (``base_T_tool`` maps tool-frame coordinates to base-frame ones).
    * Jacobians are geometric, expressed in the base frame, linear rows first, then angular.
    * An arm's base pose: every function takes ``world_T_base`` (4x4, the arm's D-H frame 0 in the world;
      None, the default: the identity, the first arm's base at the world origin). With it the transforms,
      Jacobians and IK targets are in the world frame instead of the base frame (``world_T_tool``): the
      second arm's (``era_common.arms``) kinematics are the same table on another base.

Source: "Modeling and Simulation of Satellite Servicing Manipulators" (ENPM662 report),
Table 3.1 (D-H table), Table 2.2 (link lengths), Fig. 3.4 (FK validation cases).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

N_JOINTS = 6
JOINT_NAMES: tuple[str, ...] = tuple(f"joint{i}" for i in range(1, N_JOINTS + 1))


@dataclass(frozen=True)
class DHRow:
    """One row of the standard D-H table (radians, metres)."""

    theta_offset_rad: float
    d_m: float
    a_m: float
    alpha_rad: float


#: Seed Table 3.1. Row 6 ("n") includes the end-effector (0.577 m) and cutter (0.260 m): frame n is the
#: cutter's blade tip; another tool's tip is ``tool_length_m`` beyond the flange instead (``_DH_FLOATS``).
DH_TABLE: tuple[DHRow, ...] = (
    DHRow(0.0, 0.577, 0.0, np.pi / 2),
    DHRow(-np.pi / 2, 0.0, -0.224, np.pi / 2),
    DHRow(0.0, 0.0, -1.572, 0.0),
    DHRow(0.0, 0.0, -1.572, 0.0),
    DHRow(0.0, 0.0, -0.224, -np.pi / 2),
    DHRow(0.0, 0.0, -0.837, 0.0),
)

#: The end-effector's length (m), seed Table 2.2: joint 6's axis to the tool flange, along ``-x_n``.
END_EFFECTOR_LENGTH_M = 0.577
#: The cutter's length (m), seed Table 2.2: the flange to the blade tip, along ``-x_n``. The default
#: ``tool_length_m`` everywhere: D-H row 6's ``a`` is ``-(END_EFFECTOR_LENGTH_M + CUTTER_LENGTH_M)``.
CUTTER_LENGTH_M = 0.260

#: Joint limits (rad), the seed's workspace study (§3.6): every joint in [-pi/2, pi/2].
JOINT_LOWER_RAD = np.full(N_JOINTS, -np.pi / 2)
JOINT_UPPER_RAD = np.full(N_JOINTS, np.pi / 2)

#: Joint velocity limits (rad/s) of the setpoint shaper; not in the seed (the real ERA's tip speed
#: limit is 0.1 m/s, Table 2.1; these let the 5 m arm move at a few tenths of a m/s at most).
DEFAULT_VELOCITY_LIMIT_RADPS = np.array([0.2, 0.15, 0.2, 0.25, 0.4, 0.4])
DEFAULT_ACCEL_LIMIT_RADPS2 = np.array([0.4, 0.3, 0.4, 0.5, 0.8, 0.8])

#: The real ERA's maximum tip speed (m/s), seed Table 2.1: the autonomous cut's speed by default and at most.
MAX_TIP_SPEED_MPS = 0.1

#: Designed maximum reach (m): the sum of the link lengths of Table 2.2.
MAX_REACH_M = 5.006

#: Smallest singular value of the Jacobian above which the damped solves are undamped
#: (``adaptive_damping``); the cut planner keeps its plans above it.
UNDAMPED_SIGMA_MIN = 0.05


class UnreachableError(ValueError):
    """The requested pose has no solution within the joint limits."""


def dh_transform(theta_rad: float, d_m: float, a_m: float, alpha_rad: float) -> np.ndarray:
    """Return ``i-1_T_i`` for one standard D-H row (seed eq. 3.1)."""
    ct, st = np.cos(theta_rad), np.sin(theta_rad)
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    return np.array(
        [
            [ct, -ca * st, sa * st, a_m * ct],
            [st, ca * ct, -sa * ct, a_m * st],
            [0.0, sa, ca, d_m],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def as_joint_angles(q) -> np.ndarray:
    """``q`` as a float array of ``N_JOINTS`` finite joint angles (rad); ValueError when it is not one."""
    q = np.asarray(q, dtype=float)
    if q.shape != (N_JOINTS,) or not np.isfinite(q).all():
        raise ValueError(f"q must be {N_JOINTS} finite joint angles (rad), got {q!r}")
    return q


#: The D-H rows as Python floats for the scalar chain: (theta offset, d, a, cos(alpha), sin(alpha)).
_DH_FLOATS = tuple(
    (row.theta_offset_rad, row.d_m, row.a_m, math.cos(row.alpha_rad), math.sin(row.alpha_rad)) for row in DH_TABLE
)


def _dh_floats(tool_length_m: float) -> tuple[tuple[float, ...], ...]:
    """``_DH_FLOATS`` with frame n ``tool_length_m`` (m) beyond the flange: row 6's ``a`` is the table's
    plus the difference from the cutter's length (exactly the table's for the cutter)."""
    if tool_length_m == CUTTER_LENGTH_M:
        return _DH_FLOATS
    if not (math.isfinite(tool_length_m) and 0.0 <= tool_length_m <= 1.0):
        raise ValueError(f"tool_length_m must be within 0..1 m, got {tool_length_m!r}")
    theta, d, a, ca, sa = _DH_FLOATS[-1]
    return (*_DH_FLOATS[:-1], (theta, d, a - (tool_length_m - CUTTER_LENGTH_M), ca, sa))


def _chain(q, tool_length_m: float = CUTTER_LENGTH_M) -> list[tuple[float, ...]]:
    """The frames ``base_T_0 .. base_T_n``, each as 12 floats: the rotation row by row, then the origin
    ``(r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz)``; frame n ``tool_length_m`` beyond the
    flange (m; the module's conventions).

    Each step is ``base_T_i = base_T_i-1 dh_transform(q_i + offset_i, d_i, a_i, alpha_i)`` written out
    in Python floats: the resolved-rate loop runs this every physics tick and the IK every iteration,
    and for 4x4 matrices numpy's cost per call is most of the time (the scalar chain is ~2.5x faster
    than six ``np.matmul``; it agrees with them to ~1e-15, the rounding of a different summation order).
    """
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    frames = [(r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz)]
    rows = _dh_floats(tool_length_m)
    for qi, (offset_rad, d_m, a_m, ca, sa) in zip(as_joint_angles(q).tolist(), rows, strict=True):
        ct, st = math.cos(qi + offset_rad), math.sin(qi + offset_rad)
        # Origin: p += R [a ct, a st, d]. Rotation: R = R [[ct, -ca st, sa st], [st, ca ct, -sa ct], [0, sa, ca]].
        act, ast = a_m * ct, a_m * st
        px, py, pz = (
            px + r00 * act + r01 * ast + r02 * d_m,
            py + r10 * act + r11 * ast + r12 * d_m,
            pz + r20 * act + r21 * ast + r22 * d_m,
        )
        cast, cact, sast, sact = ca * st, ca * ct, sa * st, sa * ct
        r00, r01, r02 = r00 * ct + r01 * st, r01 * cact - r00 * cast + r02 * sa, r00 * sast - r01 * sact + r02 * ca
        r10, r11, r12 = r10 * ct + r11 * st, r11 * cact - r10 * cast + r12 * sa, r10 * sast - r11 * sact + r12 * ca
        r20, r21, r22 = r20 * ct + r21 * st, r21 * cact - r20 * cast + r22 * sa, r20 * sast - r21 * sact + r22 * ca
        frames.append((r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz))
    return frames


def _transform(frame: tuple[float, ...]) -> np.ndarray:
    """One ``_chain`` frame as a 4x4 homogeneous transform."""
    r00, r01, r02, r10, r11, r12, r20, r21, r22, px, py, pz = frame
    return np.array([[r00, r01, r02, px], [r10, r11, r12, py], [r20, r21, r22, pz], [0.0, 0.0, 0.0, 1.0]])


def frame_transforms(q, tool_length_m: float = CUTTER_LENGTH_M, world_T_base=None) -> list[np.ndarray]:
    """Return ``[base_T_0, base_T_1, ..., base_T_n]``: all seven D-H frames in the base frame (in the world
    with ``world_T_base``)."""
    frames = [_transform(frame) for frame in _chain(q, tool_length_m)]
    return frames if world_T_base is None else [np.asarray(world_T_base, float) @ T for T in frames]


def forward_kinematics(q, tool_length_m: float = CUTTER_LENGTH_M, world_T_base=None) -> np.ndarray:
    """Return ``base_T_tool`` (4x4): the tool-tip frame n (``tool_length_m`` beyond the flange; default the
    cutter's blade tip) in the arm-base frame 0; ``world_T_tool`` with ``world_T_base``."""
    base_T_tool = _transform(_chain(q, tool_length_m)[-1])
    return base_T_tool if world_T_base is None else np.asarray(world_T_base, float) @ base_T_tool


def forward_kinematics_and_jacobian(
    q, tool_length_m: float = CUTTER_LENGTH_M, world_T_base=None
) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(base_T_tool, jacobian)`` from one pass over the D-H chain (frame n ``tool_length_m``
    beyond the flange); with ``world_T_base`` both in the world frame.

    Column i of the Jacobian is ``[z_i x (p_n - o_i); z_i]`` (joint i+1 turns about ``z_i``).
    """
    if world_T_base is not None:
        base_T_tool, jac = forward_kinematics_and_jacobian(q, tool_length_m)
        W = np.asarray(world_T_base, float)
        R = W[:3, :3]
        return W @ base_T_tool, np.vstack([R @ jac[:3], R @ jac[3:]])
    frames = _chain(q, tool_length_m)
    tool = frames[-1]
    px, py, pz = tool[9:]
    columns = []
    for frame in frames[:-1]:
        zx, zy, zz, ox, oy, oz = frame[2], frame[5], frame[8], frame[9], frame[10], frame[11]
        dx, dy, dz = px - ox, py - oy, pz - oz
        columns.append((zy * dz - zz * dy, zz * dx - zx * dz, zx * dy - zy * dx, zx, zy, zz))
    return _transform(tool), np.ascontiguousarray(np.array(columns).T)


def jacobian(q, tool_length_m: float = CUTTER_LENGTH_M, world_T_base=None) -> np.ndarray:
    """Geometric Jacobian (6x6) of the tool tip (default the blade tip) in the base frame (the world with
    ``world_T_base``): rows [v; omega]."""
    return forward_kinematics_and_jacobian(q, tool_length_m, world_T_base)[1]


def base_target(target_T, world_T_base) -> np.ndarray:
    """An IK target in the base frame: ``target_T`` itself (base frame) without ``world_T_base``, else
    ``base_T_world @ target_T`` (``target_T`` in the world frame). ValueError unless a finite 4x4."""
    target_T = np.asarray(target_T, dtype=float)
    if target_T.shape != (4, 4) or not np.all(np.isfinite(target_T)):
        raise ValueError("base_T_target must be a finite 4x4 homogeneous transform")
    return target_T if world_T_base is None else np.linalg.inv(np.asarray(world_T_base, float)) @ target_T


def rotation_error(base_R_target: np.ndarray, base_R_current: np.ndarray) -> np.ndarray:
    """Rotation vector (rad, base frame) that turns ``current`` onto ``target``.

    Scalar arithmetic on the nine entries (it runs every physics tick): the same operations, in the
    same order, as the matrix form ``angle * vee(R - R^T) / (2 sin(angle))`` of ``R = target current^T``.
    """
    r_err = base_R_target @ base_R_current.T
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r_err.tolist()
    angle = math.acos(min(max((r00 + r11 + r22 - 1.0) / 2.0, -1.0), 1.0))
    axis_raw = (r21 - r12, r02 - r20, r10 - r01)
    if angle < 1e-9:
        return np.array([0.5 * x for x in axis_raw])
    if np.pi - angle < 1e-6:
        # Near 180 degrees: take the axis from the symmetric part.
        sym = (r_err + np.eye(3)) / 2.0
        axis = np.sqrt(np.clip(np.diag(sym), 0.0, None))
        k = int(np.argmax(axis))
        axis = sym[k] / max(axis[k], 1e-12)
        return angle * axis / np.linalg.norm(axis)
    two_sin = 2.0 * math.sin(angle)
    return np.array([angle * x / two_sin for x in axis_raw])


def pose_error(base_T_target: np.ndarray, base_T_current: np.ndarray) -> np.ndarray:
    """6-vector [position error (m); rotation error (rad)] in the base frame."""
    dp = base_T_target[:3, 3] - base_T_current[:3, 3]
    dr = rotation_error(base_T_target[:3, :3], base_T_current[:3, :3])
    return np.concatenate([dp, dr])


def damped_pinv_solve(jac: np.ndarray, rhs: np.ndarray, damping: float) -> np.ndarray:
    """Solve ``jac @ x = rhs`` by damped least squares: ``J^T (J J^T + lambda^2 I)^-1 rhs``."""
    jjt = jac @ jac.T
    if damping:  # undamped (the usual case away from singularities): no identity matrix to add
        jjt = jjt + (damping**2) * np.eye(jjt.shape[0])
    return jac.T @ np.linalg.solve(jjt, rhs)


def adaptive_damping(jac: np.ndarray, lambda_max: float = 0.05, sigma_threshold: float = UNDAMPED_SIGMA_MIN) -> float:
    """Damping that is zero away from singularities and grows as the smallest singular value drops."""
    return _damping_at(np.linalg.svd(jac, compute_uv=False)[-1], lambda_max, sigma_threshold)


def _damping_at(sigma_min, lambda_max: float, sigma_threshold: float) -> float:
    if sigma_min >= sigma_threshold:
        return 0.0
    return lambda_max * np.sqrt(1.0 - (sigma_min / sigma_threshold) ** 2)


#: Slack (absolute, on singular values) that covers the rounding of the SVD and of the Frobenius norm
#: in ``AdaptiveDamping`` (both ~1e-15 for a Jacobian of norm ~10).
_SIGMA_ROUNDING = 1e-9


class AdaptiveDamping:
    """``adaptive_damping`` for a sequence of Jacobians that change a little at a time (the setpoint of
    one resolved-rate motion, the iterations of one IK solve), returning exactly the same values but
    without an SVD for every one.

    Singular values move no more than the matrix (Weyl: ``|sigma_i(J) - sigma_i(J_ref)| <=
    ||J - J_ref||_2 <= ||J - J_ref||_F``). While ``sigma_min(J_ref) - ||J - J_ref||_F`` stays above
    ``sigma_threshold`` (by a rounding slack), ``sigma_min(J)`` is above it too and the damping is 0.0,
    as ``adaptive_damping`` would find; otherwise the SVD runs and ``J`` becomes the reference. Away from
    singularities the SVD then runs about once in a few hundred calls instead of every call.
    """

    def __init__(self, lambda_max: float = 0.05, sigma_threshold: float = UNDAMPED_SIGMA_MIN):
        self.lambda_max, self.sigma_threshold = lambda_max, sigma_threshold
        self._jac_ref: np.ndarray | None = None
        self._sigma_ref = -np.inf

    def __call__(self, jac: np.ndarray) -> float:
        ref = self._jac_ref
        if ref is not None and ref.shape == jac.shape:
            change = (jac - ref).ravel()
            if self._sigma_ref - math.sqrt(change @ change) >= self.sigma_threshold + _SIGMA_ROUNDING:
                return 0.0
        sigma_min = np.linalg.svd(jac, compute_uv=False)[-1]
        self._jac_ref, self._sigma_ref = jac.copy(), float(sigma_min)
        return _damping_at(sigma_min, self.lambda_max, self.sigma_threshold)


@dataclass(frozen=True)
class IkResult:
    """What an inverse-kinematics solve from one start reached.

    ``q_rad`` is the closest pose it found (within the joint limits), whether or not it ``reached``
    the target; the errors are its residual (m, rad; rotation 0 for a position-only solve), and
    ``at_limit`` the joints (0-based, D-H order) it left on a limit that the target pushes past.
    """

    q_rad: np.ndarray
    reached: bool
    position_error_m: float
    rotation_error_rad: float
    at_limit: tuple[int, ...]


def _ik_from(base_T_target, q_init, position_only, max_iters, pos_tol_m, rot_tol_rad, tool_length_m) -> IkResult:
    q = np.clip(q_init, JOINT_LOWER_RAD, JOINT_UPPER_RAD)
    rows = slice(0, 3) if position_only else slice(0, 6)
    history = []
    damping = AdaptiveDamping(lambda_max=0.1)
    pinned = np.zeros(N_JOINTS, dtype=bool)
    best = None

    def result(q, err, reached):
        rot = 0.0 if position_only else float(np.linalg.norm(err[3:]))
        limits = tuple(int(i) for i in np.flatnonzero(pinned))
        return IkResult(q.copy(), reached, float(np.linalg.norm(err[:3])), rot, limits)

    for it in range(max_iters):
        base_T_tool, jac = forward_kinematics_and_jacobian(q, tool_length_m)
        err = pose_error(base_T_target, base_T_tool)
        if np.linalg.norm(err[:3]) < pos_tol_m and (position_only or np.linalg.norm(err[3:]) < rot_tol_rad):
            return result(q, err, True)
        # Give up on a start that has stalled (typically pinned against a joint limit).
        history.append(float(np.linalg.norm(err[rows])))
        if best is None or history[-1] < best[0]:
            best = (history[-1], q.copy(), err)
        if it >= 40 and history[-1] > 0.9 * history[-20] and history[-1] > 1e-4:
            break
        jac = jac[rows]
        # Damping only near singularities, and fading as the error shrinks (Levenberg-Marquardt).
        err_norm = float(np.linalg.norm(err[rows]))
        lam = max(damping(jac) * min(1.0, err_norm / 0.05), 1e-6)
        dq = damped_pinv_solve(jac, err[rows], lam)
        # Active set: joints at a limit that the step pushes outward are frozen, the rest re-solved.
        pinned = ((q <= JOINT_LOWER_RAD) & (dq < 0)) | ((q >= JOINT_UPPER_RAD) & (dq > 0))
        if pinned.any() and not pinned.all():
            free = ~pinned
            dq = np.zeros(N_JOINTS)
            dq[free] = damped_pinv_solve(jac[:, free], err[rows], max(lam, 1e-4))
        step = np.linalg.norm(dq)
        if step > 0.5:
            dq *= 0.5 / step
        q = np.clip(q + dq, JOINT_LOWER_RAD, JOINT_UPPER_RAD)
    _, q_best, err_best = best
    return result(q_best, err_best, False)


def solve_ik_near(
    base_T_target: np.ndarray,
    q_seed,
    *,
    max_iters: int = 100,
    pos_tol_m: float = 1e-6,
    rot_tol_rad: float = 1e-6,
    tool_length_m: float = CUTTER_LENGTH_M,
    world_T_base=None,
) -> IkResult:
    """Inverse kinematics from ``q_seed`` only (no restarts): the solution continuous with the seed.

    For a pose dragged or jogged a step from the seed's (the console's ghost, a straight line's
    next point): a restart could land on another branch, an arm that flips between two frames.
    Returns what was reached even when it falls short (``reached`` False, the residual and the
    joints on a limit say why). With ``world_T_base`` the target is ``world_T_tool``.
    """
    base_T_target = base_target(base_T_target, world_T_base)
    return _ik_from(base_T_target, as_joint_angles(q_seed), False, max_iters, pos_tol_m, rot_tol_rad, tool_length_m)


def inverse_kinematics(
    base_T_target: np.ndarray,
    q0=None,
    position_only: bool = False,
    *,
    restarts: int = 24,
    max_iters: int = 200,
    pos_tol_m: float = 1e-6,
    rot_tol_rad: float = 1e-6,
    seed: int = 0,
    tool_length_m: float = CUTTER_LENGTH_M,
    world_T_base=None,
) -> np.ndarray:
    """Numerical inverse kinematics within the joint limits.

    Damped least squares (adaptive damping near singularities) with the step projected onto the
    joint limits, started from ``q0`` (default: home) and then from random configurations.

    Args:
        base_T_target: desired ``base_T_tool`` (4x4); with ``position_only`` only its translation counts.
        q0: initial guess (rad).
        position_only: solve for the blade-tip position only (3 equations, 6 unknowns).
        restarts: random restarts after the first attempt.
        tool_length_m: where frame n is, beyond the flange (m; default the cutter's blade tip).
        world_T_base: the arm's base in the world (None: the identity); with it ``base_T_target`` is the
            target in the world frame, ``world_T_tool``.

    Returns:
        q (rad), within limits, reaching the target to ``pos_tol_m`` / ``rot_tol_rad``.

    Raises:
        UnreachableError: when no start converges within the limits.
    """
    world_target = base_T_target
    base_T_target = base_target(base_T_target, world_T_base)
    rng = np.random.default_rng(seed)
    starts = [np.zeros(N_JOINTS) if q0 is None else as_joint_angles(q0)]
    starts += [rng.uniform(JOINT_LOWER_RAD, JOINT_UPPER_RAD) for _ in range(restarts)]
    best_err = np.inf
    for q_init in starts:
        found = _ik_from(base_T_target, q_init, position_only, max_iters, pos_tol_m, rot_tol_rad, tool_length_m)
        if found.reached:
            return found.q_rad
        best_err = min(best_err, found.position_error_m)
    kind = "position" if position_only else "pose"
    raise UnreachableError(
        f"{kind} {np.round(np.asarray(world_target, float)[:3, 3], 4).tolist()} is unreachable within the joint limits "
        f"(best position residual {best_err:.4f} m after {len(starts)} starts)"
    )


def sample_workspace(n: int, seed: int = 0) -> np.ndarray:
    """Blade-tip positions (n, 3) in the base frame for uniform random q within the limits."""
    rng = np.random.default_rng(seed)
    qs = rng.uniform(JOINT_LOWER_RAD, JOINT_UPPER_RAD, size=(n, N_JOINTS))
    return np.array([forward_kinematics(q)[:3, 3] for q in qs])
