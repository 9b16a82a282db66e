"""PURE optimiser interface, result type, shared PIO operators and the optional final polish."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from gcs_planner.planning.problem import Problem

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class IterationInfo:
    stage: str  # "geomagnetic" | "landmark" | "polish"
    iteration: int  # 1-based within the stage
    iterations: int  # of the stage
    best_cost: float
    evaluations: int


Callback = Callable[[IterationInfo], None]


@dataclass(frozen=True, eq=False)
class OptimResult:
    x_best: FloatArray
    f_best: float
    history: FloatArray  # best cost after each iteration (initialisation first)
    history_evaluations: FloatArray  # evaluations spent at each history point
    evaluations: int
    stats: dict[str, float] = field(default_factory=dict)


class Optimiser(Protocol):
    name: str

    def minimize(
        self,
        problem: Problem,
        rng: np.random.Generator,
        *,
        max_evaluations: int | None = None,
        callback: Callback | None = None,
    ) -> OptimResult: ...


class Tracker:
    """Best-ever bookkeeping, history, clip counters and the evaluation budget."""

    def __init__(self, problem: Problem, max_evaluations: int | None) -> None:
        self.problem = problem
        self.budget = max_evaluations
        self.start = problem.evaluations
        self.x_best: FloatArray | None = None
        self.f_best = np.inf
        self.history: list[float] = []
        self.history_evals: list[int] = []
        self.stats: dict[str, float] = {"clips": 0.0, "cauchy_clips": 0.0, "cauchy_draws": 0.0}

    @property
    def used(self) -> int:
        return self.problem.evaluations - self.start

    def can_spend(self, n: int) -> bool:
        return self.budget is None or self.used + n <= self.budget

    def evaluate(self, x: FloatArray) -> FloatArray:
        f = self.problem.evaluate(x)
        i = int(np.argmin(f))
        if f[i] < self.f_best:
            self.f_best, self.x_best = float(f[i]), x[i].copy()
        return f

    def clip(self, x: FloatArray) -> FloatArray:
        c = np.clip(x, 0.0, 1.0)
        self.stats["clips"] += float(np.count_nonzero(c != x))
        return c

    def cauchy(self, draw: FloatArray, limit: float) -> FloatArray:
        self.stats["cauchy_draws"] += float(draw.size)
        self.stats["cauchy_clips"] += float(np.count_nonzero(np.abs(draw) > limit))
        return np.clip(draw, -limit, limit)

    def record(self) -> None:
        self.history.append(self.f_best)
        self.history_evals.append(self.used)

    def result(self) -> OptimResult:
        assert self.x_best is not None
        return OptimResult(
            self.x_best,
            self.f_best,
            np.array(self.history),
            np.array(self.history_evals, dtype=float),
            self.used,
            dict(self.stats),
        )


def map_compass_step(
    x: FloatArray,
    v: FloatArray,
    x_g: FloatArray,
    t: int,
    r_factor: float,
    v_limit: float,
    rng: np.random.Generator,
    per_dimension: bool,
) -> tuple[FloatArray, FloatArray]:
    """Duan's map-and-compass operator: V = V e^{-Rt} + rand (Xg - X), |V| <= limit, X += V."""
    shape = x.shape if per_dimension else (x.shape[0], 1)
    v = v * np.exp(-r_factor * t) + rng.random(shape) * (x_g - x)
    v = np.clip(v, -v_limit, v_limit)
    return x + v, v


def polish(
    problem: Problem,
    x: FloatArray,
    f: float,
    rng: np.random.Generator,
    evaluations: int,
    *,
    batch: int = 20,
    sigma: float = 0.02,
) -> tuple[FloatArray, float, int]:
    """Cheap local refinement of one point: batches of Gaussian steps, best kept, step adapted
    (grown x1.5 on success, halved otherwise). Returns (x, f, evaluations spent)."""
    spent = 0
    x = np.asarray(x, dtype=float).copy()
    while spent + batch <= evaluations:
        cand = np.clip(x + sigma * rng.standard_normal((batch, x.size)), 0.0, 1.0)
        fc = problem.evaluate(cand)
        spent += batch
        i = int(np.argmin(fc))
        if fc[i] < f:
            x, f = cand[i].copy(), float(fc[i])
            sigma = min(sigma * 1.5, 0.2)
        else:
            sigma = max(sigma * 0.5, 1e-4)
    return x, f, spent
