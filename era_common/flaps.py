"""Blanket flaps: which cuts free a flap, found from the cut polylines in blanket coordinates.

A **flap** is a rectangle of blanket cut through on three sides: it stays attached along the fourth,
uncut side (its **hinge**) and can be folded back about it; the side opposite the hinge is its
**free edge** (where the blanket tool grasps it). ``find_flaps`` is a pure function of the cuts, shared
by the sim (``sim_server.flaps`` forms the flaps it finds) and a ground program that previews a
procedure (the free edge of the rectangle its cut steps will make: ``edge_of_cut_lines``).

How the cuts are read (every tolerance below is a module constant):

* a polyline counts only where it went **through**: points more than ``THROUGH_TOL_M`` above the
  blanket's mid-plane (the planner's cut depth) scored the outer layers only and are dropped, which
  splits the polyline; a polyline given as (u, v) only counts as through everywhere;
* each run is split into straight **sides** where it bends (Ramer-Douglas-Peucker, every point within
  ``STRAIGHT_TOL_M`` of its side); sides shorter than ``MIN_SIDE_M`` are dropped; sides on one line
  whose ends are within ``CORNER_TOL_M`` are joined (a side cut in two goes);
* three sides make a flap when the middle one (the free edge) **meets** each of the other two at a
  corner (the corner, where their lines cross, within ``CORNER_TOL_M`` of both sides: a gap of a few
  millimetres or an overshoot past the corner both count), the two are square to it within
  ``SQUARE_TOL_DEG``, and both run from their corner to the same side of it. The hinge is where the
  shorter of the two ends (the rectangle freed on all three sides); the outline must lie on the blanket.

A flap is ``(id, outline, hinge, edge)`` in blanket coordinates (m, ``(u, v)`` from the blanket's
centre along ``Blanket.u`` and ``Blanket.v``): ``outline`` its four corners in order, starting with the
hinge's two (``hinge`` = ``outline[0], outline[1]``, then ``edge`` = ``outline[2], outline[3]``),
ordered so that the hinge's direction ``hinge[1] - hinge[0]`` is ``edge_dir x normal`` (``edge_dir``:
from the hinge towards the free edge): a positive fold turns the free edge out of the blanket, towards
the arm, about that direction.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: A point more than this above the mid-plane (m) did not cut through (the blade only scored the outer
#: layers). The planner cuts at the mid-plane and tracks it to a tenth of a millimetre: 1 mm of slack.
THROUGH_TOL_M = 0.001
#: A side is straight when every point of it is within this of the line between its ends (m).
STRAIGHT_TOL_M = 0.002
#: Cuts meet at a corner when the crossing of their lines is within this of both (m): "lines within a few
#: millimetres of meeting". Chosen here: the planner ends a cut within a tenth of a millimetre of its end
#: point, the blade is ~2 mm thick; 5 mm of material left at a corner tears by hand, 2 cm does not.
CORNER_TOL_M = 0.005
#: Two sides are square when their directions are within this of 90 degrees (deg); parallel within it.
SQUARE_TOL_DEG = 3.0
#: Sides shorter than this (m) are not sides of a flap (a plunge's puncture, a wiggle at a corner).
MIN_SIDE_M = 0.03
#: How near a fold's ``edge`` must come to a flap's free edge (m, each end to an end, either order).
EDGE_MATCH_TOL_M = 0.01

Point = tuple[float, float]


@dataclass(frozen=True)
class Flap:
    """A flap in blanket coordinates (m): ``outline`` its corners (the hinge's two, then the free
    edge's, module docstring), its ``id`` (counted from 0 in the order flaps formed)."""

    id: int
    outline: tuple[Point, Point, Point, Point]

    @property
    def hinge(self) -> tuple[Point, Point]:
        """The uncut side it folds about, ordered so that its direction is ``edge_dir x normal``."""
        return self.outline[0], self.outline[1]

    @property
    def edge(self) -> tuple[Point, Point]:
        """The free edge, opposite the hinge (``outline[2]`` faces ``outline[1]``)."""
        return self.outline[2], self.outline[3]

    @property
    def length_m(self) -> float:
        """Along the hinge (m)."""
        return float(np.linalg.norm(np.subtract(self.hinge[1], self.hinge[0])))

    @property
    def width_m(self) -> float:
        """From the hinge to the free edge (m)."""
        return float(np.linalg.norm(np.subtract(self.outline[2], self.outline[1])))

    def edge_dir(self) -> np.ndarray:
        """Unit (u, v) direction from the hinge towards the free edge."""
        d = np.subtract(self.outline[2], self.outline[1])
        return d / np.linalg.norm(d)

    def matches_edge(self, edge, tol_m: float = EDGE_MATCH_TOL_M) -> bool:
        """Whether ``edge`` ([[u, v], [u, v]], m) is this flap's free edge, ends within ``tol_m``, either order."""
        a, b = (np.asarray(p, float) for p in edge)
        e0, e1 = (np.asarray(p, float) for p in self.edge)
        same = max(np.linalg.norm(a - e0), np.linalg.norm(b - e1))
        swapped = max(np.linalg.norm(a - e1), np.linalg.norm(b - e0))
        return min(same, swapped) <= tol_m

    def to_json(self) -> dict:
        """``{id, outline, hinge, edge}`` as ``P/tm/blanket`` lists them (angle added by the sim)."""
        return {
            "id": self.id,
            "outline": [list(p) for p in self.outline],
            "hinge": [list(p) for p in self.hinge],
            "edge": [list(p) for p in self.edge],
        }


@dataclass(frozen=True)
class _Side:
    a: np.ndarray
    b: np.ndarray

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.b - self.a))

    @property
    def direction(self) -> np.ndarray:
        return (self.b - self.a) / self.length


def _rdp(points: np.ndarray, tol: float) -> list[np.ndarray]:
    """Split a polyline (k, 2) into straight runs (Ramer-Douglas-Peucker), each as its points."""
    if len(points) <= 2:
        return [points]
    a, b = points[0], points[-1]
    chord = b - a
    length = np.linalg.norm(chord)
    if length < 1e-12:
        dist = np.linalg.norm(points - a, axis=1)
    else:
        rel = points - a
        dist = np.abs(rel[:, 0] * chord[1] - rel[:, 1] * chord[0]) / length
    k = int(np.argmax(dist))
    if dist[k] <= tol:
        return [points]
    return _rdp(points[: k + 1], tol) + _rdp(points[k:], tol)


def _through_runs(line: np.ndarray) -> list[np.ndarray]:
    """The (u, v) runs of a polyline where it cut through (module docstring)."""
    line = np.asarray(line, float)
    if line.ndim != 2 or len(line) == 0:
        return []
    if line.shape[1] == 2:
        return [line]
    deep = line[:, 2] <= THROUGH_TOL_M
    runs, start = [], None
    for k, ok in enumerate([*deep.tolist(), False]):
        if ok and start is None:
            start = k
        elif not ok and start is not None:
            runs.append(line[start:k, :2])
            start = None
    return runs


def sides_of(cuts_uv: Sequence) -> list[_Side]:
    """The straight sides the cuts make (module docstring), in (u, v) (m)."""
    sides = []
    for line in cuts_uv:
        for run in _through_runs(line):
            for piece in _rdp(run, STRAIGHT_TOL_M):
                side = _Side(piece[0].copy(), piece[-1].copy())
                if side.length >= MIN_SIDE_M:
                    sides.append(side)
    return _join_collinear(sides)


def _join_collinear(sides: list[_Side]) -> list[_Side]:
    """Join sides on one line whose ends are within ``CORNER_TOL_M`` (a side cut in two goes)."""
    cos_parallel = math.cos(math.radians(SQUARE_TOL_DEG))
    joined = True
    while joined:
        joined = False
        for i, j in itertools.combinations(range(len(sides)), 2):
            s, t = sides[i], sides[j]
            if abs(float(s.direction @ t.direction)) < cos_parallel:
                continue
            ends = [(p, q) for p in (s.a, s.b) for q in (t.a, t.b)]
            if min(np.linalg.norm(p - q) for p, q in ends) > CORNER_TOL_M:
                continue
            points = np.array([s.a, s.b, t.a, t.b])
            along = (points - s.a) @ s.direction
            merged = _Side(points[int(np.argmin(along))], points[int(np.argmax(along))])
            sides = [x for k, x in enumerate(sides) if k not in (i, j)] + [merged]
            joined = True
            break
    return sides


def _crossing(s: _Side, t: _Side) -> np.ndarray | None:
    """Where the lines of two sides cross (None: parallel)."""
    d1, d2 = s.direction, t.direction
    det = d1[0] * (-d2[1]) - d1[1] * (-d2[0])
    if abs(det) < 1e-9:
        return None
    rhs = t.a - s.a
    x = (rhs[0] * (-d2[1]) - rhs[1] * (-d2[0])) / det
    return s.a + x * d1


def _distance_to(side: _Side, p: np.ndarray) -> float:
    """Distance (m) from ``p`` to the side (a segment)."""
    x = float(np.clip((p - side.a) @ side.direction, 0.0, side.length))
    return float(np.linalg.norm(side.a + x * side.direction - p))


def _reach_from(side: _Side, corner: np.ndarray) -> tuple[np.ndarray, float]:
    """(unit direction away from ``corner`` along the side, how far the side runs that way (m))."""
    far = side.a if np.linalg.norm(side.a - corner) > np.linalg.norm(side.b - corner) else side.b
    d = far - corner
    return d / np.linalg.norm(d), float(np.linalg.norm(d))


def _flap_of(edge: _Side, s1: _Side, s3: _Side, half_size: Point) -> tuple[Point, Point, Point, Point] | None:
    """The outline of the flap whose free edge is ``edge`` and whose other cut sides are ``s1``, ``s3``; None."""
    cos_square = math.sin(math.radians(SQUARE_TOL_DEG))
    corners = []
    for side in (s1, s3):
        if abs(float(side.direction @ edge.direction)) > cos_square:
            return None
        c = _crossing(edge, side)
        if c is None or _distance_to(edge, c) > CORNER_TOL_M or _distance_to(side, c) > CORNER_TOL_M:
            return None
        corners.append(c)
    c1, c2 = corners
    if np.linalg.norm(c2 - c1) < MIN_SIDE_M:
        return None
    (d1, r1), (d3, r3) = _reach_from(s1, c1), _reach_from(s3, c2)
    if float(d1 @ d3) < math.cos(math.radians(SQUARE_TOL_DEG)):
        return None  # not both to the same side of the edge
    depth = min(r1, r3)
    if depth < MIN_SIDE_M:
        return None
    # The hinge goes towards the flap from the edge, square to the edge, at the shorter side's depth.
    n_in = np.array([-edge.direction[1], edge.direction[0]])
    if n_in @ d1 < 0:
        n_in = -n_in
    h1, h2 = c1 + depth * n_in, c2 + depth * n_in
    edge_dir = -n_in  # hinge -> free edge
    # Order the hinge so its direction is edge_dir x normal (normal = +z of (u, v, n)): (e_v, -e_u).
    want = np.array([edge_dir[1], -edge_dir[0]])
    if (h2 - h1) @ want < 0:
        h1, h2, c1, c2 = h2, h1, c2, c1
    outline = (h1, h2, c2, c1)
    if any(abs(p[0]) > half_size[0] + 1e-9 or abs(p[1]) > half_size[1] + 1e-9 for p in outline):
        return None
    return tuple((float(p[0]), float(p[1])) for p in outline)


def _overlap(a, b) -> bool:
    """Whether two outlines' bounding boxes overlap by more than the corner tolerance."""
    a, b = np.asarray(a), np.asarray(b)
    lo, hi = np.maximum(a.min(0), b.min(0)), np.minimum(a.max(0), b.max(0))
    return bool(np.all(hi - lo > CORNER_TOL_M))


def find_flaps(cuts_uv: Sequence, blanket_size_m: Point, first_id: int = 0) -> list[Flap]:
    """The flaps the cuts free (module docstring), ids from ``first_id`` in the order found.

    Args:
        cuts_uv: the cut polylines in blanket coordinates (m): each (k, 3) ``(u, v, n)`` (``n`` from the
            mid-plane, out of the client: ``Blanket.to_plane``) or (k, 2) ``(u, v)`` (taken as through).
        blanket_size_m: the blanket's ``size`` (u, v extents, m): a flap lies on it.
        first_id: the first id given.

    A flap whose outline overlaps one found before it is left out (four sides cut: a piece cut out,
    found once, hinged along its last side).
    """
    sides = sides_of(cuts_uv)
    half = (blanket_size_m[0] / 2, blanket_size_m[1] / 2)
    found: list[Flap] = []
    for i, edge in enumerate(sides):
        others = [s for k, s in enumerate(sides) if k != i]
        for s1, s3 in itertools.combinations(others, 2):
            outline = _flap_of(edge, s1, s3, half)
            if outline is not None and not any(_overlap(outline, f.outline) for f in found):
                found.append(Flap(first_id + len(found), outline))
    return found


def edge_of_cut_lines(lines_uv: Sequence, blanket_size_m: Point) -> list[tuple[Point, Point]]:
    """The free edges of the flaps straight cut lines would free (each ``[[u, v], [u, v]]``, m): what a
    procedure's fold names before its cuts are made (``sim_server.procedure`` checks it at load)."""
    return [f.edge for f in find_flaps([np.asarray(line, float)[:, :2] for line in lines_uv], blanket_size_m)]
