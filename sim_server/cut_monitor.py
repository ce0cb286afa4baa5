"""The cut's force anomaly detector onboard: the wrist sensor's reading turned into the cutting force,
checked every physics tick against the band of ``era_common.cut.force_band``.

**The measured cutting force.** The sensor reads the wrench the arm exerts on the cutter (sensor frame,
``sim_server.wrist_sensor``). What the blanket exerts on the blade is the rest of Newton's second law
for the cutter: ``f_ext = m a - R f_sensor``, with ``m`` the tool's mass and ``a`` its acceleration as
MuJoCo computed it in the last step (``mj_objectAcceleration``, which includes ``-g``: the tool's
weight and its inertial load, both compensated; at the cutter's 19.2 g they are 0.05 N and a few mN,
but a heavier tool's are not). Its component in the blanket plane, ``|f_ext - (f_ext . n) n|``, is the
force the band checks: the normal part is the plunge's, and the plane's magnitude holds the cutting
resistance, the friction and the side force of a yawed disc alike.

**The expectation** starts from the nominal blanket (``sim_server.cutting_force.DEFAULT_MATERIAL``: the
onboard model of a plain blanket, no seams or hard points) at the plan's depth and disc yaw: its force
magnitude over the cut's speeds, fitted with the band's two parameters, is the fit's prior. The speed
along the line is the blade tip's, differenced tick to tick (MuJoCo's positions carry no noise).

Runs on the physics thread, one ``check`` per tick of the cutting phase: 6-10 µs alone, about 35 µs
inside the real tick (x1.12 of a cutting tick; benchmarks/README.md, bench_force.py (d)).
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from era_common.cut.force_band import ForceAnomaly, ForceBand, ForceBandSettings
from era_common.cut.params import CUT_DEPTH_N_M
from era_common.cut.planning import CutPlan
from era_common.model import SceneModel
from sim_server.cutting_force import DEFAULT_MATERIAL, TOOL_BODY, BlanketMaterial, cutting_force_uvn, regularization_mps
from sim_server.wrist_sensor import WristSensor

#: The share of the cut's speed the prior's fit spans (the line's ramp from rest to cruise).
PRIOR_SPEEDS = tuple(0.1 * k for k in range(1, 11))


def nominal_prior(
    plan: CutPlan, scene: SceneModel, material: BlanketMaterial = DEFAULT_MATERIAL
) -> tuple[tuple[float, float], float]:
    """The band's prior ``(theta_c N, theta_v N·s/m)`` and its ``eps`` (m/s) for ``plan`` on a plain blanket.

    The nominal model's in-plane force magnitude at the planned depth and disc yaw, at speeds up to the
    plan's, fitted by least squares with the band's regressors (``ForceBand``)."""
    b = scene.blanket
    depth_m = b.thickness / 2 - CUT_DEPTH_N_M
    grip = min(1.0, max(0.0, depth_m / b.thickness))
    cut_n = material.layers * material.cut_per_layer_n
    at_rest_n = grip * (cut_n * (1 + material.side_ratio) + material.friction_full_depth_n)
    eps = regularization_mps(material, at_rest_n)
    direction_uv = np.array(b.plane_vector(plan.direction)[:2])
    disc_uv = b.plane_vector(plan.world_R_tool[:, 1])[:2]
    rows, forces = [], []
    for share in PRIOR_SPEEDS:
        v = share * plan.speed_mps
        fu, fv, _ = cutting_force_uvn(material, b.thickness, depth_m, (*(v * direction_uv), 0.0), disc_uv)
        s = v / math.sqrt(v * v + eps * eps)
        rows.append((s, v * s))
        forces.append(math.hypot(fu, fv))
    theta, *_ = np.linalg.lstsq(np.array(rows), np.array(forces), rcond=None)
    return (float(theta[0]), float(theta[1])), eps


class CutForceMonitor:
    """Checks one cut's cutting force against its band, tick by tick (``check``).

    Args:
        scene: the scene (the blanket, the cutter body).
        sensor: the wrist sensor the sim reads every tick (its latest ``force_n``).
        plan: the cut (its line, speed, depth, roll).
        settings: the band's tuning.
    """

    def __init__(
        self, scene: SceneModel, sensor: WristSensor, plan: CutPlan, settings: ForceBandSettings | None = None
    ):
        self.scene, self.sensor = scene, sensor
        model = scene.model
        self._model, self._data = model, sensor.data
        self._body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, TOOL_BODY)
        self._mass_kg = float(model.body_subtreemass[self._body])
        self._acc = np.zeros(6)
        self._site = scene.wrist_site
        self._start = [float(x) for x in plan.start_m]
        self._direction = [float(x) for x in plan.direction]
        self._normal = [float(x) for x in scene.blanket.normal]
        prior, eps = nominal_prior(plan, scene)
        self.band = ForceBand(prior, eps, sensor.noise_force_n, settings or ForceBandSettings())
        self._last_along_m: float | None = None
        #: The last tick's measured in-plane cutting force (N) and the tip's distance along the line (m).
        self.force_n = 0.0
        self.along_m = 0.0

    def restart(self) -> None:
        """The line's motion starts again from rest (after a hold): forget the last position."""
        self._last_along_m = None

    def cutting_force_n(self) -> float:
        """The external force on the cutter in the blanket plane (N), from the sensor's latest reading."""
        mujoco.mj_objectAcceleration(self._model, self._data, mujoco.mjtObj.mjOBJ_BODY, self._body, self._acc, 0)
        m, (_, _, _, ax, ay, az) = self._mass_kg, self._acc.tolist()
        r = self._data.site_xmat[self._site].tolist()  # row-major world_R_sensor
        fx, fy, fz = self.sensor.force_n.tolist()
        ex = m * ax - (r[0] * fx + r[1] * fy + r[2] * fz)
        ey = m * ay - (r[3] * fx + r[4] * fy + r[5] * fz)
        ez = m * az - (r[6] * fx + r[7] * fy + r[8] * fz)
        nx, ny, nz = self._normal
        along_n = ex * nx + ey * ny + ez * nz
        return math.sqrt(max(0.0, ex * ex + ey * ey + ez * ez - along_n * along_n))

    def check(self, p_tip_world, dt_s: float) -> ForceAnomaly | None:
        """One tick of the cutting phase: the tip (world, m) and the tick (s); the anomaly, if this is one."""
        (px, py, pz), (sx, sy, sz), (dx, dy, dz) = p_tip_world, self._start, self._direction
        along = (px - sx) * dx + (py - sy) * dy + (pz - sz) * dz
        v = 0.0 if self._last_along_m is None else (along - self._last_along_m) / dt_s
        self._last_along_m = along
        self.force_n, self.along_m = self.cutting_force_n(), along
        return self.band.update(along, v, self.force_n)
