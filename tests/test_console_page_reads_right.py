"""Issue 21, items 6 and 9, in Chromium at 1366x768, from the operator's side: the console page (an
in-process ``ConsoleApp`` on a real sim) with its plots read from uPlot's own chart objects, its
texts from the DOM, and the initial camera from viser's client handle."""

from __future__ import annotations

import math

import numpy as np
import pytest

from console.app import ConsoleApp
from console.scene import FRAMED_NDC, project_ndc
from era_common.gl import is_software_gl
from era_common.link_settings import LinkSettings
from era_common.model import Blanket
from tests.browser import chromium_page, require_chromium, show_tab
from tests.helpers import answer, client_for, eventually, running_server

pytestmark = [pytest.mark.browser, pytest.mark.realtime]

#: The sim runs 3x real time: the cut's approach, descent and plunge (16 s of sim time before the
#: deviation plot has its first point) take a third of the wall time. What is read here is the page.
SPEED = 3.0

#: A page function (arg: a plot's title): what uPlot holds for it (viser's test point), or null.
CHART = """(title) => {
    const entry = Object.values(window.__viserTestpoints?.uplots || {})
        .find((t) => t.chart.root.querySelector('.u-title')?.textContent === title);
    if (!entry) return null;
    const c = entry.chart;
    // uPlot draws axis labels on its canvas: one fits when its text is no longer than its side of the plot area.
    const ctx = document.createElement('canvas').getContext('2d');
    const labels = c.axes.filter((a) => a.label).map((a) => {
        ctx.font = Array.isArray(a.labelFont) ? a.labelFont[0] : a.labelFont;
        return {text: a.label, width: ctx.measureText(a.label).width,
                room: (a.side % 2 ? c.bbox.height : c.bbox.width) / devicePixelRatio};
    });
    return {x: [c.scales.x.min, c.scales.x.max], y: [c.scales.y.min, c.scales.y.max],
            finite: c.data.slice(1).map((s) => Array.from(s).filter(Number.isFinite).length),
            ticks: c.axes.map((a) => a._values), labels};
}"""


def chart(page, title: str):
    """What uPlot holds for the plot ``title``, once it has drawn its axes (their tick labels), else None."""
    held = page.evaluate(CHART, title)
    return held if held and all(ticks is not None for ticks in held["ticks"]) else None


def test_plots_read_right_events_speak_degrees_and_the_small_things(tmp_path):
    require_chromium()
    with (
        running_server(LinkSettings(0.0, 0.0), cameras=False, speed=SPEED) as (_sim, endpoint),
        client_for(endpoint) as console_client,
        client_for(endpoint) as operator,
    ):
        app = ConsoleApp(console_client, port=0)
        app.events.recorder.folder.value = str(tmp_path)
        clients = []
        app.server.on_client_connect(clients.append)
        try:
            eventually(lambda: operator.state() is not None, 20, "telemetry")
            with chromium_page(app.url, 1366, 768) as page:
                page.wait_for_selector("text=Telemetry live", timeout=60_000)

                # 9: the initial view frames the arm (its box) where the panel and the panes leave room.
                camera = eventually(lambda: clients and clients[0].camera, 30, "a client camera")
                eventually(
                    lambda: np.allclose(camera.look_at, app.server.initial_camera.look_at, atol=1e-3), 30, "camera"
                )
                ndc = project_ndc(
                    app.scene.arm_extent_points(), camera.position, camera.look_at, camera.fov, 1366 / 768
                )
                (x0, x1), (y0, y1) = FRAMED_NDC
                assert np.all((ndc[:, 0] >= x0 - 0.02) & (ndc[:, 0] <= x1 + 0.02)), ndc
                assert np.all((ndc[:, 1] >= y0 - 0.02) & (ndc[:, 1] <= y1 + 0.02)), ndc
                assert np.ptp(ndc[:, 1]) > 0.6 * (y1 - y0)  # framed, not a speck

                # Issue 27: this tab (software WebGL) said so and got the cheap 3D view; a GPU's tab would not.
                tab = page.wait_for_function("() => window.eraTabGl", timeout=60_000).json_value()
                client_id = clients[0].client_id
                assert tab["client"] == client_id and tab["cheap"], tab
                assert is_software_gl(tab["renderer"]) and app.tab_cost.decisions()[client_id] == tab
                gpu = "ANGLE (NVIDIA, NVIDIA GeForce RTX 3070 Direct3D11 vs_5_0 ps_5_0, D3D11)"
                assert app.tab_cost.report({"client": [str(client_id)], "renderer": [gpu]})[1]["cheap"] is False
                assert app.tab_cost.report({"client": ["999"], "renderer": [gpu]})[0] == "404 Not Found"
                assert app.tab_cost.report({"client": ["x"], "renderer": [gpu]})[0] == "400 Bad Request"
                assert app.tab_cost.report({"client": [str(client_id)], "renderer": ["a\x00b"]})[0] == "400 Bad Request"

                # 9: the software-WebGL notice can be dismissed for good (this Chromium renders in software).
                page.locator("#era-webgl-dismiss").click(timeout=60_000)
                assert page.evaluate("() => localStorage.getItem('era.softwareWebglNotice')") == "dismissed"
                page.get_by_text("Software WebGL rendering detected").wait_for(state="detached", timeout=10_000)
                page.reload(wait_until="domcontentloaded")
                page.wait_for_function("() => window.eraSoftwareWebglNoticeClosed === true", timeout=60_000)
                # Closed by the page script on load: gone once its close animation ends, never shown for long.
                page.get_by_text("Software WebGL rendering detected").wait_for(state="detached", timeout=10_000)

                # 6: an out-of-limits target's rejection, in the page's degrees (the sim's radians on hover).
                seq = operator.move_joints([2.0, 0, 0, 0, 0, 0])
                operator.wait_for_event("rejected", ref_seq=seq, timeout=20)
                show_tab(page, "Events")
                row = page.locator(".era-event", has_text="outside the limits (°): joint1=114.6 not in [")
                row.first.wait_for(timeout=30_000)
                assert "(rad): joint1=2 not in" in row.first.get_attribute("title")

                # 9: End recording is grey, not a second red Stop.
                page.get_by_role("button", name="Record", exact=True).click(timeout=30_000)
                end = page.get_by_role("button", name="End recording", exact=True)
                end.wait_for(timeout=30_000)
                colour = end.evaluate("(b) => getComputedStyle(b).backgroundColor")
                stop = page.get_by_role("button", name="Stop (Esc)").evaluate(
                    "(b) => getComputedStyle(b).backgroundColor"
                )
                r, g, b = (int(v) for v in colour[colour.index("(") + 1 : colour.index(")")].split(",")[:3])
                assert colour != stop and max(r, g, b) - min(r, g, b) < 40, (colour, stop)  # a grey
                end.click()
                page.get_by_role("button", name="Record", exact=True).wait_for(timeout=30_000)

                # 9: the Joints tab says whose each pose is.
                show_tab(page, "Joints")
                page.get_by_text("telemetered (°)").wait_for(timeout=30_000)
                page.get_by_text("arm's target (°, sent)").wait_for(timeout=10_000)
                assert "ghost" in page.locator("p", has_text="Sliders =").first.inner_text()

                # 6: a cut: its deviation plot has a curve, its ticks read apart, its labels whole.
                show_tab(page, "Operate")
                page.get_by_text("Cut plots", exact=True).click()
                blanket = Blanket.from_json(operator.info()["blanket"])
                line = [blanket.from_plane(np.array([u, 0.05, 0.0])) for u in (-0.15, 0.15)]
                seq = operator.start_cut(*line, 0.1)
                assert answer(operator, seq)["code"] == "accepted"
                title = "Cut: lateral deviation"
                seen = eventually(
                    lambda: (c := chart(page, title)) and min(c["finite"]) >= 5 and c, 180, "a deviation curve"
                )
                assert all(math.isfinite(v) for v in seen["x"] + seen["y"]), seen
                y_ticks = seen["ticks"][1]
                assert len(y_ticks) >= 3 and len(set(y_ticks)) == len(y_ticks), seen
                assert seen["y"][0] <= 0.0 and seen["y"][1] > 0.0
                unit = app.operate.cut_plots.deviation_unit.symbol
                assert [lab["text"] for lab in seen["labels"]] == ["s since the cut started", f"deviation ({unit})"]
                assert all(lab["width"] <= lab["room"] for lab in seen["labels"]), seen["labels"]
                x_ticks = seen["ticks"][0]
                assert len(x_ticks) >= 2 and len(set(x_ticks)) == len(x_ticks), seen
                page.screenshot(path=str(tmp_path / "cut.png"))

                # 6: the link's age plot: clock ticks apart, the y label whole.
                show_tab(page, "Link")
                age = eventually(
                    lambda: (c := chart(page, "Telemetry age (joint_states, s)")) and c["finite"][0] >= 5 and c,
                    60,
                    "an age curve",
                )
                assert all(len(t) == 8 and t[2] == ":" for t in age["ticks"][0]), age  # HH:MM:SS
                assert len(set(age["ticks"][0])) == len(age["ticks"][0]) and len(set(age["ticks"][1])) >= 2, age
                assert [lab["text"] for lab in age["labels"]] == ["age (s)"]
                assert all(lab["width"] <= lab["room"] for lab in age["labels"]), age["labels"]
        finally:
            operator.stop()
            app.close()
