"""A held cut on a real sim with a hard point under the line: answered over the wire by its holder only,
naming its id, and in the console in real Chromium: the prompt says why and what the arm proposes,
Resume cut and Abort cut answer the hold, Start waits for the answer."""

from __future__ import annotations

import contextlib

import pytest

from console.app import ConsoleApp
from era_common.cut import plan_cut
from era_common.link_settings import LinkSettings
from era_common.model import SceneModel
from era_common.zenoh_session import ZenohOptions
from sim_server.config import ServerConfig
from sim_server.server import SimServer
from tests.browser import chromium_page, click_until, require_chromium, show_tab
from tests.helpers import answer, client_for, eventually, free_port
from tests.test_cut_holds import HARD_POINT, LINE_UV

pytestmark = [pytest.mark.realtime]

DELAY_S = 0.25


@contextlib.contextmanager
def server_above_the_line(scene: SceneModel):
    """A sim server (hard point under ``LINE_UV``, 3x real time, cameras off) whose arm starts at the
    line's pre-stand-off, so a cut comes to the blanket in seconds; yields (server, endpoint, line)."""
    b = scene.blanket
    (u0, v0), (u1, v1) = LINE_UV
    line = b.from_plane([u0, v0, 0.0]), b.from_plane([u1, v1, 0.0])
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    config = ServerConfig(
        link=LinkSettings(DELAY_S, DELAY_S),
        zenoh=ZenohOptions(mode="peer", listen=[endpoint]),
        speed=3.0,
        cameras=False,
        blanket_features=(HARD_POINT,),
    )
    server = SimServer(config, scene=scene)
    server.sim.reset(plan_cut(*line, 0.1, scene).q_pre_standoff)
    server.start()
    server.serve_in_thread()
    try:
        yield server, endpoint, line
    finally:
        server.stop()


def held(client, after_hold: int = 0) -> dict | None:
    """The task's hold once the arm holds on it (phase ``held``) and its id is above ``after_hold``."""
    task = client.task() or {}
    hold = task.get("hold")
    return hold if task.get("phase") == "held" and hold and hold["hold"] > after_hold else None


@pytest.mark.browser
def test_a_hold_is_answered_by_its_holder_only_with_resume_then_abort_from_the_page(scene):
    require_chromium()
    with (
        server_above_the_line(scene) as (_server, ep, line),
        client_for(ep) as console_client,
        client_for(ep) as other,
    ):
        app = ConsoleApp(console_client, port=0)
        try:
            eventually(lambda: app.ctx.telemetry_live and other.task() is not None, 30, "telemetry")
            refused = answer(other, other.resume_cut(1))
            assert "no cut is running: hold 1 is not current" in refused["message"], refused
            assert console_client.claim_authority()["granted"]
            console_operator = console_client.operator
            with chromium_page(app.url, 1366, 768) as page:
                show_tab(page, "Operate")
                assert not app.operate.resume_button.visible and not app.operate.hold_prompt.visible
                assert answer(console_client, console_client.start_cut(*line))["code"] == "accepted"
                first = eventually(lambda: held(other), 60, "the cut held at the hard point")
                event = next(e for e in other.events() if e["code"] == "cut_hold")
                assert event["hold"]["hold"] == first["hold"] and event["level"] == "warning"
                assert first["reason"] == "force_high" and first["proposal"] == "abort"
                assert other.task()["cut_force_band"][1] == pytest.approx(first["band"][1])
                # The other side of the rule: a non-holder, and a resume of another hold, change nothing.
                for client, hold_id, reason in (
                    (other, first["hold"], f"command authority is held by '{console_operator}'"),
                    (console_client, first["hold"] + 1, f"hold {first['hold'] + 1} is not the current one"),
                ):
                    refused = answer(client, client.resume_cut(hold_id))
                    assert refused["code"] == "rejected" and reason in refused["message"], refused
                assert held(other) == first  # nothing moved
                # The cut's force plot: the measured force over the band's top, the band drawn.
                plot = app.operate.cut_plots.force_plot

                def plotted() -> bool:
                    app.operate.cut_plots.update()
                    return len(plot.sent[0]) > 2 and max(plot.sent[1]) > first["band"][1]

                eventually(plotted, 20, "the force over its band plotted")
                assert plot.sent[4][-1] == pytest.approx(first["band"][1], rel=0.05)  # the band it held on
                # The page: the prompt, Start waiting, then the operator's answers with the buttons.
                page.wait_for_selector(f".era-hold >> text=hold {first['hold']}", timeout=30_000)
                prompt = page.locator(".era-hold").inner_text()
                assert "force above its band" in prompt and "It proposes Abort cut" in prompt, prompt
                assert "hard point" in prompt
                page.wait_for_selector("text=the cut is held: answer it with Resume cut or Abort cut", timeout=20_000)
                assert page.get_by_role("button", name="Start autonomous cut", exact=True).is_disabled()


                click_until(page, "Resume cut", lambda: (other.task() or {}).get("state") == "cutting")
                # (a loaded page may take a second click, which answers the next hold: find this one's)
                accepted = [e for e in other.events() if e["code"] == "accepted"]
                resumed = next(e for e in accepted if f"hold {first['hold']} resumed" in e["message"])
                assert resumed["ref"]["operator"] == console_operator
                second = eventually(lambda: held(other, first["hold"]), 60, "held again: the hard point climbs")
                page.wait_for_selector(f".era-hold >> text=hold {second['hold']}", timeout=30_000)
                click_until(page, "Abort cut", lambda: (other.task() or {}).get("state") in ("retract", "aborted"))
                eventually(lambda: (other.task() or {}).get("state") == "aborted", 60, "aborted: retracted")
                page.wait_for_selector(".era-hold", state="hidden", timeout=30_000)
                assert not app.operate.resume_button.visible
                refused = answer(console_client, console_client.resume_cut(second["hold"]))
                assert "no cut is running" in refused["message"], refused
        finally:
            console_client.release_authority()
            app.close()
