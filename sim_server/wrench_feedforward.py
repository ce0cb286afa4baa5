"""Force feed-forward from the wrist sensor: the joints hold the arm against what the tool feels.

The seed's PID gains are soft for a 5 m arm (joint 1's Kp of 1000 N·m/rad lets the blade tip yield
up to 14 mm per newton at cutting poses), so the blanket's resistance (``sim_server.cutting_force``,
about 1 N) alone would push the tip 2 to 20 mm off the cut line. Like the model feed-forward
(``sim_server.arm``: ``M q̈ + bias``), this adds to the PID's output what the controller can know:
the external wrench on the tool as the wrist sensor measures it, carried to the joints by the
flange's Jacobian, ``τ = J_pᵀ F + J_rᵀ T``. The sensor reads what the arm side exerts on the tool
(``P/tm/wrench``'s convention): the external load, and the tool's own weight held up and its m·a. All
of it is fed forward: the tool is a body of its own, welded to the flange (``era_common.tools``), so
the model feed-forward (``M q̈ + bias`` of the arm's joints) knows nothing of its mass; the sensor
carries it to the joints instead, whichever tool is in hand (the 0.8 kg blanket tool weighs 2 N),
and nothing with none. With it the PID only corrects what the feed-forward misses.

The reading used is MuJoCo's, noise-free (``SceneModel.wrist_wrench``), from the state MuJoCo computed
in the previous step (one tick, 2 ms, old); the onboard sensor adds 0.02 N σ of noise to it, which
would be about 0.1 N·m on the joints, far below what the PID corrects every tick.
"""

from __future__ import annotations

import mujoco
import numpy as np

from era_common.model import SceneModel, index_of


class WrenchFeedforward:
    """Joint torques (N·m, D-H order) that cancel the wrench on the tool the wrist sensor reads (its load,
    weight and m·a).

    Args:
        scene: the scene model; it must carry the wrist sensor (``SceneModel.wrist_force_index``).
    """

    def __init__(self, scene: SceneModel):
        if scene.wrist_force_index is None or scene.wrist_torque_index is None:
            raise ValueError("the model has no wrist force/torque sensor to feed forward")
        self.scene = scene
        m = scene.model
        self._site = scene.wrist_site
        f, t = scene.wrist_force_index, scene.wrist_torque_index
        #: ``sensordata`` indices of the force, then the torque (read at once).
        self._index = index_of([*range(f.start, f.stop), *range(t.start, t.stop)])
        self._jac = np.zeros((6, m.nv))  # translational rows, then rotational: mj_jacSite fills both views
        self._jacp, self._jacr = self._jac[:3], self._jac[3:]
        self._dof = scene.dof_index

    def torques(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """``J_pᵀ F + J_rᵀ T`` of the wrist site for the sensor's reading (world frame, torque about the
        sensor's origin). In plain floats but for the one product with the Jacobian: this runs every tick."""
        fx, fy, fz, tx, ty, tz = data.sensordata[self._index].tolist()
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = data.site_xmat[self._site].tolist()
        wrench = (
            r00 * fx + r01 * fy + r02 * fz,
            r10 * fx + r11 * fy + r12 * fz,
            r20 * fx + r21 * fy + r22 * fz,
            r00 * tx + r01 * ty + r02 * tz,
            r10 * tx + r11 * ty + r12 * tz,
            r20 * tx + r21 * ty + r22 * tz,
        )
        mujoco.mj_jacSite(model, data, self._jacp, self._jacr, self._site)
        return (np.array(wrench) @ self._jac)[self._dof]
