"""The operator is never misled (issue 21, items 1, 2 and 4): a replay reads REPLAY with its controls and
every command control off; with no telemetry the command controls are off with the reason and a click
sends nothing; a running cut disables Start. Real sim, real ``era-record``/``era-replay``, real
Zenoh on loopback, the console in real headless Chromium."""

from __future__ import annotations

import contextlib
import json
import os
import threading
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from console.app import ConsoleApp
from console.panels.base import ConsoleContext
from console.panels.operate import lies_along
from console.text import banner_html
from era_client import TeleopClient
from era_common.link_settings import LinkSettings
from era_common.zenoh_session import ZenohOptions
from sim_server.config import ServerConfig
from sim_server.server import SimServer
from tests.browser import chromium_page, require_chromium, show_tab, slider
from tests.helpers import client_for, eventually, free_port, running_server
from tests.test_recorder import program as recorder  # python -m recorder ..., output collected

SHOTS = os.environ.get("ERA_GUARD_SHOTS")  # a folder: screenshots of each state, to look at


def shot(page, name: str) -> None:
    if SHOTS:
        page.screenshot(path=str(Path(SHOTS) / f"{name}.png"))


def button(page, name: str):
    return page.get_by_role("button", name=name)


@pytest.mark.unit
def test_a_line_lies_along_a_cut_within_the_tolerance_and_a_parallel_one_does_not():
    cut = [[0.0, -0.2, 1.0], [0.0, 0.0, 1.0005], [0.0, 0.2, 1.0]]  # a cut with a 0.5 mm kink
    assert lies_along([0, -0.2, 1], [0, 0.2, 1], [cut], 0.005, 0.9)
    assert lies_along([0, -0.1, 1.003], [0, 0.1, 1.003], [cut], 0.005, 0.9)  # a part of it, 3 mm off
    assert not lies_along([0, -0.2, 1.01], [0, 0.2, 1.01], [cut], 0.005, 0.9)  # parallel, 1 cm off
    assert not lies_along([0, -0.2, 1], [0, 0.6, 1], [cut], 0.005, 0.9)  # half of it beyond the cut
    assert not lies_along([0, -0.2, 1], [0, 0.2, 1], [], 0.005, 0.9)


@pytest.mark.browser
@pytest.mark.process
@pytest.mark.realtime
def test_a_replay_says_replay_commands_nothing_and_the_page_pauses_and_seeks_it(tmp_path):
    require_chromium()
    path = tmp_path / "short.mcap"
    with contextlib.ExitStack() as stack:  # holds the browser, started while the recording runs
        with running_server(LinkSettings(0.1, 0.1), cameras=False) as (_server, ep), client_for(ep) as client:
            client.wait_for(lambda c: c.state() is not None, timeout=30)
            with recorder("record", "-o", str(path), "--connect", ep, "--duration", "6") as rec:
                rec.wait_line("era-record: recording")
                client.move_joints([0.3, 0.0, 0.0, 0.0, 0.0, 0.0])
                page = stack.enter_context(chromium_page("about:blank", 1366, 768))
                rec.proc.wait(timeout=60)
        replay_ep = f"tcp/127.0.0.1:{free_port()}"
        with (
            recorder("replay", str(path), "--listen", replay_ep, "--loop") as replay,
            client_for(replay_ep, prefix="replay") as wire,
        ):
            replay.wait_line("era-replay: playing")
            # On the wire: speed and seek through the SDK; a bad value is logged and changes nothing.
            status = eventually(lambda: _status(wire), 10, "a replay status")
            assert status["speed"] == 1 and status["file"] == str(path)
            wire.set_replay_speed(2)
            eventually(lambda: wire.replay_status()["speed"] == 2, 10, "speed 2")
            wire.set_replay_speed(-1)
            replay.wait_line("ignored speed on replay/replay/control: speed must be a number within 0..1000")
            assert wire.replay_status()["speed"] == 2
            wire.wait_for(lambda c: c.state() is not None and c.state()["original_stamp"] - _first_stamp(path) > 3, 20)
            seq_before, stamp_before = wire.state()["seq"], wire.state()["stamp"]
            wire.seek_replay(0.5)
            eventually(lambda: wire.replay_status()["position_s"] < 2.0, 10, "the playhead back near 0.5 s")
            # After a seek backwards seq goes back, stamps go on (shifted to the replay's clock): the
            # client takes the samples by arrival, so it shows them (nothing dropped as old).
            wire.wait_for(lambda c: c.state()["seq"] < seq_before, 10)
            assert wire.state()["stamp"] > stamp_before
            wire.seek_replay(99.0)
            replay.wait_line("ignored seek on replay/replay/control: position_s must be a number within 0.000..")

            console_client = client_for(replay_ep, prefix="replay")
            app = ConsoleApp(console_client, port=0)
            try:
                eventually(lambda: app.ctx.replay is not None, 20, "the console sees the replay")
                page.goto(app.url, wait_until="domcontentloaded", timeout=60_000)
                banner = page.locator("#era-replay-banner")
                banner.wait_for(timeout=60_000)
                eventually(
                    lambda: "short.mcap" in banner.inner_text() and " s · ×2" in banner.inner_text(), 30, "the banner"
                )
                # The page's replay controls drive R/replay/status (paused first: a still arm keeps
                # the software-rendered page responsive for the rest).
                button(page, "Pause replay").click()
                eventually(lambda: wire.replay_status()["state"] == "paused", 10, "paused from the page")
                eventually(lambda: "PAUSED" in banner.inner_text(), 20, "the banner says paused")
                stop = button(page, "Stop (Esc)")
                eventually(stop.is_disabled, 30, "Stop disabled")
                # The floating STOP over the panes is off with it, and looks it (grey, not red).
                floating = page.locator("#era-stop")
                eventually(floating.is_disabled, 10, "the floating STOP disabled")
                grey = floating.evaluate("(b) => getComputedStyle(b).backgroundColor")
                assert grey == "rgb(74, 77, 82)", grey
                # Operate is the first tab: Start and Abort disabled, each with the reason beside it.
                eventually(button(page, "Start autonomous cut").is_disabled, 10, "Start disabled")
                eventually(button(page, "Abort cut").is_disabled, 10, "Abort disabled")
                reasons = page.locator(".era-block:visible", has_text="replay of short.mcap")
                eventually(lambda: reasons.count() >= 3, 10, "the reasons beside Stop, Start and Abort")
                shot(page, "replay-operate")
                timeline = slider(page, "Time in recording (s)")
                timeline.focus()
                timeline.press("Home")
                shot(page, "replay-seek")
                eventually(lambda: wire.replay_status()["position_s"] == 0.0, 20, "seeked to 0 from the page")
                assert wire.replay_status()["state"] == "paused"
                eventually(lambda: "0.0 / " in banner.inner_text(), 20, "the banner at 0.0 s")
                # A seek while paused shows the recording there at once, not only once resumed.
                first_s = _first_stamp(path)
                wire.seek_replay(1.0)
                for reader in (wire, console_client):
                    eventually(lambda c=reader: 0.0 <= c.state()["original_stamp"] - first_s <= 1.0, 20, "a 1 s still")
                # Still paused (the playhead itself is not checked here: a busy page may send its own
                # slider's seek late, and the page's seek is checked above).
                assert wire.replay_status()["state"] == "paused"
                show_tab(page, "Joints")
                eventually(button(page, "Apply joint targets").is_disabled, 10, "Apply disabled")
                shot(page, "replay-paused")
                button(page, "Resume replay").click()
                eventually(lambda: wire.replay_status()["state"] == "playing", 10, "resumed from the page")
                eventually(lambda: wire.replay_status()["position_s"] > 0.5, 10, "playing on")
            finally:
                app.close()
                console_client.close()


def _status(client: TeleopClient) -> dict | None:
    """The replay's status, None while it does not answer yet (its queryable is declared after its
    first line is printed)."""
    try:
        return client.replay_status(timeout=0.5)
    except TimeoutError:
        return None


def _first_stamp(path: Path) -> float:
    """The first joint state's stamp in the recording (its clock)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=["era/tm/joint_states"]):
            return json.loads(message.data)["stamp"]
    raise AssertionError("no joint state recorded")


@pytest.mark.browser
@pytest.mark.process
@pytest.mark.realtime
def test_with_no_telemetry_commands_are_off_until_it_comes_and_a_running_cut_disables_start():
    require_chromium()
    console_ep = f"tcp/127.0.0.1:{free_port()}"
    console_client = TeleopClient(ZenohOptions(mode="peer", listen=[console_ep]))
    app = ConsoleApp(console_client, port=0)
    server = None
    try:
        with client_for(console_ep) as listener:
            sent: list[tuple[str, dict]] = []
            lock = threading.Lock()

            def on_tc(sample) -> None:
                with lock:
                    sent.append((str(sample.key_expr), json.loads(sample.payload.to_bytes())))

            tc_sub = listener.session.declare_subscriber("era/tc/**", on_tc)
            with chromium_page(app.url, 1366, 768) as page:
                page.wait_for_selector("text=NO TELEMETRY", timeout=60_000)
                show_tab(page, "Joints")
                apply = button(page, "Apply joint targets")
                eventually(apply.is_disabled, 20, "Apply disabled")
                reason = page.locator(".era-block:visible", has_text="no telemetry: commands wait")
                eventually(reason.count, 10, "Apply's reason shown")
                shot(page, "no-telemetry-joints")
                apply.click(force=True)
                app.joints.send_joint_targets()  # the handler too sends nothing
                # Fence: a put after both on the console's own session arrives after anything they sent.
                console_client.send_raw("fence", b"{}")
                eventually(lambda: any(k == "era/tc/fence" for k, _ in sent), 10, "the fence")
                with lock:
                    assert [k for k, _ in sent] == ["era/tc/fence"], sent
                # Telemetry comes: Apply works again, and sends.
                cfg = ServerConfig(
                    link=LinkSettings(0.1, 0.1), cameras=False, zenoh=ZenohOptions(mode="peer", connect=[console_ep])
                )
                server = SimServer(cfg)
                server.start()
                server.serve_in_thread()
                page.wait_for_selector("text=Telemetry live", timeout=60_000)
                eventually(lambda: not apply.is_disabled(), 20, "Apply enabled")
                apply.click()
                eventually(lambda: any(k == "era/tc/joints" for k, _ in sent), 10, "tc/joints from Apply")
                # A running cut disables Start (Abort is the way); once it ends, Start is back.
                show_tab(page, "Operate")
                start = button(page, "Start autonomous cut")
                eventually(lambda: not start.is_disabled(), 90, "Start enabled (the line checked)")
                result = app.gizmo.result
                listener.wait_for(lambda c: c.state() is not None, 20)
                listener.start_cut(result.start_m, result.end_m, 0.05)
                listener.wait_for(lambda c: (c.task() or {}).get("state") == "approach", 20)
                eventually(start.is_disabled, 20, "Start disabled while the cut runs")
                note = page.locator(".era-block:visible", has_text="a cut is running (approach): Abort is the way")
                eventually(note.count, 10, "the reason beside Start")
                shot(page, "cut-running")
                button(page, "Abort cut").click()

                def abort_sent() -> bool:
                    with lock:
                        return any(k == "era/tc/cut" and b.get("action") == "abort" for k, b in sent)

                eventually(abort_sent, 20, "tc/cut abort from the page")
                ended = ("aborted", "done", "failed")
                listener.wait_for(lambda c: (c.task() or {}).get("state") in ended, 60)
                assert listener.task()["state"] == "aborted", (listener.task(), listener.events(5))
                eventually(lambda: not start.is_disabled(), 20, "Start back once the cut ended")
            tc_sub.undeclare()
    finally:
        app.close()
        console_client.close()
        if server is not None:
            server.stop()


@pytest.mark.unit
def test_the_one_gate_says_replay_first_then_no_telemetry_and_stop_only_in_a_replay():
    ctx = ConsoleContext(*([None] * 2), SimpleNamespace(home_qpos=np.zeros(6)), *([None] * 5))
    assert ctx.command_block().startswith("no telemetry: ") and ctx.stop_block() is None
    ctx.telemetry_live = True
    assert ctx.command_block() is None and ctx.stop_block() is None
    ctx.replay = {"file": "/tmp/x/cut.mcap", "original_prefix": "era"}
    assert ctx.command_block().startswith("replay of cut.mcap: ") and ctx.stop_block() == ctx.command_block()
    ctx.telemetry_live = False
    assert ctx.command_block().startswith("replay of cut.mcap: ")


@pytest.mark.unit
def test_the_banner_reads_replay_with_file_time_speed_and_pause():
    status = {"state": "paused", "position_s": 12.34, "duration_s": 40.0, "speed": 2.0}
    banner = banner_html(0.2, 0.1, "Command: you", {"file": "/a/<b>.mcap", "status": status})
    assert "data-state='replay'" in banner and "Telemetry live" not in banner
    assert "REPLAY · &lt;b&gt;.mcap · 12.3 / 40.0 s · ×2 · PAUSED" in banner
    assert "asking the replay" in banner_html(None, None, "", {"file": "f.mcap", "status": None})
    assert "data-state='live'" in banner_html(0.2, 0.1, "Command: you")
