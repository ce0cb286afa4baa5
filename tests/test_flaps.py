"""Flap detection (``era_common.flaps.find_flaps``): three sides of a rectangle cut through make a flap
hinged along the fourth; anything short of that makes none."""

from __future__ import annotations

import numpy as np
import pytest

from era_common.flaps import CORNER_TOL_M, find_flaps

pytestmark = [pytest.mark.unit]

SIZE = (1.0, 0.6)  # the packaged blanket's (u, v) extents (m)


def line(a, b, n_m: float = 0.0, step_m: float = 0.002) -> np.ndarray:
    """A cut from a to b (u, v) at ``n_m`` above the mid-plane, a point every 2 mm, as ``BlanketCuts`` keeps it."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    k = max(2, int(np.linalg.norm(b - a) / step_m) + 1)
    uv = a + np.linspace(0, 1, k)[:, None] * (b - a)
    return np.column_stack([uv, np.full(k, n_m)])


#: The standard flap: the free edge along u at v = 0.1, the sides down to v = -0.05; hinge at v = -0.05.
EDGE = ((-0.15, 0.1), (0.15, 0.1))
SIDES = (((-0.15, 0.1), (-0.15, -0.05)), ((0.15, 0.1), (0.15, -0.05)))


def three_cuts(gap_m: float = 0.0, n_m: float = 0.0):
    """The edge and the two sides; the second side starts ``gap_m`` short of its corner."""
    (a1, b1), (a2, b2) = SIDES
    return [line(*EDGE, n_m=n_m), line(a1, b1), line((a2[0], a2[1] - gap_m), b2)]


def test_three_sides_cut_through_make_a_flap_hinged_along_the_fourth():
    (flap,) = find_flaps(three_cuts(), SIZE)
    assert flap.id == 0
    hinge = np.array(flap.hinge)
    edge = np.array(flap.edge)
    np.testing.assert_allclose(sorted(hinge[:, 0]), [-0.15, 0.15], atol=1e-9)
    np.testing.assert_allclose(hinge[:, 1], [-0.05, -0.05], atol=1e-9)
    np.testing.assert_allclose(edge[:, 1], [0.1, 0.1], atol=1e-9)
    assert flap.width_m == pytest.approx(0.15, abs=1e-9)
    assert flap.length_m == pytest.approx(0.30, abs=1e-9)
    # hinge direction = edge_dir x normal: the edge is towards +v, so the hinge runs towards +u
    assert hinge[1, 0] > hinge[0, 0]
    assert flap.matches_edge([[0.15, 0.1], [-0.15, 0.1]])  # either order
    assert not flap.matches_edge([[0.15, 0.1], [-0.15, 0.08]])


def test_cut_order_and_direction_do_not_matter_and_a_side_may_be_cut_in_two_goes():
    (a1, b1), (a2, b2) = SIDES
    cuts = [line(b2, a2), line((0.15, 0.1), (0.0, 0.1)), line((0.0, 0.1), (-0.15, 0.1)), line(b1, a1)]
    (flap,) = find_flaps(cuts, SIZE)
    np.testing.assert_allclose(np.array(flap.hinge)[:, 1], [-0.05, -0.05], atol=1e-9)


def test_an_l_shaped_polyline_is_two_sides():
    (a1, b1), (a2, b2) = SIDES
    l_shape = np.vstack([line(b1, a1), line(a1, EDGE[1])[1:]])
    (flap,) = find_flaps([l_shape, line(a2, b2)], SIZE)
    assert flap.width_m == pytest.approx(0.15, abs=1e-9)


def test_a_gap_within_the_corner_tolerance_still_frees_the_flap():
    assert len(find_flaps(three_cuts(gap_m=CORNER_TOL_M * 0.8), SIZE)) == 1


def test_two_sides_make_no_flap():
    assert find_flaps(three_cuts()[:2], SIZE) == []


def test_a_gap_of_2_cm_at_a_corner_makes_no_flap():
    assert find_flaps(three_cuts(gap_m=0.02), SIZE) == []


def test_a_cut_not_through_makes_no_flap():
    # the free edge only scored the outer layers: the blade tip 2 mm above the mid-plane (of a 6 mm blanket)
    assert find_flaps(three_cuts(n_m=0.002), SIZE) == []
    # through at the cut depth (the mid-plane), a tenth of a millimetre off: a flap
    assert len(find_flaps(three_cuts(n_m=0.0001), SIZE)) == 1


def test_sides_not_square_or_on_opposite_sides_make_no_flap():
    (a1, b1), (a2, _b2) = SIDES
    slanted = [line(*EDGE), line(a1, b1), line(a2, (0.25, -0.05))]
    assert find_flaps(slanted, SIZE) == []
    zigzag = [line(*EDGE), line(a1, b1), line(a2, (0.15, 0.25))]  # the second side goes the other way
    assert find_flaps(zigzag, SIZE) == []


def test_the_shorter_side_sets_the_hinge():
    (a1, b1), (a2, _b2) = SIDES
    (flap,) = find_flaps([line(*EDGE), line(a1, b1), line(a2, (0.15, 0.0))], SIZE)
    assert flap.width_m == pytest.approx(0.10, abs=1e-9)


def test_ids_count_from_first_id_and_a_second_flap_is_found_apart():
    cuts = [
        *three_cuts(),
        line((-0.45, -0.1), (-0.25, -0.1)),
        line((-0.45, -0.1), (-0.45, -0.25)),
        line((-0.25, -0.1), (-0.25, -0.25)),
    ]
    flaps = find_flaps(cuts, SIZE, first_id=3)
    assert [f.id for f in flaps] == [3, 4]


def _cut_through(cuts, scene, uv_line) -> None:
    """Feed ``cuts`` (``BlanketCuts``) the tip along ``uv_line`` (u, v, n) on the mid-plane, then out of it."""
    for uvn in uv_line:
        cuts.update(scene.blanket.from_plane(uvn))
    cuts.update(scene.blanket.from_plane([0.0, 0.0, 0.05]))  # out: the cut ends


def test_a_flap_the_sim_forms_leaves_the_shared_scene_model_as_compiled():
    """The sim places flaps in its own copy: a console (and its renderers) sharing the scene in one process
    builds its pictures from a nominal model, where a cleared slot is a speck again, not the sim's flap."""
    from era_common.model import SceneModel
    from sim_server.arm import ArmSimulation
    from sim_server.blanket import BlanketCuts

    scene = SceneModel()
    body = scene.flap_slots.slots[0].body
    compiled = scene.model.body_pos[body].copy()
    sim, cuts = ArmSimulation(scene), BlanketCuts(scene.blanket)
    for uv_line in three_cuts():
        _cut_through(cuts, scene, uv_line)
    (flap,) = sim.flaps.update(cuts)
    assert np.linalg.norm(sim.model.body_pos[body] - compiled) > 0.01, "the sim's flap is placed in its model"
    np.testing.assert_array_equal(scene.model.body_pos[body], compiled)
    renderer_scene = SceneModel(scene.model)  # as the predicted view builds its renderer's scene
    renderer_scene.flap_slots.place(renderer_scene.model, scene.blanket, flap)
    renderer_scene.flap_slots.show(renderer_scene.model, scene.blanket, [])
    np.testing.assert_array_equal(renderer_scene.model.body_pos[body], compiled)
