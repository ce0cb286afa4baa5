"""Regenerate the console screenshots in docs/: one per tab, at 1366x768, while a cut runs.

Starts ``era-teleop`` on free ports (0.5 s + 0.5 s link), opens the page in headless Chromium
(``tests/browser.py``), starts an autonomous cut through a ``TeleopClient`` and takes each tab;
``--two-arms`` instead moves the holder (the second arm) near the client's grapple fixture, selects it in
the page's Arm selector, edits its joint 1 on the Joints tab (its ghost apart) and takes that::

    .venv-test/bin/python scripts/screenshots.py            # writes docs/console-<tab>.png
    .venv-test/bin/python scripts/screenshots.py --two-arms # writes docs/console-two-arms.png
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from era_common.model import Blanket  # noqa: E402
from tests.browser import PANES_DRAWN, chromium_page, show_tab, until_it_takes  # noqa: E402
from tests.helpers import client_for, free_port, wait_for_port  # noqa: E402
from tests.test_console import choose  # noqa: E402
from tests.test_console_arms import click_slider  # noqa: E402
from tests.test_two_arms import q_grasp  # noqa: E402

TABS = ("Operate", "Joints", "Tool", "Link", "Events", "Authority")  # Tool: Change tool first, then Fold a flap


def two_arms(client, page) -> None:
    """The holder on its way to the fixture, selected, its joint 1 edited: docs/console-two-arms.png."""
    client.move_joints(np.add(q_grasp(), [0.0, -0.25, 0.2, 0.0, 0.0, 0.0]), arm="holder")
    client.wait_for(lambda c: abs(c.state(arm="holder")["velocity"][1]) > 0.01, 30)
    client.wait_for(lambda c: max(map(abs, c.state(arm="holder")["velocity"])) < 1e-3, 60)
    field = page.locator("label").filter(has_text=re.compile(r"^Arm$")).first.get_attribute("for")
    selected = page.locator("#era-arms [data-arm='holder'][data-selected='1']")
    until_it_takes(lambda: choose(page, field, "holder"), selected.count, "the holder selected")
    show_tab(page, "Joints")
    page.wait_for_selector("#era-sliders-arm[data-arm='holder']", timeout=30_000)
    time.sleep(2.0)
    click_slider(page, "joint1", 0.78)
    page.mouse.move(600, 120)  # off the slider: no tooltip over the panel
    time.sleep(3.0)
    page.screenshot(path=str(ROOT / "docs" / "console-two-arms.png"))
    print("wrote docs/console-two-arms.png")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--two-arms", action="store_true", help="only docs/console-two-arms.png")
    args = parser.parse_args()
    web, zenoh_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    cmd = [sys.executable, "-m", "era_teleop", "--port", str(web), "--listen", endpoint]
    proc = subprocess.Popen([*cmd, "--up-delay", "0.5", "--down-delay", "0.5"], cwd=ROOT, env=os.environ)
    try:
        wait_for_port(web, 90)
        with client_for(endpoint) as client, chromium_page(f"http://127.0.0.1:{web}", 1366, 768) as page:
            client.wait_for(lambda c: c.state() is not None, 60)
            page.wait_for_selector("text=Telemetry live", timeout=60_000)
            page.wait_for_function(PANES_DRAWN, arg=[["tool", "base"], 640, 480], timeout=60_000)
            notice = page.locator(".mantine-Notification-root button")  # viser's software-WebGL notice
            if notice.count():
                notice.first.click(force=True)
            if args.two_arms:
                two_arms(client, page)
                return
            blanket = Blanket.from_json(client.info()["blanket"])
            line = [blanket.from_plane(np.array([u, 0.05, 0.0])) for u in (-0.3, 0.3)]
            client.start_cut(*line, 0.1)
            client.wait_for(lambda c: (c.task() or {}).get("state") == "cutting", 120)
            time.sleep(1.0)
            for tab in TABS:
                show_tab(page, tab)
                time.sleep(1.5)
                page.screenshot(path=str(ROOT / "docs" / f"console-{tab.lower()}.png"))
                print("wrote", f"docs/console-{tab.lower()}.png")
    finally:
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=20)


if __name__ == "__main__":
    main()
