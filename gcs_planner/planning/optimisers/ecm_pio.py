"""PURE ECM-PIO: pigeon-inspired optimisation with Cauchy mutation (the paper's sections 2.1-2.3).

Geomagnetic stage (Nc1 iterations): Duan's map-and-compass update towards the global best, then the
Cauchy mutation ``X' = X + c1 (X - Xg)`` with one ``c1 = tan(pi (rand - 1/2))`` per pigeon (eqs. 4-5)
and greedy selection of the better of X and X' (eq. 6; a second evaluation per pigeon, counted).
Landmark stage (Nc2 iterations): ``X = X + c2 (Xg - X)`` with ``c2 = tan(pi/2 rand)`` per pigeon
(eqs. 7-8). Xg is the best pigeon ever seen (elitist). Extreme Cauchy draws are clipped to
``cauchy_clip`` and counted; positions are clipped to [0, 1] and counted. The classic population
halving of the landmark stage is a switch (off by default, docs/algorithm.md).

``mutation="adaptive"`` (``"paper"``, the default, is eq. 5 alone) goes past the paper where eq. 5
stops working: the map-and-compass pull collapses the swarm onto Xg within a few tens of
iterations, after which ``X - Xg`` is ~0 and eq. 5 no longer moves anyone, so the search stalls
on the seeded route. A pigeon that has come within ``sigma sqrt(D)`` of Xg is instead mutated
around Xg itself, ``X' = Xg + sigma c`` with a standard Cauchy draw per dimension, and sigma adapts
to success (x1.5 after an iteration that improved Xg, x0.8 otherwise, within [1e-4, 0.1]). Pigeons
still far from Xg keep eq. 5. The greedy selection and the evaluation count are unchanged.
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


def cauchy_c1(rng: np.random.Generator, n: int) -> np.ndarray:
    """Eq. 4: standard Cauchy draws (sign split 50/50, median |c1| = 1)."""
    return np.tan(np.pi * (rng.random(n) - 0.5))


def cauchy_c2(rng: np.random.Generator, n: int) -> np.ndarray:
    """Eq. 7: half-Cauchy draws, c2 >= 0 (median 1)."""
    return np.tan(0.5 * np.pi * rng.random(n))


@dataclass
class EcmPio:
    pigeons: int = 50
    iterations_geomagnetic: int = 100
    iterations_landmark: int = 50
    velocity_limit: float = 1.2
    map_compass_factor: float = 0.2
    landmark_halving: bool = False
    min_pigeons: int = 4
    cauchy_clip: float = 10.0
    rand_per_dimension: bool = False
    initial_velocity: float = 0.05  # |V0| as a fraction of the velocity limit
    mutation: str = "paper"  # "paper": eq. 5 only; "adaptive": see the module docstring
    sigma0: float = 0.02  # initial scale of the adaptive mutation around Xg (normalised units)
    name: str = "ecm-pio"

    def __post_init__(self) -> None:
        if self.mutation not in ("paper", "adaptive"):
            raise ValueError(f"mutation must be 'paper' or 'adaptive', not {self.mutation!r}")

    def _mutate(
        self,
        tr: Tracker,
        x: np.ndarray,
        x_g: np.ndarray,
        sigma: float,
        rng: np.random.Generator,
    ) -> np.ndarray:
        """Eq. 5 for every pigeon ("paper"), or around Xg for those already near it ("adaptive")."""
        c1 = tr.cauchy(cauchy_c1(rng, len(x)), self.cauchy_clip)
        xm = x + c1[:, None] * (x - x_g)
        if self.mutation == "adaptive":
            near = np.linalg.norm(x - x_g, axis=1) < sigma * np.sqrt(x.shape[1])
            if near.any():
                c = tr.cauchy(cauchy_c1(rng, int(near.sum()) * x.shape[1]), self.cauchy_clip)
                xm[near] = x_g + sigma * c.reshape(-1, x.shape[1])
                tr.stats["mutations_around_best"] = tr.stats.get(
                    "mutations_around_best", 0.0
                ) + float(near.sum())
        return tr.clip(xm)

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
        sigma = self.sigma0
        for t in range(1, self.iterations_geomagnetic + 1):
            if not tr.can_spend(2 * len(x)):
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
            f_before = tr.f_best
            xm = self._mutate(tr, x, tr.x_best, sigma, rng)
            fm = tr.evaluate(xm)
            sigma = min(sigma * 1.5, 0.1) if tr.f_best < f_before else max(sigma * 0.8, 1e-4)
            better = fm < f
            x = np.where(better[:, None], xm, x)
            f = np.where(better, fm, f)
            tr.record()
            if callback:
                callback(
                    IterationInfo("geomagnetic", t, self.iterations_geomagnetic, tr.f_best, tr.used)
                )
        for t in range(1, self.iterations_landmark + 1):
            if self.landmark_halving and len(x) > self.min_pigeons:
                keep = np.argsort(f, kind="stable")[: max(len(x) // 2, self.min_pigeons)]
                x, f = x[keep], f[keep]
            if not tr.can_spend(len(x)):
                break
            assert tr.x_best is not None
            c2 = tr.cauchy(cauchy_c2(rng, len(x)), self.cauchy_clip)
            x = tr.clip(x + c2[:, None] * (tr.x_best - x))
            f = tr.evaluate(x)
            tr.record()
            if callback:
                callback(IterationInfo("landmark", t, self.iterations_landmark, tr.f_best, tr.used))
        return tr.result()
