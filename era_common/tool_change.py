"""Planning a tool change (``P/tc/tool`` change): put the tool in hand into its slot, take another from its own.

Shared by the sim (``sim_server.tool_change`` runs the plan) and a ground program that previews one,
as ``era_common.cut`` is. Everything is planned for the **flange** (frame n with ``tool_length_m=0``):
the slots' frames are where the flange must be to stow or take a tool (``era_common.tools``), the
nominal ones of the registry (a slot moved on purpose, ``--tool-misalign``, is found off at the
interface, not here). The pieces are the cut's and the tool pose's: joint-space routes checked for
clearance (``era_common.cut.planning.approach_routes``, ``ClearanceChecker`` with the right tool on
the flange) and straight lines checked sample by sample (``era_common.tool_move.plan_line_move``).

A leg (``ToolChangeLeg``, action ``stow`` or ``take``), phase by phase (``sim_server.tool_change``):

=========  ==============================================================================
phase      motion
=========  ==============================================================================
approach   joint-space route to the pre-insert pose: the flange ``INSERT_DEPTH_M`` above the slot
align      hold there until the flange is within ``ALIGN_TOL_M`` of it (or ``ALIGN_TIMEOUT_S``)
insert     the flange straight down the slot's axis to the slot's frame at ``INSERT_SPEED_MPS``
release    (stow) the interface checks the tool's mount against the slot, switches the welds, dwells
capture    (take) the interface checks the flange against the tool's mount, switches the welds, dwells
retract    the flange straight back up to the pre-insert pose at ``RETRACT_SPEED_MPS``
=========  ==============================================================================

then, after both legs, ``return``: a joint-space route back to where the change started.

World frame (= the arm base D-H frame 0), m, m/s, rad, s.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from era_common.collision import ClearanceChecker
from era_common.cut.planning import approach_routes, first_clear_route
from era_common.model import SceneModel
from era_common.tool_move import LineMove, ToolMoveInfeasible, plan_line_move, solve_joint_move
from era_common.tools import TOOL_BOX, TOOL_NAMES, ToolBox, tool_spec
from era_common.trajectory import joint_path_duration_s

#: Height of the pre-insert pose above a slot's frame, along its axis (m): every tool's tip then stands
#: clear above the box's rim (the longest, the blanket tool's 0.30 m, 3 cm above it). Chosen here.
INSERT_DEPTH_M = 0.10
#: Flange speeds (m/s) of the insertion and of the retract. Chosen here: the insertion slow, near the
#: cut's plunge (0.02 m/s), so the arm's tracking error on arrival is small against the envelope.
INSERT_SPEED_MPS = 0.025
RETRACT_SPEED_MPS = 0.05
#: Turn rate the lines may use (rad/s): they do not turn; a cap for the timing only.
LINE_TURN_RADPS = math.radians(2.0)
#: The align phase ends once the flange is within these of the pre-insert pose (m, rad) and slower than
#: ``ALIGN_SPEED_MPS``, or after ``ALIGN_TIMEOUT_S`` (s). Chosen here: a tenth of the envelope.
ALIGN_TOL_M = 0.5e-3
ALIGN_TOL_RAD = math.radians(0.2)
ALIGN_SPEED_MPS = 1e-3
ALIGN_TIMEOUT_S = 5.0
#: After a capture or a release the arm holds still this long (s): the weld pulls the tool onto its
#: frame (a few tens of ms) and the wrist sensor sees that pull settle. Chosen here.
DWELL_S = 0.5


class ToolChangeInfeasible(ValueError):  # noqa: N818 - the outcome, as ``CutInfeasible``
    """A tool change that cannot be made; ``str(exc)`` is the reason."""


@dataclass(frozen=True)
class ToolChangeLeg:
    """One half of a change: ``stow`` the tool in hand into its slot, or ``take`` ``tool`` from its slot.

    ``approach_waypoints`` run from where the leg starts to ``q_pre`` (the flange at the pre-insert
    pose ``world_T_pre``); ``insert`` takes the flange down to the slot's frame, ``retract`` back up
    (both checked lines of the flange, ``tool_length_m`` 0).
    """

    action: Literal["stow", "take"]
    tool: str
    slot: str
    approach_waypoints: tuple[np.ndarray, ...]
    approach_route: str
    world_T_pre: np.ndarray
    q_pre: np.ndarray
    insert: LineMove
    retract: LineMove
    approach_s: float

    @property
    def duration_s(self) -> float:
        """Planned time of the leg (s): the align phase counted as instant, the dwell as planned."""
        return self.approach_s + self.insert.duration_s + DWELL_S + self.retract.duration_s


@dataclass(frozen=True)
class ToolChangePlan:
    """A checked change from ``tool_from`` (None: no tool in hand) to ``tool_to``, starting at ``q_from``:
    its legs in order (a stow, unless the flange is empty, then a take) and the route back to ``q_from``."""

    tool_from: str | None
    tool_to: str
    q_from: np.ndarray
    legs: tuple[ToolChangeLeg, ...]
    return_waypoints: tuple[np.ndarray, ...]
    return_route: str
    return_s: float

    @property
    def duration_s(self) -> float:
        """Planned time of the whole change (s)."""
        return sum(leg.duration_s for leg in self.legs) + self.return_s

    def keyframes(self) -> list[tuple[float, str, np.ndarray, str | None]]:
        """The plan's joint configurations in order, for a preview on the ground: each with the planned
        time (s from the start) at which the arm reaches it, the phase that ends there (the onboard
        task's names, ``P/tm/task`` ``phase``) and the tool on the flange on the way there (None: none).

        Joint-space routes are timed in proportion to their joint distance (as ``CutPlan.keyframes``);
        the lines by their checked samples, evenly in time (their ramps not shown); the align phase as
        instant and each capture or release as its dwell, the arm still.
        """
        q0 = np.asarray(self.q_from, float)
        frames: list[tuple[float, str, np.ndarray, str | None]] = [(0.0, "start", q0.copy(), self.tool_from)]
        t, tool = 0.0, self.tool_from

        def route(waypoints, duration_s: float, phase: str) -> None:
            nonlocal t
            steps = [float(np.abs(np.subtract(b, a)).max()) for a, b in itertools.pairwise(waypoints)]
            for q, step in zip(waypoints[1:], steps, strict=True):
                t += duration_s * step / max(sum(steps), 1e-12)
                frames.append((t, phase, np.asarray(q, float).copy(), tool))

        def line(move: LineMove, phase: str) -> None:
            nonlocal t
            samples = move.q_samples_rad
            for k, q in enumerate(samples[1:], start=1):
                frames.append((t + move.duration_s * k / (len(samples) - 1), phase, np.asarray(q, float).copy(), tool))
            t += move.duration_s

        for leg in self.legs:
            route(leg.approach_waypoints, leg.approach_s, "approach")  # from where the last leg ended
            line(leg.insert, "insert")
            tool = None if leg.action == "stow" else leg.tool
            t += DWELL_S
            frames.append((t, "release" if leg.action == "stow" else "capture", frames[-1][2].copy(), tool))
            line(leg.retract, "retract")
        route(self.return_waypoints, self.return_s, "return")
        return frames


def world_T_pre_insert(slot: str, box: ToolBox = TOOL_BOX) -> np.ndarray:
    """The flange's pre-insert pose above ``slot`` (4x4, world): its frame raised ``INSERT_DEPTH_M`` along its axis."""
    world_T = box.world_T_slot(slot)
    world_T[:3, 3] += INSERT_DEPTH_M * world_T[:3, 0]
    return world_T


def plan_tool_change(
    scene: SceneModel,
    tool_to: str,
    tool_in_hand: str | None,
    q_from,
    velocity_limit_radps,
    accel_limit_radps2,
    box: ToolBox = TOOL_BOX,
) -> ToolChangePlan:
    """Check and plan the change to ``tool_to`` from the arm's setpoint ``q_from`` (rad) with ``tool_in_hand``,
    to the slots of ``box`` (the registry's; another only to test the checks).

    Raises:
        ToolChangeInfeasible: an unknown tool, the tool already in hand, a slot the arm cannot reach,
            a route or a line that collides (the reason names which).
    """
    if tool_to not in TOOL_NAMES:
        raise ToolChangeInfeasible(f"unknown tool '{tool_to}'; valid: {', '.join(TOOL_NAMES)}")
    if tool_to == tool_in_hand:
        raise ToolChangeInfeasible(f"the {tool_to} is in hand already")
    limits = (np.asarray(velocity_limit_radps, float), np.asarray(accel_limit_radps2, float))
    checker = ClearanceChecker(scene)
    q = np.asarray(q_from, dtype=float).copy()
    legs = []
    if tool_in_hand is not None:
        legs.append(_leg(checker, limits, box, "stow", tool_in_hand, q, tool_in_hand, None))
        q = legs[-1].retract.q_samples_rad[-1]
    legs.append(_leg(checker, limits, box, "take", tool_to, q, None, tool_to))
    q = legs[-1].retract.q_samples_rad[-1]
    checker.tool_in_hand = tool_to
    route = first_clear_route(checker, approach_routes(q, np.asarray(q_from, dtype=float)))
    if isinstance(route, str):
        raise ToolChangeInfeasible(f"the way back with the {tool_to} collides: {route}")
    name, waypoints = route
    back_s = joint_path_duration_s(waypoints, *limits)
    q_start = np.asarray(q_from, float).copy()
    return ToolChangePlan(tool_in_hand, tool_to, q_start, tuple(legs), tuple(waypoints), name, back_s)


def _leg(checker: ClearanceChecker, limits, box, action: str, tool: str, q_start, going, leaving) -> ToolChangeLeg:
    """One leg from ``q_start``: the flange carries ``going`` (None: nothing) there and ``leaving`` back."""
    slot = tool_spec(tool).slot
    what = f"the {tool}'s {slot}"
    world_T_pre = world_T_pre_insert(slot, box)
    try:
        q_pre = solve_joint_move(world_T_pre, q_start, tool_length_m=0.0).q_goal_rad
    except ToolMoveInfeasible as exc:
        raise ToolChangeInfeasible(f"{what} is unreachable: {exc}") from None
    checker.tool_in_hand = going
    route = first_clear_route(checker, approach_routes(q_start, q_pre))
    if isinstance(route, str):
        raise ToolChangeInfeasible(f"the way to {what} collides: {route}")
    name, waypoints = route
    v_limits = limits[0]
    try:
        insert = plan_line_move(
            box.world_T_slot(slot), q_pre, INSERT_SPEED_MPS, LINE_TURN_RADPS, v_limits, checker, tool_length_m=0.0
        )
        checker.tool_in_hand = leaving
        retract = plan_line_move(
            world_T_pre,
            insert.q_samples_rad[-1],
            RETRACT_SPEED_MPS,
            LINE_TURN_RADPS,
            v_limits,
            checker,
            tool_length_m=0.0,
        )
    except ToolMoveInfeasible as exc:
        raise ToolChangeInfeasible(f"{what} is unreachable along its axis: {exc}") from None
    approach_s = joint_path_duration_s(waypoints, *limits)
    return ToolChangeLeg(action, tool, slot, tuple(waypoints), name, world_T_pre, q_pre, insert, retract, approach_s)
