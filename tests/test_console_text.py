"""console.text: the console's words and markup, as pure functions (no viser, no client)."""

from __future__ import annotations

import subprocess
import sys
import time
from types import SimpleNamespace

import pytest

from console import text
from console.units import DEGREES, RADIANS


@pytest.mark.process
def test_the_text_module_needs_no_viser():
    code = "import sys, console.text; assert 'viser' not in sys.modules, 'console.text imported viser'"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.unit
def test_telemetered_strings_are_escaped_wherever_they_are_shown():
    evil = "<b>x</b>"
    assert evil not in text.task_markdown({"state": "cutting", "phase": evil, "message": evil})
    assert evil not in text.events_html([{"stamp": 0, "level": "info", "code": evil, "message": evil}])
    assert evil not in text.authority_markdown(evil, "me", note=evil)
    state = {"name": [evil], "position": [0.0], "target": [0.0]}
    assert "&lt;b&gt;x&lt;/b&gt;" in text.joint_table(state, DEGREES)
    bad = {f"era/tm/{evil}": SimpleNamespace(count=3, last_s=0.0, last_reason=evil)}
    assert evil not in text.rejected_html(bad) and "3 dropped" in text.rejected_html(bad)


@pytest.mark.unit
def test_the_task_line_names_state_and_phase_and_both_fractions():
    task = {"state": "cutting", "phase": "plunge", "progress": 0.25, "completion": 0.5, "line_length_m": 0.4}
    assert text.task_markdown(task) == (
        "**Task:** `cutting · plunge`  \ntime through plan 25 % · line cut 50.0 % of 400 mm"
    )
    assert text.task_markdown({"state": "idle", "phase": "idle"}) == "**Task:** `idle`"
    # Deviations in the deviation plot's unit: µm under a millimetre, mm from one up.
    done = {"state": "done", "phase": "done", "cut_length_m": 0.4, "deviation_rms_m": 4e-6, "deviation_max_m": 1.2e-5}
    assert text.task_markdown(done).endswith("blade path 400 mm · deviation RMS 4.0 µm, max 12.0 µm")
    done |= {"deviation_rms_m": 6e-4, "deviation_max_m": 1.5e-3}
    assert text.task_markdown(done).endswith("deviation RMS 0.60 mm, max 1.50 mm")
    assert text.task_markdown(None) == "**Task:** no task telemetry yet"


@pytest.mark.unit
def test_numbers_clocks_and_times_from_now():
    assert text.number(1.23456, 3) == "+1.235" and text.number(2e7) == "+2.000e+07"
    assert text.clock(float("nan")) == "--:--:--" and text.clock(1e300) == "--:--:--"
    assert text.clock(0) == time.strftime("%H:%M:%S", time.localtime(0))
    assert text.eta(1.25) == "in 1.2 s" and text.eta(-0.5) == "0.5 s ago"


@pytest.mark.unit
def test_the_joint_table_shows_each_unit_with_its_digits():
    state = {"name": ["joint1"], "position": [0.5], "target": [-1.0]}
    assert text.joint_table(state, DEGREES).splitlines()[-1] == "| joint1 | +28.65 | -57.30 |"
    assert text.joint_table(state, RADIANS).splitlines()[-1] == "| joint1 | +0.5000 | -1.0000 |"
    assert text.joint_table(None, RADIANS) == "Telemetered joints: —"


@pytest.mark.unit
def test_the_banner_says_live_or_lost_and_who_commands():
    live = text.banner_html(0.512, 0.1, "Command: you")
    assert "data-state='live'" in live and "age 0.51 s" in live
    lost = text.banner_html(None, 3.0, text.command_words("bob", "me"))
    assert "no telemetry for 3.0 s" in lost and "Command: bob (yours are rejected)" in lost
    assert "no telemetry yet" in text.banner_html(None, None, text.command_words(None, "me"))


@pytest.mark.unit
def test_commands_in_flight_are_listed_with_their_times_from_now():
    cmd = SimpleNamespace(key="era/tc/joints", seq=7, reaches_arm_s=101.0, confirmable_s=None)
    shown = text.link_markdown(0.25, [cmd], now_s=100.0)
    assert "**0.25 s**" in shown and "| joints | 7 | in 1.0 s | ? |" in shown
    assert text.link_markdown(None, [], 0.0).endswith("No command in flight.")


@pytest.mark.unit
def test_the_joint_table_says_which_pose_is_the_ghosts_and_which_the_arms():
    table = text.joint_table({"name": ["joint1"], "position": [0.5], "target": [-1.0]}, DEGREES).splitlines()
    assert table[0] == text.GHOST_NOTE and "ghost" in table[0] and "not sent" in table[0]
    assert table[2] == "| joint | telemetered (°) | arm's target (°, sent) |"


@pytest.mark.unit
def test_events_speak_the_pages_unit_and_keep_the_sims_words_in_the_tooltip():
    reason = "joint target outside the limits (rad): joint1=2 not in [-1.571, 1.571]; joint3=-3 not in [-2.5, 2.5]"
    event = {"stamp": 0, "level": "warning", "code": "rejected", "message": reason}
    shown = text.events_html([event], DEGREES)
    assert "outside the limits (°): joint1=114.6 not in [-90.0, 90.0]; joint3=-171.9 not in [-143.2, 143.2]" in shown
    assert f"title='{reason}'" in shown  # the sim's own text on hover
    assert reason in text.events_html([event], RADIANS) and "title=" not in text.events_html([event], RADIANS)
    assert text.angles_in("tc/joints accepted: moving to [0.1, -0.2, 0.0, 1e-05, 3.1416, 0.5] rad", DEGREES) == (
        "tc/joints accepted: moving to [5.7, -11.5, 0.0, 0.0, 180.0, 28.6]°"
    )
    assert text.angles_in("joint2 at +1.234 rad, within 0.05 rad of its limit", DEGREES) == (
        "joint2 at 70.7°, within 2.9° of its limit"
    )
    assert text.angles_in("a radial 5 radians, joint1 stuck", DEGREES) == "a radial 5 radians, joint1 stuck"


@pytest.mark.unit
def test_holds_and_procedures_read_right_and_escape_what_the_wire_says():
    evil = "<b>x</b>"
    hold = {"hold": 7, "reason": evil, "proposal": evil, "since": 100.0, "message": evil}
    procedure = {
        "name": evil,
        "state": "held",
        "autonomy": "contact",
        "step": 1,
        "steps": [
            {"kind": "wait", "what": "wait", "state": "done", "gated": True, "planned_s": 0.0, "actual_s": 2.04},
            {"kind": "cut", "what": evil, "state": "held", "gated": True, "planned_s": 14.96, "actual_s": None},
        ],
        "hold": hold,
        "message": evil,
    }
    shown = text.procedure_markdown(procedure)
    assert evil not in shown and "| 1 | &lt;b&gt;x&lt;/b&gt; (gate) | held ◀ | 15.0 s |  |" in shown
    assert "| 0 | wait (gate) | done | 0.0 s | 2.0 s |" in shown
    assert text.procedure_markdown({"name": None}) == "**Procedure:** none loaded"
    waiting = text.waiting_words(procedure, None, now_s=103.25)
    assert waiting.startswith("The arm waits for the ground: procedure '<b>x</b>' held at step 1 (hold 7) since 3.2 s")
    assert evil not in text.banner_html(0.1, 0.1, "Command: open", None, waiting)  # escaped there
    cut = {"state": "held", "hold": {**hold, "reason": "force_high"}}
    assert "cut held (hold 7) since 0.0 s — force_high" in text.waiting_words(None, cut, now_s=99.0)
    assert text.waiting_words({"state": "running"}, {"state": "cutting"}, now_s=0.0) is None
    prompt = text.procedure_hold_html(hold, now_s=105.0, round_trip_s=5.0)
    assert evil not in prompt and "since 5.0 s" in prompt and "one round trip (5.0 s)" in prompt
    held_cut = {**hold, "reason": "force_high", "proposal": "abort"}
    assert "It proposes <b>Abort cut</b>" in text.hold_html(held_cut, braking=False)
    assert evil not in text.hold_html(hold, braking=True) and "braking to rest" in text.hold_html(hold, braking=True)
