"""In Chromium: a command in flight is visible where it was given, and the page knows when the console is gone.

One browser session, against a real sim with the seed's 2.5 s + 2.5 s link: first a console in this
process (its scene read through viser's server-side handles), then ``era-console`` as a program,
killed with SIGKILL and started again on the same port.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from console.app import ConsoleApp
from console.panels.in_flight import InFlightPanel
from tests.browser import chromium_page, require_chromium
from tests.helpers import Program, client_for, eventually, free_port, start_sim_process

pytestmark = [pytest.mark.browser, pytest.mark.process, pytest.mark.realtime]

UP_S = DOWN_S = 2.5
DISCONNECT_BOUND_S = 15.0  # the page says the console is gone within this (7 s seen at a load of 12 on 2 cores)

COUNTDOWN = re.compile(r"stop on its way: reaches the arm in (\d+\.\d) s")
#: Records every text the in-flight element shows, in order, as ``window.eraInFlightShown``: the page
#: may apply several updates in one of its slow frames, and a test reading it now and then misses most.
RECORD_IN_FLIGHT = """() => {
    window.eraInFlightShown = [];
    const note = () => {
        const e = document.getElementById('era-in-flight'), text = e ? e.textContent : '';
        const shown = window.eraInFlightShown;
        if (!shown.length || shown[shown.length - 1][1] !== text) shown.push([Date.now() / 1000, text]);
    };
    new MutationObserver(note).observe(document.body, { subtree: true, childList: true, characterData: true });
}"""
IN_FLIGHT_TEXT = "() => (document.getElementById('era-in-flight') || {}).textContent || ''"
BANNER = (
    "() => { const b = document.getElementById('era-banner');"
    " return b ? [b.dataset.state, b.textContent, getComputedStyle(b).backgroundColor] : null; }"
)
PRESS_STOP = "() => [...document.querySelectorAll('button')].find((e) => e.textContent.trim() === 'Stop (Esc)').click()"
#: true when the topmost element at the centre of the panel's Stop button is the disconnection veil
STOP_UNDER_VEIL = """() => {
    const stop = [...document.querySelectorAll('button')].find((e) => e.textContent.trim() === 'Stop (Esc)');
    const r = stop.getBoundingClientRect();
    return document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2).closest('#era-disconnected') !== null;
}"""


def look(page, name: str) -> None:
    """With ``ERA_LOOK`` set, a screenshot of the state reached in /tmp/<name>.png, to look at."""
    if os.environ.get("ERA_LOOK"):
        page.screenshot(path=f"/tmp/{name}.png", timeout=120_000)


def sample_marker(app, panel, stop, samples: list, counts: list) -> None:
    """Every 50 ms while ``stop`` is in flight and its marker in the scene: how far the marker is ahead
    of the telemetered tip now, and how far off the prediction from the joint state it was placed from (m)."""
    while stop.in_flight:
        placed = panel.marker_placed
        if app.scene.command_marker is not None and placed is not None and stop.in_flight:
            placed_from, position = placed
            ahead = np.linalg.norm(position - app.client.state()["tool"]["position"])
            samples.append((float(ahead), float(np.linalg.norm(panel.predicted_tip(stop, placed_from) - position))))
        if found := COUNTDOWN.search(panel.status.content):
            counts.append(float(found.group(1)))
        time.sleep(0.05)


def start_console(endpoint: str, web_port: int) -> Program:
    proc = subprocess.Popen(
        [sys.executable, "-m", "console", "--connect", endpoint, "--port", str(web_port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    program = Program(proc, "era-console")
    program.wait_line("era-console ready", timeout_s=90)
    return program


def test_stop_shows_its_countdown_marker_and_answer_and_the_page_notices_the_console_dying():
    require_chromium()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    sim_args = ("--up-delay", str(UP_S), "--down-delay", str(DOWN_S), "--no-cameras")
    with (
        Program(start_sim_process(endpoint, *sim_args), "era-sim") as sim,
        client_for(endpoint) as console_client,
        client_for(endpoint) as mover,
    ):
        # The sim, this console and Chromium come up at once (a console before its sim waits for it:
        # tests/test_faults.py). The era-console program starts with the second part: idle, it
        # would still take a tenth of a core from the page measured here.
        app = ConsoleApp(console_client, port=0)
        try:
            in_flight = app.panel(InFlightPanel)
            with chromium_page(app.url, 1366, 768) as page:
                sim.wait_line("sim server up", timeout_s=90)
                page.wait_for_selector("text=Telemetry live", timeout=90_000)
                mover.wait_for(lambda c: c.state() is not None, timeout=30)
                for client in (console_client, mover):  # the delays, known to both
                    assert client.info(timeout=10)["link"]["up_delay_s"] == UP_S
                page.evaluate(RECORD_IN_FLIGHT)
                clicked_s = time.time()
                # A DOM click on the panel's Stop (what the floating STOP does): Playwright's mouse click can
                # wait tens of seconds for a page busy drawing the moving arm in software WebGL.
                page.evaluate(PRESS_STOP)

                (stop,) = eventually(
                    lambda: [c for c in console_client.sent_commands() if c.key.endswith("/stop")], 30, "tc/stop sent"
                )
                assert clicked_s <= stop.stamp and stop.reaches_arm_s == pytest.approx(stop.stamp + UP_S)
                # The marker, sampled beside the page (whose evaluations can take seconds on a loaded machine).
                panel_counts = []  # the countdowns the panel's element held
                samples = []  # (metres ahead of the telemetered tip, metres off the prediction), while in flight
                sampling = threading.Thread(
                    target=sample_marker, args=(app, in_flight, stop, samples, panel_counts), daemon=True
                )
                sampling.start()
                look(page, "era-in-flight")
                # Its answer comes down after the round trip: the accepted line, the marker gone.
                eventually(
                    lambda: "stop reached the arm (accepted)" in page.evaluate(IN_FLIGHT_TEXT),
                    UP_S + DOWN_S + 60,
                    "the accepted line",
                )
                sampling.join(timeout=10)
                # What the page showed, in order: the countdown (under 2.5 s, never going up), then the answer.
                shown = [text for _t, text in page.evaluate("() => window.eraInFlightShown")]
                counts = [float(m.group(1)) for t in shown if (m := COUNTDOWN.search(t))]
                assert counts and 0.0 < counts[0] <= UP_S and counts == sorted(counts, reverse=True), shown
                answered = next(i for i, t in enumerate(shown) if "stop reached the arm (accepted)" in t)
                assert answered > next(i for i, t in enumerate(shown) if COUNTDOWN.search(t)), shown
                # The panel itself (sampled every 50 ms) counted down in tenths of a second.
                assert len(set(panel_counts)) >= 5 and panel_counts == sorted(panel_counts, reverse=True), panel_counts
                assert app.scene.command_marker is None
                # While in flight the marker was where the prediction puts the tip at the stop's arrival (the
                # arm at rest: where it is).
                assert samples and max(off for _ahead, off in samples) < 1e-9, samples
                assert max(ahead for ahead, _off in samples) < 0.01, samples

                # The arm swinging (joint 1 at its 0.2 rad/s, 7 s) in the telemetry: a stop (the button's own
                # callback, at a time the test controls) lands well ahead of the telemetered tip.
                mover.move_joints([-1.4, 0.2, 0.2, 0.2, 0.0, 0.0])
                eventually(lambda: np.abs(console_client.state()["velocity"]).max() > 0.1, 30, "the arm moving")
                app.always.stop_arm()
                stop = console_client.sent_commands()[-1]
                samples.clear()
                sample_marker(app, in_flight, stop, samples, [])
                assert samples and max(off for _ahead, off in samples) < 1e-9, samples
                ahead_m = max(ahead for ahead, _off in samples)
                assert ahead_m > 0.1, samples
                print(f"marker up to {ahead_m:.2f} m ahead of the telemetered tip")
                assert "on its way" not in page.evaluate(IN_FLIGHT_TEXT)
                # It fades and goes.
                eventually(lambda: "reached" not in page.evaluate(IN_FLIGHT_TEXT), 15, "the answer fading out")
                look(page, "era-in-flight-after")

                # era-console as a program: killed, the page says so; started again, the page recovers.
                web_port = free_port()
                console = start_console(endpoint, web_port)
                try:
                    page.goto(f"http://127.0.0.1:{web_port}", wait_until="domcontentloaded", timeout=60_000)
                    page.wait_for_selector("text=Telemetry live", timeout=90_000)
                    page.wait_for_function("() => window.eraConsole && window.eraConsole.connected", timeout=30_000)
                    console.proc.kill()  # SIGKILL: no goodbye from the server
                    killed_s = time.monotonic()
                    page.wait_for_function(
                        "() => { const b = document.getElementById('era-banner');"
                        " return b && b.dataset.state === 'disconnected'; }",
                        timeout=DISCONNECT_BOUND_S * 1000,
                    )
                    noticed_s = time.monotonic() - killed_s
                    _state, words, colour = page.evaluate(BANNER)
                    assert words == "console disconnected: reload when it is back", words
                    assert colour == "rgb(179, 38, 30)", colour  # the red of the NO TELEMETRY banner
                    # The controls are blocked: the veil is on top of the Stop button, and takes the click.
                    assert page.evaluate(STOP_UNDER_VEIL)
                    look(page, "era-console-disconnected")
                finally:
                    console.kill()
                print(f"page noticed the console's death in {noticed_s:.2f} s")
                console = start_console(endpoint, web_port)  # the same port
                try:
                    # The page reloads by itself once the console answers: live again, no veil.
                    page.wait_for_selector("text=Telemetry live", timeout=120_000)
                    assert page.evaluate(BANNER)[0] == "live"
                    assert page.locator("#era-disconnected").count() == 0
                    assert "disconnected" not in page.evaluate(BANNER)[1]
                    look(page, "era-console-back")
                finally:
                    console.kill()
        finally:
            app.close()
