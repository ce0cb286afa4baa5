"""The onboard autonomous MLI cut: planning (``plan_cut``) and execution (``CutTask``).

Frames and units: everything is in the world frame, which is the arm-base D-H frame 0, so the
kinematics' base frame is the world. Metres, m/s, radians, seconds. ``world_R_tool`` is the
orientation of the blade-tip frame n (blade along ``-x_n``, rotary disc axis along ``y_n``).

Planning (``plan_cut``) validates the request against the wire contract (both points on the
blanket, ``>= 0.05 m`` apart, speed in [0.005, 0.1] m/s), then searches the blade's roll about the
blanket normal (the blade points along ``-normal``, into the blanket): for each roll it solves IK at
the cut start and marches along the line with continuation, requiring every joint ``>= 0.02 rad``
inside its limits and a well-conditioned Jacobian. The rolls are ranked by their smallest joint-limit
margin; the best one whose plunge, line, retract, abort-retract and approach are clear of the
spacecraft (MuJoCo clearance check) is the plan.

The approach keeps every joint-space (free) move away from the client's hull. Near the blanket
the blade moves only as Cartesian lines along the normal:

* ``depart``: when the arm starts with the blade pointing into the blanket close above it (e.g. at
  the stand-off where the previous cut ended), it first rises along ``+normal`` (blade orientation
  held) to the pre-stand-off height, as far as the joint limits allow;
* ``approach``: joint-space straight segments (the first clear of a few route shapes) to the
  *pre-stand-off* pose: the blade at ``PRE_STANDOFF_M`` above the start along the normal, or as high
  as the joint limits allow (pulling the blade back along the normal folds joint 4 towards its
  limit; typically 0.13-0.2 m is reachable), so the swing ends well clear of the hull;
* ``descend``: the blade comes in along ``-normal`` to the stand-off ``STANDOFF_M`` above the start.

Only when no route to the pre-stand-off is clear does the planner fall back to a joint-space route
straight to the stand-off.

Execution (``CutTask``), one ``step`` per physics tick:

=============  ==========  ================================================================
state          phase       motion
=============  ==========  ================================================================
``approach``   depart      (optional) blade tip along ``+normal`` away from the blanket
``approach``   approach    joint-space straight segments to the pre-stand-off pose
``approach``   descend     (optional) blade tip along ``-normal`` to the stand-off
``approach``   plunge      blade tip along ``-normal`` to the cut depth (blanket mid-plane)
``cutting``    cutting     blade tip along the line at the requested speed
``retract``    retract     along ``+normal`` to the stand-off above the end
``done``       done        holding
=============  ==========  ================================================================

``abort()`` during the plunge, cut or retract brakes and rises along the normal to the stand-off
height (state ``retract``, phase ``abort_retract``); during the approach (depart, joint path or
descend) it brakes to rest on the checked path (phase ``abort_stop``); then state ``aborted``,
holding. ``fail(reason)`` holds the current setpoint at once (state ``failed``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from sim_server.arm import DEFAULT_ACCEL_LIMIT_RADPS2, DEFAULT_VELOCITY_LIMIT_RADPS
from sim_server.collision import CUTTER_CLEARANCE_M, LINK_CLEARANCE_M, ClearanceChecker
from sim_server.control import LineMotion
from sim_server.kinematics import (
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    MAX_TIP_SPEED_MPS,
    N_JOINTS,
    UnreachableError,
    forward_kinematics_and_jacobian,
    inverse_kinematics,
)
from sim_server.model import Blanket, SceneModel
from sim_server.motions import BrakeMotion, JointPathMotion, RetractMotion, joint_path_duration_s
from sim_server.protocol import fmt

#: Cut speed range (m/s): at most the ERA's maximum tip speed; at least what cuts the blanket's
#: diagonal (1.17 m) in 4 minutes, so a typo like 1e-9 cannot hold the arm at the blanket for years.
MAX_SPEED_MPS = MAX_TIP_SPEED_MPS
MIN_SPEED_MPS = 0.005
#: Shortest accepted cut (m).
MIN_LENGTH_M = 0.05
#: Stand-off height (m) above the blanket mid-plane, along the normal.
STANDOFF_M = 0.10
#: Blade-tip speeds (m/s) of the plunge to cut depth and of the retract.
PLUNGE_SPEED_MPS = 0.02
RETRACT_SPEED_MPS = 0.05
#: Highest pre-stand-off (m above the mid-plane, along the normal) the joint-space approach aims at;
#: lower when the joint limits stop the blade earlier on its way out along the normal.
PRE_STANDOFF_M = 0.35
#: A descent (or departure) shorter than this (m) is not worth its own Cartesian move.
MIN_NORMAL_MOVE_M = 0.02
#: Blade-tip speed (m/s) of the departure and the descent along the normal (well clear of the hull).
NORMAL_MOVE_SPEED_MPS = 0.05
#: Marching step (m) along the normal for the departure and the descent.
NORMAL_STEP_M = 0.01
#: The departure applies when the blade points into the blanket within this angle of ``-normal``
#: and the tip is above the blanket (inflated by ``DEPART_ZONE_M`` sideways), below the pre-stand-off.
DEPART_MAX_TILT_RAD = np.radians(20.0)
DEPART_ZONE_M = 0.3
#: Cut depth: the blade tip's n-coordinate (m) relative to the blanket mid-plane.
CUT_DEPTH_N_M = 0.0
#: Joints must stay this far (rad) inside their limits everywhere on the plan.
LIMIT_MARGIN_RAD = 0.02
#: Smallest accepted singular value of the Jacobian (the resolved-rate motion is undamped above it).
MIN_SIGMA = 0.05
#: Iteration cap of a warm-started IK solve (converged ones take < 10).
WARM_IK_ITERS = 60
#: Distinct IK branches kept per roll.
MAX_BRANCHES = 2
#: Blade rolls about the normal that are tried.
N_ROLLS = 24
#: Marching steps (m): coarse while ranking the rolls, fine when verifying the chosen one.
SCAN_STEP_M = 0.05
VERIFY_STEP_M = 0.01
#: Spacing (m) of the abort-retract checks along the line at stand-off height.
ABORT_CHECK_STEP_M = 0.04
#: A sample counts towards the cut when the tip is in the material within this distance of the line (m).
CUT_LATERAL_TOL_M = 0.005

STATES = ("idle", "approach", "cutting", "retract", "done", "aborted", "failed")
PHASES = ("depart", "approach", "descend", "plunge", "cutting", "retract")


class CutInfeasible(ValueError):  # noqa: N818 (the name is the project's API)
    """A cut request that cannot be planned.

    Attributes:
        check: the failed check: ``invalid_input``, ``start_off_blanket``, ``end_off_blanket``,
            ``too_short``, ``speed``, ``unreachable`` or ``collision``.
    """

    def __init__(self, check: str, message: str):
        super().__init__(f"{check}: {message}")
        self.check = check


@dataclass(frozen=True)
class CutPlan:
    """A checked cut, everything in the world frame (m, rad, s).

    ``start_m``/``end_m`` are the cut line at the cut depth (the requested points projected onto
    the blanket mid-plane); the stand-offs are ``standoff_m`` above them along the normal, the
    pre-stand-off ``pre_standoff_m`` (``>= standoff_m``; equal when there is no descent) above the
    start. ``q_from`` is the configuration planned from; the departure rises ``depart_m`` (0: none)
    along the normal from there. ``approach_waypoints`` starts where the joint-space approach starts
    (``q_from``, or the top of the departure) and ends at ``q_pre_standoff``. ``durations_s`` holds
    the planned time of each phase (``PHASES``; 0 for a phase that is skipped).
    """

    start_m: np.ndarray
    end_m: np.ndarray
    requested_start_m: np.ndarray
    requested_end_m: np.ndarray
    speed_mps: float
    normal: np.ndarray
    world_R_tool: np.ndarray
    roll_rad: float
    standoff_m: float
    plunge_speed_mps: float
    retract_speed_mps: float
    q_standoff_start: np.ndarray
    q_cut_start: np.ndarray
    q_cut_end: np.ndarray
    q_standoff_end: np.ndarray
    q_from: np.ndarray
    depart_m: float
    pre_standoff_m: float
    q_pre_standoff: np.ndarray
    approach_waypoints: tuple[np.ndarray, ...]
    approach_route: str
    min_limit_margin_rad: float
    min_sigma: float
    durations_s: dict[str, float]
    planning_time_s: float
    blanket: Blanket = field(repr=False)

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end_m - self.start_m))

    @property
    def direction(self) -> np.ndarray:
        """Unit vector start -> end (world)."""
        return (self.end_m - self.start_m) / self.length_m

    @property
    def standoff_start_m(self) -> np.ndarray:
        return self.start_m + self.standoff_m * self.normal

    @property
    def standoff_end_m(self) -> np.ndarray:
        return self.end_m + self.standoff_m * self.normal

    @property
    def pre_standoff_start_m(self) -> np.ndarray:
        return self.start_m + self.pre_standoff_m * self.normal

    @property
    def duration_s(self) -> float:
        """Planned total duration (s)."""
        return float(sum(self.durations_s.values()))

    def to_json(self) -> dict:
        return {
            "start": self.start_m.tolist(),
            "end": self.end_m.tolist(),
            "speed": self.speed_mps,
            "length_m": self.length_m,
            "roll_rad": self.roll_rad,
            "approach_route": self.approach_route,
            "depart_m": self.depart_m,
            "pre_standoff_m": self.pre_standoff_m,
            "min_limit_margin_rad": self.min_limit_margin_rad,
            "durations_s": dict(self.durations_s),
            "planned_duration_s": self.duration_s,
            "planning_time_s": self.planning_time_s,
        }


# -- planning helpers -------------------------------------------------------------------------
def blade_rotation(blanket: Blanket, roll_rad: float) -> np.ndarray:
    """``world_R_tool`` with the blade (-x_n) along -normal and y_n at ``roll_rad`` from u towards v."""
    x = blanket.normal
    y = np.cos(roll_rad) * blanket.u + np.sin(roll_rad) * blanket.v
    return np.column_stack([x, y, np.cross(x, y)])


def _pose(world_R_tool: np.ndarray, p_m: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = world_R_tool, p_m
    return T


def _limit_margin(q: np.ndarray) -> float:
    return float(np.min(np.minimum(q - JOINT_LOWER_RAD, JOINT_UPPER_RAD - q)))


def _sigma_min(q: np.ndarray) -> float:
    return float(np.linalg.svd(forward_kinematics_and_jacobian(q)[1], compute_uv=False)[-1])


def _points(a_m: np.ndarray, b_m: np.ndarray, step_m: float) -> np.ndarray:
    """Points from a to b (both included), at most ``step_m`` apart, shape (k, 3)."""
    n = max(1, int(np.ceil(np.linalg.norm(b_m - a_m) / step_m)))
    return a_m + np.linspace(0.0, 1.0, n + 1)[:, None] * (b_m - a_m)


class _MarchError(Exception):
    """Continuation along a path left the feasible set: where and why."""

    def __init__(self, where: str, fraction: float, reason: str):
        super().__init__(f"{where} at {fraction:.0%}: {reason}")
        self.where, self.fraction, self.reason = where, fraction, reason


def _march(world_R_tool, points_m, q_seed, where: str, stats: dict) -> list[np.ndarray]:
    """IK with continuation along ``points_m``; every solution inside the margins and well conditioned."""
    qs, q = [], q_seed
    for k, p in enumerate(points_m):
        fraction = k / max(1, len(points_m) - 1)
        q = _ik(world_R_tool, p, q)
        if q is None:
            raise _MarchError(where, fraction, "no IK solution continues the path")
        margin, sigma = _limit_margin(q), _sigma_min(q)
        stats["margin"] = min(stats.get("margin", np.inf), margin)
        stats["sigma"] = min(stats.get("sigma", np.inf), sigma)
        if margin < LIMIT_MARGIN_RAD:
            joint = int(np.argmin(np.minimum(q - JOINT_LOWER_RAD, JOINT_UPPER_RAD - q)))
            raise _MarchError(
                where, fraction, f"joint{joint + 1} at {q[joint]:+.3f} rad, within {LIMIT_MARGIN_RAD} rad of its limit"
            )
        if sigma < MIN_SIGMA:
            raise _MarchError(where, fraction, f"near a singularity (sigma_min {sigma:.3f} < {MIN_SIGMA})")
        qs.append(q)
    return qs


@dataclass
class _RollCandidate:
    roll_rad: float
    world_R_tool: np.ndarray
    q_cut_start: np.ndarray
    margin_rad: float = np.inf
    sigma: float = np.inf
    failure: _MarchError | None = None


def _ik(world_R_tool, p_m, q0, *, restarts: int = 0, seed: int = 0) -> np.ndarray | None:
    """IK solution (rad) for the blade at ``p_m`` with ``world_R_tool``, or None."""
    if q0 is None:
        return None
    iters = WARM_IK_ITERS if restarts == 0 else 200
    try:
        return inverse_kinematics(_pose(world_R_tool, p_m), q0=q0, restarts=restarts, max_iters=iters, seed=seed)
    except UnreachableError:
        return None


def _distinct(q: np.ndarray, others: list[np.ndarray], tol_rad: float = 0.05) -> bool:
    return all(np.max(np.abs(q - o)) > tol_rad for o in others)


def _scan_rolls(blanket, start_m, end_m, rolls, q_current) -> list[_RollCandidate]:
    """IK branches at the cut start for every roll, then a coarse march along the line for each.

    Each roll is solved from ``q_current`` and by continuation from its neighbours' solutions (a sweep
    round the roll circle each way), keeping up to ``MAX_BRANCHES`` distinct solutions per roll.
    """
    n = len(rolls)
    R_of = [blade_rotation(blanket, r) for r in rolls]
    branches: list[list[np.ndarray]] = [[] for _ in range(n)]

    def add(k: int, q: np.ndarray | None) -> None:
        if q is not None and len(branches[k]) < MAX_BRANCHES and _distinct(q, branches[k]):
            branches[k].append(q)

    for k in range(n):
        add(k, _ik(R_of[k], start_m, q_current))
    if not any(branches):
        # Nothing continues from the current configuration: cold starts at a few rolls.
        for k in range(0, n, max(1, n // 6)):
            add(k, _ik(R_of[k], start_m, np.zeros(N_JOINTS), restarts=6, seed=k))
    if n > 1:
        for order, step in ((range(1, n), -1), (range(n - 2, -1, -1), 1)):
            for k in order:
                for q_seed in list(branches[(k + step) % n]):
                    if len(branches[k]) >= MAX_BRANCHES:
                        break
                    if _distinct(q_seed, branches[k], 0.5):  # not already the same branch here
                        add(k, _ik(R_of[k], start_m, q_seed))
    candidates = []
    line_pts = _points(start_m, end_m, SCAN_STEP_M)
    for k in range(n):
        if not branches[k]:
            candidates.append(
                _RollCandidate(
                    rolls[k],
                    R_of[k],
                    np.full(N_JOINTS, np.nan),
                    -np.inf,
                    0.0,
                    _MarchError("cut start", 0.0, "no IK solution"),
                )
            )
        for q0 in branches[k]:
            cand, stats = _RollCandidate(rolls[k], R_of[k], q0), {}
            try:
                _march(R_of[k], line_pts, q0, "cut line", stats)
            except _MarchError as exc:
                cand.failure = exc
            cand.margin_rad, cand.sigma = stats.get("margin", -np.inf), stats.get("sigma", 0.0)
            candidates.append(cand)
    return candidates


@dataclass
class _Verified:
    q_standoff_start: np.ndarray
    q_cut_start: np.ndarray
    q_cut_end: np.ndarray
    q_standoff_end: np.ndarray
    margin_rad: float
    sigma: float
    checked_paths: dict[str, list[np.ndarray]]


def _verify(cand: _RollCandidate, start_m, end_m, normal, standoff_m, plunge_up: list[np.ndarray]) -> _Verified:
    """Fine march of the line, retract and abort-retract tops after the (reversed) plunge; raises _MarchError.

    ``checked_paths`` holds the sampled paths still to be clearance-checked (the plunge is checked earlier).
    """
    R, stats = cand.world_R_tool, {}
    _march(R, [start_m], cand.q_cut_start, "cut start", stats)
    top_end = end_m + standoff_m * normal
    line_pts = _points(start_m, end_m, VERIFY_STEP_M)
    line = _march(R, line_pts, cand.q_cut_start, "cut line", stats)
    retract = _march(R, _points(end_m, top_end, VERIFY_STEP_M), line[-1], "retract", stats)
    # Abort anywhere on the line rises to the stand-off height: check those tops too.
    every = max(1, round(ABORT_CHECK_STEP_M / VERIFY_STEP_M))
    abort_tops = []
    for k in range(0, len(line), every):
        abort_tops += _march(R, [line_pts[k] + standoff_m * normal], line[k], "abort retract", stats)
    return _Verified(
        q_standoff_start=plunge_up[-1],
        q_cut_start=line[0],
        q_cut_end=line[-1],
        q_standoff_end=retract[-1],
        margin_rad=min(stats["margin"], min(_limit_margin(q) for q in plunge_up)),
        sigma=min(stats["sigma"], min(_sigma_min(q) for q in plunge_up)),
        checked_paths={"cut line": line, "retract": retract, "abort retract": abort_tops},
    )


def _rise(world_R_tool, p0_m, q0, normal, rise_m: float) -> list[np.ndarray]:
    """IK continuation from ``q0`` (blade at ``p0_m``) along ``+normal``, in ``NORMAL_STEP_M`` steps up to
    ``rise_m``, as far as the margins allow: ``[q0, q1, ...]`` (``qk`` has the blade ``k`` steps up)."""
    qs, q = [np.asarray(q0, float)], np.asarray(q0, float)
    for k in range(1, int(np.floor(rise_m / NORMAL_STEP_M + 1e-9)) + 1):
        q = _ik(world_R_tool, p0_m + k * NORMAL_STEP_M * normal, q)
        if q is None or _limit_margin(q) < LIMIT_MARGIN_RAD or _sigma_min(q) < MIN_SIGMA:
            break
        qs.append(q)
    return qs


def _normal_move_s(length_m: float, speed_mps: float) -> float:
    """Planned duration (s) of a ``LineMotion`` of ``length_m`` (0 for none)."""
    if length_m <= 0.0:
        return 0.0
    t = length_m / speed_mps
    return t + min(1.0, t)


def _departure(q_from: np.ndarray, blanket: Blanket, top_m: float) -> list[np.ndarray] | None:
    """The departure path (joint configurations, ``NORMAL_STEP_M`` apart along ``+normal``) from ``q_from``
    towards ``top_m`` above the mid-plane, when the arm starts with the blade pointing into the blanket
    close above it; None when no departure applies (or it would be shorter than ``MIN_NORMAL_MOVE_M``)."""
    T = forward_kinematics_and_jacobian(q_from)[0]
    normal = np.asarray(blanket.normal, float)
    if float(-T[:3, 0] @ -normal) < np.cos(DEPART_MAX_TILT_RAD):
        return None
    u, v, h = blanket.to_plane(T[:3, 3])
    over = abs(u) <= blanket.size[0] / 2 + DEPART_ZONE_M and abs(v) <= blanket.size[1] / 2 + DEPART_ZONE_M
    if not over or not (-blanket.thickness <= h <= top_m - MIN_NORMAL_MOVE_M):
        return None
    qs = _rise(T[:3, :3], T[:3, 3], q_from, normal, top_m - h)
    return qs if (len(qs) - 1) * NORMAL_STEP_M >= MIN_NORMAL_MOVE_M - 1e-9 else None


def _approach_routes(q_from: np.ndarray, q_standoff: np.ndarray) -> list[tuple[str, list[np.ndarray]]]:
    """Candidate joint waypoint lists from ``q_from`` to ``q_standoff``, in order of preference.

    ``direct`` is one joint-space straight segment. When it sweeps the blade or a link too close to
    the client (typically the blade swinging in across the hull), the alternatives turn joint 1
    (the base) to its final angle first, then move the rest (and, failing that, the wrist last),
    optionally after going home (straight up) first.
    """
    home = np.zeros(N_JOINTS)

    def joint1_first(q_a):
        return np.r_[q_standoff[0], q_a[1:]]

    def wrist_last(q_a):
        return np.r_[q_standoff[:4], q_a[4:]]

    routes = [
        ("direct", [q_from, q_standoff]),
        ("joint1_first", [q_from, joint1_first(q_from), q_standoff]),
        ("joint1_first_wrist_last", [q_from, joint1_first(q_from), wrist_last(joint1_first(q_from)), q_standoff]),
    ]
    if np.max(np.abs(q_from - home)) > 1e-6:
        routes += [
            ("via_home", [q_from, home, q_standoff]),
            ("via_home_joint1_first", [q_from, home, joint1_first(home), q_standoff]),
            (
                "via_home_joint1_first_wrist_last",
                [q_from, home, joint1_first(home), wrist_last(joint1_first(home)), q_standoff],
            ),
        ]
    return routes


def _first_clear_route(checker: ClearanceChecker, routes) -> tuple[str, list[np.ndarray]] | str:
    """The first route whose every segment is clear; else a description of the direct route's clash."""
    first_problem = None
    for name, waypoints in routes:
        problem = None
        for k in range(len(waypoints) - 1):
            hit = checker.first_clash_on_segment(waypoints[k], waypoints[k + 1])
            if hit is not None:
                problem = f"approach ({name}) segment {k + 1} at {hit[0]:.0%}: {hit[1][0]}"
                break
        if problem is None:
            return name, waypoints
        first_problem = first_problem or problem
    return first_problem or "no approach route"


def _check_on_blanket(blanket: Blanket, p_m: np.ndarray, which: str) -> None:
    u, v, n = blanket.to_plane(p_m)
    if not blanket.contains(p_m):
        raise CutInfeasible(
            f"{which}_off_blanket",
            f"{which} point {np.round(p_m, 4).tolist()} is off the blanket: its blanket coordinates are "
            f"u={fmt(u)} m, v={fmt(v)} m, n={fmt(n)} m; valid is |u| <= {blanket.size[0] / 2:.3f} m, "
            f"|v| <= {blanket.size[1] / 2:.3f} m, |n| <= {blanket.thickness:.4f} m "
            f"(center {np.round(blanket.center, 4).tolist()}, normal {np.round(blanket.normal, 4).tolist()})",
        )


def _as_point(p, which: str) -> np.ndarray:
    try:
        arr = np.asarray(p, dtype=float)
    except (TypeError, ValueError) as exc:
        raise CutInfeasible("invalid_input", f"{which} must be 3 numbers (m), got {p!r}") from exc
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise CutInfeasible("invalid_input", f"{which} must be 3 finite numbers (m), got {p!r}")
    return arr


def plan_cut(
    start,
    end,
    speed_mps: float = MAX_SPEED_MPS,
    scene: SceneModel | None = None,
    q_current=None,
    *,
    standoff_m: float = STANDOFF_M,
    plunge_speed_mps: float = PLUNGE_SPEED_MPS,
    retract_speed_mps: float = RETRACT_SPEED_MPS,
    n_rolls: int = N_ROLLS,
    blade_aligned: bool = False,
    velocity_limit_radps=DEFAULT_VELOCITY_LIMIT_RADPS,
    accel_limit_radps2=DEFAULT_ACCEL_LIMIT_RADPS2,
) -> CutPlan:
    """Validate and plan a straight cut from ``start`` to ``end`` (world, m) at ``speed_mps``.

    Args:
        start, end: line end points (world, m), each on the blanket per the contract.
        speed_mps: blade-tip speed along the line, in [MIN_SPEED_MPS, MAX_SPEED_MPS].
        scene: the scene (default: a freshly loaded ``SceneModel``).
        q_current: joint configuration (rad) the approach starts from (default: home).
        standoff_m: stand-off height above the mid-plane (m).
        plunge_speed_mps, retract_speed_mps: tip speeds along the normal (m/s).
        n_rolls: blade rolls about the normal to try (evenly spaced over 2 pi).
        blade_aligned: only the two rolls that put the rotary disc's plane along the line.
        velocity_limit_radps, accel_limit_radps2: joint limits used to time the approach.

    Returns:
        The ``CutPlan``.

    Raises:
        CutInfeasible: with ``check`` naming the first failed check.
    """
    t0 = time.perf_counter()
    scene = scene if scene is not None else SceneModel()
    blanket = scene.blanket
    requested_start, requested_end = _as_point(start, "start"), _as_point(end, "end")
    _check_on_blanket(blanket, requested_start, "start")
    _check_on_blanket(blanket, requested_end, "end")
    normal = np.asarray(blanket.normal, dtype=float)

    def to_depth(p):
        return p - ((p - blanket.center) @ normal - CUT_DEPTH_N_M) * normal

    start_m, end_m = to_depth(requested_start), to_depth(requested_end)
    length_m = float(np.linalg.norm(end_m - start_m))
    if length_m < MIN_LENGTH_M:
        raise CutInfeasible(
            "too_short", f"the line is {length_m:.4f} m long in the blanket plane; at least {MIN_LENGTH_M} m is needed"
        )
    try:
        speed_mps = float(speed_mps)
    except (TypeError, ValueError) as exc:
        raise CutInfeasible(
            "speed", f"speed must be a number in [{MIN_SPEED_MPS}, {MAX_SPEED_MPS}] m/s, got {speed_mps!r}"
        ) from exc
    if not (np.isfinite(speed_mps) and MIN_SPEED_MPS <= speed_mps <= MAX_SPEED_MPS):
        raise CutInfeasible(
            "speed",
            f"speed {speed_mps:.4g} m/s is outside [{MIN_SPEED_MPS}, {MAX_SPEED_MPS}] m/s (at most the ERA's "
            "maximum tip speed; at least what finishes the longest cut in 4 minutes)",
        )
    q_from = scene.home_qpos.copy() if q_current is None else np.asarray(q_current, dtype=float).copy()
    if q_from.shape != (N_JOINTS,) or not np.all(np.isfinite(q_from)):
        raise CutInfeasible("invalid_input", f"q_current must be {N_JOINTS} finite joint angles (rad)")

    if blade_aligned:
        side = np.cross(normal, (end_m - start_m) / length_m)  # the disc axis y_n must be along this
        base = float(np.arctan2(side @ blanket.v, side @ blanket.u))
        rolls = np.array([base, base + np.pi])
    else:
        rolls = np.arange(n_rolls) * (2.0 * np.pi / n_rolls)
    candidates = _scan_rolls(blanket, start_m, end_m, rolls, q_from)
    feasible = sorted((c for c in candidates if c.failure is None), key=lambda c: -c.margin_rad)
    if not feasible:
        best = max(candidates, key=lambda c: (c.failure.fraction if c.failure else 0.0, c.margin_rad))
        raise CutInfeasible(
            "unreachable",
            f"no blade roll about the normal (of {len(rolls)} tried) keeps the whole line within the joint "
            f"limits with {LIMIT_MARGIN_RAD} rad margin and away from singularities; the best, roll "
            f"{np.degrees(best.roll_rad):.0f} deg, fails in the {best.failure}. Shorter lines closer to the "
            f"blanket centre are more likely feasible",
        )

    checker = ClearanceChecker(scene)
    # The departure does not depend on the roll: plan and check it once.
    depart = _departure(q_from, blanket, PRE_STANDOFF_M)
    if depart is not None:
        checker.required_clearance(CUTTER_CLEARANCE_M)
        if checker.first_clash_on_path(depart) is not None:
            depart = None  # swing from where the arm is instead
    route_starts = ([("depart", depart)] if depart is not None else []) + [("", [q_from])]
    problems = []

    def prepare(cand):
        """(plunge path, descent path or None) of a roll; None (problem noted) when its plunge fails."""
        label, R = f"roll {np.degrees(cand.roll_rad):.0f} deg", cand.world_R_tool
        try:
            # Plunge first (short), so the approach is checked before the long fine march.
            plunge_up = _march(
                R, _points(start_m, start_m + standoff_m * normal, VERIFY_STEP_M), cand.q_cut_start, "plunge", {}
            )
        except _MarchError as exc:
            problems.append(("unreachable", f"{label}: {exc}"))
            return None
        checker.required_clearance(CUTTER_CLEARANCE_M)  # at the cut the blade works 3 mm off the hull
        hit = checker.first_clash_on_path(plunge_up)
        if hit is not None:
            problems.append(("collision", f"{label}: plunge at sample {hit[0]}: {hit[1][0]}"))
            return None
        # Out along the normal from the stand-off to the pre-stand-off, as far as the limits allow.
        descent = _rise(R, start_m + standoff_m * normal, plunge_up[-1], normal, PRE_STANDOFF_M - standoff_m)
        usable = (len(descent) - 1) * NORMAL_STEP_M >= MIN_NORMAL_MOVE_M - 1e-9
        return plunge_up, (descent if usable and checker.first_clash_on_path(descent) is None else None)

    def attempts():
        """(roll, plunge path, approach target path) to try, in order. Rolls whose stand-off leaves room
        for a descent along the normal come first; the others (a joint already near its limit at the
        stand-off), and the rolls whose pre-stand-off no route reaches, then go straight to the stand-off."""
        deferred = []
        for cand in feasible:
            prep = prepare(cand)
            if prep is None:
                continue
            plunge_up, descent = prep
            if descent is not None:
                yield cand, plunge_up, descent
            deferred.append((cand, plunge_up))
        for cand, plunge_up in deferred:
            yield cand, plunge_up, plunge_up[-1:]

    unusable: set[int] = set()  # rolls whose line, retract or abort-retract failed the checks
    for cand, plunge_up, target in attempts():
        if id(cand) in unusable:
            continue
        label = f"roll {np.degrees(cand.roll_rad):.0f} deg"
        checker.required_clearance(LINK_CLEARANCE_M)  # free move: the blade keeps off the hull too
        chosen, route_problem = None, None
        for start_name, start_path in route_starts:
            route = _first_clear_route(checker, _approach_routes(start_path[-1], target[-1]))
            if isinstance(route, str):
                route_problem = route_problem or route
                continue
            chosen = (start_path if start_name == "depart" else None, route, target)
            break
        if chosen is None:
            problems.append(("collision", f"{label}: {route_problem}"))
            continue
        try:
            verified = _verify(cand, start_m, end_m, normal, standoff_m, plunge_up)
        except _MarchError as exc:
            problems.append(("unreachable", f"{label}: {exc}"))
            unusable.add(id(cand))
            continue
        clash = None
        checker.required_clearance(CUTTER_CLEARANCE_M)
        for where, qs in verified.checked_paths.items():
            hit = checker.first_clash_on_path(qs)
            if hit is not None:
                clash = f"{where} at sample {hit[0]}: {hit[1][0]}"
                break
        if clash is not None:
            problems.append(("collision", f"{label}: {clash}"))
            unusable.add(id(cand))
            continue
        depart_path, (route_name, waypoints), descent = chosen
        depart_m = (len(depart_path) - 1) * NORMAL_STEP_M if depart_path is not None else 0.0
        descend_m = (len(descent) - 1) * NORMAL_STEP_M
        extra = (depart_path or []) + descent
        line_s = length_m / speed_mps
        plunge_s, retract_s = standoff_m / plunge_speed_mps, standoff_m / retract_speed_mps
        durations = {
            "depart": _normal_move_s(depart_m, NORMAL_MOVE_SPEED_MPS),
            "approach": joint_path_duration_s(waypoints, velocity_limit_radps, accel_limit_radps2),
            "descend": _normal_move_s(descend_m, NORMAL_MOVE_SPEED_MPS),
            "plunge": plunge_s + min(1.0, plunge_s),
            "cutting": line_s + min(1.0, line_s),
            "retract": retract_s + min(1.0, retract_s),
        }
        return CutPlan(
            start_m=start_m,
            end_m=end_m,
            requested_start_m=requested_start,
            requested_end_m=requested_end,
            speed_mps=speed_mps,
            normal=normal.copy(),
            world_R_tool=cand.world_R_tool,
            roll_rad=float(cand.roll_rad),
            standoff_m=float(standoff_m),
            plunge_speed_mps=float(plunge_speed_mps),
            retract_speed_mps=float(retract_speed_mps),
            q_standoff_start=verified.q_standoff_start,
            q_cut_start=verified.q_cut_start,
            q_cut_end=verified.q_cut_end,
            q_standoff_end=verified.q_standoff_end,
            q_from=q_from.copy(),
            depart_m=float(depart_m),
            pre_standoff_m=float(standoff_m + descend_m),
            q_pre_standoff=np.asarray(descent[-1], float).copy(),
            approach_waypoints=tuple(np.asarray(w, float).copy() for w in waypoints),
            approach_route=route_name,
            min_limit_margin_rad=min(verified.margin_rad, *(_limit_margin(q) for q in extra)),
            min_sigma=min(verified.sigma, *(_sigma_min(q) for q in extra)),
            durations_s=durations,
            planning_time_s=time.perf_counter() - t0,
            blanket=blanket,
        )
    kinds = {k for k, _ in problems}
    check = "collision" if "collision" in kinds else "unreachable"
    detail = "; ".join(msg for _, msg in problems[:3])
    if len(problems) > 3:
        detail += f" (and {len(problems) - 3} more)"
    raise CutInfeasible(check, f"none of the {len(feasible)} kinematically feasible blade rolls is usable: {detail}")


# -- execution --------------------------------------------------------------------------------
class CutQuality:
    """Accumulates the cut's quality from blade-tip samples (world, m).

    * coverage: every tick the tip is inside the blanket material and within ``CUT_LATERAL_TOL_M``
      of the line, its projection onto the line (clipped to [0, length]) extends the current run;
      runs end when the tip leaves; ``cut_length_m`` is the length of the union of the runs.
    * deviation (lateral, in the blanket plane, from the line) and depth error (n-coordinate minus
      the cut depth): over the samples flagged ``cutting``.
    """

    def __init__(self, start_m: np.ndarray, end_m: np.ndarray, blanket: Blanket):
        self.start_m, self.blanket = np.asarray(start_m, float), blanket
        delta = np.asarray(end_m, float) - self.start_m
        self.length_m = float(np.linalg.norm(delta))
        self.direction = delta / self.length_m
        self.normal = np.asarray(blanket.normal, float)
        self._half_extent = np.array([blanket.size[0] / 2, blanket.size[1] / 2, blanket.thickness / 2])
        self._plane_R_world = np.array([blanket.u, blanket.v, blanket.normal], dtype=float)
        self._runs: list[tuple[float, float]] = []
        self._run: list[float] | None = None
        self.n_samples = 0
        self._dev_sq_sum = 0.0
        self.deviation_max_m = 0.0
        self._depth_sq_sum = 0.0
        self.depth_error_max_m = 0.0

    def add(self, p_tip_world, cutting: bool) -> None:
        p = np.asarray(p_tip_world, dtype=float)
        d = p - self.start_m
        s = float(d @ self.direction)
        depth = float(d @ self.normal) - CUT_DEPTH_N_M
        lateral_vec = d - s * self.direction - (depth + CUT_DEPTH_N_M) * self.normal
        lateral = float(np.sqrt(lateral_vec @ lateral_vec))
        if cutting:
            self.n_samples += 1
            self._dev_sq_sum += lateral * lateral
            self.deviation_max_m = max(self.deviation_max_m, lateral)
            self._depth_sq_sum += depth * depth
            self.depth_error_max_m = max(self.depth_error_max_m, abs(depth))
        uvn = self._plane_R_world @ (p - self.blanket.center)
        in_material = bool(np.all(np.abs(uvn) <= self._half_extent)) and lateral <= CUT_LATERAL_TOL_M
        if in_material:
            s = min(max(s, 0.0), self.length_m)
            if self._run is None:
                self._run = [s, s]
            else:
                self._run[0], self._run[1] = min(self._run[0], s), max(self._run[1], s)
        elif self._run is not None:
            self._runs.append((self._run[0], self._run[1]))
            self._run = None

    @property
    def cut_length_m(self) -> float:
        """Length (m) of the line cut so far (union of the in-material runs)."""
        runs = sorted(self._runs + ([tuple(self._run)] if self._run is not None else []))
        total, reach = 0.0, -np.inf
        for a, b in runs:
            if b > reach:
                total += b - max(a, reach)
                reach = b
        return total

    @property
    def completion(self) -> float:
        return self.cut_length_m / self.length_m

    @property
    def deviation_rms_m(self) -> float:
        return float(np.sqrt(self._dev_sq_sum / self.n_samples)) if self.n_samples else 0.0

    @property
    def depth_error_rms_m(self) -> float:
        return float(np.sqrt(self._depth_sq_sum / self.n_samples)) if self.n_samples else 0.0


class CutTask:
    """Executes a ``CutPlan``: a ``Motion`` for ``ArmSimulation.start_motion``.

    Quality: with ``sim`` given, every ``step`` reads the blade tip (``tool_tip`` site, world) from
    ``sim.data`` (the pose MuJoCo computed in the previous tick, one tick stale). Without ``sim``,
    call ``observe(p_tip_world)`` once per tick yourself.

    ``progress`` (0..1) is the planned time of the phases passed plus the time spent in the current
    one (capped at its plan), over the plan's total; 1 when done.

    Args:
        plan: the plan (from ``plan_cut``).
        sim: the simulation (``ArmSimulation``) this task drives; gives the tip, the start setpoint and
            the joint velocity/acceleration limits of the approach.
        settle_tol_m: the plunge and the cut end when the tip is within this distance (m) of their
            end point (or ``settle_timeout_s`` after their setpoint got there).
        start_tolerance_rad: fail at once if the setpoint moved more than this since planning.
    """

    def __init__(
        self,
        plan: CutPlan,
        sim=None,
        *,
        velocity_limit_radps=None,
        accel_limit_radps2=None,
        settle_tol_m: float = 0.5e-3,
        settle_timeout_s: float = 3.0,
        start_tolerance_rad: float = 0.02,
    ):
        self.plan = plan
        self.sim = sim
        default_v = sim.shaper.velocity_limit_radps if sim is not None else DEFAULT_VELOCITY_LIMIT_RADPS
        default_a = sim.shaper.accel_limit_radps2 if sim is not None else DEFAULT_ACCEL_LIMIT_RADPS2
        self.velocity_limit_radps = np.asarray(velocity_limit_radps if velocity_limit_radps is not None else default_v)
        self.accel_limit_radps2 = np.asarray(accel_limit_radps2 if accel_limit_radps2 is not None else default_a)
        self.settle_tol_m = settle_tol_m
        self.settle_timeout_s = settle_timeout_s
        self.start_tolerance_rad = start_tolerance_rad
        self.quality = CutQuality(plan.start_m, plan.end_m, plan.blanket)
        self.state = "approach"
        if plan.depart_m > 0:
            self.phase, self.message = "depart", "departing from the blanket along the normal"
        else:
            self.phase, self.message = "approach", "approaching the pre-stand-off above the start"
        self._started = False
        self.elapsed_s = 0.0
        self.phase_durations_s: dict[str, float] = {}
        self._phase_start_s = 0.0
        self._settle_since_s: float | None = None
        self._motion = None
        self._q_hold = np.asarray(plan.q_from, float).copy()
        self._qdot_last = np.zeros(N_JOINTS)
        self._tip_m: np.ndarray | None = None
        self._aborting = False
        self._progress_frozen: float | None = None
        self._tip_site = sim.scene.tool_site if sim is not None else None

    # -- Motion protocol ------------------------------------------------------------------
    def step(self, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """One tick: observe the tip (with ``sim``), advance the phase; return (q, qdot) setpoints."""
        if self.sim is not None:
            self.observe(self.sim.data.site_xpos[self._tip_site])
        if not self._started and not self.finished:
            self._begin_approach()
        if self.finished or self._motion is None:
            return self._q_hold.copy(), np.zeros(N_JOINTS)
        self.elapsed_s += dt_s
        q, qdot = self._motion.step(dt_s)
        self._q_hold, self._qdot_last = q, qdot
        self._advance_phase()
        if self.finished:
            return self._q_hold.copy(), np.zeros(N_JOINTS)
        return q, qdot

    def observe(self, p_tip_world) -> None:
        """Record the actual blade tip (world, m) for the quality figures."""
        self._tip_m = np.array(p_tip_world, dtype=float)
        self.quality.add(self._tip_m, cutting=self.phase == "cutting")

    # -- commands -------------------------------------------------------------------------
    def abort(self) -> bool:
        """Stop and retract to the stand-off height, then hold (state ``aborted``).

        Returns:
            False when the task had already finished (nothing to abort).
        """
        if self.finished or self._aborting:
            return False
        self._aborting = True
        self._progress_frozen = self.progress
        if not self._started or self._motion is None:
            self._enter("aborted", "aborted", "aborted before the approach began")
            self._motion = None
        elif self.phase == "approach" and isinstance(self._motion, JointPathMotion):
            self._motion.stop()
            self._enter("abort_stop", "approach", "aborting: braking on the approach path")
        elif self.phase in ("depart", "descend"):
            self._start_brake()
        elif self.phase == "retract":
            self.message = "aborting: retracting to the stand-off"
        else:
            self._start_abort_retract()
        return True

    def fail(self, reason: str) -> None:
        """Hold the current setpoint at once (state ``failed``, ``message`` = ``reason``)."""
        self._end_now("failed", reason)

    def cancel(self, reason: str) -> None:
        """End at once because another command took the arm over (state ``aborted``); no retract."""
        if not self.finished:
            self._end_now("aborted", reason)

    def _end_now(self, state: str, reason: str) -> None:
        if self._progress_frozen is None:
            self._progress_frozen = self.progress
        self._enter(state, state, reason)
        self._motion = None

    # -- status ---------------------------------------------------------------------------
    @property
    def finished(self) -> bool:
        return self.state in ("done", "aborted", "failed")

    @property
    def progress(self) -> float:
        if self.state == "done":
            return 1.0
        if self._progress_frozen is not None:
            return self._progress_frozen
        planned = self.plan.durations_s
        total = sum(planned.values())
        passed = 0.0
        for name in PHASES:
            if name == self.phase:
                passed += min(self.elapsed_s - self._phase_start_s, planned[name])
                break
            passed += planned[name]
        return float(min(1.0, passed / total)) if total > 0 else 0.0

    def telemetry(self) -> dict:
        """The ``P/tm/task`` payload without ``seq``/``stamp`` (m, s)."""
        q = self.quality
        return {
            "task": "cut",
            "state": self.state,
            "progress": self.progress,
            "cut_length_m": q.cut_length_m,
            "deviation_rms_m": q.deviation_rms_m,
            "deviation_max_m": q.deviation_max_m,
            "message": self.message,
            "phase": self.phase,
            "completion": q.completion,
            "line_length_m": q.length_m,
            "depth_error_max_m": q.depth_error_max_m,
            "duration_s": self.elapsed_s,
            "planned_duration_s": self.plan.duration_s,
        }

    def result(self) -> dict:
        """Summary for the ``cut_done`` / ``cut_aborted`` / ``cut_failed`` event (m, s)."""
        q = self.quality
        durations = dict(self.phase_durations_s)
        if not self.finished and self.phase in PHASES:
            durations[self.phase] = self.elapsed_s - self._phase_start_s
        cutting_s = durations.get("cutting", 0.0)
        planned_cutting_s = self.plan.durations_s["cutting"]
        return {
            "task": "cut",
            "state": self.state,
            "message": self.message,
            "start": self.plan.start_m.tolist(),
            "end": self.plan.end_m.tolist(),
            "speed": self.plan.speed_mps,
            "line_length_m": q.length_m,
            "cut_length_m": q.cut_length_m,
            "completion": q.completion,
            "deviation_rms_m": q.deviation_rms_m,
            "deviation_max_m": q.deviation_max_m,
            "depth_error_rms_m": q.depth_error_rms_m,
            "depth_error_max_m": q.depth_error_max_m,
            "duration_s": self.elapsed_s,
            "planned_duration_s": self.plan.duration_s,
            "phase_durations_s": durations,
            "planned_phase_durations_s": dict(self.plan.durations_s),
            "cutting_duration_s": cutting_s,
            "planned_cutting_duration_s": planned_cutting_s,
            "cutting_duration_ratio": cutting_s / planned_cutting_s if planned_cutting_s > 0 else None,
        }

    # -- internals ------------------------------------------------------------------------
    def _enter(self, phase: str, state: str, message: str) -> None:
        if self.phase in PHASES:
            self.phase_durations_s[self.phase] = self.elapsed_s - self._phase_start_s
        self.phase, self.state, self.message = phase, state, message
        self._phase_start_s = self.elapsed_s
        self._settle_since_s = None

    def _begin_approach(self) -> None:
        self._started = True
        plan = self.plan
        q_now = np.asarray(plan.q_from, float).copy()
        if self.sim is not None:
            q_now = np.asarray(self.sim.q_target, float).copy()
            moved = float(np.max(np.abs(q_now - plan.q_from)))
            if moved > self.start_tolerance_rad:
                self._q_hold = q_now
                self.fail(f"the arm's setpoint moved {moved:.3f} rad since the cut was planned; plan again")
                return
        self._q_hold = q_now
        if plan.depart_m > 0:
            base_T_tool = forward_kinematics_and_jacobian(q_now)[0]
            p0 = base_T_tool[:3, 3]
            self._motion = LineMotion(
                p0, p0 + plan.depart_m * plan.normal, NORMAL_MOVE_SPEED_MPS, base_T_tool[:3, :3], q_now
            )
        else:
            self._begin_joint_path()

    def _begin_joint_path(self) -> None:
        waypoints = [np.asarray(w, float) for w in self.plan.approach_waypoints]
        waypoints[0] = self._q_hold.copy()  # where the setpoint is (within the start tolerance of the plan)
        self._motion = JointPathMotion(waypoints, self.velocity_limit_radps, self.accel_limit_radps2)

    def _line(self, a_m, b_m, speed_mps) -> LineMotion:
        return LineMotion(a_m, b_m, speed_mps, self.plan.world_R_tool, self._q_hold)

    def _settled_at(self, target_m: np.ndarray) -> bool:
        """True once the tip is within tolerance of ``target_m`` (or the settle timeout passed)."""
        if self._settle_since_s is None:
            self._settle_since_s = self.elapsed_s
        if self._tip_m is None or np.linalg.norm(self._tip_m - target_m) <= self.settle_tol_m:
            return True
        return self.elapsed_s - self._settle_since_s >= self.settle_timeout_s

    def _advance_phase(self) -> None:
        plan, motion = self.plan, self._motion
        if not motion.done:
            return
        if self.phase == "depart":
            self._enter("approach", "approach", "approaching the pre-stand-off above the start")
            self._begin_joint_path()
        elif self.phase == "approach" and plan.pre_standoff_m > plan.standoff_m + 1e-9:
            self._enter("descend", "approach", "descending along the normal to the stand-off")
            self._motion = self._line(plan.pre_standoff_start_m, plan.standoff_start_m, NORMAL_MOVE_SPEED_MPS)
        elif self.phase in ("approach", "descend"):
            self._enter("plunge", "approach", "plunging to the cut depth")
            self._motion = self._line(plan.standoff_start_m, plan.start_m, plan.plunge_speed_mps)
        elif self.phase == "plunge" and self._settled_at(plan.start_m):
            self._enter("cutting", "cutting", f"cutting {plan.length_m:.3f} m at {plan.speed_mps:.3f} m/s")
            self._motion = self._line(plan.start_m, plan.end_m, plan.speed_mps)
        elif self.phase == "cutting" and self._settled_at(plan.end_m):
            self._enter("retract", "retract", "retracting to the stand-off above the end")
            self._motion = self._line(plan.end_m, plan.standoff_end_m, plan.retract_speed_mps)
        elif self.phase == "retract":
            if self._aborting:
                self._finish_abort()
            else:
                q = self.quality
                self._enter(
                    "done",
                    "done",
                    f"done: {q.completion:.1%} of {q.length_m:.3f} m cut, deviation "
                    f"max {q.deviation_max_m * 1000:.2f} mm",
                )
                self._motion = None
        elif self.phase in ("abort_stop", "abort_retract"):
            self._finish_abort()

    def _start_brake(self) -> None:
        """Abort a Cartesian approach move (depart, descend): brake the tip to rest on its line."""
        q = self._q_hold
        base_T_tool, jac = forward_kinematics_and_jacobian(q)
        self._enter("abort_stop", "approach", "aborting: braking on the approach path")
        self._motion = BrakeMotion(base_T_tool[:3, 3], jac[:3] @ self._qdot_last, self._motion.base_R_tool, q)

    def _start_abort_retract(self) -> None:
        q = self._q_hold
        base_T_tool, jac = forward_kinematics_and_jacobian(q)
        p0 = base_T_tool[:3, 3]
        v0 = jac[:3] @ self._qdot_last
        height = float((p0 - self.plan.blanket.center) @ self.plan.normal)
        rise = max(self.plan.standoff_m - height, 1e-6)
        self._enter("abort_retract", "retract", "aborting: retracting along the normal to the stand-off")
        self._motion = RetractMotion(
            p0, v0, self.plan.normal, rise, self.plan.retract_speed_mps, self.plan.world_R_tool, q
        )

    def _finish_abort(self) -> None:
        q = self.quality
        self._enter("aborted", "aborted", f"aborted after cutting {q.cut_length_m:.3f} of {q.length_m:.3f} m; holding")
        self._motion = None
