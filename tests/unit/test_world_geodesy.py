"""ENU <-> WGS84 round trips about a mission origin (world.geodesy)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_planner.world.geodesy import Origin, en_to_lonlat, enu_to_lla, lla_to_enu, lonlat_to_en

origins = st.builds(Origin, st.floats(-80, 80), st.floats(-180, 180), st.floats(-100, 3000))
enu = st.lists(
    st.tuples(st.floats(-20000, 20000), st.floats(-20000, 20000), st.floats(-50, 2000)),
    min_size=1,
    max_size=20,
)


@settings(max_examples=60, deadline=None)
@given(origins, enu)
def test_enu_lla_enu_round_trip_below_a_millimetre(origin, pts):
    p = np.array(pts)
    back = lla_to_enu(enu_to_lla(p, origin), origin)
    assert np.max(np.abs(back - p)) < 1e-3


# lon/lat pairs live on the ellipsoid while en_to_lonlat starts from the tangent plane, so the
# 2D round trip drifts by about d**3 / (2 R**2): 0.3 mm at 3 km, 1.5 mm at 5 km (a city's scale).
en_local = st.lists(
    st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000)), min_size=1, max_size=20
)


@settings(max_examples=60, deadline=None)
@given(origins, en_local)
def test_lonlat_round_trip_and_shapes(origin, pts):
    en = np.array(pts).reshape(-1, 1, 2)
    ll = en_to_lonlat(en, origin)
    assert ll.shape == en.shape
    assert np.max(np.abs(lonlat_to_en(ll, origin) - en)) < 1e-3


def test_origin_maps_to_zero_and_north_is_north():
    o = Origin(47.397742, 8.545594, 488.0)
    np.testing.assert_allclose(lla_to_enu([47.397742, 8.545594, 488.0], o), 0, atol=1e-6)
    north = enu_to_lla([0.0, 1000.0, 0.0], o)
    east = enu_to_lla([1000.0, 0.0, 0.0], o)
    assert north[0] > o.lat_deg and abs(north[1] - o.lon_deg) < 1e-9
    assert east[1] > o.lon_deg
    # ~1000 m of latitude is ~0.009 degrees
    assert abs((north[0] - o.lat_deg) * 111_200 - 1000) < 5
