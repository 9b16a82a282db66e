"""``WorldGeometry.wind_leg_clearance``'s compiled closed form (``kernels.wind_leg_bounds``)
gives the numpy version's values bit for bit: legs beside, through, above and below the
cylinders, short and degenerate ones, at the caps the leg tests use."""

from __future__ import annotations

import numpy as np
import pytest
from city_worlds import small_city_world

from gcs_planner.planning import geometry as geometry_module
from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.world.model import WindZone

WIND = (
    WindZone(np.array([200.0, 200.0]), 40.0, 20.0, 0.0, 1000.0),
    WindZone(np.array([100.0, 300.0]), 25.0, 20.0, 30.0, 70.0),  # a slab: some legs sampled
    WindZone(np.array([330.0, 90.0]), 60.0, 60.0),  # to the sky
)


@pytest.mark.parametrize("cap", [0.5, 1.0, 1.75, 11.0])
def test_wind_leg_bounds_are_the_numpy_closed_form(
    monkeypatch: pytest.MonkeyPatch, cap: float
) -> None:
    geo = WorldGeometry.build(small_city_world(WIND), building_required_m=8.0, no_fly_margin_m=5.0)
    rng = np.random.default_rng(21)
    n = 3000
    a = rng.uniform([-80.0, -80.0, 0.0], [480.0, 480.0, 110.0], (n, 3))
    b = np.where(
        (np.arange(n) % 3 == 0)[:, None],
        rng.uniform([-80.0, -80.0, 0.0], [480.0, 480.0, 110.0], (n, 3)),
        a + rng.normal(0.0, 30.0, (n, 3)) * [1.0, 1.0, 0.3],
    )
    b[::50] = a[::50]  # points: zero-length legs
    b[1::50, :2] = a[1::50, :2]  # vertical legs
    for settle in (None, 1e-6):
        fast = geo.wind_leg_clearance(a, b, cap, settle)
        monkeypatch.setattr(geometry_module, "USE_KERNELS", False)
        slow = geo.wind_leg_clearance(a, b, cap, settle)
        monkeypatch.setattr(geometry_module, "USE_KERNELS", True)
        np.testing.assert_array_equal(fast, slow)
        assert (fast < 0.0).any() and (fast < cap).any() and (fast == cap).any()
