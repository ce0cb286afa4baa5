"""The wrist force/torque sensor in the Operate tab: its latest reading, its plots and its arrow in 3D.

``P/tm/wrench`` is MuJoCo's convention (``docs/protocol.md``): the wrench the arm side exerts on the
tool, in the sensor frame ``wrist_ft`` (axes those of the blade-tip frame, origin on the tool flange).
The arrow in the 3D view draws its opposite, the **load on the wrist**: the tool's weight and
whatever pushes the tool (a force f on the blade shows as f), rotated from the sensor's telemetered
axes into the world and drawn from the blade tip (the sensor's own origin is inside the wrist's
housing, where an arrow would hide), ``ARROW_M_PER_N`` metres per newton (at most ``ARROW_MAX_M``);
hidden below ``ARROW_MIN_N``.
"""

from __future__ import annotations

import mujoco
import numpy as np

from console import text
from console.panels.base import ConsoleContext, Panel, Snapshot, set_content
from console.plots import WrenchPlots
from era_common.model import SceneModel
from era_common.rotations import wxyz_to_matrix
from era_common.wire import SimInfo

ARROW_M_PER_N = 0.04
ARROW_MAX_M = 0.8
ARROW_MIN_N = 0.2  # below this (the cutter's weight is 0.05 N) no arrow: only noise and weight
ARROW_REDRAW_M = 0.003  # the arrow is re-sent when an end moves this much
ARROW_RGB = (255, 80, 200)
SENSOR_SITE = "wrist_ft"
#: The readout is rewritten every this many refreshes (1 Hz at 20 Hz): each rewrite is a GUI update
#: every open tab applies (a software-WebGL page pays for it), and the plots show the detail.
READOUT_EVERY = 20


def has_wrist_sensor(scene_model: SceneModel) -> bool:
    """Whether the model carries the wrist sensor's site (a model without one: no arrow)."""
    return mujoco.mj_name2id(scene_model.model, mujoco.mjtObj.mjOBJ_SITE, SENSOR_SITE) >= 0


class WrenchPanel(Panel):
    TAB = "Operate"

    def __init__(self, ctx: ConsoleContext):
        super().__init__(ctx)
        gui = ctx.gui
        self.info = None  # SimInfo.wrench, once known
        self.readout = gui.add_html(text.wrench_markdown(None, None))
        self.show_arrow = gui.add_checkbox(
            "Show wrist load arrow", True, hint=f"the load on the wrist in 3D, {ARROW_M_PER_N * 1e3:g} mm per N"
        )
        self.show_arrow.on_update(lambda _e: self._draw(force=True))
        with gui.add_folder("Wrist force/torque (last 60 s)", expand_by_default=False):
            self.plots = WrenchPlots(gui, ctx.client)
        self._has_sensor = has_wrist_sensor(ctx.scene_model)
        self.arrow = ctx.server.scene.add_arrows(
            "/wrist_load",
            np.zeros((1, 2, 3)),
            ARROW_RGB,
            shaft_radius=0.006,
            head_radius=0.015,
            head_length=0.03,
            visible=False,
        )
        self._drawn: np.ndarray | None = None  # the arrow's ends as last sent (2, 3), None while hidden

    def refresh_info(self, info: SimInfo) -> None:
        self.info = info.wrench
        if info.wrench is not None:
            self.plots.set_limits(info.wrench.limit_force_n, info.wrench.limit_torque_nm)

    def refresh(self, snapshot: Snapshot) -> None:
        if snapshot.tick % READOUT_EVERY == 0:  # 1 Hz: the noise would change its digits at every text tick
            set_content(self.readout, text.wrench_markdown(self.ctx.client.latest("wrench"), self.info))
        self.plots.update(snapshot.wall_s)
        self._draw()

    def load_arrow_m(self) -> np.ndarray | None:
        """The arrow's ends (2, 3; world, m) for the latest wrench, from the telemetered blade tip, or
        None when there is none to draw (no sensor, no reading, a load under ``ARROW_MIN_N``)."""
        body, state = self.ctx.client.latest("wrench"), self.ctx.client.state()
        if body is None or state is None or not self._has_sensor:
            return None
        world_R_sensor = wxyz_to_matrix(state["tool"]["wxyz"])  # the sensor's axes are the blade tip's
        world_p_tip = np.asarray(state["tool"]["position"], float)
        load_world_n = -(world_R_sensor @ np.asarray(body["force"], float))
        magnitude = float(np.linalg.norm(load_world_n))
        if not np.isfinite(magnitude) or magnitude < ARROW_MIN_N:
            return None
        length = min(ARROW_MAX_M, ARROW_M_PER_N * magnitude)
        return np.array([world_p_tip, world_p_tip + load_world_n / magnitude * length])

    def _draw(self, force: bool = False) -> None:
        ends = self.load_arrow_m() if self.show_arrow.value else None
        if ends is None:
            if self._drawn is not None or force:
                self.arrow.visible = False
                self._drawn = None
            return
        if not force and self._drawn is not None and np.abs(ends - self._drawn).max() < ARROW_REDRAW_M:
            return
        self.arrow.points = ends[None]
        if self._drawn is None:
            self.arrow.visible = True
        self._drawn = ends

    def close(self) -> None:
        self.plots.close()
