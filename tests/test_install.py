"""A user's install: the built wheel in a fresh venv, with no test extras, run from another folder.

The suite itself runs in a venv without system site-packages (scripts/test.sh), so a dependency
missing from pyproject.toml fails everywhere; this module adds what only an installed wheel shows:
the model found inside the installed package, the console scripts, and the three programs serving
a real browser. ``era-teleop`` runs here with ``--zenoh-config``, the case where its console used
to connect nowhere.
"""

from __future__ import annotations

import contextlib
import json
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from era_common.cameras import FIXED_CAMERA_NAMES
from tests.browser import PANES_DRAWN, chromium_page, require_chromium, show_tab
from tests.helpers import Program, free_port
from tests.wheel import outside_env
from tests.wheel import wheel_venv as shared_wheel_venv

pytestmark = [pytest.mark.process]


def installed(venv: Path, name: str, *args: str, cwd: Path) -> Program:
    """A program of the installed wheel, run from ``cwd`` with nothing of the checkout on its path."""
    proc = subprocess.Popen(
        [str(venv / "bin" / name), *args],
        cwd=cwd,
        env=outside_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    return Program(proc, name)


def assert_clean_exit(program: Program) -> None:
    """SIGTERM: the program exits 0 and printed no traceback, ever."""
    _exit_s, code, _tail = program.terminate()
    assert code == 0, program.output()
    assert "Traceback" not in program.output(), program.output()


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory) -> Path:
    require_chromium()
    return shared_wheel_venv(tmp_path_factory)


@pytest.fixture(scope="module")
def browser():
    """One headless Chromium for the module's two pages (each test opens its own tab)."""
    with chromium_page("about:blank") as page:
        yield page.context


@contextlib.contextmanager
def new_tab(browser, url: str) -> Iterator:
    """A new tab of ``browser`` at ``url``."""
    page = browser.new_page()
    try:
        page.goto(url, wait_until="domcontentloaded", timeout=60_000)
        yield page
    finally:
        page.close()


@pytest.mark.browser
@pytest.mark.realtime
def test_era_teleop_from_the_wheel_serves_a_live_console_with_a_zenoh_config_file(wheel_venv, browser, tmp_path):
    zenoh_port, web_port = free_port(), free_port()
    config = tmp_path / "zenoh.json5"
    config.write_text(
        json.dumps(
            {
                "mode": "peer",
                "listen": {"endpoints": [f"tcp/127.0.0.1:{zenoh_port}"]},
                "scouting": {"multicast": {"enabled": False}},
            }
        )
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    teleop = installed(
        wheel_venv,
        "era-teleop",
        "--zenoh-config",
        str(config),
        "--port",
        str(web_port),
        "--up-delay",
        "0.2",
        "--down-delay",
        "0.2",
        "--camera-size",
        "160x120",
        "--camera-fps",
        "5",
        cwd=elsewhere,
    )
    with teleop:
        teleop.wait_line("era-teleop ready")
        with new_tab(browser, f"http://127.0.0.1:{web_port}") as page:
            page.wait_for_selector("#era-banner[data-state=live]", timeout=90_000)
            buttons = {"Operate": "Start autonomous cut", "Joints": "Apply joint targets", "Authority": "Take command"}
            for tab, name in buttons.items():
                show_tab(page, tab)
                assert page.get_by_role("button", name=name, exact=True).count() == 1, name
            assert page.get_by_role("button", name="Stop (Esc)", exact=True).count() == 1
            page.wait_for_function(PANES_DRAWN, arg=[list(FIXED_CAMERA_NAMES), 160, 120], timeout=90_000)
            assert teleop.proc.poll() is None, teleop.output()
        assert_clean_exit(teleop)
    assert list(elsewhere.iterdir()) == [], "era-teleop wrote into the folder it was started from"


@pytest.mark.browser
@pytest.mark.realtime
def test_era_sim_and_era_console_from_the_wheel_serve_a_live_console(wheel_venv, browser, tmp_path):
    endpoint, web_port = f"tcp/127.0.0.1:{free_port()}", free_port()
    zero_delay = ("--up-delay", "0", "--down-delay", "0")
    with (
        installed(wheel_venv, "era-sim", "--listen", endpoint, "--no-cameras", *zero_delay, cwd=tmp_path) as sim,
        installed(wheel_venv, "era-console", "--connect", endpoint, "--port", str(web_port), cwd=tmp_path) as console,
    ):
        sim.wait_line("sim server up")
        console.wait_line("era-console ready")
        with new_tab(browser, f"http://127.0.0.1:{web_port}") as page:
            page.wait_for_selector("#era-banner[data-state=live]", timeout=90_000)
            assert page.get_by_role("button", name="Start autonomous cut", exact=True).count() == 1
        assert sim.proc.poll() is None and console.proc.poll() is None
        assert_clean_exit(console)
        assert_clean_exit(sim)
