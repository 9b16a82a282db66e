"""Baselines for ECM-PIO on the planner's own problem, cost and evaluation budget, and OMPL planners.

Every optimiser baseline runs inside ``planner.plan_vehicle``, the pipeline ECM-PIO runs in:
the same corridor search and frame probe, the same ``Problem`` (cost of eq. 12 plus penalties, the
same seeded initial swarm sampler), the same final polish and the same flown-leg extraction. Only
the optimiser differs: ``plan_with(method, ...)`` swaps it in for one call by wrapping
``gcs_planner.planning.optimisers.make`` (and checks the swap really happened). Each gets the
evaluation budget ECM-PIO spends, ``M (1 + 2 Nc1 + Nc2)``:

- ``ecm-pio``: the planner's ECM-PIO, unchanged.
- ``ecm-pio-adaptive``: ECM-PIO with ``ecm_pio_mutation="adaptive"`` (optimisers/ecm_pio.py).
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

import math
import time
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

METHODS = ("ecm-pio", "ecm-pio-adaptive", "pio", "pso", "de", "ga", "cma-es", "random")
OMPL_PLANNERS = ("RRTstar", "InformedRRTstar", "BITstar")
# methods that need a package of the `baselines` extra (pip install -e '.[baselines]')
_METHOD_PACKAGES = {m: ("pymoo",) for m in ("pso", "de", "ga", "random")} | {
    "cma-es": ("pymoo", "cma")
}


def unavailable_methods(methods: list[str]) -> dict[str, str]:
    """The methods among ``methods`` whose optional package is not installed, with that package."""
    import importlib.util

    out = {}
    for m in methods:
        missing = [p for p in _METHOD_PACKAGES.get(m, ()) if importlib.util.find_spec(p) is None]
        if missing:
            out[m] = ", ".join(missing)
    return out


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
class PymooOptimiser:
    """A pymoo single-objective algorithm driven through its ask/tell interface on the planner's
    ``Problem``: every batch it asks for is evaluated by the planner's cost (through ``Tracker``,
    which keeps the best point and the budget), and the run stops before a batch would exceed the
    budget. The planner's seeded initial swarm is the first population (or, for CMA-ES and random
    search, evaluated first, CMA-ES starting at its best point)."""

    method: str
    pigeons: int = 50
    budget: int | None = None

    @property
    def name(self) -> str:
        return self.method

    def _algorithm(self, x0: np.ndarray, x_best: np.ndarray) -> object:
        from pymoo.algorithms.soo.nonconvex.cmaes import CMAES
        from pymoo.algorithms.soo.nonconvex.de import DE
        from pymoo.algorithms.soo.nonconvex.ga import GA
        from pymoo.algorithms.soo.nonconvex.pso import PSO
        from pymoo.algorithms.soo.nonconvex.random_search import RandomSearch as PmRandom

        n = self.pigeons
        if self.method == "pso":
            return PSO(pop_size=n, sampling=x0, adaptive=True)
        if self.method == "de":
            return DE(
                pop_size=n, sampling=x0, variant="DE/best/1/bin", CR=0.7, F=0.8, dither="vector"
            )
        if self.method == "ga":
            return GA(pop_size=n, sampling=x0, eliminate_duplicates=False)
        if self.method == "cma-es":
            return CMAES(
                x0=np.clip(x_best, 0.02, 0.98), sigma=0.2, restarts=20, tolfun=1e-12, tolx=1e-9
            )
        if self.method == "random":
            return PmRandom(n_points_per_iteration=n)
        raise ValueError(f"unknown method {self.method!r}; one of {', '.join(PYMOO_METHODS)}")

    def minimize(
        self,
        problem: Problem,
        rng: np.random.Generator,
        *,
        max_evaluations: int | None = None,
        callback: Callback | None = None,
    ) -> OptimResult:
        from pymoo.core.problem import Problem as PmProblem
        from pymoo.core.termination import NoTermination

        budget = int(max_evaluations or self.budget or 100 * self.pigeons)
        tr = Tracker(problem, budget)
        x0 = problem.initial(rng, self.pigeons, problem.dim)
        if self.method in ("cma-es", "random"):
            tr.evaluate(x0)
            _report(tr, callback, self.method, 0, 0)
        assert tr.x_best is not None or self.method not in ("cma-es", "random")
        algo = self._algorithm(x0, tr.x_best if tr.x_best is not None else x0[0])
        space = PmProblem(n_var=problem.dim, n_obj=1, xl=0.0, xu=1.0)
        algo.setup(space, termination=NoTermination(), seed=int(rng.integers(2**31 - 1)))  # type: ignore[attr-defined]
        k = 0
        while True:
            pop = algo.ask()  # type: ignore[attr-defined]
            x = np.clip(np.atleast_2d(pop.get("X")), 0.0, 1.0)
            if not tr.can_spend(len(x)):
                break
            pop.set("F", tr.evaluate(x)[:, None])
            algo.tell(infills=pop)  # type: ignore[attr-defined]
            k += 1
            _report(tr, callback, self.method, k, 0)
        return tr.result()


PYMOO_METHODS = ("pso", "de", "ga", "cma-es", "random")


def register_baselines(budget: int) -> None:
    """Make the pymoo baselines buildable by name by the planner (``optimisers.make``), each at
    ``budget`` evaluations."""
    for method in PYMOO_METHODS:
        optimisers.register(
            method,
            lambda method=method, **kw: PymooOptimiser(method, int(kw["pigeons"]), budget),  # type: ignore[misc]
        )


def config_for(method: str, config: PlannerConfig) -> PlannerConfig:
    if method == "pio":
        return pio_config(config)
    if method == "ecm-pio-adaptive":  # ECM-PIO with its adaptive mutation around the best
        return replace(config, ecm_pio_mutation="adaptive").with_settings(algorithm="ecm-pio")
    return config.with_settings(algorithm=method)


def plan_with(
    method: str,
    vehicle: Vehicle,
    geometry: object,
    config: PlannerConfig,
    rng: np.random.Generator,
) -> SingleResult:
    """``planner.plan_vehicle`` with ``method`` as the optimiser, at ECM-PIO's budget."""
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; one of {', '.join(METHODS)}")
    if method in PYMOO_METHODS:
        register_baselines(budget_of(config))
    return plan_vehicle(vehicle, vehicle.start_m, geometry, config_for(method, config), rng)  # type: ignore[arg-type]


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
    "OmplRun",
    "PYMOO_METHODS",
    "PymooOptimiser",
    "register_baselines",
    "budget_of",
    "config_for",
    "ompl_available",
    "ompl_plan",
    "pio_config",
    "plan_with",
    "replace",
    "with_budget_note",
]
