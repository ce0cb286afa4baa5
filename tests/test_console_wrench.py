"""The wrist sensor in the console against a real sim: the reading, its plots and the load arrow in 3D."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from console.app import ConsoleApp
from console.panels.wrench import ARROW_M_PER_N
from era_common.link_settings import LinkSettings
from tests.helpers import client_for, eventually, running_server

pytestmark = [pytest.mark.realtime]


def test_a_push_on_the_tool_reads_in_the_console_plots_and_shows_as_the_load_arrow():
    with running_server(LinkSettings(0.1, 0.1), cameras=False) as (server, ep), client_for(ep) as client:
        app = ConsoleApp(client, port=0)
        try:
            panel = app.wrench
            eventually(lambda: panel.info is not None and client.latest("wrench") is not None, 30, "the sensor")
            assert panel.info.frame == "wrist_ft"
            eventually(lambda: "Wrist: |F| 0." in panel.readout.content, 10, "the cutter's weight, 0.05 N, read")
            assert not panel.arrow.visible  # 0.05 N of weight: no arrow
            cutter = mujoco.mj_name2id(server.sim.model, mujoco.mjtObj.mjOBJ_BODY, "cutter")
            push_n = np.array([0.0, 0.0, 5.0])  # world frame, at the cutter's centre of mass
            server.sim.data.xfrc_applied[cutter, :3] = push_n

            def load_shown() -> bool:
                body = client.latest("wrench")
                return body is not None and abs(np.linalg.norm(body["force"]) - 5.0) < 0.3 and panel.arrow.visible

            eventually(load_shown, 20, "a 5 N push read and drawn")
            ends = np.asarray(panel.arrow.points)[0]
            direction = (ends[1] - ends[0]) / np.linalg.norm(ends[1] - ends[0])
            assert direction @ (push_n / 5.0) > 0.99, direction  # the load on the wrist: the push's way
            assert np.linalg.norm(ends[1] - ends[0]) == pytest.approx(5.0 * ARROW_M_PER_N, rel=0.1)
            eventually(lambda: "|F| 5.0" in panel.readout.content or "|F| 4.9" in panel.readout.content, 10, "readout")
            # The plots: the force norm near 5 N, the onboard limit drawn.
            eventually(lambda: panel.plots.update() > 0 or len(panel.plots.plots[0].sent[0]) > 2, 10, "the plots")
            eventually(lambda: np.nanmax(panel.plots.plots[0].sent[4]) > 4.7, 10, "the force norm plotted")
            assert np.nanmax(panel.plots.plots[0].sent[5]) == panel.info.limit_force_n
            server.sim.data.xfrc_applied[cutter, :3] = 0.0
            eventually(lambda: not panel.arrow.visible, 20, "the arrow gone with the push")
        finally:
            app.close()
