"""The wrist force/torque sensor onboard: MuJoCo's reading of the model's sensor, plus our noise.

MuJoCo computes the ``force`` and ``torque`` sensors on the ``wrist_ft`` site every step (the wrench
the arm side exerts on the cutter, in the site frame, about its origin: ``SceneModel.wrist_wrench``)
and stores a ``noise`` attribute it does not apply. ``WristSensor.read`` takes that reading and adds
white Gaussian noise of the configured σ per axis (``era_common.wrench_settings``), seeded, so a run
with a seed is repeatable. Everything onboard that looks at the wrench (the safety limit, the
telemetry) reads this one measured value, as a real controller reads its real sensor.
"""

from __future__ import annotations

import mujoco
import numpy as np

from era_common.model import WRIST_SITE, SceneModel, index_of
from era_common.wire import Wrench, WrenchReading
from era_common.wrench_settings import WrenchSettings

#: Stream of the noise generator under a server's seed (the link uses the seed itself).
NOISE_STREAM = 23


class WristSensor:
    """The measured wrench of ``data`` (one ``read()`` per physics tick).

    Args:
        scene: the scene model (it must carry the wrist sensor).
        data: the simulation's data, read after each step.
        settings: σ of the noise (N, N·m).
        seed: the noise's seed (None: a fresh one).

    Attributes:
        force_n, torque_nm: the latest measured force (N) and torque (N·m), sensor frame.
    """

    frame = WRIST_SITE

    def __init__(self, scene: SceneModel, data: mujoco.MjData, settings: WrenchSettings, seed: int | None = None):
        if scene.wrist_force_index is None or scene.wrist_torque_index is None:
            raise ValueError("the model has no wrist force/torque sensor (era_common/assets/build.py writes it)")
        self.scene, self.data = scene, data
        #: σ of the noise per force axis (N): what a detector on this reading must tolerate.
        self.noise_force_n = float(settings.noise_force_n)
        self._sigma = np.repeat([settings.noise_force_n, settings.noise_torque_nm], 3)
        self._rng = np.random.default_rng(None if seed is None else [seed, NOISE_STREAM])
        self._wrench = np.zeros(6)  # force (N), torque (N·m): one array, one addition per tick
        f, t = scene.wrist_force_index, scene.wrist_torque_index
        #: ``sensordata`` indices of force then torque (those of ``SceneModel.wrist_wrench``), read at once.
        self._index = index_of([*range(f.start, f.stop), *range(t.start, t.stop)])

    @property
    def force_n(self) -> np.ndarray:
        return self._wrench[:3]

    @property
    def torque_nm(self) -> np.ndarray:
        return self._wrench[3:]

    def read(self) -> None:
        """Take this tick's reading: MuJoCo's noise-free wrench (``SceneModel.wrist_wrench``: computed in
        the step, from the state at its start) plus the noise."""
        self._wrench = self.data.sensordata[self._index] + self._rng.standard_normal(6) * self._sigma

    def reading(self) -> WrenchReading:
        """The latest measured wrench as an event carries it."""
        return WrenchReading(
            frame=self.frame, force_n=tuple(self.force_n.tolist()), torque_nm=tuple(self.torque_nm.tolist())
        )

    def telemetry(self) -> Wrench:
        """The latest measured wrench as ``P/tm/wrench`` (``seq`` and ``stamp`` set when queued)."""
        return Wrench(
            sim_time_s=float(self.data.time),
            frame=self.frame,
            force_n=tuple(self.force_n.tolist()),
            torque_nm=tuple(self.torque_nm.tolist()),
        )
