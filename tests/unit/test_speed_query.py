"""The leg-clearance fast paths give the same values / booleans as the plain algorithm."""

from __future__ import annotations

import numpy as np
from city_worlds import CORNERS, small_city_world
from tolerances import assert_close

from gcs_planner.planning.geometry import WorldGeometry
from gcs_planner.world.model import WindZone, World
from gcs_planner.world.query import _SEGMENT_TOL_M, PrismSet


def city() -> World:
    wind = (WindZone(np.array([200.0, 200.0]), 40.0, 20.0, 0.0, 1000.0),)
    return small_city_world(wind, keep_clear_m=CORNERS[:2])


def plain_segment_clearance(ps: PrismSet, a: np.ndarray, b: np.ndarray, cap: float) -> np.ndarray:
    """The branch and bound with separate left and right end queries (the previous code)."""
    seg_len = np.linalg.norm(b - a, axis=1)
    step = min(max(cap, 2.0), 50.0)
    inner = cap + step
    n_int = np.maximum(np.ceil(seg_len / step).astype(np.int64), 1)
    seg = np.repeat(np.arange(len(a)), n_int)
    j = np.arange(seg.size) - np.repeat(np.cumsum(n_int) - n_int, n_int)
    t0, t1 = j / n_int[seg], (j + 1) / n_int[seg]
    d0 = ps.signed_distance(a[seg] + t0[:, None] * (b - a)[seg], inner)
    d1 = ps.signed_distance(a[seg] + t1[:, None] * (b - a)[seg], inner)
    best = np.full(len(a), cap)
    np.minimum.at(best, seg, np.minimum(d0, d1))
    while seg.size:
        keep = (d0 + d1 - (t1 - t0) * seg_len[seg]) / 2.0 < best[seg] - _SEGMENT_TOL_M
        seg, t0, t1, d0, d1 = seg[keep], t0[keep], t1[keep], d0[keep], d1[keep]
        if not seg.size:
            break
        tm = (t0 + t1) / 2.0
        dm = ps.signed_distance(a[seg] + tm[:, None] * (b - a)[seg], inner)
        np.minimum.at(best, seg, dm)
        seg = np.concatenate([seg, seg])
        t0, t1 = np.concatenate([t0, tm]), np.concatenate([tm, t1])
        d0, d1 = np.concatenate([d0, dm]), np.concatenate([dm, d1])
    return best


def legs(n: int = 600) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    a = rng.uniform([-50, -50, 0], [450, 450, 100], (n, 3))
    return a, a + rng.normal(0.0, 80.0, (n, 3)) * [1, 1, 0.2]


def test_shared_end_points_give_the_plain_segment_clearance() -> None:
    ps = PrismSet.from_buildings(city().buildings)
    a, b = legs()
    for cap in (1.0, 11.0, 60.0):
        want = plain_segment_clearance(ps, a, b, cap)
        assert (want < cap).any()
        assert_close(ps.segment_clearance(a, b, cap), want)


def test_stopped_segments_keep_the_boolean_and_the_others_their_value() -> None:
    ps = PrismSet.from_buildings(city().buildings)
    a, b = legs()
    full = ps.segment_clearance(a, b, 11.0)
    got = ps.segment_clearance(a, b, 11.0, stop=lambda best: best < 8.0)
    assert ((full < 8.0) & (got != full)).any()  # some failing legs stopped early
    np.testing.assert_array_equal(got < 8.0, full < 8.0)
    assert_close(got[full >= 8.0], full[full >= 8.0])
    assert (got >= full).all()


def test_legs_clear_are_the_margin_booleans_with_wind() -> None:
    geo = WorldGeometry.build(city(), building_required_m=8.0, no_fly_margin_m=5.0)
    a, b = legs()
    m = geo.leg_margins(a, b)
    for tol in (-0.5, 0.0, 0.25, 1.5):
        got = geo.legs_clear(a, b, tol)
        assert got.any() and (~got).any()
        np.testing.assert_array_equal(got, m >= -tol)


def test_height_cap_raster_equals_the_per_building_loop() -> None:
    from scipy.ndimage import maximum_filter

    from gcs_planner.planning.geometry import HeightCap

    world = city()
    cap = HeightCap.build(world, radius_m=25.0)
    assert cap is not None
    lo = np.array([cap.x0, cap.y0])
    top = np.zeros(cap.top_m.shape, dtype=np.float32)
    for b in world.buildings:
        i0, j0 = np.floor((b.footprint_m.min(axis=0) - lo) / cap.cell_m).astype(int)
        i1, j1 = np.floor((b.footprint_m.max(axis=0) - lo) / cap.cell_m).astype(int)
        sl = top[i0 : i1 + 1, j0 : j1 + 1]
        np.maximum(sl, b.height_m, out=sl)
    k = int(np.ceil(25.0 / cap.cell_m)) + 1
    want = maximum_filter(top, size=2 * k + 1, mode="constant", cval=0.0)
    assert want.max() > 0.0
    np.testing.assert_array_equal(cap.top_m, want)


def test_last_clear_is_the_last_clear_leg_with_and_without_extra() -> None:
    geo = WorldGeometry.build(city(), building_required_m=8.0, no_fly_margin_m=5.0)
    a, b = legs(300)
    rng = np.random.default_rng(9)

    def extra(p: np.ndarray, q: np.ndarray) -> np.ndarray:
        return np.where(q[:, 0] > 200.0, -1.0, 1.0)  # a keep-out by the end point's x

    found = 0
    for start in range(0, 300, 20):
        aa = np.repeat(a[start][None], 40, axis=0)
        bb = b[rng.integers(0, 300, 40)]
        for tol in (0.0, 0.25, 1.5):
            ok = geo.legs_clear(aa, bb, tol)
            want = int(np.flatnonzero(ok)[-1]) if ok.any() else -1
            assert geo.last_clear(aa, bb, tol) == want
            ok &= extra(aa, bb) >= -tol
            want = int(np.flatnonzero(ok)[-1]) if ok.any() else -1
            assert geo.last_clear(aa, bb, tol, extra) == want
            found += want >= 0
    assert found > 5


def test_settled_intervals_keep_the_boolean() -> None:
    ps = PrismSet.from_buildings(city().buildings)
    a, b = legs()
    full = ps.segment_clearance(a, b, 11.0)
    settled = 0
    for t in (8.0, 9.5, 10.9):
        got = ps.segment_clearance(a, b, 11.0, settle_m=t + 1e-6)
        assert (got >= full).all()
        settled += int(((got > full) & (full >= t)).sum())
        np.testing.assert_array_equal(got >= t, full >= t)
    assert settled > 0
