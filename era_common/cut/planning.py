"""Route planning of a cut: the roll scan, the march along the line, its verification, the approach routes.

``plan_cut`` turns a request (checked by ``era_common.cut.request``) into a ``CutPlan``; the search is
described in ``sim_server.cut``. World frame (= the arm-base D-H frame 0), m, m/s, rad, s.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass, field

import numpy as np

from era_common.collision import CUTTER_CLEARANCE_M, LINK_CLEARANCE_M, ClearanceChecker
from era_common.cut.params import (
    ABORT_CHECK_STEP_M,
    BRANCH_TOL_RAD,
    COLD_IK_ITERS,
    COLD_IK_RESTARTS,
    COLD_START_ROLLS,
    DEPART_MAX_TILT_RAD,
    DEPART_ZONE_M,
    LIMIT_MARGIN_RAD,
    MAX_BRANCHES,
    MAX_SPEED_MPS,
    MIN_NORMAL_MOVE_M,
    MIN_SIGMA,
    N_ROLLS,
    NEW_BRANCH_SEED_RAD,
    NORMAL_MOVE_SPEED_MPS,
    NORMAL_STEP_M,
    PLUNGE_SPEED_MPS,
    PRE_STANDOFF_M,
    RETRACT_SPEED_MPS,
    SCAN_STEP_M,
    STANDOFF_M,
    VERIFY_STEP_M,
    WARM_IK_ITERS,
    Phase,
)
from era_common.cut.request import CutInfeasible, check_request
from era_common.kinematics import (
    DEFAULT_ACCEL_LIMIT_RADPS2,
    DEFAULT_VELOCITY_LIMIT_RADPS,
    JOINT_LOWER_RAD,
    JOINT_UPPER_RAD,
    N_JOINTS,
    UnreachableError,
    forward_kinematics_and_jacobian,
    inverse_kinematics,
)
from era_common.model import Blanket, SceneModel
from era_common.trajectory import joint_path_duration_s, line_timing


@dataclass(frozen=True)
class CutPlan:
    """A checked cut, everything in the world frame (m, rad, s).

    ``start_m``/``end_m`` are the cut line at the cut depth (the requested points projected onto
    the blanket mid-plane); the stand-offs are ``standoff_m`` above them along the normal, the
    pre-stand-off ``pre_standoff_m`` (``>= standoff_m``; equal when there is no descent) above the
    start. ``q_from`` is the configuration planned from; the departure rises ``depart_m`` (0: none)
    along the normal from there. ``approach_waypoints`` starts where the joint-space approach starts
    (``q_from``, or the top of the departure) and ends at ``q_pre_standoff``. ``durations_s`` holds
    the planned time of each phase (``PLANNED_PHASES``; 0 for a phase that is skipped).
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
    durations_s: dict[Phase, float]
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

    def keyframes(self) -> list[tuple[float, Phase, np.ndarray]]:
        """The plan's joint configurations in order, each with the planned time (s from the start)
        at which the arm reaches it and the phase that ends there; for a preview on the ground.

        Between two keyframes the onboard motion is a straight tool line (depart, descend, plunge,
        cut, retract) or a joint-space path (the approach waypoints, timed here in proportion to
        their joint distance): joint interpolation between them shows the route, not the exact path.
        """
        frames = [(0.0, Phase.DEPART, self.q_from)]
        t = self.durations_s.get(Phase.DEPART, 0.0)
        waypoints = list(self.approach_waypoints)
        frames.append((t, Phase.DEPART, waypoints[0]))
        steps = [float(np.abs(b - a).max()) for a, b in itertools.pairwise(waypoints)]
        approach = self.durations_s.get(Phase.APPROACH, 0.0)
        for q, step in zip(waypoints[1:], steps, strict=True):
            t += approach * step / max(sum(steps), 1e-12)
            frames.append((t, Phase.APPROACH, q))
        for phase, q in (
            (Phase.DESCEND, self.q_standoff_start),
            (Phase.PLUNGE, self.q_cut_start),
            (Phase.CUTTING, self.q_cut_end),
            (Phase.RETRACT, self.q_standoff_end),
        ):
            t += self.durations_s.get(phase, 0.0)
            frames.append((t, phase, q))
        return [(time_s, phase, np.asarray(q, float).copy()) for time_s, phase, q in frames]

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
    iters = WARM_IK_ITERS if restarts == 0 else COLD_IK_ITERS
    try:
        return inverse_kinematics(_pose(world_R_tool, p_m), q0=q0, restarts=restarts, max_iters=iters, seed=seed)
    except UnreachableError:
        return None


def _distinct(q: np.ndarray, others: list[np.ndarray], tol_rad: float = BRANCH_TOL_RAD) -> bool:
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
        for k in range(0, n, max(1, n // COLD_START_ROLLS)):
            add(k, _ik(R_of[k], start_m, np.zeros(N_JOINTS), restarts=COLD_IK_RESTARTS, seed=k))
    if n > 1:
        for order, step in ((range(1, n), -1), (range(n - 2, -1, -1), 1)):
            for k in order:
                for q_seed in list(branches[(k + step) % n]):
                    if len(branches[k]) >= MAX_BRANCHES:
                        break
                    if _distinct(q_seed, branches[k], NEW_BRANCH_SEED_RAD):  # not already the same branch here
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


def approach_routes(q_from: np.ndarray, q_standoff: np.ndarray) -> list[tuple[str, list[np.ndarray]]]:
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


def first_clear_route(checker: ClearanceChecker, routes) -> tuple[str, list[np.ndarray]] | str:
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


def plan_cut(
    start,
    end,
    speed_mps: float = MAX_SPEED_MPS,
    scene: SceneModel | None = None,
    q_current=None,
    *,
    blade_aligned: bool = False,
    blanket: Blanket | None = None,
) -> CutPlan:
    """Validate and plan a straight cut from ``start`` to ``end`` (world, m) at ``speed_mps``.

    The stand-off, the plunge and retract speeds and the rolls tried are those of
    ``era_common.cut.params``; the approach is timed with the arm's default joint limits
    (``sim_server.arm.DEFAULT_VELOCITY_LIMIT_RADPS``, ``DEFAULT_ACCEL_LIMIT_RADPS2``).

    Args:
        start, end: line end points (world, m), each on the blanket per the contract.
        speed_mps: blade-tip speed along the line, in [MIN_SPEED_MPS, MAX_SPEED_MPS].
        scene: the scene (default: a freshly loaded ``SceneModel``).
        q_current: joint configuration (rad) the approach starts from (default: home).
        blade_aligned: only the two rolls that put the rotary disc's plane along the line
            (instead of ``N_ROLLS`` evenly spaced over 2 pi).
        blanket: the blanket where it is now (world frame; the sim: ``ArmSimulation.blanket_now``, a
            ground program: ``ClientBody.blanket_at_pose`` of the telemetered client pose); default the
            scene's, the client at rest. The line is projected onto its mid-plane, the blade set square to it.

    Returns:
        The ``CutPlan``.

    Raises:
        CutInfeasible: with ``check`` naming the first failed check.
    """
    t0 = time.perf_counter()
    scene = scene if scene is not None else SceneModel()
    blanket = scene.blanket if blanket is None else blanket
    request = check_request(blanket, start, end, speed_mps, scene.home_qpos if q_current is None else q_current)
    start_m, end_m, length_m = request.start_m, request.end_m, request.length_m
    speed_mps, q_from = request.speed_mps, request.q_from
    normal = np.asarray(blanket.normal, dtype=float)

    if blade_aligned:
        side = np.cross(normal, (end_m - start_m) / length_m)  # the disc axis y_n must be along this
        base = float(np.arctan2(side @ blanket.v, side @ blanket.u))
        rolls = np.array([base, base + np.pi])
    else:
        rolls = np.arange(N_ROLLS) * (2.0 * np.pi / N_ROLLS)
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
                R, _points(start_m, start_m + STANDOFF_M * normal, VERIFY_STEP_M), cand.q_cut_start, "plunge", {}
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
        descent = _rise(R, start_m + STANDOFF_M * normal, plunge_up[-1], normal, PRE_STANDOFF_M - STANDOFF_M)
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
            route = first_clear_route(checker, approach_routes(start_path[-1], target[-1]))
            if isinstance(route, str):
                route_problem = route_problem or route
                continue
            chosen = (start_path if start_name == "depart" else None, route, target)
            break
        if chosen is None:
            problems.append(("collision", f"{label}: {route_problem}"))
            continue
        try:
            verified = _verify(cand, start_m, end_m, normal, STANDOFF_M, plunge_up)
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
        durations = {
            Phase.DEPART: line_timing(depart_m, NORMAL_MOVE_SPEED_MPS).duration_s,
            Phase.APPROACH: joint_path_duration_s(waypoints, DEFAULT_VELOCITY_LIMIT_RADPS, DEFAULT_ACCEL_LIMIT_RADPS2),
            Phase.DESCEND: line_timing(descend_m, NORMAL_MOVE_SPEED_MPS).duration_s,
            Phase.PLUNGE: line_timing(STANDOFF_M, PLUNGE_SPEED_MPS).duration_s,
            Phase.CUTTING: line_timing(length_m, speed_mps).duration_s,
            Phase.RETRACT: line_timing(STANDOFF_M, RETRACT_SPEED_MPS).duration_s,
        }
        return CutPlan(
            start_m=start_m,
            end_m=end_m,
            requested_start_m=request.requested_start_m,
            requested_end_m=request.requested_end_m,
            speed_mps=speed_mps,
            normal=normal.copy(),
            world_R_tool=cand.world_R_tool,
            roll_rad=float(cand.roll_rad),
            standoff_m=STANDOFF_M,
            plunge_speed_mps=PLUNGE_SPEED_MPS,
            retract_speed_mps=RETRACT_SPEED_MPS,
            q_standoff_start=verified.q_standoff_start,
            q_cut_start=verified.q_cut_start,
            q_cut_end=verified.q_cut_end,
            q_standoff_end=verified.q_standoff_end,
            q_from=q_from.copy(),
            depart_m=float(depart_m),
            pre_standoff_m=float(STANDOFF_M + descend_m),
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
