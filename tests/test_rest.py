"""When the arm counts as at rest (``era_common.rest``), and when a command sent earlier still holds the gates of
the commands that start from rest (``console.panels.base._may_move_arm``)."""

from __future__ import annotations

import pytest

from console.panels.base import LOST_AFTER_S, _may_move_arm
from era_client.client import SentCommand
from era_common.rest import AT_REST_RADPS, GOING_RAD, REST_HOLD_S, RestWatch, sample_moving

pytestmark = pytest.mark.unit

STEP_S = 0.02  # a joint state every 20 ms of sim time (50 Hz)


def joint_state(t_s: float, rate_radps: float = 0.0, off_target_rad: float = 0.0) -> dict:
    """A ``P/tm/joint_states`` body with what the watch reads: joint 2 turning at ``rate_radps``, joint 3
    ``off_target_rad`` short of its target."""
    position = [0.0, 0.1, 0.2, 0.3, 0.4, 0.5]
    target = list(position)
    target[3] += off_target_rad
    velocity = [0.0, 0.0, rate_radps, 0.0, 0.0, 0.0]
    return {"sim_time": t_s, "stamp": 1000.0 + t_s, "position": position, "target": target, "velocity": velocity}


def feed(watch: RestWatch, t0_s: float, duration_s: float, **state) -> float:
    """Observe joint states from ``t0_s`` for ``duration_s`` of sim time; the sim time after the last one."""
    n = round(duration_s / STEP_S)
    for i in range(n):
        watch.observe(joint_state(t0_s + i * STEP_S, **state))
    return t0_s + n * STEP_S


def test_one_still_sample_is_not_rest_a_second_of_them_is():
    watch = RestWatch()
    assert not watch.at_rest() and watch.still_s() == 0.0  # nothing seen yet
    watch.observe(joint_state(5.0))
    assert not watch.at_rest()
    feed(watch, 5.0, REST_HOLD_S + STEP_S)
    assert watch.at_rest() and watch.still_s() == pytest.approx(REST_HOLD_S)


def test_a_settling_joint_passing_through_zero_speed_is_moving_until_it_has_stayed_still():
    """The refusal a fresh-clone run met: still on one sample, 0.0012 rad/s on the next."""
    watch = RestWatch()
    t_s = feed(watch, 0.0, 0.5, rate_radps=0.004)
    t_s = feed(watch, t_s, 0.04)  # two samples through zero speed
    t_s = feed(watch, t_s, 0.1, rate_radps=1.2e-3)
    assert not watch.at_rest()
    t_s = feed(watch, t_s, REST_HOLD_S - 0.1)
    assert not watch.at_rest()  # not yet a whole hold since it last turned
    feed(watch, t_s, 0.2)
    assert watch.at_rest()


def test_the_bounds_are_the_onboard_ones_on_both_sides():
    assert not sample_moving(joint_state(0.0, rate_radps=AT_REST_RADPS * 0.99))
    assert sample_moving(joint_state(0.0, rate_radps=AT_REST_RADPS * 1.01))
    assert sample_moving(joint_state(0.0, rate_radps=-AT_REST_RADPS * 1.01))  # either way round
    assert not sample_moving(joint_state(0.0, off_target_rad=GOING_RAD * 0.99))
    assert sample_moving(joint_state(0.0, off_target_rad=-GOING_RAD * 1.01))  # on its way, however slowly


def test_a_reset_stepping_sim_time_back_starts_the_hold_again():
    watch = RestWatch()
    feed(watch, 100.0, 2.0)
    assert watch.at_rest()
    watch.observe(joint_state(0.0))  # the reset's first joint state
    assert not watch.at_rest() and watch.still_s() == 0.0
    feed(watch, 0.0, REST_HOLD_S + STEP_S)
    assert watch.at_rest()


def test_a_joint_on_its_way_to_its_target_is_not_at_rest_even_at_zero_speed():
    watch = RestWatch()
    t_s = feed(watch, 0.0, 2.0)
    watch.observe(joint_state(t_s, off_target_rad=0.01))  # a new target, the joint not yet turning
    assert not watch.at_rest()


def sent(stamp_s: float, answer_stamp_s: float | None = None) -> SentCommand:
    """A ``tc/joints`` sent at ``stamp_s`` over a 2.5 s + 2.5 s link, answered at ``answer_stamp_s`` onboard."""
    command = SentCommand("era/tc/joints", 4, stamp_s, {"seq": 4}, reaches_arm_s=stamp_s + 2.5)
    command.confirmable_s = stamp_s + 5.0
    if answer_stamp_s is not None:
        command.answer = {"code": "accepted", "stamp": answer_stamp_s}
    return command


def test_an_unanswered_command_holds_the_gates_until_it_is_long_overdue():
    command, state = sent(100.0), joint_state(0.0)
    assert _may_move_arm(command, state, 101.0)  # on its way
    assert _may_move_arm(command, state, 105.0 + LOST_AFTER_S - 0.1)  # overdue: perhaps a long plan onboard
    assert not _may_move_arm(command, state, 105.0 + LOST_AFTER_S + 0.1)  # lost on the link: no gate for ever


def test_an_answered_command_holds_them_until_a_joint_state_sampled_after_its_answer():
    command = sent(100.0, answer_stamp_s=102.5)
    assert _may_move_arm(command, {**joint_state(0.0), "stamp": 102.4}, 106.0)  # its motion not in the telemetry
    assert not _may_move_arm(command, {**joint_state(0.0), "stamp": 102.6}, 106.0)
    assert _may_move_arm(command, None, 106.0)  # no joint state at all
