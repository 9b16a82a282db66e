"""supervisor.obstruction: who must yield to a vehicle holding in the air (pure geometry)."""

from __future__ import annotations

import numpy as np

from gcs_planner.supervisor.obstruction import Flying, ahead, clear_of_held, obstructions, reach_m

NORTH = np.array([[100.0, -100.0, 30.0], [100.0, 350.0, 30.0], [100.0, 350.0, 0.0]])


def test_ahead_cuts_a_polyline_at_a_length_and_keeps_short_ones_whole() -> None:
    cut = ahead(NORTH, 100.0)
    assert np.allclose(cut, [[100.0, -100.0, 30.0], [100.0, 0.0, 30.0]])
    assert np.allclose(ahead(NORTH, 1e4), NORTH)
    assert np.allclose(ahead(NORTH, 0.0), NORTH[:1])
    # a cut in the second leg keeps the first vertex
    assert np.allclose(ahead(NORTH, 460.0)[-1], [100.0, 350.0, 20.0])


def test_a_flying_vehicle_yields_only_once_its_path_ahead_reaches_the_held_one() -> None:
    held = {1: np.array([99.2, 200.0, 30.0]), 3: np.array([400.0, 0.0, 30.0])}
    far = Flying(NORTH, 7.0, 2.5)  # 115 m ahead tested: the held vehicle is 300 m on
    assert reach_m(far) == 7.0 * 15.0 + 49.0 / 5.0
    assert obstructions(held, {2: far}, 15.0) == []
    near = Flying(NORTH + [0.0, 200.0, 0.0], 7.0, 2.5)  # from y = 100: it passes 0.8 m beside it
    (ob,) = obstructions(held, {2: near}, 15.0)
    assert (ob.flying, ob.held) == (2, 1) and abs(ob.distance_m - 0.8) < 1e-6
    # a held vehicle is no obstacle to itself, nor one above the separation
    assert obstructions({2: held[1]}, {2: near}, 15.0) == []
    high = {1: np.array([99.2, 200.0, 50.0])}
    assert obstructions(high, {2: near}, 15.0) == []


def test_the_way_is_clear_once_the_held_vehicle_has_moved_off_the_path() -> None:
    path = NORTH + [0.0, 200.0, 0.0]
    assert not clear_of_held(path, {1: np.array([99.2, 200.0, 30.0])}, 15.0, 120.0)
    assert clear_of_held(path, {1: np.array([130.0, 200.0, 30.0])}, 15.0, 120.0)
    assert clear_of_held(path, {}, 15.0, 120.0)
