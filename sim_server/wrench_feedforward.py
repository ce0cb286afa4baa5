"""Force feed-forward from the wrist sensor: the joints hold the arm against what the tool feels.

The seed's PID gains are soft for a 5 m arm (joint 1's Kp of 1000 N·m/rad lets the blade tip yield
up to 14 mm per newton at cutting poses), so the blanket's resistance (``sim_server.cutting_force``,
about 1 N) alone would push the tip 2 to 20 mm off the cut line. Like the model feed-forward
(``sim_server.arm``: ``M q̈ + bias``), this adds to the PID's output what the controller can know:
the external wrench on the tool as the wrist sensor measures it, carried to the joints by the
flange's Jacobian, ``τ = J_pᵀ F + J_rᵀ T``. The sensor reads what the arm side exerts on the tool
(``P/tm/wrench``'s convention), which at rest is the tool's weight held up: that part is taken off,
as the model feed-forward's gravity already holds it (what is left is the external load, plus the
19 g tool's own m·a, negligible). With it the PID only corrects what the feed-forward misses.

The reading used is MuJoCo's, noise-free (``SceneModel.wrist_wrench``), from the state MuJoCo computed
in the previous step (one tick, 2 ms, old); the onboard sensor adds 0.02 N σ of noise to it, which
would be about 0.1 N·m on the joints, far below what the PID corrects every tick.
"""

from __future__ import annotations

import mujoco
import numpy as np

from era_common.model import SceneModel, index_of
from sim_server.cutting_force import TOOL_BODY


class WrenchFeedforward:
    """Joint torques (N·m, D-H order) that cancel the external wrench on the tool the wrist sensor reads.

    Args:
        scene: the scene model; it must carry the wrist sensor (``SceneModel.wrist_force_index``).
    """

    def __init__(self, scene: SceneModel):
        if scene.wrist_force_index is None or scene.wrist_torque_index is None:
            raise ValueError("the model has no wrist force/torque sensor to feed forward")
        self.scene = scene
        m = scene.model
        self._site = scene.wrist_site
        self._tool = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, TOOL_BODY)
        #: The tool's weight (N, world): the sensor holds it up at rest (+m|g| upwards).
        self._weight_n = tuple((float(m.body_subtreemass[self._tool]) * np.asarray(m.opt.gravity, float)).tolist())
        f, t = scene.wrist_force_index, scene.wrist_torque_index
        #: ``sensordata`` indices of the force, then the torque (read at once).
        self._index = index_of([*range(f.start, f.stop), *range(t.start, t.stop)])
        self._jac = np.zeros((6, m.nv))  # translational rows, then rotational: mj_jacSite fills both views
        self._jacp, self._jacr = self._jac[:3], self._jac[3:]
        self._dof = scene.dof_index

    def torques(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """``J_pᵀ F + J_rᵀ T`` of the wrist site for the sensor's reading less the tool's weight held up
        (world frame, torque about the sensor's origin). In plain floats but for the one product with the
        Jacobian: this runs every tick (``np.cross`` alone would cost more than all of it)."""
        fx, fy, fz, tx, ty, tz = data.sensordata[self._index].tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = data.site_xmat[self._site].tolist()
        sx, sy, sz = data.site_xpos[self._site].tolist()
        cx, cy, cz = data.xipos[self._tool].tolist()
        lx, ly, lz = cx - sx, cy - sy, cz - sz  # from the sensor's origin to the tool's centre of mass
        wx, wy, wz = self._weight_n
        # At rest the sensor reads -weight (held up) and lever x -weight about its origin: take them off.
        wrench = (
            r00 * fx + r01 * fy + r02 * fz + wx,
            r10 * fx + r11 * fy + r12 * fz + wy,
            r20 * fx + r21 * fy + r22 * fz + wz,
            r00 * tx + r01 * ty + r02 * tz + ly * wz - lz * wy,
            r10 * tx + r11 * ty + r12 * tz + lz * wx - lx * wz,
            r20 * tx + r21 * ty + r22 * tz + lx * wy - ly * wx,
        )
        mujoco.mj_jacSite(model, data, self._jacp, self._jacr, self._site)
        return (np.array(wrench) @ self._jac)[self._dof]
