"""What the built wheel holds, installed in a fresh venv with no test extras, probed from another folder.

The venv (``tests/wheel.py``) is built once per run and shared with ``tests/test_install.py``, which
runs the wheel's programs in a browser. This module needs no clock and no browser: it runs beside the
clock group (``beside_clock``), so the build is usually done before ``test_install`` asks for it.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from tests.wheel import ROOT, outside_env
from tests.wheel import wheel_venv as shared_wheel_venv

pytestmark = [pytest.mark.process, pytest.mark.beside_clock]


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory) -> Path:
    return shared_wheel_venv(tmp_path_factory)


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
