"""The Procedure tab on a real sim (a hard point under the line) in real Chromium: a procedure built
with the buttons from the Operate tab's line, checked on the ground and uploaded, started, its gate
answered with Go and its cut's force hold with Skip, the banner saying when the arm waits."""

from __future__ import annotations

import pytest

from console.app import ConsoleApp
from tests.browser import chromium_page, click_until, require_chromium, show_tab, wait_enabled
from tests.helpers import client_for, eventually
from tests.test_console_holds import server_above_the_line
from tests.test_cut_holds import LINE_UV

pytestmark = [pytest.mark.realtime]


@pytest.mark.browser
def test_a_procedure_built_with_the_buttons_runs_and_its_holds_are_answered_from_the_page(scene):
    require_chromium()
    with (
        server_above_the_line(scene) as (_server, ep, _line),
        client_for(ep) as console_client,
        client_for(ep) as other,
    ):
        app = ConsoleApp(console_client, port=0)
        try:
            eventually(lambda: app.ctx.telemetry_live and other.procedure() is not None, 30, "telemetry")
            for name, uv in zip(("start", "end"), LINE_UV, strict=True):
                app.operate.gizmo.set_uv(name, uv)
            app.operate.gizmo.request_check()
            eventually(lambda: app.ctx.cut_line is not None and app.ctx.cut_line[3], 60, "the line checked")
            with chromium_page(app.url, 1366, 768) as page:
                show_tab(page, "Procedure")


                click_until(page, "Add wait", lambda: len(app.procedure.steps) == 1)
                click_until(page, "Add cut: the Operate tab's line", lambda: len(app.procedure.steps) == 2)
                app.procedure.autonomy.value = "anomaly"
                page.wait_for_selector("text=cut 0.350 m at 0.1 m/s", timeout=20_000)
                # The whole procedure on the ghost first (nothing sent): the wait, then the cut's phases.
                click_until(page, "Preview on the ghost", lambda: app.ctx.previewing)
                page.wait_for_selector("text=/Preview: step [01]/", timeout=30_000)
                # What it plays: the wait, then the cut's phases (at 5x the plunge lasts less than a page's frame
                # under load, so the plan is read rather than the line that shows it).
                frames, error = app.procedure.ground_plan(list(app.procedure.steps), app.ctx.telemetered_q())
                phases = [phase for _t, phase, *_rest in frames]
                assert error is None and phases[1] == "step 0: wait (the arm waits)", (error, phases)
                assert "step 1: plunge" in phases and phases.index("step 1: plunge") > 1, phases
                eventually(lambda: not app.ctx.previewing, 120, "the preview played to its end")
                page.wait_for_selector("text=/Preview: step/", state="detached", timeout=30_000)
                assert other.procedure()["state"] == "none"
                click_until(page, "Check and upload", lambda: (other.procedure() or {}).get("state") == "loaded")
                loaded = other.procedure()
                assert [s["kind"] for s in loaded["steps"]] == ["wait", "cut"]
                assert [s["gated"] for s in loaded["steps"]] == [True, False]
                page.wait_for_selector("text=Checked on the ground: 2 steps", timeout=20_000)
                wait_enabled(page, "Start procedure")  # the load's state reached the page
                click_until(page, "Start procedure", lambda: (other.procedure() or {}).get("state") == "held")
                gate = other.procedure()["hold"]
                assert gate["reason"] == "gate"
                page.wait_for_selector(f".era-procedure-hold >> text=hold {gate['hold']} · gate", timeout=30_000)
                page.wait_for_selector("#era-waiting >> text=The arm waits for the ground: procedure", timeout=30_000)
                click_until(page, "Go", lambda: (other.procedure() or {}).get("state") == "running")
                eventually(
                    lambda: (other.procedure() or {}).get("state") == "held"
                    and other.procedure()["hold"]["reason"] == "force_high",
                    60,
                    "the cut held at the hard point, the procedure with it",
                )
                hard = other.procedure()["hold"]
                page.wait_for_selector(f".era-procedure-hold >> text=hold {hard['hold']} · force_high", timeout=30_000)
                eventually(lambda: other.task()["phase"] == "held", 20, "at rest on the line")
                click_until(page, "Skip step", lambda: (other.procedure() or {}).get("state") != "held")
                eventually(lambda: other.procedure()["state"] == "done", 60, "the procedure done")
                assert [s["state"] for s in other.procedure()["steps"]] == ["done", "skipped"]
                page.wait_for_selector("#era-waiting", state="detached", timeout=30_000)
                page.wait_for_selector("text=skipped", timeout=20_000)
        finally:
            app.close()
