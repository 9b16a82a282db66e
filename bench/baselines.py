"""Baselines for ECM-PIO on the planner's own problem, cost and evaluation budget, and OMPL planners.

Every optimiser baseline runs inside ``planner.plan_vehicle``, the pipeline ECM-PIO runs in:
the same corridor search and frame probe, the same ``Problem`` (cost of eq. 12 plus penalties, the
same seeded initial swarm sampler), the same final polish and the same flown-leg extraction. Only
the optimiser differs: ``plan_with(method, ...)`` swaps it in for one call by wrapping
``gcs_planner.planning.optimisers.make`` (and checks the swap really happened). Each gets the
evaluation budget ECM-PIO spends, ``M (1 + 2 Nc1 + Nc2)``:

- ``ecm-pio``: the planner's ECM-PIO, unchanged.
- ``pio``: classic PIO (population halving in the landmark stage) with extra map-and-compass
  iterations so that it spends the same budget.
- ``pso``: pyswarms ``GlobalBestPSO`` (Clerc's constriction coefficients, clipping at the box).
- ``de``: ``scipy.optimize.differential_evolution`` (best1bin, vectorised, ``init`` = the swarm).
- ``cma-es``: ``cma`` with its default population, started at the best initial pigeon; restarts
  while the budget lasts.
- ``random``: the initial swarm, then uniform samples (what the seeds alone are worth).

``ompl_plan`` runs OMPL's RRT*, Informed RRT* or BIT* for a wall-clock budget on the same world
(R^3 inside the world bounds and the altitude band; the validity checker and motion validator
are ``PrismSet.signed_distance`` / ``segment_clearance`` with the safety distance), and reports
the length of what it returns, takeoff and landing columns included, checked like our paths.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace

import numpy as np

from gcs_planner.mission.model import Mission, Vehicle
from gcs_planner.planning import optimisers
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.planning.optimisers.base import Callback, IterationInfo, OptimResult, Tracker
from gcs_planner.planning.planner import plan_vehicle
from gcs_planner.planning.problem import Problem
from gcs_planner.planning.single import SingleResult
from gcs_planner.world.query import PrismSet

METHODS = ("ecm-pio", "pio", "pso", "de", "cma-es", "random")
OMPL_PLANNERS = ("RRTstar", "InformedRRTstar", "BITstar")
# methods that need a package of the `baselines` extra (pip install -e '.[baselines]')
_METHOD_PACKAGE = {"pso": "pyswarms", "cma-es": "cma"}


def unavailable_methods(methods: list[str]) -> dict[str, str]:
    """The methods among ``methods`` whose optional package is not installed, with that package."""
    import importlib.util

    return {
        m: pkg
        for m in methods
        if (pkg := _METHOD_PACKAGE.get(m)) is not None and importlib.util.find_spec(pkg) is None
    }


def budget_of(config: PlannerConfig) -> int:
    """ECM-PIO's evaluations: initial swarm, two per pigeon per geomagnetic iteration, one per
    pigeon per landmark iteration."""
    s = config.settings
    return s.pigeons * (1 + 2 * s.iterations_geomagnetic + s.iterations_landmark)


def pio_config(config: PlannerConfig) -> PlannerConfig:
    """Classic PIO at ECM-PIO's budget: one evaluation per pigeon per map-and-compass iteration
    and a halving landmark stage, so it gets the difference as extra geomagnetic iterations."""
    s = config.settings
    land = sum(
        max(s.pigeons // 2**k, config.pio_min_pigeons) for k in range(1, s.iterations_landmark + 1)
    )
    nc1 = max((budget_of(config) - s.pigeons - land) // s.pigeons, 1)
    return config.with_settings(algorithm="pio", iterations_geomagnetic=int(nc1))


# ---- optimisers with the planner's interface ---------------------------------------------------


def _report(tr: Tracker, cb: Callback | None, stage: str, k: int, n: int) -> None:
    tr.record()
    if cb:
        cb(IterationInfo(stage, k, n, tr.f_best, tr.problem.evaluations))


@dataclass
class Pso:
    pigeons: int = 50
    name: str = "pso"

    def minimize(
        self,
        problem: Problem,
        rng: np.random.Generator,
        *,
        max_evaluations: int | None = None,
        callback: Callback | None = None,
    ) -> OptimResult:
        import pyswarms as ps  # optional extra

        budget = int(max_evaluations or 100 * self.pigeons)
        tr = Tracker(problem, budget)
        iters = max(budget // self.pigeons, 1)
        x0 = problem.initial(rng, self.pigeons, problem.dim)
        dim = problem.dim
        # pyswarms draws from numpy's global generator (also when it builds the swarm): seed it
        # from ours for the whole run and restore it afterwards (bench edge only)
        state = np.random.get_state()
        np.random.seed(int(rng.integers(2**31 - 1)))
        opt = ps.single.GlobalBestPSO(
            n_particles=self.pigeons,
            dimensions=dim,
            options={"c1": 1.49618, "c2": 1.49618, "w": 0.7298},
            bounds=(np.zeros(dim), np.ones(dim)),
            init_pos=x0,
            bh_strategy="nearest",
            velocity_clamp=(-0.5, 0.5),
        )
        k = [0]

        def f(x: np.ndarray) -> np.ndarray:
            out = tr.evaluate(np.clip(x, 0.0, 1.0))
            k[0] += 1
            _report(tr, callback, "pso", k[0], iters)
            return out

        try:
            opt.optimize(f, iters=iters, verbose=False)
        finally:
            np.random.set_state(state)
        return tr.result()


@dataclass
class De:
    pigeons: int = 50
    mutation: tuple[float, float] = (0.5, 1.0)
    recombination: float = 0.7
    name: str = "de"

    def minimize(
        self,
        problem: Problem,
        rng: np.random.Generator,
        *,
        max_evaluations: int | None = None,
        callback: Callback | None = None,
    ) -> OptimResult:
        from scipy.optimize import differential_evolution

        budget = int(max_evaluations or 100 * self.pigeons)
        tr = Tracker(problem, budget)
        x0 = problem.initial(rng, self.pigeons, problem.dim)
        gens = max(budget // self.pigeons - 1, 1)
        k = [0]

        def f(x: np.ndarray) -> np.ndarray:  # vectorised: x is (dim, S)
            out = tr.evaluate(np.clip(np.atleast_2d(x.T), 0.0, 1.0))
            k[0] += 1
            _report(tr, callback, "de", k[0], gens + 1)
            return out

        differential_evolution(
            f,
            [(0.0, 1.0)] * problem.dim,
            init=x0,
            maxiter=gens,
            tol=0.0,
            atol=0.0,
            mutation=self.mutation,
            recombination=self.recombination,
            polish=False,
            vectorized=True,
            updating="deferred",
            rng=rng,
        )
        return tr.result()


@dataclass
class Cmaes:
    pigeons: int = 50
    sigma0: float = 0.2
    name: str = "cma-es"

    def minimize(
        self,
        problem: Problem,
        rng: np.random.Generator,
        *,
        max_evaluations: int | None = None,
        callback: Callback | None = None,
    ) -> OptimResult:
        import cma  # optional extra

        budget = int(max_evaluations or 100 * self.pigeons)
        tr = Tracker(problem, budget)
        tr.evaluate(problem.initial(rng, self.pigeons, problem.dim))
        _report(tr, callback, "cma-es", 0, 0)
        k = 0
        while tr.x_best is not None and tr.can_spend(8):
            es = cma.CMAEvolutionStrategy(
                np.clip(tr.x_best, 0.02, 0.98),
                self.sigma0,
                {
                    "bounds": [0.0, 1.0],
                    "seed": int(rng.integers(1, 2**31 - 1)),
                    "verbose": -9,
                    "maxfevals": budget - tr.used,
                    "tolfun": 1e-12,
                    "tolx": 1e-9,
                },
            )
            while not es.stop():
                lam = es.popsize
                if not tr.can_spend(lam):
                    break
                x = np.array(es.ask())
                fx = tr.evaluate(np.clip(x, 0.0, 1.0))
                es.tell(list(x), fx.tolist())
                k += 1
                _report(tr, callback, "cma-es", k, 0)
            else:
                continue  # converged: restart from the best with the budget left
            break
        return tr.result()


@dataclass
class RandomSearch:
    pigeons: int = 50
    name: str = "random"

    def minimize(
        self,
        problem: Problem,
        rng: np.random.Generator,
        *,
        max_evaluations: int | None = None,
        callback: Callback | None = None,
    ) -> OptimResult:
        budget = int(max_evaluations or 100 * self.pigeons)
        tr = Tracker(problem, budget)
        tr.evaluate(problem.initial(rng, self.pigeons, problem.dim))
        _report(tr, callback, "random", 0, 0)
        k = 0
        while tr.can_spend(self.pigeons):
            tr.evaluate(rng.random((self.pigeons, problem.dim)))
            k += 1
            _report(tr, callback, "random", k, 0)
        return tr.result()


_EXTRA = {"pso": Pso, "de": De, "cma-es": Cmaes, "random": RandomSearch}


class _Budgeted:
    """An optimiser forced to stop at ``budget`` evaluations (the planner passes none)."""

    def __init__(self, inner: object, budget: int) -> None:
        self.inner, self.budget = inner, budget
        self.name = getattr(inner, "name", "?")

    def minimize(self, problem, rng, *, max_evaluations=None, callback=None):  # type: ignore[no-untyped-def]
        return self.inner.minimize(  # type: ignore[attr-defined]
            problem, rng, max_evaluations=self.budget, callback=callback
        )


@contextlib.contextmanager
def _swap_optimiser(method: str, pigeons: int, budget: int) -> Iterator[list[int]]:
    original = optimisers.make
    used = [0]

    def make(name: str, **kwargs: object):  # type: ignore[no-untyped-def]
        used[0] += 1
        return _Budgeted(_EXTRA[method](pigeons=pigeons), budget)

    optimisers.make = make  # type: ignore[assignment]
    try:
        yield used
    finally:
        optimisers.make = original  # type: ignore[assignment]


def config_for(method: str, config: PlannerConfig) -> PlannerConfig:
    if method == "pio":
        return pio_config(config)
    return config.with_settings(algorithm=method)


def plan_with(
    method: str,
    vehicle: Vehicle,
    geometry: object,
    config: PlannerConfig,
    rng: np.random.Generator,
) -> SingleResult:
    """``planner.plan_vehicle`` with ``method`` as the optimiser, at ECM-PIO's budget."""
    if method in ("ecm-pio", "pio"):
        return plan_vehicle(vehicle, vehicle.start_m, geometry, config_for(method, config), rng)  # type: ignore[arg-type]
    if method not in _EXTRA:
        raise ValueError(f"unknown method {method!r}; one of {', '.join(METHODS)}")
    cfg = config_for(method, config)
    with _swap_optimiser(method, cfg.settings.pigeons, budget_of(config)) as used:
        res = plan_vehicle(vehicle, vehicle.start_m, geometry, cfg, rng)  # type: ignore[arg-type]
    if not used[0]:
        raise RuntimeError("the planner no longer builds its optimiser via optimisers.make")
    return res


# ---- OMPL ----------------------------------------------------------------------------------------


@dataclass
class OmplRun:
    planner: str
    solved: bool
    exact: bool
    feasible: bool
    length_m: float
    min_clearance_m: float
    path_m: np.ndarray
    wall_s: float
    checks: int


def ompl_available() -> str | None:
    """None if OMPL's Python bindings import, else the reason."""
    try:
        from ompl import base, geometric  # noqa: F401
    except Exception as exc:  # pragma: no cover - depends on the machine
        return f"{type(exc).__name__}: {exc}"
    return None


def ompl_plan(
    planner: str,
    mission: Mission,
    vehicle: Vehicle,
    time_s: float,
    seed: int,
    *,
    range_m: float | None = None,
) -> OmplRun:
    """One OMPL run for ``vehicle`` (see module docstring)."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    ou.setLogLevel(ou.LogLevel.LOG_NONE)
    ou.RNG.setSeed(int(seed))
    s = mission.planner
    w = mission.world
    lo_z, hi_z = s.altitude_min_m, min(s.altitude_max_m, float(w.bounds_max_m[2]))
    solid = PrismSet.from_buildings(w.buildings, inflate_m=s.building_safety_m)
    zones = PrismSet.from_no_fly_zones(w.no_fly_zones, inflate_m=s.no_fly_margin_m)
    checks = [0]

    def clearance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = solid.segment_clearance(a, b, 1.0)
        if zones.n:
            d = np.minimum(d, zones.segment_clearance(a, b, 1.0))
        return d

    space = ob.RealVectorStateSpace(3)
    bounds = ob.RealVectorBounds(3)
    for i, (lo, hi) in enumerate(
        [
            (w.bounds_min_m[0], w.bounds_max_m[0]),
            (w.bounds_min_m[1], w.bounds_max_m[1]),
            (lo_z, hi_z),
        ]
    ):
        bounds.setLow(i, float(lo))
        bounds.setHigh(i, float(hi))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def valid(st) -> bool:  # type: ignore[no-untyped-def]
        checks[0] += 1
        p = np.array([[st[0], st[1], st[2]]])
        ok = solid.signed_distance(p, 1.0)[0] >= 0.0
        return bool(ok and (not zones.n or zones.signed_distance(p, 1.0)[0] >= 0.0))

    class Motion(ob.MotionValidator):  # exact segment test, one vectorised call per motion
        def checkMotion(self, s1, s2, *rest):  # type: ignore[no-untyped-def]
            checks[0] += 1
            a = np.array([[s1[0], s1[1], s1[2]]])
            b = np.array([[s2[0], s2[1], s2[2]]])
            return bool(clearance(a, b)[0] >= 0.0)

    si.setStateValidityChecker(valid)
    motion = Motion(si)
    si.setMotionValidator(motion)
    si.setup()
    zt = max(float(vehicle.start_m[2]), lo_z, vehicle.takeoff_altitude_m)
    zg = max(float(vehicle.goal_m[2]), lo_z)
    a3 = np.array([*vehicle.start_m[:2], zt])
    b3 = np.array([*vehicle.goal_m[:2], zg])
    start, goal = space.allocState(), space.allocState()
    for i in range(3):
        start[i], goal[i] = float(a3[i]), float(b3[i])
    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(start, goal)
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    pl = getattr(og, planner)(si)
    if range_m is not None and hasattr(pl, "setRange"):
        pl.setRange(float(range_m))
    pl.setProblemDefinition(pdef)
    pl.setup()
    t0 = time.perf_counter()
    status = pl.solve(float(time_s))
    wall = time.perf_counter() - t0
    solved = bool(pdef.hasSolution())
    exact = solved and bool(pdef.hasExactSolution())
    if not solved:
        return OmplRun(
            planner, False, False, False, math.inf, -math.inf, np.zeros((0, 3)), wall, checks[0]
        )
    path = pdef.getSolutionPath()
    pts = np.array([[path.getState(i)[k] for k in range(3)] for i in range(path.getStateCount())])
    full = [pts]
    if zt > vehicle.start_m[2]:
        full.insert(0, np.asarray(vehicle.start_m, float)[None])
    if zg > vehicle.goal_m[2]:
        full.append(np.asarray(vehicle.goal_m, float)[None])
    p = np.concatenate(full)
    length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
    band = pts  # the columns are below the band by construction
    margin = float(clearance(band[:-1], band[1:]).min()) if len(band) > 1 else 0.0
    del status
    return OmplRun(
        planner,
        True,
        exact,
        bool(exact and margin >= -0.05),
        length,
        margin + s.building_safety_m,
        p,
        wall,
        checks[0],
    )


def with_budget_note(config: PlannerConfig) -> str:
    s = config.settings
    return (
        f"budget {budget_of(config)} evaluations = M (1 + 2 Nc1 + Nc2) with M = {s.pigeons}, "
        f"Nc1 = {s.iterations_geomagnetic}, Nc2 = {s.iterations_landmark}, "
        f"plus {config.polish_evaluations} polish evaluations for every method"
    )


__all__ = [
    "METHODS",
    "unavailable_methods",
    "OMPL_PLANNERS",
    "Cmaes",
    "De",
    "OmplRun",
    "Pso",
    "RandomSearch",
    "budget_of",
    "config_for",
    "ompl_available",
    "ompl_plan",
    "pio_config",
    "plan_with",
    "replace",
    "with_budget_note",
]
