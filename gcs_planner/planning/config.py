"""PURE planner configuration: the mission's PlannerSettings plus every reading of the paper's gaps.

``PlannerSettings`` (mission file) carries the paper's parameters; ``PlannerConfig`` adds each
ambiguous choice of docs/algorithm.md as a named switch with its default, so an ablation can flip it
and ``Plan.settings`` records all of them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np

from gcs_planner.mission.model import PlannerSettings


@dataclass(frozen=True)
class PlannerConfig:
    settings: PlannerSettings = field(default_factory=PlannerSettings)
    # encoding
    frame: str = "auto"  # "auto": line frame unless only a corridor route is clear; "line"; "route"
    route_lateral_m: float = 30.0  # route frame: lateral offsets within +- this
    field_step_m: float = 2.0  # lateral and vertical node spacing of that table
    corridor_cell_m: float | None = None  # grid of the corridor search (None: from the world size)
    # the corridor grid's pad (vehicle_path.corridor_pad_m): half a cell diagonal, at most this
    # (None: no cap). Only cells above 5.9 m feel it (paper's 10.4 m: its 25 m streets open)
    corridor_pad_max_m: float | None = 4.2
    # ... for an in-flight replan (``for_replans(in_flight=True)``; None: no cap). Its routes
    # through the opened streets were ~15 % slower to find and fly on paper (more corners, more
    # levels worth pulling, loiters that do not fit): 0.16-0.20 s against 0.16-0.17 s without
    # the cap, for a remaining team 2 % longer (bench/RESULTS.md, fourteenth round). A worker's
    # first such replan builds the uncapped grids' building test (paper: up to 0.14 s)
    inflight_corridor_pad_max_m: float | None = None
    # True: when the route frame is optimised, its first corridor route, from a search clear of
    # nothing but the world (a plan's own vehicles, not its separation replans, which keep to
    # the others' tubes), is searched again at its level any-angle (``grid_search.ANY_ANGLE``,
    # lazy Theta*; ``vehicle_path.any_angle_first``) and that route is taken when it is
    # shorter: an 8-connected chain keeps the grid's corners (staircases along the streets).
    # About 20-30 ms a vehicle on paper's 500 x 500 grid; none for a line-frame plan.
    # ``inflight_...``: the same for an in-flight replan (``for_replans(in_flight=True)``; off)
    # off by default: with it, two of test_replan_resume's pop-up scenarios on small change (uav1
    # flies on instead of holding; bench/RESULTS.md, fifteenth round) and were not looked into
    corridor_any_angle: bool = False
    inflight_corridor_any_angle: bool = False
    # ... also for a plan's separation replans (the first route among the others' tubes): on
    # paper the team went from 1.0213 to 1.0191 of the upper bounds, but one of the 50 family
    # missions (14) could then not be separated (bench/flight_safety.py offline): off
    separation_any_angle: bool = False
    # True: the flown path's vertical profile is made taut over the roofs under its plan view
    # (``flown.taut_profile``: the shortest profile above them, every leg tested exactly, the
    # takeoff and approach columns vertical); ``inflight_...``: in an in-flight replan
    # off by default: its profile left legs of 1.8 m between held stops, which vehicles_sim flew
    # 3.6 s faster than the model times them, and family-16 then arrived 6.0-6.6 s apart at
    # 0 % loss (1.8-2.0 s without it; bench/RESULTS.md, fifteenth round)
    taut_profile: bool = False
    inflight_taut_profile: bool = False
    corridor_fraction: float = 0.5  # lateral half width as a fraction of the start->goal distance
    lateral_min_m: float = 150.0  # ... but at least this
    # smoothing / sampling
    sample_spacing_m: float | None = None  # None: the building safety distance (clamped to 2-20 m)
    # cost
    solid_clearance_hard: bool = True  # True: closer than building_safety_m is infeasible
    wind_inside_infeasible: bool = True  # True: entering a wind zone's cylinder is infeasible
    epsilon_m: float = 0.5  # clamp of l in 1/l (eqs. 9-10)
    # optimiser
    cauchy_clip: float = 10.0  # |c1|, c2 clipped to this (heavy tails otherwise leave the box)
    # ECM-PIO's mutation: "adaptive" (pigeons collapsed onto the best are mutated around it with
    # an adaptive Cauchy scale, optimisers/ecm_pio.py) or "paper" (eq. 5 alone, which stalls once
    # the swarm has collapsed)
    ecm_pio_mutation: str = "adaptive"
    pio_min_pigeons: int = 4  # floor of the classic landmark operator's halving
    init: str = "mixed"  # "random" | "mixed" (straight line, high band, corridor seeds + random)
    init_line_fraction: float = 0.2
    init_corridor_fraction: float = 0.2
    polish_evaluations: int = 300  # local refinement of the best pigeon (0: off)
    # flown legs / cooperation
    flown_tolerance_m: float = 0.0  # flown legs may undercut the safety distance by this (m)
    separation_rounds: int = 3  # replans per vehicle in conflict (prioritised planning)
    # None: the mission's (PlannerSettings.separation_rule / separation_buffer_s); "3d": paths
    # (hence vehicles) apart; "4d": the vehicles apart with the buffer's timing margin
    separation_rule: str | None = None
    separation_buffer_s: float | None = None
    # how a conflicting path is moved: "layers" (replanned in 3D against the others' paths, so it
    # may cross above or below them: altitude layers); "between" (the paper's rule: first in the
    # corridor between the other paths in plan view, no crossing, then in 3D)
    deconfliction: str = "layers"
    separation_pick: str = "fitness"  # which of a conflicting pair is replanned: "fitness" the
    # worse one (the paper); "shortest": both are, the shorter team is kept (twice the replans)
    loiter_slack: float = 0.1  # lengthened paths get this much speed margin above V_min
    # a start delay (a hold at the top of the takeoff column) of up to this long replaces a
    # loiter when the arrival window is empty (0: loiters only)
    start_hold_max_s: float = 300.0
    # True (in-flight replans): a vehicle no clear loiter lengthens enough flies its slowest and
    # arrives early (said in the notes) instead of failing the plan: the vehicles are airborne,
    # and a replan that fails keeps them holding
    arrive_early_if_no_loiter: bool = False
    # True: a separation round replans one vehicle of every disjoint conflicting pair at once,
    # each against the paths at the round's start on its own random stream, so planner.plan's
    # map_fn (Ray, a process pool) runs them in parallel; False: the closest pair only (the paper)
    separation_batch: bool = False
    # the replan budget: an in-flight emergency replan (``emergency.replan``: the affected
    # vehicles and the separation rounds that follow) and, with ``separation_replan_budget``,
    # every separation replan of a plan, run ECM-PIO with at most this many pigeons, geomagnetic
    # and landmark iterations and polish evaluations (each the smaller of this and the
    # mission's; None: the mission's). Those replans start from a corridor route that already
    # clears the new zone or the other paths, where the optimiser refines a seed rather than
    # searches, and a replan is waited for in flight (issue 13: < 0.2 s). bench/RESULTS.md:
    # on small.yaml's pop-up (10 seeds) 20 pigeons with 60 + 10 iterations give the full
    # budget's team length (1.0085 against 1.0084 of the upper bounds); with 30 + 10 the
    # less converged first replan set off separation rounds in 4 of 10 seeds (up to 1.049).
    replan_pigeons: int | None = 20
    replan_iterations_geomagnetic: int | None = 60
    replan_iterations_landmark: int | None = 10
    # ... and an in-flight replan (``for_replans(in_flight=True)``, emergency.replan: the
    # vehicles wait in the air for it) at most this many geomagnetic iterations. Since its
    # vehicles are planned clear of the others (replan_clear_of_others) no separation round
    # followed in 48 pop-up cases, and 20 instead of 60 gave the same team lengths (small
    # -0.06 %, paper -0.01 %) in 0.76x and 0.53x the time (bench/replans.py --against, a
    # loaded machine: the ratios are rough)
    inflight_iterations_geomagnetic: int | None = 20
    # None: the plan's own polish (300 by default); the daemon's tiny test missions, whose
    # pigeons and iterations are below the caps, then replan exactly as without the budget
    replan_polish_evaluations: int | None = None
    separation_replan_budget: bool = True
    # True: an in-flight replan plans each affected vehicle clear of the other vehicles'
    # remaining paths in 3D from the start (their tubes, as a separation round would), and only
    # if that finds no acceptable path plans it alone and lets the separation rounds part it
    # from the others. The rounds' 4D crossings are shorter, but each round is a full plan: over
    # 12 pop-up cases each, small.yaml went from 39 plans in 6.0 s to 18 in 3.4 s (team +0.04 %),
    # paper.yaml from 33 in 11.9 s to 12 in 6.1 s (team +3.2 %), the daemon's captured
    # 3-vehicle jobs from 0.69-0.85 s to 0.32-0.35 s (bench/RESULTS.md)
    replan_clear_of_others: bool = True

    def __post_init__(self) -> None:
        choices = {
            "frame": ("auto", "line", "route"),
            "init": ("random", "mixed"),
            "ecm_pio_mutation": ("paper", "adaptive"),
            "separation_rule": (None, "3d", "4d"),
            "deconfliction": ("layers", "between"),
            "separation_pick": ("fitness", "shortest"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, not {getattr(self, name)!r}")

    @property
    def rule(self) -> str:
        """The separation rule in force: this config's, else the mission's."""
        return self.separation_rule or self.settings.separation_rule

    @property
    def buffer_s(self) -> float:
        """The 4D rule's timing margin (s): this config's, else the mission's."""
        b = self.separation_buffer_s
        return float(self.settings.separation_buffer_s if b is None else b)

    @property
    def landmark_halving(self) -> bool:
        h = self.settings.landmark_halving
        return (self.settings.algorithm == "pio") if h is None else bool(h)

    def corridor_cell(self, span_m: float) -> float:
        if self.corridor_cell_m is not None:
            return float(self.corridor_cell_m)
        return float(np.clip(span_m / 500.0, 4.0, 12.0))

    def spacing_m(self) -> float:
        if self.sample_spacing_m is not None:
            return float(self.sample_spacing_m)
        return float(min(max(self.settings.building_safety_m, 2.0), 20.0))

    def for_replans(self, in_flight: bool = False) -> PlannerConfig:
        """This config with the replan budget in force (see the fields above; ``in_flight``:
        an emergency replan's); the smaller of each limit and the mission's own, so a replan
        never optimises longer than a plan."""
        s = self.settings

        def cap(own: int, limit: int | None) -> int:
            return own if limit is None else min(own, limit)

        geomagnetic = cap(s.iterations_geomagnetic, self.replan_iterations_geomagnetic)
        if in_flight:
            geomagnetic = cap(geomagnetic, self.inflight_iterations_geomagnetic)
        return replace(
            self.with_settings(
                pigeons=cap(s.pigeons, self.replan_pigeons),
                iterations_geomagnetic=geomagnetic,
                iterations_landmark=cap(s.iterations_landmark, self.replan_iterations_landmark),
            ),
            polish_evaluations=cap(self.polish_evaluations, self.replan_polish_evaluations),
            corridor_pad_max_m=(
                self.inflight_corridor_pad_max_m if in_flight else self.corridor_pad_max_m
            ),
            corridor_any_angle=(
                self.inflight_corridor_any_angle if in_flight else self.corridor_any_angle
            ),
            taut_profile=self.inflight_taut_profile if in_flight else self.taut_profile,
        )

    def with_settings(self, **changes: object) -> PlannerConfig:
        return replace(self, settings=replace(self.settings, **changes))  # type: ignore[arg-type]

    def as_dict(self) -> dict[str, object]:
        d = asdict(self)
        s = d.pop("settings")
        out: dict[str, object] = dict(s)
        out.update(d)
        out["landmark_halving"] = self.landmark_halving
        out["separation_rule"] = self.rule
        out["separation_buffer_s"] = self.buffer_s
        out["sample_spacing_m"] = self.spacing_m()
        return out
