"""The console and the flaps (issues 24 and 25, part 5): ``P/tm/blanket`` flaps read with hostile entries left
out, each drawn at its angle about its hinge with the opening under it (the model's own slot boxes), a
preview's flap in the ghost's colour, and a fold plan as the ghost's keyframes with the flap turning."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
import viser

from console.flaps import ShownFlap, fold_keyframes, telemetered_flaps, with_angles
from console.prediction import PredictedView
from console.prediction_error import mean_abs_error
from console.scene import FLAPS_ROOT, GHOST_FLAPS_ROOT, ConsoleScene
from era_common.flap_slots import FLAP_SLOTS, edge_point
from era_common.flaps import Flap, find_flaps
from era_common.fold import plan_fold
from era_common.kinematics import DEFAULT_ACCEL_LIMIT_RADPS2, DEFAULT_VELOCITY_LIMIT_RADPS
from tests.helpers import skip_unless
from tests.test_fold import FLAP_UV
from tests.test_prediction import Pictures, _render_one

#: The standard flap's outline (tests/test_fold.py's): hinge at v = -0.075, free edge at v = 0.075.
OUTLINE = [[-0.15, -0.075], [0.15, -0.075], [0.15, 0.075], [-0.15, 0.075]]
SIZE = (1.0, 1.0)


def _entry(**fields) -> dict:
    return {"id": 0, "outline": OUTLINE, "hinge": OUTLINE[:2], "edge": OUTLINE[2:], "angle_deg": 30.0} | fields


@pytest.mark.unit
def test_well_formed_flaps_are_read_and_each_hostile_one_is_left_out_alone():
    (formed,) = find_flaps([np.array(line) for line in FLAP_UV], SIZE)
    assert [list(p) for p in formed.outline] == OUTLINE  # the sim's order
    good = telemetered_flaps({"flaps": [_entry()]}, SIZE, FLAP_SLOTS)
    assert good == (ShownFlap(Flap(0, tuple(map(tuple, OUTLINE))), 30.0),)
    hostile = [
        _entry(id=FLAP_SLOTS),  # no slot for it
        _entry(id=-1),
        _entry(id=True),
        _entry(id="0"),
        _entry(angle_deg=float("nan")),
        _entry(angle_deg=181.0),
        _entry(angle_deg=-0.5),
        _entry(angle_deg="30"),
        _entry(outline=[[0.0, 0.0]] * 4),  # degenerate
        _entry(outline=[[-0.15, -0.075], [0.15, -0.075], [0.1, 0.075], [-0.15, 0.075]]),  # not square
        _entry(outline=[[1e300, 0.0], [0.0, 0.0], [0.0, 0.1], [1e300, 0.1]]),  # off the blanket
        _entry(outline=[[0.0, 0.0]] * 3),
        _entry(outline="abc"),
        "not a flap",
    ]
    for entry in hostile:
        assert telemetered_flaps({"flaps": [entry]}, SIZE, FLAP_SLOTS) == (), entry
    # A hostile entry beside good ones hides only itself; a duplicated id keeps the first.
    mixed = [_entry(id=2, angle_deg=float("inf")), _entry(id=1), _entry(id=1, angle_deg=90.0), _entry(id=0)]
    assert [(s.flap.id, s.angle_deg) for s in telemetered_flaps({"flaps": mixed}, SIZE, FLAP_SLOTS)] == [
        (0, 30.0),
        (1, 30.0),
    ]
    for sample in (None, {}, {"flaps": None}, {"flaps": "x"}):
        assert telemetered_flaps(sample, SIZE, FLAP_SLOTS) == ()
    assert with_angles(good, {0: 90.0})[0].angle_deg == 90.0 and with_angles(good, None) == good


@pytest.fixture(scope="module")
def console_scene(scene):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield ConsoleScene(server, scene)
    server.stop()


@pytest.mark.unit
def test_a_flap_is_drawn_turned_about_its_hinge_over_its_opening_and_a_preview_s_in_the_ghost_s_colour(
    console_scene, scene
):
    blanket = scene.blanket
    (shown,) = telemetered_flaps({"flaps": [_entry(angle_deg=0.0)]}, blanket.size, FLAP_SLOTS)
    console_scene.set_flaps([shown])
    flap, opening = (
        console_scene.flap_handles[f"{FLAPS_ROOT}/flap0"],
        console_scene.flap_handles[f"{FLAPS_ROOT}/opening0"],
    )
    assert flap.visible and opening.visible
    # Lying flat: the flap covers its opening, both on the blanket's face, the flap just above.
    uvn_flap, uvn_open = blanket.to_plane(flap.position), blanket.to_plane(opening.position)
    np.testing.assert_allclose(uvn_flap[:2], [0.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(uvn_open[:2], [0.0, 0.0], atol=1e-6)
    assert blanket.thickness / 2 < uvn_open[2] < uvn_flap[2] < blanket.thickness / 2 + 0.01
    # Turned to 90°: the flap's centre stands half its width out of the blanket, above the hinge line.
    turned = ShownFlap(shown.flap, 90.0)
    console_scene.set_flaps([turned])
    uvn = blanket.to_plane(flap.position)
    assert uvn[1] == pytest.approx(-0.075, abs=0.005) and uvn[2] == pytest.approx(0.075, abs=0.005)
    # The sim's own geometry: the box's far edge is where era_common.flap_slots puts the free edge.
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, np.asarray(flap.wxyz, float))
    far = np.asarray(flap.position) + rot.reshape(3, 3) @ [0.0, shown.flap.width_m / 2, 0.0]
    edge = edge_point(blanket, shown.flap, math.radians(90.0))
    assert np.linalg.norm(far - edge) < 0.003
    np.testing.assert_allclose(opening.position, blanket.from_plane(uvn_open), atol=1e-9)  # the opening stays
    # A preview's angle: a ghost flap there; the same angle as the telemetered one: none.
    console_scene.set_ghost_flaps([ShownFlap(shown.flap, 45.0)])
    ghost = console_scene.flap_handles[f"{GHOST_FLAPS_ROOT}/flap0"]
    assert ghost.visible and blanket.to_plane(ghost.position)[2] == pytest.approx(
        blanket.thickness / 2 + 0.075 * math.sin(math.radians(45)), abs=0.003
    )
    console_scene.set_ghost_flaps([turned])
    assert not ghost.visible
    console_scene.set_ghost_flaps(None)
    # The flap gone (a reset): hidden.
    console_scene.set_flaps([])
    assert not flap.visible and not opening.visible


@pytest.mark.unit
def test_a_fold_s_keyframes_turn_the_flap_with_the_arm_and_end_at_the_angle_asked(scene):
    (shown,) = telemetered_flaps({"flaps": [_entry(angle_deg=0.0)]}, scene.blanket.size, FLAP_SLOTS)
    plan = plan_fold(
        scene, shown.flap, 120.0, "gripper", np.zeros(6), DEFAULT_VELOCITY_LIMIT_RADPS, DEFAULT_ACCEL_LIMIT_RADPS2
    )
    frames = fold_keyframes(plan, "gripper")
    times = [f[0] for f in frames]
    assert times == sorted(times) and times[-1] == pytest.approx(plan.duration_s, rel=1e-9)
    phases = [f[1] for f in frames]
    assert [p for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]] == [
        "start",
        "approach",
        "descend",
        "grasp",
        "fold",
        "release",
        "retract",
    ]
    angles = [f[4][0] for f in frames]
    assert angles[0] == 0.0 and angles[-1] == 120.0 and angles == sorted(angles)
    assert all(f[3] == "gripper" for f in frames)
    np.testing.assert_allclose(frames[-1][2], plan.retract.q_samples_rad[-1])


@pytest.mark.process
def test_the_predicted_tool_view_shows_the_flap_at_its_angle(scene):
    """The tool camera where the fold grasps the edge: the flap lying flat, then turned to 60° (the slots
    placed in the renderer's own model, the angle in qpos), then flat again: the same picture as first."""
    (shown,) = telemetered_flaps({"flaps": [_entry(angle_deg=0.0)]}, scene.blanket.size, FLAP_SLOTS)
    plan = plan_fold(
        scene, shown.flap, 120.0, "gripper", np.zeros(6), DEFAULT_VELOCITY_LIMIT_RADPS, DEFAULT_ACCEL_LIMIT_RADPS2
    )
    q_pre = plan.descend.q_samples_rad[0]  # 5 cm back from the edge, looking along the tool
    pictures = Pictures()
    with PredictedView(scene, pictures, 320, 240) as v:
        skip_unless(v.wait_ready(60.0), f"offscreen rendering unavailable on this machine: {v.error}")
        _, none = _render_one(v, pictures, q_pre, tool_in_hand="gripper")
        _, flat = _render_one(v, pictures, q_pre, tool_in_hand="gripper", flaps=[shown])
        _, turned = _render_one(v, pictures, q_pre, tool_in_hand="gripper", flaps=[ShownFlap(shown.flap, 60.0)])
        assert not v.update(q_pre, tool_in_hand="gripper", flaps=[ShownFlap(shown.flap, 60.01)])  # below 0.05°
        _, again = _render_one(v, pictures, q_pre, tool_in_hand="gripper", flaps=[shown])
        with pytest.raises(ValueError, match="one of the model's 4 slots"):
            v.update(q_pre, flaps=[ShownFlap(Flap(7, shown.flap.outline), 0.0)])
    assert mean_abs_error(flat, turned) > 2.0, "the turned flap shows"
    assert mean_abs_error(flat, again) < 0.5, "and lies flat again"
    assert mean_abs_error(none, flat) > 0.5, "the opening's edge and the flap's show against the plain blanket"
