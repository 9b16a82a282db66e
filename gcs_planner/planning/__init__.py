"""PURE planning: encoding, smoothing, cost, optimisers, cooperation, emergency replanning.

Entry points (no I/O, no clocks, randomness only through the Generator passed in):

- ``planner.plan(mission, rng, *, progress=None, config=None, map_fn=None) -> Plan``;
  ``map_fn`` (default builtin ``map``) runs the independent initial per-vehicle plans, e.g. an
  edge's ``ProcessPoolExecutor.map``; each vehicle draws from its own ``rng.spawn`` child, so
  the plan does not depend on it
- ``emergency.affected_vehicles(plan, states, zone, settings) -> list[int]``
- ``emergency.replan(mission, plan, states, zone, rng, *, progress=None, config=None)
  -> ReplanResult(plan, affected, new_start_m, notes, replanned)`` with ``emergency.VehicleState``
- ``config.PlannerConfig(settings=PlannerSettings, ...)``: every reading of the paper's gaps
- ``optimisers.EcmPio / ClassicPio(...).minimize(problem, rng, *, max_evaluations, callback)``
- ``progress.ProgressEvent``: what ``progress`` callbacks receive

Pipeline per vehicle (``vehicle_path.plan_vehicle``): corridor search (``corridor``), frame
choice, cost (``cost`` over ``smoothing`` of ``encoding``), optimiser, polish, flown legs
(``flown``); then, for the team (``deconflict``), time coordination (``cooperation``) and
separation (``separation``: 3D path distance and 4D closest approach).
"""
