"""``flown.tube_margins`` compiled (``kernels.tube_leg_margins``) gives the numpy margins
(``separation.segment_distances``, the minimum over the tubes' legs, less the radius) bit for
bit: crossing, parallel, collinear and degenerate legs (a vehicle holding: a repeated
waypoint), in the batch sizes string pulling asks for."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.planning import flown


def _tubes(rng: np.random.Generator) -> list[np.ndarray]:
    walk = [
        np.cumsum(rng.normal(0.0, 60.0, (int(rng.integers(2, 25)), 3)), axis=0) for _ in range(3)
    ]
    hold = np.repeat(rng.normal(0.0, 100.0, (1, 3)), 3, axis=0)  # a point, three times
    line = np.array([[0.0, 0.0, 50.0], [400.0, 0.0, 50.0], [400.0, 300.0, 50.0]])
    return [*walk, hold, line, line[:1]]  # and a one-point path (no legs)


def test_tube_margins_are_the_numpy_margins(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(31)
    for _ in range(40):
        tubes = _tubes(rng)
        radius = float(rng.uniform(0.0, 40.0))
        margins = flown.tube_margins(tubes, radius)
        assert margins is not None
        for m in (1, 2, 4, 7, 30):
            a = rng.normal(0.0, 150.0, (m, 3))
            b = a + rng.normal(0.0, 80.0, (m, 3))
            b[::3] = a[::3]  # zero-length legs
            if m > 1:  # parallel to and along the straight tube, overlapping it
                a[1] = [50.0, float(rng.uniform(-5, 5)), 50.0]
                b[1] = [350.0, a[1, 1], 50.0]
            fast = margins(a, b)
            monkeypatch.setattr(flown, "USE_KERNELS", False)
            slow = margins(a, b)
            monkeypatch.setattr(flown, "USE_KERNELS", True)
            np.testing.assert_array_equal(fast, slow)


def test_no_tubes_no_margins() -> None:
    assert flown.tube_margins([np.zeros((1, 3))], 5.0) is None
