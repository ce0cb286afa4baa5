"""Planning a fold (``P/tc/fold``): grasp a flap's free edge with the blanket tool and turn it about the hinge.

Shared by the sim (``sim_server.fold`` runs the plan) and a ground program that previews one, as
``era_common.tool_change`` is. The pieces are the cut's and the tool pose's: a joint-space approach
checked for clearance (``era_common.cut.planning.approach_routes``, ``ClearanceChecker`` with the blanket
tool on the flange), straight lines checked sample by sample (``era_common.tool_move.plan_line_move``)
and, for the fold itself, an arc sampled and solved the same way (IK continuation, joint margins,
conditioning, clearance), timed as a line (``line_timing``).

**The grasp.** The blanket tool's jaws (``era_common.tools``: they pinch at its tip, an edge between them
along its ``z_n``) close on the middle of the free edge from above: the tip on the edge
(``era_common.flap_slots.edge_point``), the tool square to the flap (``-x_n`` into it), ``z_n`` along the
edge, leaning ``GRASP_TILTS_DEG`` from square towards the free edge's side. Onboard the grasp is a real
one: a connect constraint pins the tip to the flap's edge (``sim_server.flaps``) and the hinge follows
the arm. A blanket is limp where it is pinched, so the grasp holds the edge's position, not the flap's
angle: along the arc the tool turns about the hinge by ``GRIP_TURN_SHARE`` of the flap's turn (against
it), which keeps its axis pointing away from the hinge and its flange far out from the arm's base.
With the seed's ±90° limits the arm cannot bring the flange near itself: a tool square to the flap
folds joint 4 against its limit some 15-40° into the fold (a scan of IK solutions along the arc).

=========  ==============================================================================
phase      motion
=========  ==============================================================================
approach   joint-space route to the pre-grasp pose: the tip ``GRASP_STANDOFF_M`` back from the edge
descend    the tip straight down its axis onto the edge at ``DESCEND_SPEED_MPS``
grasp      the jaws close: the grasp on, a dwell of ``DWELL_S``
fold       the arc: the edge about the hinge to the angle asked for, at ``FOLD_RATE_DPS``
release    the jaws open: the flap locked where it is, a dwell of ``DWELL_S``
retract    the tip straight back up its axis ``GRASP_STANDOFF_M`` at ``RETRACT_SPEED_MPS``; the arm holds there
=========  ==============================================================================

World frame (= the arm base D-H frame 0), m, m/s, rad, s (deg where a name says so).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from era_common.collision import ClearanceChecker
from era_common.cut.params import LIMIT_MARGIN_RAD, MIN_SIGMA
from era_common.cut.planning import approach_routes, first_clear_route
from era_common.flap_slots import edge_point, world_T_hinge
from era_common.flaps import Flap
from era_common.kinematics import JOINT_LOWER_RAD, JOINT_UPPER_RAD, forward_kinematics_and_jacobian, solve_ik_near
from era_common.model import Blanket, SceneModel
from era_common.tool_move import LineMove, ToolMoveInfeasible, plan_line_move, solve_joint_move
from era_common.tools import GRASP, needs, tool_spec
from era_common.trajectory import joint_path_duration_s, line_timing

#: The tool that folds (the registry's tool that can ``GRASP``).
FOLD_TOOL = "gripper"
#: The pre-grasp pose: the tip this far back along the tool's axis from the edge (m). Chosen here.
GRASP_STANDOFF_M = 0.05
#: Tip speeds (m/s) down onto the edge and back up. Chosen here: the cut's plunge and retract speeds.
DESCEND_SPEED_MPS = 0.02
RETRACT_SPEED_MPS = 0.03
#: The flap's turn rate about its hinge (deg/s): a 0.15 m flap's edge moves at ~8 mm/s. Chosen here:
#: slow enough for the seed's joints (the arc is also slowed to ``LINE_JOINT_SPEED_SHARE`` of them).
FOLD_RATE_DPS = 3.0
#: The tool turns about the hinge by this share of the flap's turn (module docstring): a 120° fold turns
#: it 36° back. Chosen here from a scan (-0.5 to 0.3): the standard flap reaches 165° with it, 37° with 0.
GRIP_TURN_SHARE = -0.3
#: The grasp's tilts tried, in order (deg; ``world_T_grasp``): the tool's axis leaning from the blanket's
#: normal towards the free edge's side. With the seed's ±90° limits the blanket tool's 0.30 m puts the
#: flange where the arm folds against joint 4's limit when square to the blanket near its middle; leaning
#: 10-30° gives the joints room, more puts its capsule on the blanket (a scan of IK solutions over the
#: blanket). Chosen here.
GRASP_TILTS_DEG = (20.0, 10.0, 30.0)
#: The arc is checked every this many degrees of the flap's turn.
ARC_STEP_DEG = 1.0
#: After the jaws close and open the arm holds this long (s): the grasp settles.
DWELL_S = 0.5
#: Share of each joint's velocity limit the arc may use (the rest is the tracking's room): the lines'.
ARC_JOINT_SPEED_SHARE = 0.8


class FoldInfeasible(ValueError):  # noqa: N818 - the outcome, as ``CutInfeasible``
    """A fold that cannot be made; ``str(exc)`` is the reason."""


def rotation_about(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """The rotation matrix of ``angle_rad`` about the unit ``axis`` (Rodrigues)."""
    k = np.asarray(axis, float)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle_rad) * kx + (1.0 - math.cos(angle_rad)) * (kx @ kx)


@dataclass(frozen=True)
class FoldArc:
    """The fold's arc: the tip on the flap's edge from ``angle_from_rad`` to ``angle_to_rad`` about the hinge
    (axis ``hinge_axis`` through ``world_p_hinge_m``), the tool at ``tool_R(angle)``.

    The flap's angle runs ``angle_from + s (angle_to - angle_from)`` with ``s`` 0..1 on
    ``line_timing(1, 1 / cruise_s)``; ``q_samples_rad`` are the checked IK solutions every ``ARC_STEP_DEG``.
    """

    blanket: Blanket
    flap: Flap
    world_R_grasp0: np.ndarray  # the tool at the flap's angle 0
    angle_from_rad: float
    angle_to_rad: float
    cruise_s: float
    ramp_s: float
    duration_s: float
    q_samples_rad: tuple[np.ndarray, ...]

    @property
    def hinge_axis(self) -> np.ndarray:
        return world_T_hinge(self.blanket, self.flap)[:3, 0]

    @property
    def world_p_hinge_m(self) -> np.ndarray:
        return world_T_hinge(self.blanket, self.flap)[:3, 3]

    def tip(self, angle_rad: float) -> np.ndarray:
        """The tip (the edge's midpoint) at the flap's ``angle_rad`` (world, m)."""
        return edge_point(self.blanket, self.flap, angle_rad)

    def tool_R(self, angle_rad: float) -> np.ndarray:
        """The tool's orientation with the flap at ``angle_rad``."""
        return rotation_about(self.hinge_axis, GRIP_TURN_SHARE * angle_rad) @ self.world_R_grasp0


def world_T_grasp(
    blanket: Blanket, flap: Flap, angle_rad: float, side: float, tilt_deg: float, standoff_m: float = 0.0
) -> np.ndarray:
    """The tool's tip pose grasping the flap's edge at ``angle_rad``: ``side`` ±1 says which way its ``y_n``
    points along the flap, ``tilt_deg`` how far its axis leans from the blanket's normal towards the free
    edge's side, about the hinge (at the flap's angle 0); ``standoff_m`` back along its axis."""
    frame = world_T_hinge(blanket, flap)
    x = blanket.normal
    y = side * frame[:3, 1]
    world_R0 = rotation_about(frame[:3, 0], -math.radians(tilt_deg)) @ np.column_stack([x, y, np.cross(x, y)])
    world_T = np.eye(4)
    world_T[:3, :3] = rotation_about(frame[:3, 0], GRIP_TURN_SHARE * angle_rad) @ world_R0
    world_T[:3, 3] = edge_point(blanket, flap, angle_rad) + standoff_m * world_T[:3, 0]
    return world_T


@dataclass(frozen=True)
class FoldPlan:
    """A checked fold of ``flap`` from ``angle_from_deg`` to ``angle_to_deg``, from ``q_from``: its phases'
    motions (module docstring) and durations."""

    flap: Flap
    angle_from_deg: float
    angle_to_deg: float
    q_from: np.ndarray
    approach_waypoints: tuple[np.ndarray, ...]
    approach_route: str
    approach_s: float
    descend: LineMove
    arc: FoldArc
    retract: LineMove

    @property
    def duration_s(self) -> float:
        """Planned time of the whole fold (s)."""
        return (
            self.approach_s
            + self.descend.duration_s
            + DWELL_S
            + self.arc.duration_s
            + DWELL_S
            + self.retract.duration_s
        )


def _margin(q: np.ndarray) -> tuple[float, int]:
    margins = np.minimum(q - JOINT_LOWER_RAD, JOINT_UPPER_RAD - q)
    joint = int(np.argmin(margins))
    return float(margins[joint]), joint


def _arc_samples(arc_of, checker: ClearanceChecker, q_start: np.ndarray, a0: float, a1: float, length_m: float):
    """IK along the arc from ``q_start`` (at ``a0``) towards ``a1``: (samples, the last angle reached, why it
    stopped or None)."""
    n = max(1, math.ceil(abs(math.degrees(a1 - a0)) / ARC_STEP_DEG))
    samples, q, reached = [q_start], q_start, a0
    for k in range(1, n + 1):
        a = a0 + (a1 - a0) * k / n
        found = solve_ik_near(arc_of(a), q, tool_length_m=length_m)
        if not found.reached:
            return samples, reached, "the tip cannot follow the edge within the joint limits"
        q = found.q_rad
        margin, joint = _margin(q)
        if margin < LIMIT_MARGIN_RAD:
            return samples, reached, f"joint{joint + 1} comes within {LIMIT_MARGIN_RAD} rad of its limit"
        sigma = float(np.linalg.svd(forward_kinematics_and_jacobian(q, length_m)[1], compute_uv=False)[-1])
        if sigma < MIN_SIGMA:
            return samples, reached, f"the arm comes near a singularity (smallest singular value {sigma:.3f})"
        clashes = checker.clashes(q)
        if clashes:
            return samples, reached, f"the arm collides: {clashes[0]}"
        samples.append(q)
        reached = a
    return samples, reached, None


def plan_fold(
    scene: SceneModel,
    flap: Flap,
    angle_to_deg: float,
    tool_in_hand: str | None,
    q_from,
    velocity_limit_radps,
    accel_limit_radps2,
    angle_from_deg: float = 0.0,
) -> FoldPlan:
    """Check and plan the fold of ``flap`` (now at ``angle_from_deg``) to ``angle_to_deg`` from the arm's
    setpoint ``q_from`` (rad) with ``tool_in_hand``.

    Raises:
        FoldInfeasible: the wrong tool, the angle the flap has already, the edge out of reach, an arc that
            leaves the reach before ``angle_to_deg`` (the reason gives the range the arm reaches), a route
            or a line that collides.
    """
    missing = needs(GRASP, "the fold", tool_in_hand)
    if missing is not None:
        raise FoldInfeasible(missing)
    if abs(angle_to_deg - angle_from_deg) < ARC_STEP_DEG / 2:
        raise FoldInfeasible(f"flap {flap.id} is at {angle_from_deg:.1f}° already")
    length_m = tool_spec(tool_in_hand).length_m
    blanket = scene.blanket
    a0, a1 = math.radians(angle_from_deg), math.radians(angle_to_deg)
    q_from = np.asarray(q_from, float).copy()
    velocity = np.asarray(velocity_limit_radps, float)
    checker = ClearanceChecker(scene, tool_in_hand=tool_in_hand)
    best = None  # the grasp that reaches furthest: (reached, why, (side, tilt), q_grasp, samples)
    first_problem = None
    for tilt, side in itertools.product(GRASP_TILTS_DEG, (1.0, -1.0)):
        try:
            world_T = world_T_grasp(blanket, flap, a0, side, tilt)
            q_grasp = solve_joint_move(world_T, q_from, tool_length_m=length_m).q_goal_rad
        except ToolMoveInfeasible as exc:
            first_problem = first_problem or f"flap {flap.id}'s edge is out of reach: {exc}"
            continue
        margin, joint = _margin(q_grasp)
        if margin < LIMIT_MARGIN_RAD or checker.clashes(q_grasp):
            first_problem = first_problem or f"flap {flap.id}'s edge is out of reach: joint{joint + 1} at its limit"
            continue
        samples, reached, why = _arc_samples(
            lambda a, side=side, tilt=tilt: world_T_grasp(blanket, flap, a, side, tilt),
            checker,
            q_grasp,
            a0,
            a1,
            length_m,
        )
        if best is None or abs(reached - a0) > abs(best[0] - a0):
            best = (reached, why, (side, tilt), q_grasp, samples)
        if why is None:
            break
    if best is None:
        raise FoldInfeasible(first_problem)
    reached, why, (side, tilt), q_grasp, samples = best
    if why is not None:
        lo, hi = sorted((angle_from_deg, math.degrees(reached)))
        raise FoldInfeasible(
            f"a fold of flap {flap.id} to {angle_to_deg:g}° is out of reach: from {angle_from_deg:.0f}° the arm "
            f"reaches {lo:.0f}..{hi:.0f}° (beyond, {why})"
        )
    world_T_pre = world_T_grasp(blanket, flap, a0, side, tilt, GRASP_STANDOFF_M)
    try:
        q_pre = solve_joint_move(world_T_pre, q_grasp, tool_length_m=length_m).q_goal_rad
        descend = plan_line_move(
            world_T_grasp(blanket, flap, a0, side, tilt),
            q_pre,
            DESCEND_SPEED_MPS,
            math.radians(2.0),
            velocity,
            checker,
            tool_length_m=length_m,
        )
        world_T_end = world_T_grasp(blanket, flap, a1, side, tilt, GRASP_STANDOFF_M)
        retract = plan_line_move(
            world_T_end, samples[-1], RETRACT_SPEED_MPS, math.radians(2.0), velocity, checker, tool_length_m=length_m
        )
    except ToolMoveInfeasible as exc:
        raise FoldInfeasible(f"flap {flap.id}'s edge cannot be reached along the tool's axis: {exc}") from None
    route = first_clear_route(checker, approach_routes(q_from, q_pre))
    if isinstance(route, str):
        raise FoldInfeasible(f"the way to flap {flap.id}'s edge collides: {route}")
    name, waypoints = route
    approach_s = joint_path_duration_s(waypoints, velocity, np.asarray(accel_limit_radps2, float))
    # The arc's timing: the flap's turn at FOLD_RATE_DPS, slowed where a joint would pass its share.
    rates = np.abs(np.diff(np.array(samples), axis=0)) * (len(samples) - 1)  # dq/ds
    needed_s = float((rates.max(axis=0) / (ARC_JOINT_SPEED_SHARE * velocity)).max())
    cruise_s = max(abs(angle_to_deg - angle_from_deg) / FOLD_RATE_DPS, needed_s, 1e-3)
    ramp_s, arc_s = line_timing(1.0, 1.0 / cruise_s)
    arc = FoldArc(
        blanket,
        flap,
        world_T_grasp(blanket, flap, 0.0, side, tilt)[:3, :3],
        a0,
        a1,
        cruise_s,
        ramp_s,
        arc_s,
        tuple(samples),
    )
    return FoldPlan(
        flap, angle_from_deg, angle_to_deg, q_from, tuple(waypoints), name, approach_s, descend, arc, retract
    )
