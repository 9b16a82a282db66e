"""String pulling's chord ends (``flown._candidates``) on Python numbers are the numpy
version's, for every start of many sample counts and candidate counts: the legs chosen, and so
every route and flown path, stay the same."""

from __future__ import annotations

import numpy as np

from gcs_planner.planning import flown


def _candidates_numpy(i: int, n: int, count: int) -> np.ndarray:
    near = np.arange(i + 1, min(i + 5, n))
    far = np.unique(np.round(np.geomspace(1, n - 1 - i, count)).astype(np.int64) + i)
    lin = np.unique(np.linspace(i + 1, n - 1, count).astype(np.int64))
    c = np.unique(np.concatenate([near, far, lin]))
    return c[(c > i) & (c < n)]


def test_candidates_are_the_numpy_ones() -> None:
    for count in (1, 2, 5, 24, 33):
        for n in [*range(2, 140), 997, 2049]:
            for i in range(n - 1):
                got = flown._candidates(i, n, count)
                assert got.dtype == np.int64
                np.testing.assert_array_equal(got, _candidates_numpy(i, n, count))
