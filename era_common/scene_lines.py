"""Lines drawn into a MuJoCo scene as capsules: the cuts and markings the renderer process draws
(``era_common.render_process``), in a module of MuJoCo and NumPy alone (a bare renderer in
``benchmarks/bench_renderer_memory.py`` draws the same ones).

World frame, metres; colours RGBA 0..1.
"""

from __future__ import annotations

import itertools

import mujoco
import numpy as np

CUT_RGBA = np.array([0.08, 0.05, 0.02, 1.0], dtype=np.float32)
CUT_WIDTH_M = 0.004
#: How far above the blanket's outer face the cuts are drawn (m), so they show on it.
CUT_LIFT_M = 0.0015
#: How far a drawn cut may stand from the recorded one (m): well under a pixel of either camera at its
#: working distance (about 1 mm at 0.5 m), and a tenth of the cut's drawn width.
SIMPLIFY_TOL_M = 2e-4


def simplify_polyline(points, tolerance_m: float = SIMPLIFY_TOL_M) -> np.ndarray:
    """The fewest of ``points`` (k, 3) that keep every dropped point within ``tolerance_m`` of the line
    drawn through the kept ones (Ramer-Douglas-Peucker; the ends always kept). A straight cut sampled every
    2 mm (about 500 points a metre) becomes its two ends: one capsule to draw instead of hundreds, the same
    picture to within a pixel at its edges (``benchmarks/bench_renderer_memory.py``: the heap and the render
    time the capsules cost)."""
    pts = np.asarray(points, dtype=float)
    if len(pts) <= 2:
        return pts
    keep = np.zeros(len(pts), dtype=bool)
    keep[[0, -1]] = True
    spans = [(0, len(pts) - 1)]
    while spans:
        i, j = spans.pop()
        if j - i < 2:
            continue
        a, inner = pts[i], pts[i + 1 : j]
        chord = pts[j] - a
        length = float(np.linalg.norm(chord))
        rel = inner - a
        # Each inner point's distance from the chord (from its start, where the chord has no length).
        dist = np.linalg.norm(np.cross(rel, chord / length) if length > 0.0 else rel, axis=1)
        k = int(np.argmax(dist))
        if dist[k] > tolerance_m:
            keep[i + 1 + k] = True
            spans += [(i, i + 1 + k), (i + 1 + k, j)]
    return pts[keep]


def cut_lift_m(normal, thickness_m: float) -> np.ndarray:
    """The offset (m, world) from a blanket's mid-plane to where its cuts are drawn: its outer face (half
    its ``thickness_m`` along its outward unit ``normal``) and ``CUT_LIFT_M`` beyond."""
    return np.asarray(normal, dtype=float) * (thickness_m / 2 + CUT_LIFT_M)


def add_polylines(
    scene: mujoco.MjvScene, polylines, rgba=CUT_RGBA, width_m: float = CUT_WIDTH_M, lift_m: np.ndarray | None = None
) -> None:
    """Append capsules along each polyline (world frame) to a renderer's scene, as far as room allows."""
    for line in polylines:
        pts = np.asarray(line, dtype=float)
        if lift_m is not None:
            pts = pts + lift_m
        for a, b in itertools.pairwise(pts):
            if scene.ngeom >= scene.maxgeom:
                return
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba)
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, width_m / 2, a, b)
            scene.ngeom += 1
