"""The plan command's fork map returns what the builtin map returns, in order."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_planner.commands.plan import _SHARED, ForkMap


def _square_sum(a: np.ndarray) -> float:
    return float((a * a).sum())


@pytest.mark.timeout(30)
def test_fork_map_is_the_builtin_map_and_leaves_nothing_shared() -> None:
    tasks = [np.arange(k, k + 50, dtype=float) for k in range(5)]
    assert ForkMap(2)(_square_sum, iter(tasks)) == list(map(_square_sum, tasks))
    assert _SHARED == []
