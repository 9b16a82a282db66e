"""``PrismSet.samples_below`` (the cheap every-4th-sample rejection of ``WorldGeometry``'s leg
tests) compiled for box buildings gives the numpy booleans: the signed distances of the same
sample points, with one ring and with two."""

from __future__ import annotations

import numpy as np
import pytest
from city_worlds import small_city_world

from gcs_planner.world import query
from gcs_planner.world.query import PrismSet


def _reference(ps: PrismSet, a, b, n_int, every, cap, threshold):  # type: ignore[no-untyped-def]
    """The straightforward numpy version: every sample point, then any below the threshold."""
    out = np.zeros(len(a), dtype=bool)
    for i in range(len(a)):
        t = np.arange(0, n_int[i] + 1, every) / n_int[i]
        d = ps.signed_distance(a[i] + t[:, None] * (b[i] - a[i]), cap)
        out[i] = bool((d < threshold).any())
    return out


@pytest.mark.parametrize("every", [1, 4])
def test_samples_below_is_the_numpy_test(monkeypatch: pytest.MonkeyPatch, every: int) -> None:
    ps = PrismSet.from_buildings(small_city_world().buildings)
    assert ps._compiled
    rng = np.random.default_rng(9)
    a = rng.uniform([-120.0, -120.0, 0.0], [520.0, 520.0, 90.0], (600, 3))
    b = np.where(
        (np.arange(600) % 3 == 0)[:, None],
        rng.uniform([-120.0, -120.0, 0.0], [520.0, 520.0, 90.0], (600, 3)),
        a + rng.normal(0.0, 15.0, (600, 3)),
    )
    for cap, threshold in ((11.0, 9.75), (11.0, 10.25), (24.0, 12.0), (80.0, 30.0)):
        step = min(max(cap, 2.0), 50.0)
        n_int = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / step).astype(np.int64), 1)
        fast = ps.samples_below(a, b, n_int, every, cap + step, threshold)
        monkeypatch.setattr(query, "USE_KERNELS", False)
        slow = ps.samples_below(a, b, n_int, every, cap + step, threshold)
        ref = _reference(ps, a, b, n_int, every, cap + step, threshold)
        monkeypatch.setattr(query, "USE_KERNELS", True)
        np.testing.assert_array_equal(fast, slow)
        np.testing.assert_array_equal(fast, ref)
        assert 0 < fast.sum() < len(a)  # some legs rejected, others not
