"""The examples run as users run them, against a real sim server on loopback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from era_common.cameras import FIXED_CAMERA_NAMES
from era_common.link_settings import LinkSettings
from tests.helpers import running_server

pytestmark = [pytest.mark.process, pytest.mark.realtime, pytest.mark.beside_clock]

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
#: The moving examples' sims run 3x real time: their moves settle in a third of the wall time; what
#: they print of the link (its round trip, each answer after it) is wall time, as it was.
SPEED = 3.0


def run_example(name: str, *args: str, timeout: float = 240) -> str:
    result = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, timeout=timeout
    )
    assert result.returncode == 0, result.stdout + result.stderr
    return result.stdout


def test_joint_move_sequence_waits_out_the_link():
    with running_server(LinkSettings(0.3, 0.3), cameras=False, speed=SPEED) as (server, ep):
        out = run_example("01_joint_moves.py", "--connect", ep)
        assert out.count("accepted after") == 3
        assert "round trip 0.6 s" in out and out.strip().endswith("done")
        np.testing.assert_allclose(server.sim.q, np.zeros(6), atol=2e-3)  # the last move is home


def test_frame_grabber_saves_decodable_jpegs(tmp_path):
    config = {"camera_width": 320, "camera_height": 240, "camera_fps": 10}
    with running_server(LinkSettings(0.1, 0.1), **config) as (_server, ep):
        out = run_example("02_grab_frames.py", "--connect", ep, "--out", str(tmp_path), "--count", "2")
    files = sorted(tmp_path.glob("*.jpg"))
    # The cutter in hand: the fixed cameras only (the inspector's sends nothing while it is stowed).
    names = FIXED_CAMERA_NAMES
    assert {f.name.split("_")[0] for f in files} == set(names) and len(files) == 2 * len(names), out
    for f in files:
        assert cv2.imread(str(f)).shape == (240, 320, 3)


def test_a_procedure_runs_and_its_gate_is_answered_with_go():
    with running_server(LinkSettings(0.2, 0.2), speed=2.0, cameras=False) as (_server, ep):
        out = run_example("05_procedure.py", "--connect", ep)
    assert "held at step 1 (hold 1, gate)" in out and out.count(": accepted:") == 3, out
    assert "procedure done in" in out and "move (joints): done, wait: done, move (joints): done" in out, out
    assert out.strip().endswith("done")


def test_tool_moves_go_down_a_line_back_and_turn_about_the_tip():
    with running_server(LinkSettings(0.2, 0.2), cameras=False, speed=SPEED) as (_server, ep):
        out = run_example("04_tool_moves.py", "--connect", ep)
    assert out.count(": accepted:") == 4 and out.count("line of 0.0300 m") == 2, out
    moved_mm = float(out.split("tip moved ")[1].split(" mm")[0])
    assert moved_mm < 1.0, out  # a turn about the blade tip keeps the tip where it is
    assert out.strip().endswith("done")
