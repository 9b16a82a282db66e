"""Load a mission file: YAML -> schema validation -> domain objects -> whole-mission checks.

This is the only place that reads mission, GeoJSON and mesh files. Every failure is a
MissionFileError naming the file, the line and the field. Bare names (``small``, ``paper``) resolve
to the missions shipped inside the package, so ``gcs-planner check paper`` works from any directory.
"""

from __future__ import annotations

import difflib
import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import BaseModel, ValidationError

from gcs_planner.errors import MissionFileError
from gcs_planner.mission import schema as S
from gcs_planner.mission.checks import check_mission
from gcs_planner.mission.model import Mission, PlannerSettings, ScheduledEvent, Vehicle
from gcs_planner.mission.yaml_lines import format_path, line_of, parse_yaml
from gcs_planner.world.geodesy import Origin, lla_to_enu
from gcs_planner.world.model import Building, NoFlyZone, WindZone, World

if TYPE_CHECKING:
    from importlib.resources.abc import Traversable

_ALL_FIELDS = sorted(
    {
        name
        for obj in vars(S).values()
        if isinstance(obj, type) and issubclass(obj, BaseModel) and obj is not BaseModel
        for name in obj.model_fields
    }
)


def missions_dir() -> Traversable:
    """The folder of example missions: ``gcs_planner/missions`` in an installed package (the wheel
    maps the repository's top-level ``missions/`` there), else ``missions/`` of the source checkout."""
    packaged = resources.files("gcs_planner") / "missions"
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[2] / "missions"


def embedded_missions() -> list[str]:
    """Names of the missions shipped with the package."""
    root = missions_dir()
    if not root.is_dir():
        return []
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def resolve_mission_path(name_or_path: str) -> Path:
    """A path as given if it exists; else a bare name of an embedded mission; else an error."""
    p = Path(name_or_path)
    if p.exists():
        return p
    stem = p.name[:-5] if p.name.endswith(".yaml") else p.name
    if p.parent == Path(".") and stem in embedded_missions():
        return Path(str(missions_dir() / f"{stem}.yaml"))
    raise MissionFileError(
        f"no such file (embedded missions: {', '.join(embedded_missions())})",
        file=str(name_or_path),
    )


def _message(err: Any) -> str:
    kind, ctx = err["type"], err.get("ctx", {})
    if kind == "extra_forbidden":
        key = str(err["loc"][-1])
        close = difflib.get_close_matches(key, _ALL_FIELDS, n=1)
        return "unknown key" + (f" (did you mean '{close[0]}'?)" if close else "")
    if kind == "missing":
        return "required"
    simple = {
        "greater_than": "must be > {gt:g}",
        "greater_than_equal": "must be >= {ge:g}",
        "less_than": "must be < {lt:g}",
        "less_than_equal": "must be <= {le:g}",
        "too_short": "needs at least {min_length} items",
        "too_long": "takes at most {max_length} items",
        "literal_error": "must be one of {expected}",
    }
    if kind in simple:
        return simple[kind].format(**ctx)
    if kind in ("float_parsing", "float_type", "int_parsing", "int_type", "int_from_float"):
        return "must be a number" if kind.startswith("float") else "must be a whole number"
    if kind in ("tuple_type", "list_type"):
        return "must be a list"
    if kind == "model_type" or kind == "dict_type":
        return "must be a mapping of keys to values"
    if kind == "value_error":
        return str(err["msg"]).removeprefix("Value error, ")
    return str(err["msg"])


def _validate(data: Any, lines: dict[tuple[Any, ...], int], file: str) -> S.MissionModel:
    if not isinstance(data, dict):
        raise MissionFileError(
            "a mission file is a YAML mapping (name, origin, world, vehicles, ...)",
            file=file,
            line=1,
        )
    try:
        return S.MissionModel.model_validate(data)
    except ValidationError as exc:
        errors = exc.errors()
        # an unknown key (a typo) explains the "required" error it causes: report it first; then
        # the error that comes first in the file, since later ones often follow from it
        errors.sort(
            key=lambda e: (e["type"] != "extra_forbidden", line_of(lines, tuple(e["loc"])) or 0)
        )
        each = [
            MissionFileError(
                _message(e),
                file=file,
                line=line_of(lines, tuple(e["loc"])),
                field=format_path(tuple(e["loc"])) or None,
            )
            for e in errors
        ]
        first = each[0]
        more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
        raise MissionFileError(
            first.message + more,
            file=file,
            line=first.line,
            field=first.field,
            each=tuple(each),
        ) from None


def _ccw(poly: np.ndarray) -> np.ndarray:
    x, y = poly[:, 0], poly[:, 1]
    area2 = float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    return poly if area2 >= 0 else poly[::-1].copy()


def _en(origin: Origin, latlon: Any) -> np.ndarray:
    ll = np.asarray(latlon, dtype=float).reshape(-1, 2)
    lla = np.column_stack([ll, np.full(len(ll), origin.alt_m)])
    return lla_to_enu(lla, origin)[:, :2]


def _point(origin: Origin, enu: Any, lla: Any) -> np.ndarray:
    if enu is not None:
        return np.asarray(enu, dtype=float)
    lat, lon, alt_rel = lla
    return lla_to_enu(np.array([lat, lon, origin.alt_m + alt_rel]), origin)


def zone_from_model(origin: Origin, z: S.ZoneModel, name: str | None = None) -> NoFlyZone:
    """A validated zone (mission file or control API) -> the ENU domain zone, counter-clockwise."""
    name = name or z.name
    assert name
    if z.circle is not None:
        c = z.circle
        center = (
            np.asarray(c.center_m, float)
            if c.center_m is not None
            else _en(origin, c.center_lla)[0]
        )
        return NoFlyZone(
            name,
            center_m=center,
            radius_m=c.radius_m,
            floor_m=z.floor_m,
            ceiling_m=z.ceiling_or_inf_m,
        )
    poly = np.asarray(z.polygon_m, float) if z.polygon_m is not None else _en(origin, z.polygon_lla)
    return NoFlyZone(name, polygon_m=_ccw(poly), floor_m=z.floor_m, ceiling_m=z.ceiling_or_inf_m)


@dataclass(frozen=True)
class _Where:
    """Where a referenced file is named in the mission file, for errors about that file."""

    file: str
    line: int | None
    field: str

    def error(self, message: str) -> MissionFileError:
        return MissionFileError(message, file=self.file, line=self.line, field=self.field)


def _buildings(
    m: S.MissionModel, origin: Origin, base: Path, file: str, lines: dict[tuple[Any, ...], int]
) -> list[Building]:
    w = m.world
    out: list[Building] = []
    if w.city is not None:
        from gcs_planner.world.city import CitySpec, generate_city

        c = w.city
        spec = CitySpec(
            size_m=c.size_m,
            origin_m=c.origin_m,
            block_m=c.block_m,
            street_m=c.street_m,
            height_min_m=c.height_m[0],
            height_max_m=c.height_m[1],
            height_spread=c.height_spread,
            density=c.density,
            lots_per_block=c.lots_per_block,
            jitter=c.jitter,
            keep_clear_m=tuple((float(e), float(n), float(r)) for e, n, r in c.keep_clear_m),
            seed=c.seed,
        )
        out.extend(generate_city(spec, np.random.default_rng(c.seed)))
    if w.geojson is not None:
        from gcs_planner.world.importers import buildings_from_geojson

        path = base / w.geojson
        where = _Where(file, line_of(lines, ("world", "geojson")), "world.geojson")
        try:
            data = json.loads(read_utf8(path, file=str(path)))
        except json.JSONDecodeError as exc:
            raise where.error(f"{path}:{exc.lineno}: not valid JSON: {exc.msg}") from None
        try:
            out.extend(
                buildings_from_geojson(
                    data,
                    origin,
                    default_height_m=w.geojson_default_height_m,
                    level_height_m=w.geojson_level_height_m,
                )
            )
        except MissionFileError as exc:
            raise where.error(
                f"{path}: {exc.field + ': ' if exc.field else ''}{exc.message}"
            ) from None
    if w.mesh is not None:
        import trimesh

        from gcs_planner.world.importers import buildings_from_mesh, mesh_to_enu, mesh_up_axis

        path = base / w.mesh
        where = _Where(file, line_of(lines, ("world", "mesh")), "world.mesh")
        try:
            loaded = trimesh.load(str(path))
        except Exception as exc:  # trimesh raises many types for unreadable files
            raise where.error(f"cannot load mesh {path}: {exc}") from None
        if not isinstance(loaded, trimesh.Trimesh | trimesh.Scene):
            raise where.error(f"{path} holds no triangles (a {type(loaded).__name__})")
        up = mesh_up_axis(str(path)) if w.mesh_up_axis == "auto" else w.mesh_up_axis
        try:
            mesh = mesh_to_enu(loaded, up_axis=up, unit_m=w.mesh_unit_m)
        except ValueError as exc:
            raise where.error(f"{path} {exc}") from None
        out.extend(buildings_from_mesh(mesh))
    for b in w.buildings:
        out.append(Building(_ccw(np.asarray(b.footprint_m, float)), b.height_m, b.name))
    return out


def _bounds(
    m: S.MissionModel, buildings: list[Building], points: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    if m.world.bounds is not None:
        return np.asarray(m.world.bounds.min_m, float), np.asarray(m.world.bounds.max_m, float)
    xy = [b.footprint_m for b in buildings] + [p[None, :2] for p in points]
    allxy = np.concatenate(xy, axis=0)
    margin = 100.0
    lo = np.array([*(allxy.min(axis=0) - margin), 0.0])
    hi = np.array([*(allxy.max(axis=0) + margin), m.planner.altitude_m.max + 30.0])
    return lo, hi


def _wind(origin: Origin, wz: S.WindZoneModel, default_safety_m: float) -> WindZone:
    center = (
        np.asarray(wz.center_m, float) if wz.center_m is not None else _en(origin, wz.center_lla)[0]
    )
    return WindZone(
        center, wz.radius_m, wz.safety_m or default_safety_m, wz.floor_m, wz.ceiling_m, wz.name
    )


def build_mission(
    m: S.MissionModel, *, file: str, base: Path, lines: dict[tuple[Any, ...], int]
) -> Mission:
    origin = Origin(m.origin.lat_deg, m.origin.lon_deg, m.origin.alt_m)
    p = m.planner
    settings = PlannerSettings(
        algorithm=p.algorithm,
        pigeons=p.pigeons,
        iterations_geomagnetic=p.iterations.geomagnetic,
        iterations_landmark=p.iterations.landmark,
        waypoints=p.waypoints,
        velocity_limit=p.velocity_limit,
        map_compass_factor=p.map_compass_factor,
        landmark_halving=p.landmark_halving,
        k1=p.weights.k1,
        k2=p.weights.k2,
        k3=p.weights.k3,
        building_safety_m=p.safety_m.building,
        wind_safety_m=p.safety_m.wind,
        no_fly_margin_m=p.safety_m.no_fly,
        separation_m=p.separation_m,
        separation_rule=p.separation_rule,
        separation_buffer_s=p.separation_buffer_s,
        altitude_min_m=p.altitude_m.min,
        altitude_max_m=p.altitude_m.max,
        seed=p.seed,
    )
    vehicles = []
    for v in m.vehicles:
        vehicles.append(
            Vehicle(
                name=v.name,
                sysid=v.sysid,
                start_m=_point(origin, v.start_m, v.start_lla),
                goal_m=_point(origin, v.goal_m, v.goal_lla),
                speed_min_mps=v.speed_mps.min,
                speed_max_mps=v.speed_mps.max,
                range_m=v.range_m,
                turn_radius_m=v.turn_radius_m,
                climb_rate_mps=v.climb_rate_mps,
                descent_rate_mps=v.descent_rate_mps,
                max_climb_angle_deg=v.max_climb_angle_deg,
                takeoff_altitude_m=v.takeoff_altitude_m,
                link=v.link,
                signing_key_file=None
                if v.signing_key_file is None
                else str(base / v.signing_key_file),
                autopilot=v.autopilot or "ardupilot",
                autopilot_override=v.autopilot,
                final_action=v.final_action,
                acceptance_radius_m=v.acceptance_radius_m,
            )
        )
    buildings = _buildings(m, origin, base, file, lines)
    lo, hi = _bounds(m, buildings, [v.start_m for v in vehicles] + [v.goal_m for v in vehicles])
    world = World(
        buildings=tuple(buildings),
        bounds_min_m=lo,
        bounds_max_m=hi,
        wind_zones=tuple(_wind(origin, w, settings.wind_safety_m) for w in m.world.wind_zones),
        no_fly_zones=tuple(zone_from_model(origin, z) for z in m.world.no_fly_zones),
    )
    events = tuple(
        ScheduledEvent(e.at_s, "add_no_fly_zone", zone_from_model(origin, e.add_no_fly_zone))
        for e in m.events
    )
    return Mission(
        name=m.name,
        origin=origin,
        world=world,
        vehicles=tuple(vehicles),
        planner=settings,
        events=events,
        source=file,
        signing_key_file=None if m.signing_key_file is None else str(base / m.signing_key_file),
    )


def read_utf8(path: Path, *, file: str) -> str:
    """The text of a file that must be UTF-8; unreadable or other bytes are a MissionFileError."""
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MissionFileError(f"cannot read: {exc.strerror}", file=file) from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw[: exc.start].count(b"\n") + 1
        raise MissionFileError(
            f"not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset {exc.start})",
            file=file,
            line=line,
        ) from None


def load_mission_text(text: str, *, file: str = "<mission>", base: Path | None = None) -> Mission:
    data, lines = parse_yaml(text, file)
    model = _validate(data, lines, file)
    mission = build_mission(model, file=file, base=base or Path("."), lines=lines)
    check_mission(mission, lines=lines, file=file)
    return mission


def load_mission(path: str | Path) -> Mission:
    """Load and fully check a mission file (or an embedded mission by bare name)."""
    p = resolve_mission_path(str(path))
    text = read_utf8(p, file=str(path))
    return load_mission_text(text, file=str(path), base=p.parent)


__all__ = [
    "embedded_missions",
    "missions_dir",
    "load_mission",
    "load_mission_text",
    "resolve_mission_path",
]
