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
