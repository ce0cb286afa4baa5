"""The blanket's flaps as the console takes them from ``P/tm/blanket``, and a fold plan as the ghost plays it.

``telemetered_flaps`` reads the ``flaps`` of a ``P/tm/blanket`` sample into ``ShownFlap``s (an
``era_common.flaps.Flap`` and its angle) and keeps only what the scene and the predicted view can draw
truthfully: anyone on the network can put on ``P/tm/**``, and the client's checks (``era_common.wire``)
pass a flap whose numbers are finite but absurd. A flap is left out, and only that flap, unless its id
names one of the model's slots (``era_common.flap_slots.FLAP_SLOTS``) once, its corners lie on the
blanket, its sides are at least ``MIN_SIDE_M`` long and square within ``SQUARE_TOL_DEG`` (the rectangle
``era_common.flaps`` forms), and its angle is within the wire's 0..180°.

``fold_keyframes`` turns an ``era_common.fold.FoldPlan`` into the ghost player's keyframes, each with
the flap's angle at that moment, so a preview shows the flap following the arc.

Blanket coordinates (m, ``(u, v)`` from its centre), degrees where a name says so.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from era_common.flaps import MIN_SIDE_M, SQUARE_TOL_DEG, Flap
from era_common.fold import DWELL_S, FoldPlan
from era_common.wire.telecommands import MAX_FOLD_DEG

#: A corner may stand this far beyond the blanket's outline (m) and still count as on it: the sim's
#: flaps lie inside it; a millimetre of rounding is no reason to hide one.
OUTLINE_SLACK_M = 0.001


@dataclass(frozen=True)
class ShownFlap:
    """A flap to draw: its geometry (blanket coordinates) and its angle about the hinge (deg, 0 lying flat)."""

    flap: Flap
    angle_deg: float


def _corners(value) -> tuple | None:
    try:
        points = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        return None
    if points.shape != (4, 2) or not np.isfinite(points).all():
        return None
    return tuple((float(u), float(v)) for u, v in points)


def _is_rectangle(outline: tuple) -> bool:
    """Four sides at least ``MIN_SIDE_M`` long, each square to the next within ``SQUARE_TOL_DEG``."""
    points = np.asarray(outline)
    sides = [points[(k + 1) % 4] - points[k] for k in range(4)]
    with np.errstate(over="ignore", invalid="ignore"):  # 1e300: an inf length, off the blanket anyway
        lengths = [float(np.linalg.norm(s)) for s in sides]
    if not all(math.isfinite(x) for x in lengths):
        return False
    if min(lengths) < MIN_SIDE_M:
        return False
    limit = math.sin(math.radians(SQUARE_TOL_DEG))
    return all(
        abs(float(a @ b)) / (la * lb) <= limit
        for (a, la), (b, lb) in itertools.pairwise([*zip(sides, lengths, strict=True), (sides[0], lengths[0])])
    )


def telemetered_flaps(sample: dict | None, blanket_size_m: Sequence[float], slots: int) -> tuple[ShownFlap, ...]:
    """The drawable flaps of a ``P/tm/blanket`` sample (module docstring), in id order; none without one."""
    if not isinstance(sample, dict) or not isinstance(sample.get("flaps"), list):
        return ()
    half_u, half_v = blanket_size_m[0] / 2 + OUTLINE_SLACK_M, blanket_size_m[1] / 2 + OUTLINE_SLACK_M
    found: dict[int, ShownFlap] = {}
    for entry in sample["flaps"]:
        if not isinstance(entry, dict):
            continue
        flap_id, angle = entry.get("id"), entry.get("angle_deg")
        if isinstance(flap_id, bool) or not isinstance(flap_id, int) or not 0 <= flap_id < slots or flap_id in found:
            continue
        if isinstance(angle, bool) or not isinstance(angle, int | float) or not 0.0 <= angle <= MAX_FOLD_DEG:
            continue  # NaN fails the comparison too
        outline = _corners(entry.get("outline"))
        if outline is None or not _is_rectangle(outline):
            continue
        if any(abs(u) > half_u or abs(v) > half_v for u, v in outline):
            continue
        found[flap_id] = ShownFlap(Flap(flap_id, outline), float(angle))
    return tuple(found[k] for k in sorted(found))


def with_angles(flaps: Sequence[ShownFlap], angles_deg: dict[int, float] | None) -> tuple[ShownFlap, ...]:
    """``flaps`` with the angles ``angles_deg`` gives ({flap id: deg}; a preview's) in place of their own."""
    if not angles_deg:
        return tuple(flaps)
    return tuple(ShownFlap(f.flap, float(angles_deg.get(f.flap.id, f.angle_deg))) for f in flaps)


def fold_keyframes(plan: FoldPlan, tool: str | None) -> list[tuple[float, str, np.ndarray, str | None, dict]]:
    """The fold's joint configurations in order, for the ghost: ``(t s, phase, q rad, tool on the flange,
    {flap id: angle deg})``, the phase the onboard task names (``P/tm/task`` ``phase``) that ends there.

    The approach is timed in proportion to its joint distance (as ``CutPlan.keyframes``), the lines and
    the arc by their checked samples, evenly in time, the arc's samples each a degree of the flap's turn
    (``era_common.fold.ARC_STEP_DEG``); the grasp and the release as their dwell, the arm still.
    """
    flap_id, a0, a1 = plan.flap.id, plan.angle_from_deg, plan.angle_to_deg
    frames = [(0.0, "start", np.asarray(plan.q_from, float).copy(), tool, {flap_id: a0})]
    t = 0.0

    def add(dt: float, phase: str, q, angle: float) -> None:
        nonlocal t
        t += dt
        frames.append((t, phase, np.asarray(q, float).copy(), tool, {flap_id: angle}))

    waypoints = plan.approach_waypoints
    steps = [float(np.abs(np.subtract(b, a)).max()) for a, b in itertools.pairwise(waypoints)]
    for q, step in zip(waypoints[1:], steps, strict=True):
        add(plan.approach_s * step / max(sum(steps), 1e-12), "approach", q, a0)
    arc = plan.arc.q_samples_rad
    for phase, samples, duration_s, angles in (
        ("descend", plan.descend.q_samples_rad, plan.descend.duration_s, [a0] * len(plan.descend.q_samples_rad)),
        ("fold", arc, plan.arc.duration_s, np.linspace(a0, a1, len(arc)).tolist()),
        ("retract", plan.retract.q_samples_rad, plan.retract.duration_s, [a1] * len(plan.retract.q_samples_rad)),
    ):
        if phase == "fold":
            add(DWELL_S, "grasp", frames[-1][2], a0)
        for k, q in enumerate(samples[1:], start=1):
            add(duration_s / (len(samples) - 1), phase, q, angles[k])
        if phase == "fold":
            add(DWELL_S, "release", frames[-1][2], a1)
    return frames
