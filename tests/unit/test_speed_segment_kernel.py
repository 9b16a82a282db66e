"""The compiled segment query (``world.kernels.segment_clearance``) gives the numpy branch and
bound's values bit for bit: plain, with the stop test string pulling uses, with settling, with
one ring and with two (``signed_distance``'s expanding radii), and inflated sets."""

from __future__ import annotations

import numpy as np
import pytest
from city_worlds import small_city_world

from gcs_planner.world import query
from gcs_planner.world.query import PrismSet


def both(monkeypatch: pytest.MonkeyPatch, fn):  # type: ignore[no-untyped-def]
    fast = fn()
    monkeypatch.setattr(query, "USE_KERNELS", False)
    slow = fn()
    monkeypatch.setattr(query, "USE_KERNELS", True)
    return fast, slow


@pytest.mark.parametrize("inflate", [0.0, 5.0])
def test_segment_clearance_is_the_numpy_branch_and_bound(
    monkeypatch: pytest.MonkeyPatch, inflate: float
) -> None:
    ps = PrismSet.from_buildings(small_city_world().buildings)
    if inflate:
        ps = PrismSet(
            ps._kind[: ps.n].tolist(),
            ps._box[: ps.n],
            [None] * ps.n,
            np.zeros((ps.n, 3)),
            inflate_m=inflate,
        )
    assert ps._compiled
    rng = np.random.default_rng(5)
    a = rng.uniform([-120.0, -120.0, 0.0], [520.0, 520.0, 80.0], (400, 3))
    # long and short legs: across the city, and a few metres (chords of a string pull)
    b = np.where(
        (np.arange(400) % 2 == 0)[:, None],
        rng.uniform(-120, 520, (400, 3)),
        a + rng.normal(0, 6, (400, 3)),
    )
    b[:5] = a[:5]  # zero-length legs
    rings = set()
    for cap in (1.0, 9.0, 11.0, 30.0):
        rings.add(len(ps._rings(cap + min(max(cap, 2.0), 50.0))))
        fast, slow = both(monkeypatch, lambda c=cap: ps.segment_clearance(a, b, c))
        np.testing.assert_array_equal(fast, slow)
        assert (fast < 0).any() and (fast == cap).any()
        for req, tol in ((8.0, 0.25), (8.0, -2.0)):
            kw = {"stop_below": (req, tol), "settle_m": req + 1e-6 - tol}
            fast, slow = both(monkeypatch, lambda c=cap, k=kw: ps.segment_clearance(a, b, c, **k))
            np.testing.assert_array_equal(fast, slow)
            # and the booleans a leg test reads are those of the full minimum
            full = ps.segment_clearance(a, b, cap)
            np.testing.assert_array_equal(fast - req >= -tol, full - req >= -tol)
    assert rings >= {1, 2}  # both kernel shapes were compared
