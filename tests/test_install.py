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
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from era_common.cameras import CAMERA_NAMES
from tests.browser import PANES_DRAWN, chromium_page, require_chromium, show_tab
from tests.helpers import Program, free_port

pytestmark = [pytest.mark.process]

ROOT = Path(__file__).resolve().parent.parent


def outside_env() -> dict[str, str]:
    """This environment with nothing of the checkout on the path (no ``PYTHONPATH``, no venv)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return env | {"PYTHONUNBUFFERED": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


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
    """A fresh venv (no system site-packages) with only the built wheel and its dependencies."""
    require_chromium()
    base = tmp_path_factory.mktemp("install")
    # Build from a copy of the tracked files: setuptools builds in the source tree (build/), and the
    # wheel must hold what a clean clone holds, not what lies around in this checkout.
    source, dist = base / "source", base / "dist"
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in filter(None, tracked.decode().split("\0")):
        if (ROOT / name).is_file():  # (a file deleted but not yet committed is skipped)
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    venv = base / "venv"
    making_venv = subprocess.Popen([sys.executable, "-m", "venv", str(venv)])  # while the wheel builds
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(source)],
        check=True,
        capture_output=True,
    )
    (wheel,) = dist.glob("era_teleop-*.whl")
    assert making_venv.wait(timeout=300) == 0, "python -m venv failed"
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)], check=True)
    return venv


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


def test_the_wheel_ships_the_model_and_only_its_dependencies(wheel_venv, tmp_path):
    probe = "\n".join(
        [
            "import importlib.util, json",
            "from era_common.assets import ASSETS_DIR",
            "from era_common.model import SceneModel",
            "from era_client import TeleopClient",  # the SDK and the launcher ship as packages of their own
            "import era_teleop.launcher",
            "meshes = sorted(p.name for p in (ASSETS_DIR / 'meshes').iterdir())",
            "has_pytest = importlib.util.find_spec('pytest') is not None",
            "nbody = SceneModel().model.nbody",
            "print(json.dumps({'assets': str(ASSETS_DIR), 'meshes': meshes, 'nbody': nbody, 'pytest': has_pytest}))",
        ]
    )
    out = subprocess.run(
        [str(wheel_venv / "bin" / "python"), "-c", probe],
        cwd=tmp_path,
        env=outside_env(),
        capture_output=True,
        text=True,
        check=True,
    )
    found = json.loads(out.stdout)
    assert Path(found["assets"]).is_relative_to(wheel_venv), found  # inside the installed package
    assert not Path(found["assets"]).is_relative_to(ROOT)
    assert "link1.stl" in found["meshes"] and "cutter.stl" in found["meshes"]
    assert found["nbody"] > 8
    assert not found["pytest"], "the test extra leaked into a plain install"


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
            page.wait_for_function(PANES_DRAWN, arg=[list(CAMERA_NAMES), 160, 120], timeout=90_000)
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
