"""The built wheel in a fresh venv, made once per test run and shared by the modules that use it.

``tests/test_wheel.py`` (what the wheel holds) runs beside the clock group and usually builds it
first; ``tests/test_install.py`` (the programs from the wheel, in a browser) finds it ready. Under
pytest-xdist both workers see one directory, the run's base temp, and an ``flock`` makes the second
one wait for the first's build instead of building again.
"""

from __future__ import annotations

import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def outside_env() -> dict[str, str]:
    """This environment with nothing of the checkout on the path (no ``PYTHONPATH``, no venv)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    return env | {"PYTHONUNBUFFERED": "1", "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def run_shared_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test run's own temp directory: shared by every xdist worker (each has a child of it)."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def wheel_venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh venv (no system site-packages) with only the built wheel and its dependencies."""
    base = run_shared_dir(tmp_path_factory) / "wheel"
    base.mkdir(exist_ok=True)
    venv, done = base / "venv", base / "built"
    with open(base / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes
        if not done.exists():
            _build(base, venv)
            done.touch()
    return venv


def _build(base: Path, venv: Path) -> None:
    # Build from a copy of the tracked files: setuptools builds in the source tree (build/), and the
    # wheel must hold what a clean clone holds, not what lies around in this checkout.
    source, dist = base / "source", base / "dist"
    shutil.rmtree(source, ignore_errors=True)
    shutil.rmtree(dist, ignore_errors=True)
    shutil.rmtree(venv, ignore_errors=True)
    tracked = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in filter(None, tracked.decode().split("\0")):
        if (ROOT / name).is_file():  # (a file deleted but not yet committed is skipped)
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    making_venv = subprocess.Popen([sys.executable, "-m", "venv", str(venv)])  # while the wheel builds
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(dist), str(source)],
        check=True,
        capture_output=True,
    )
    (wheel,) = dist.glob("era_teleop-*.whl")
    assert making_venv.wait(timeout=300) == 0, "python -m venv failed"
    subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", str(wheel)], check=True)
