"""The sweep file: its schema (pydantic), its loader with ``file:line`` errors, and its cells.

A sweep crosses scenarios (mission files or generated city families) x planner-setting variants
(a grid) x seeds x methods, and for ``kind: vehicle`` also each benchmarked vehicle::

    name: optimisers
    kind: vehicle                 # vehicle: each vehicle planned alone; team: the whole plan;
                                  # flight: the whole plan, then flown in vehicles_sim (below)
    scenarios:
      - {mission: small}                                  # vehicles: all (default), first, [0, 2]
      - {name: city-base, city: {variant: base}, vehicles: first}
    seeds: {first: 1000, count: 20}                      # or a list: [1, 2, 3]
    methods: [ecm-pio, pio]       # the mission's settings with that algorithm (pio then spends
                                  # fewer evaluations; bench/baselines.py gives it ECM-PIO's budget);
                                  # team kind: also ecm-pio+shortest (separation_pick)
    methods_from: ../bench/baselines.py   # optional: config_for / plan_with for more methods
    settings: {pigeons: [30, 50]} # PlannerSettings or PlannerConfig names -> values (a grid)
    reference: {levels: 4}        # certified bounds per vehicle: length / bound ratios
    baseline: ecm-pio             # the Wilcoxon tests pair every other method with this one
    flight: {speedup: 20, loss: [0, 0.2]}   # kind flight: the daemon flies each plan with
                                  # vehicles_sim in this process, at this speed-up, per link loss

Every cell has a key, a hash of what determines its result (the mission file's bytes, the city
spec, the settings, method, seed, vehicle and the methods module's bytes), so a finished cell is
recognised after an interruption or when the sweep file grows. Only the code of gcs-planner itself
is not hashed: rerun into a fresh directory after changing the planner.
"""

from __future__ import annotations

import difflib
import hashlib
import itertools
import json
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from gcs_planner.errors import MissionFileError
from gcs_planner.mission.loader import resolve_mission_path
from gcs_planner.mission.model import PlannerSettings
from gcs_planner.mission.yaml_lines import format_path, line_of, parse_yaml
from gcs_planner.planning.config import PlannerConfig
from gcs_planner.sweep.families import CITY_VARIANTS

Scalar = bool | int | float | str | None
BUILTIN_METHODS = ("ecm-pio", "pio")
SEPARATION_PICKS = ("fitness", "shortest")
SETTING_NAMES = tuple(f.name for f in fields(PlannerSettings))
CONFIG_NAMES = tuple(f.name for f in fields(PlannerConfig) if f.name != "settings")
# the settings a reference bound depends on (the rest only change how the optimiser searches)
REFERENCE_SETTINGS = ("building_safety_m", "altitude_min_m", "altitude_max_m", "no_fly_margin_m")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SeedRangeModel(_Strict):
    first: int = 1
    count: Annotated[int, Field(ge=1, le=1_000_000)]


class CityModel(_Strict):
    variant: str = "base"
    size_m: Annotated[float, Field(gt=0, le=50_000)] = 2000.0
    city_seed: int = 11
    vehicles: Annotated[int, Field(ge=1, le=250)] = 3

    @model_validator(mode="after")
    def _known_variant(self) -> CityModel:
        if self.variant not in CITY_VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(CITY_VARIANTS)}")
        return self


class ScenarioModel(_Strict):
    name: Annotated[str, Field(min_length=1)] | None = None
    mission: Annotated[str, Field(min_length=1)] | None = None
    city: CityModel | None = None
    vehicles: (
        Literal["all", "first"] | Annotated[list[Annotated[int, Field(ge=0)]], Field(min_length=1)]
    ) = "all"

    @model_validator(mode="after")
    def _one_source(self) -> ScenarioModel:
        if (self.mission is None) == (self.city is None):
            raise ValueError("give exactly one of 'mission' (a file or embedded name) or 'city'")
        return self


class ReferenceModel(_Strict):
    levels: Annotated[int, Field(ge=1, le=8)] = 4


class FlightModel(_Strict):
    speedup: Annotated[float, Field(gt=0, le=100)] = 20.0
    loss: Annotated[list[Annotated[float, Field(ge=0, le=0.9)]], Field(min_length=1)] = [0.0]
    timeout_s: Annotated[float, Field(gt=0)] = 900.0


class SweepModel(_Strict):
    name: Annotated[str, Field(min_length=1)]
    description: str = ""
    kind: Literal["vehicle", "team", "flight"] = "vehicle"
    scenarios: Annotated[list[ScenarioModel], Field(min_length=1)]
    seeds: SeedRangeModel | Annotated[list[int], Field(min_length=1)]
    methods: Annotated[list[Annotated[str, Field(min_length=1)]], Field(min_length=1)] = ["ecm-pio"]
    methods_from: str | None = None
    settings: dict[str, Annotated[list[Scalar], Field(min_length=1)]] = {}
    reference: ReferenceModel | None = None
    baseline: str | None = None
    flight: FlightModel | None = None

    @model_validator(mode="after")
    def _flight_only_for_flights(self) -> SweepModel:
        if self.flight is not None and self.kind != "flight":
            raise ValueError("'flight:' is for kind: flight (plans flown in vehicles_sim)")
        return self


_ALL_KEYS = sorted(
    {
        n
        for m in (
            SeedRangeModel,
            CityModel,
            ScenarioModel,
            ReferenceModel,
            FlightModel,
            SweepModel,
        )
        for n in m.model_fields
    }
)


@dataclass(frozen=True)
class Source:
    """Where a scenario's mission comes from: a file (path and content hash) or a city spec."""

    mission_path: str | None = None
    mission_sha: str | None = None
    city: tuple[tuple[str, Any], ...] = ()

    def identity(self) -> dict[str, Any]:
        if self.mission_path is not None:
            return {"mission_sha": self.mission_sha}
        return {"city": dict(self.city)}


@dataclass(frozen=True)
class Cell:
    """One experiment: ``kind`` "vehicle" (one vehicle alone), "team", "flight" (the team's
    plan flown at ``speedup`` with ``loss`` on every link) or "reference"."""

    kind: str
    scenario: str
    source: Source
    variant: str
    settings: tuple[tuple[str, Scalar], ...]
    method: str
    seed: int
    vehicle: int | None = None
    methods_from: str | None = None
    methods_sha: str | None = None
    levels: int | None = None
    loss: float | None = None
    speedup: float | None = None
    timeout_s: float | None = None

    @property
    def key(self) -> str:
        ident = {
            "kind": self.kind,
            "source": self.source.identity(),
            "settings": [list(kv) for kv in self.settings],
            "method": self.method,
            "seed": self.seed,
            "vehicle": self.vehicle,
            "methods": self.methods_sha,
            "levels": self.levels,
        }
        if self.kind == "flight":  # (the other kinds' keys stay what they were)
            ident["flight"] = [self.loss, self.speedup]
        blob = json.dumps(ident, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


@dataclass(frozen=True)
class Scenario:
    name: str
    source: Source
    vehicles: tuple[int, ...]
    vehicle_names: tuple[str, ...]


@dataclass(frozen=True)
class Sweep:
    name: str
    description: str
    kind: str
    file: str
    scenarios: tuple[Scenario, ...]
    variants: tuple[tuple[str, tuple[tuple[str, Scalar], ...]], ...]  # (label, settings)
    seeds: tuple[int, ...]
    methods: tuple[str, ...]
    methods_from: str | None
    methods_sha: str | None
    reference_levels: int | None
    baseline: str
    flight: tuple[float, tuple[float, ...], float] | None = None  # speedup, losses, timeout_s
    cells: tuple[Cell, ...] = field(default=())
    references: tuple[Cell, ...] = field(default=())


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _error(
    msg: str, file: str, lines: dict[tuple[Any, ...], int], loc: tuple[Any, ...]
) -> MissionFileError:
    return MissionFileError(
        msg, file=file, line=line_of(lines, loc), field=format_path(loc) or None
    )


def _message(err: Any) -> str:
    kind, ctx = err["type"], err.get("ctx", {})
    if kind == "extra_forbidden":
        close = difflib.get_close_matches(str(err["loc"][-1]), _ALL_KEYS, n=1)
        return "unknown key" + (f" (did you mean '{close[0]}'?)" if close else "")
    if kind == "missing":
        return "required"
    if kind == "literal_error":
        return f"must be one of {ctx.get('expected')}"
    if kind in ("greater_than", "greater_than_equal", "less_than_equal", "too_short"):
        return str(err["msg"]).lower()
    return str(err["msg"]).removeprefix("Value error, ")


def _validate(data: Any, lines: dict[tuple[Any, ...], int], file: str) -> SweepModel:
    if not isinstance(data, dict):
        raise MissionFileError(
            "a sweep file is a YAML mapping (name, scenarios, seeds, ...)", file=file, line=1
        )
    try:
        return SweepModel.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        errors.sort(
            key=lambda e: (e["type"] != "extra_forbidden", line_of(lines, tuple(e["loc"])) or 0)
        )
        err = errors[0]
        # a union's branch name (e.g. "list[int]", "SeedRangeModel") is noise in the location
        loc = tuple(
            p
            for p in err["loc"]
            if not (
                isinstance(p, str) and ("[" in p or p.endswith("Model") or p.startswith("literal"))
            )
        )
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise _error(_message(err) + more, file, lines, loc) from None


def _check_setting(name: str, value: Scalar) -> str | None:
    """None if ``name = value`` makes a valid PlannerConfig, else why not."""
    try:
        if name in SETTING_NAMES:
            PlannerConfig().with_settings(**{name: value})
            want = type(getattr(PlannerSettings(), name))
        else:
            PlannerConfig(**{name: value})  # type: ignore[arg-type]
            want = type(getattr(PlannerConfig(), name))
    except (TypeError, ValueError) as exc:
        return str(exc)
    if want is bool and not isinstance(value, bool):
        return "must be true or false"
    if want in (int, float) and (isinstance(value, bool) or not isinstance(value, int | float)):
        return "must be a number"
    if want is int and not isinstance(value, int):
        return "must be a whole number"
    if want is str and not isinstance(value, str):
        return "must be a string"
    return None


def apply_settings(
    config: PlannerConfig, settings: tuple[tuple[str, Scalar], ...]
) -> PlannerConfig:
    """``config`` with a variant's settings (PlannerSettings or PlannerConfig names) applied."""
    s_changes = {k: v for k, v in settings if k in SETTING_NAMES}
    c_changes = {k: v for k, v in settings if k not in SETTING_NAMES}
    cfg = config.with_settings(**s_changes) if s_changes else config
    return replace(cfg, **c_changes) if c_changes else cfg  # type: ignore[arg-type]


def _variants(
    model: SweepModel, file: str, lines: dict[tuple[Any, ...], int]
) -> tuple[tuple[str, tuple[tuple[str, Scalar], ...]], ...]:
    known = SETTING_NAMES + CONFIG_NAMES
    for name, values in model.settings.items():
        if name not in known:
            close = difflib.get_close_matches(name, known, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise _error(f"not a planner setting{hint}", file, lines, ("settings", name))
        for i, v in enumerate(values):
            why = _check_setting(name, v)
            if why:
                raise _error(f"{v!r}: {why}", file, lines, ("settings", name, i))
    names = list(model.settings)
    out = []
    for combo in itertools.product(*(model.settings[n] for n in names)):
        settings = tuple(zip(names, combo, strict=True))
        label = ",".join(f"{k}={v}" for k, v in settings) or "default"
        out.append((label, settings))
    return tuple(out)


def _methods(model: SweepModel, file: str, lines: dict[tuple[Any, ...], int], module: Any) -> None:
    known = tuple(getattr(module, "METHODS", ())) if module is not None else BUILTIN_METHODS
    for i, m in enumerate(model.methods):
        base, _, pick = m.partition("+")
        if pick and (model.kind == "vehicle" or pick not in SEPARATION_PICKS):
            raise _error(
                f"'{m}': '+{pick}' names a separation pick ({', '.join(SEPARATION_PICKS)}) and only a team sweep has one",
                file,
                lines,
                ("methods", i),
            )
        if known and base not in known:
            src = model.methods_from or "gcs-planner (give methods_from: for more)"
            raise _error(
                f"unknown method '{base}' (known to {src}: {', '.join(known)})",
                file,
                lines,
                ("methods", i),
            )
        if model.kind != "vehicle" and module is None and base not in BUILTIN_METHODS:
            raise _error(
                f"a team sweep plans with {', '.join(BUILTIN_METHODS)}", file, lines, ("methods", i)
            )
    if len(set(model.methods)) != len(model.methods):
        raise _error("a method is listed twice", file, lines, ("methods",))
    if model.baseline is not None and model.baseline not in model.methods:
        raise _error(f"'{model.baseline}' is not one of the methods", file, lines, ("baseline",))


def load_methods_module(path: str) -> Any:
    """The Python file a sweep names in ``methods_from`` (imported by path, once per process)."""
    import importlib.util
    import sys

    name = "_sweep_methods_" + hashlib.sha256(path.encode()).hexdigest()[:12]
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise MissionFileError("cannot import this Python file", file=path)
    mod = importlib.util.module_from_spec(spec)
    # bench/baselines.py imports its siblings as top-level modules: let it find them
    parent = str(Path(path).parent)
    if parent not in sys.path:
        sys.path.insert(0, parent)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


def _scenario(
    i: int,
    sm: ScenarioModel,
    base: Path,
    file: str,
    lines: dict[tuple[Any, ...], int],
    mission_sizes: dict[str, tuple[str, ...]],
) -> Scenario:
    loc = ("scenarios", i)
    if sm.mission is not None:
        given = Path(sm.mission)
        cand = given if given.is_absolute() else base / given
        try:
            path = cand if cand.exists() else resolve_mission_path(sm.mission)
        except MissionFileError as exc:
            raise _error(exc.message, file, lines, (*loc, "mission")) from None
        key = str(path.resolve())
        if key not in mission_sizes:
            from gcs_planner.mission.loader import load_mission

            m = load_mission(path)
            mission_sizes[key] = tuple(v.name for v in m.vehicles)
        source = Source(mission_path=key, mission_sha=_sha(path))
        names = mission_sizes[key]
        default_name = Path(sm.mission).stem
    else:
        assert sm.city is not None
        c = sm.city
        source = Source(city=tuple(sorted(c.model_dump().items())))
        names = tuple(f"uav{k + 1}" for k in range(c.vehicles))
        default_name = f"city-{c.variant}" + (f"-{c.vehicles}" if c.vehicles != 3 else "")
    if sm.vehicles == "all":
        idx = tuple(range(len(names)))
    elif sm.vehicles == "first":
        idx = (0,)
    else:
        idx = tuple(sm.vehicles)
        for j, k in enumerate(idx):
            if k >= len(names):
                raise _error(
                    f"vehicle index {k}: the mission has {len(names)} vehicles",
                    file,
                    lines,
                    (*loc, "vehicles", j),
                )
    return Scenario(sm.name or default_name, source, idx, tuple(names[k] for k in idx))


def load_sweep_text(text: str, *, file: str = "<sweep>", base: Path | None = None) -> Sweep:
    data, lines = parse_yaml(text, file)
    model = _validate(data, lines, file)
    base = base or Path(".")
    module = None
    methods_from = methods_sha = None
    if model.methods_from is not None:
        p = Path(model.methods_from)
        p = p if p.is_absolute() else base / p
        if not p.is_file():
            raise _error("no such Python file", file, lines, ("methods_from",))
        methods_from, methods_sha = str(p.resolve()), _sha(p)
        module = load_methods_module(methods_from)
        for fn in ("plan_with", "config_for"):
            if not callable(getattr(module, fn, None)):
                raise _error(f"{p} defines no {fn}()", file, lines, ("methods_from",))
    _methods(model, file, lines, module)
    variants = _variants(model, file, lines)
    sizes: dict[str, tuple[str, ...]] = {}
    scenarios = tuple(
        _scenario(i, s, base, file, lines, sizes) for i, s in enumerate(model.scenarios)
    )
    seen: dict[str, int] = {}
    for i, s in enumerate(scenarios):
        if s.name in seen:
            raise _error(
                f"scenario name '{s.name}' is used twice (give one a name:)",
                file,
                lines,
                ("scenarios", i),
            )
        seen[s.name] = i
    seeds = (
        tuple(model.seeds)
        if isinstance(model.seeds, list)
        else tuple(range(model.seeds.first, model.seeds.first + model.seeds.count))
    )
    fm = (model.flight or FlightModel()) if model.kind == "flight" else None
    sweep = Sweep(
        name=model.name,
        description=model.description,
        kind=model.kind,
        file=file,
        scenarios=scenarios,
        variants=variants,
        seeds=seeds,
        methods=tuple(model.methods),
        methods_from=methods_from,
        methods_sha=methods_sha,
        reference_levels=model.reference.levels if model.reference else None,
        baseline=model.baseline or model.methods[0],
        flight=None if fm is None else (fm.speedup, tuple(fm.loss), fm.timeout_s),
    )
    return replace(sweep, cells=expand(sweep), references=reference_cells(sweep))


def load_sweep(path: str | Path) -> Sweep:
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise MissionFileError(f"cannot read: {exc.strerror}", file=str(path)) from None
    return load_sweep_text(text, file=str(path), base=p.parent)


def expand(sweep: Sweep) -> tuple[Cell, ...]:
    """Every cell, seeds outside methods (a partial run still pairs the methods on its seeds)."""
    out = []
    for sc in sweep.scenarios:
        for label, settings in sweep.variants:
            for seed in sweep.seeds:
                for method in sweep.methods:
                    vehicles: tuple[int | None, ...] = (
                        sc.vehicles if sweep.kind == "vehicle" else (None,)
                    )
                    losses: tuple[float | None, ...] = sweep.flight[1] if sweep.flight else (None,)
                    for vi in vehicles:
                        for loss in losses:
                            out.append(
                                Cell(
                                    kind=sweep.kind,
                                    scenario=sc.name,
                                    source=sc.source,
                                    variant=label,
                                    settings=settings,
                                    method=method,
                                    seed=seed,
                                    vehicle=vi,
                                    methods_from=sweep.methods_from,
                                    methods_sha=sweep.methods_sha,
                                    loss=loss,
                                    speedup=sweep.flight[0] if sweep.flight else None,
                                    timeout_s=sweep.flight[2] if sweep.flight else None,
                                )
                            )
    return tuple(out)


def reference_cells(sweep: Sweep) -> tuple[Cell, ...]:
    """One reference cell per scenario vehicle and distinct reference-relevant settings."""
    if sweep.reference_levels is None:
        return ()
    out: dict[str, Cell] = {}
    for sc in sweep.scenarios:
        for _label, settings in sweep.variants:
            rel = tuple(
                (k, v)
                for k, v in settings
                if k in REFERENCE_SETTINGS or k == "wind_inside_infeasible"
            )
            for vi in sc.vehicles:
                c = Cell(
                    kind="reference",
                    scenario=sc.name,
                    source=sc.source,
                    variant=",".join(f"{k}={v}" for k, v in rel) or "default",
                    settings=rel,
                    method="reference",
                    seed=0,
                    vehicle=vi,
                    levels=sweep.reference_levels,
                )
                out.setdefault(c.key, c)
    return tuple(out.values())
