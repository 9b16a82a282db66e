"""segment_distances against a brute force, degenerate segments (points) included: a vehicle
holding in the air is a point, and the distance of a leg to it must be the leg's, not its start's."""

from __future__ import annotations

import numpy as np

from gcs_planner.planning.separation import path_distance, segment_distances


def _brute(p: np.ndarray, q: np.ndarray) -> float:
    s = np.linspace(0.0, 1.0, 401)[:, None]
    a, b = p[0] + s * (p[1] - p[0]), q[0] + s * (q[1] - q[0])
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=2)))


def test_segment_distances_match_a_brute_force_with_points_on_either_side() -> None:
    rng = np.random.default_rng(3)
    for k in range(300):
        p, q = rng.normal(size=(2, 3)) * 20.0, rng.normal(size=(2, 3)) * 20.0
        if k % 3 == 0:
            q[1] = q[0]  # the second a point
        if k % 5 == 0:
            p[1] = p[0]  # the first a point
        d = float(segment_distances(p[0], p[1], q[0], q[1]))
        bf = _brute(p, q)
        assert d <= bf + 1e-9 and bf - d < 0.2, (k, d, bf)


def test_a_leg_passing_beside_a_point_is_that_close_whichever_comes_first() -> None:
    leg = np.array([[100.0, 100.0, 30.0], [100.0, 214.8, 30.0]])
    point = np.array([[99.2, 200.0, 30.0]])
    assert abs(path_distance(leg, point) - 0.8) < 1e-9
    assert abs(path_distance(point, leg) - 0.8) < 1e-9
