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

from era_common.model import SceneModel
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
        self._weight_n = float(m.body_subtreemass[self._tool]) * np.asarray(m.opt.gravity, dtype=float)
        self._jacp = np.zeros((3, m.nv))
        self._jacr = np.zeros((3, m.nv))
        self._dof = scene.dof_index

    def torques(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """``J_pᵀ F + J_rᵀ T`` of the wrist site for the sensor's reading less the tool's weight held up
        (world frame, torque about the sensor's origin)."""
        site_R = data.site_xmat[self._site].reshape(3, 3)
        force_s, torque_s = self.scene.wrist_wrench(data)
        lever_m = data.xipos[self._tool] - data.site_xpos[self._site]
        # At rest the sensor reads -weight (held up) and lever x -weight about its origin: take them off.
        force_w = site_R @ force_s + self._weight_n
        torque_w = site_R @ torque_s + np.cross(lever_m, self._weight_n)
        mujoco.mj_jacSite(model, data, self._jacp, self._jacr, self._site)
        return (self._jacp.T @ force_w + self._jacr.T @ torque_w)[self._dof]
