"""The small seeded city the planning unit tests share: 400 m x 400 m, roofs 15-60 m, the four
corners kept clear (imported by the test modules; not a test file)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from gcs_planner.world.city import CitySpec, generate_city
from gcs_planner.world.model import NoFlyZone, WindZone, World

CORNERS = ((0, 0, 30), (400, 400, 30), (0, 400, 30), (400, 0, 30))


def small_city_world(
    wind: Sequence[WindZone] = (),
    zones: Sequence[NoFlyZone] = (),
    keep_clear_m: tuple[tuple[float, float, float], ...] = CORNERS,
) -> World:
    spec = CitySpec(
        size_m=(400.0, 400.0),
        block_m=70.0,
        street_m=30.0,
        height_min_m=15.0,
        height_max_m=60.0,
        density=0.6,
        keep_clear_m=keep_clear_m,
    )
    b = generate_city(spec, np.random.default_rng(5))
    return World(
        b, np.array([-50.0, -50, 0]), np.array([450.0, 450, 100]), tuple(wind), tuple(zones)
    )
