"""PURE optimisation problem: what an optimiser sees (dimension, vectorised cost, initial swarm).

The optimisers work in normalised coordinates ([0, 1]^dim) and know nothing about paths; the
planner builds a ``Problem`` per vehicle from its ``PathCost`` and seeding strategy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def _uniform(rng: np.random.Generator, n: int, dim: int) -> FloatArray:
    return rng.random((n, dim))


@dataclass(eq=False)
class Problem:
    dim: int
    cost: Callable[[FloatArray], FloatArray]  # (P, dim) -> (P,)
    initial: Callable[[np.random.Generator, int, int], FloatArray] = _uniform  # (rng, P, dim)
    name: str = ""
    evaluations: int = field(default=0, init=False)

    def evaluate(self, x: FloatArray) -> FloatArray:
        """Costs (P,) of pigeons (P, dim); counts every evaluation."""
        x = np.atleast_2d(x)
        self.evaluations += x.shape[0]
        return np.asarray(self.cost(x), dtype=float)
