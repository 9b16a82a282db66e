"""PURE classic PIO (Duan & Qiao 2014), the paper's baseline.

Map-and-compass stage (Nc1 iterations): ``V = V e^{-Rt} + rand (Xg - X)``, ``X = X + V``.
Landmark stage (Nc2 iterations): sort, keep the better half (down to ``min_pigeons``), move every
pigeon by ``rand (Xc - X)`` towards the fitness-weighted centre ``Xc = sum(X_i w_i) / sum(w_i)``
with ``w_i = 1 / (f_i - f_min + 1)`` (a shift-invariant fitness for minimisation).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gcs_planner.planning.optimisers.base import (
    Callback,
    IterationInfo,
    OptimResult,
    Tracker,
    map_compass_step,
)
from gcs_planner.planning.problem import Problem


@dataclass
class ClassicPio:
    pigeons: int = 50
    iterations_geomagnetic: int = 100
    iterations_landmark: int = 50
    velocity_limit: float = 1.2
    map_compass_factor: float = 0.2
    landmark_halving: bool = True
    min_pigeons: int = 4
    rand_per_dimension: bool = False
    initial_velocity: float = 0.05
    name: str = "pio"

    def minimize(
        self,
        problem: Problem,
        rng: np.random.Generator,
        *,
        max_evaluations: int | None = None,
        callback: Callback | None = None,
    ) -> OptimResult:
        tr = Tracker(problem, max_evaluations)
        m, dim = self.pigeons, problem.dim
        x = tr.clip(problem.initial(rng, m, dim))
        v = rng.uniform(-1.0, 1.0, (m, dim)) * self.velocity_limit * self.initial_velocity
        f = tr.evaluate(x)
        tr.record()
        for t in range(1, self.iterations_geomagnetic + 1):
            if not tr.can_spend(len(x)):
                break
            assert tr.x_best is not None
            x, v = map_compass_step(
                x,
                v,
                tr.x_best,
                t,
                self.map_compass_factor,
                self.velocity_limit,
                rng,
                self.rand_per_dimension,
            )
            x = tr.clip(x)
            f = tr.evaluate(x)
            tr.record()
            if callback:
                callback(
                    IterationInfo("geomagnetic", t, self.iterations_geomagnetic, tr.f_best, tr.used)
                )
        for t in range(1, self.iterations_landmark + 1):
            order = np.argsort(f, kind="stable")
            n_keep = max(len(x) // 2, self.min_pigeons) if self.landmark_halving else len(x)
            keep = order[: min(n_keep, len(x))]
            x, f = x[keep], f[keep]
            if not tr.can_spend(len(x)):
                break
            w = 1.0 / (f - f.min() + 1.0)
            centre = (x * w[:, None]).sum(axis=0) / w.sum()
            shape = x.shape if self.rand_per_dimension else (len(x), 1)
            x = tr.clip(x + rng.random(shape) * (centre - x))
            f = tr.evaluate(x)
            tr.record()
            if callback:
                callback(IterationInfo("landmark", t, self.iterations_landmark, tr.f_best, tr.used))
        return tr.result()
