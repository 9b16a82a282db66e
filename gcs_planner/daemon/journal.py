"""The daemon's state directory: what must survive a restart.

``state.json`` is a snapshot (mission identity, current plan, no-fly zones, per-vehicle upload
state, launch clock) rewritten atomically (write a temporary file, fsync, rename), so a crash leaves
either the old or the new snapshot, never half of one. ``events.jsonl`` is the append-only history
(one JSON object a line, fsynced). ``api-token`` holds the control API's bearer token (mode 0600),
``api.json`` where the API listens. Plans and zones are (de)serialised here as plain JSON.
"""

from __future__ import annotations

import json
import math
import os
import secrets
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.planning.result import Plan, VehiclePlan
from gcs_planner.world.model import NoFlyZone

STATE_FILE = "state.json"
EVENTS_FILE = "events.jsonl"
TOKEN_FILE = "api-token"
API_FILE = "api.json"


def default_state_dir() -> Path:
    base = os.environ.get("XDG_STATE_HOME") or os.path.join(
        os.path.expanduser("~"), ".local", "state"
    )
    return Path(base) / "gcs-planner"


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def _arr(a: np.ndarray | None) -> list[Any] | None:
    return None if a is None else np.asarray(a, dtype=float).round(4).tolist()


def zone_to_json(z: NoFlyZone) -> dict[str, Any]:
    out: dict[str, Any] = {"name": z.name, "floor_m": z.floor_m, "ceiling_m": _num(z.ceiling_m)}
    if z.polygon_m is not None:
        out["polygon_m"] = _arr(z.polygon_m)
    else:
        out["center_m"] = _arr(z.center_m)
        out["radius_m"] = z.radius_m
    return out


def zone_from_json(d: dict[str, Any]) -> NoFlyZone:
    ceiling = d.get("ceiling_m")
    common = dict(
        name=str(d["name"]),
        floor_m=float(d.get("floor_m", 0.0)),
        ceiling_m=math.inf if ceiling is None else float(ceiling),
    )
    if d.get("polygon_m") is not None:
        return NoFlyZone(polygon_m=np.asarray(d["polygon_m"], dtype=float), **common)  # type: ignore[arg-type]
    return NoFlyZone(
        center_m=np.asarray(d["center_m"], dtype=float),
        radius_m=float(d["radius_m"]),
        **common,  # type: ignore[arg-type]
    )


def vehicle_plan_to_json(v: VehiclePlan) -> dict[str, Any]:
    return {
        "name": v.name,
        "sysid": v.sysid,
        "waypoints_m": _arr(v.waypoints_m),
        "length_m": v.length_m,
        "cruise_speed_mps": v.cruise_speed_mps,
        "feasible": v.feasible,
        "cost": _num(v.cost),
        "min_clearance_m": _num(v.min_clearance_m),
        "smoothed_m": _arr(v.smoothed_m),
        "control_points_m": _arr(v.control_points_m),
        "evaluations": v.evaluations,
        "infeasible_reason": v.infeasible_reason,
    }


def vehicle_plan_from_json(d: dict[str, Any]) -> VehiclePlan:
    def arr(key: str) -> np.ndarray:
        return np.asarray(d.get(key) or np.zeros((0, 3)), dtype=float)

    return VehiclePlan(
        name=d["name"],
        sysid=int(d["sysid"]),
        waypoints_m=arr("waypoints_m"),
        length_m=float(d["length_m"]),
        cruise_speed_mps=float(d["cruise_speed_mps"]),
        feasible=bool(d["feasible"]),
        cost=math.inf if d.get("cost") is None else float(d["cost"]),
        min_clearance_m=math.inf
        if d.get("min_clearance_m") is None
        else float(d["min_clearance_m"]),
        smoothed_m=arr("smoothed_m"),
        control_points_m=arr("control_points_m"),
        evaluations=int(d.get("evaluations", 0)),
        infeasible_reason=d.get("infeasible_reason"),
    )


def plan_to_json(p: Plan) -> dict[str, Any]:
    return {
        "vehicles": [vehicle_plan_to_json(v) for v in p.vehicles],
        "arrival_time_s": p.arrival_time_s,
        "min_separation_m": _num(p.min_separation_m),
        "min_approach_4d_m": _num(p.min_approach_4d_m),
        "algorithm": p.algorithm,
        "seed": p.seed,
        "evaluations": p.evaluations,
        "settings": json.loads(json.dumps(p.settings, default=str)),
    }


def plan_from_json(d: dict[str, Any]) -> Plan:
    def f(key: str) -> float:
        return math.inf if d.get(key) is None else float(d[key])

    return Plan(
        vehicles=tuple(vehicle_plan_from_json(v) for v in d["vehicles"]),
        arrival_time_s=float(d["arrival_time_s"]),
        min_separation_m=f("min_separation_m"),
        min_approach_4d_m=f("min_approach_4d_m"),
        algorithm=str(d.get("algorithm", "")),
        seed=int(d.get("seed", 0)),
        evaluations=int(d.get("evaluations", 0)),
        settings=dict(d.get("settings") or {}),
    )


def write_atomic(path: Path, text: str, mode: int = 0o644) -> None:
    """Write ``text`` to ``path`` so that readers see the old or the new content, never a mix."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class Journal:
    """Snapshot plus append-only event log in one state directory."""

    def __init__(self, state_dir: Path | str) -> None:
        self.dir = Path(state_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        with_dir_mode = self.dir.stat().st_mode & 0o777
        if with_dir_mode & 0o077:
            os.chmod(self.dir, 0o700)  # the token lives here

    @property
    def state_path(self) -> Path:
        return self.dir / STATE_FILE

    def load(self) -> dict[str, Any] | None:
        try:
            return dict(json.loads(self.state_path.read_text(encoding="utf-8")))
        except FileNotFoundError:
            return None
        except (json.JSONDecodeError, OSError, ValueError):
            # Atomic writes make this unlikely; keep the evidence rather than crash or overwrite it.
            bad = self.state_path.with_suffix(".corrupt")
            os.replace(self.state_path, bad)
            return None

    def save(self, state: dict[str, Any]) -> None:
        write_atomic(self.state_path, json.dumps(state, indent=1, default=str))

    def append_event(self, event: dict[str, Any]) -> None:
        with open(self.dir / EVENTS_FILE, "a", encoding="utf-8") as fh:
            fh.write(json.dumps(event, default=str) + "\n")
            fh.flush()
            os.fsync(fh.fileno())

    def events(self) -> list[dict[str, Any]]:
        out = []
        try:
            with open(self.dir / EVENTS_FILE, encoding="utf-8") as fh:
                for line in fh:
                    try:
                        out.append(json.loads(line))
                    except json.JSONDecodeError:
                        continue  # a torn last line after a crash
        except FileNotFoundError:
            pass
        return out

    def clear(self) -> None:
        for name in (STATE_FILE, EVENTS_FILE):
            p = self.dir / name
            if p.exists():
                p.unlink()


def ensure_token(path: Path, token: str | None = None) -> str:
    """The API token: ``token`` if given (also written), else the file's, else a new random one."""
    if token is None and path.exists():
        existing = path.read_text(encoding="utf-8").strip()
        if existing:
            if path.stat().st_mode & 0o077:
                os.chmod(path, 0o600)
            return existing
    token = token or secrets.token_urlsafe(32)
    write_atomic(path, token + "\n", mode=0o600)
    return token
