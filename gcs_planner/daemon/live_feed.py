"""What the live page is fed: the scene, a snapshot per connection, then the changes.

:class:`OrchestratorFeed` reads a running orchestrator's state (mission, plan, vehicles, zones,
history, replans, flown tracks) and never changes it (the page acts through the control API).
What the orchestrator does not keep, it gets for itself: battery
and message rate from its own subscription to the registry's raw messages, and the events the
history does not record (verified uploads, breaches, link lost and back) by polling.
"""

from __future__ import annotations

import math
import time
from typing import Any, Protocol

import numpy as np

from gcs_planner.daemon.journal import zone_to_json
from gcs_planner.planning.flight import arrival_time_s

DEFAULT_RATE_HZ = 10.0


class Feed(Protocol):
    """What the page is fed: a scene once, a snapshot per connection, then changes."""

    rate_hz: float

    def scene(self) -> dict[str, Any]: ...

    def snapshot(self) -> dict[str, Any]: ...

    def changes(self, cursor: dict[str, Any]) -> list[dict[str, Any]]:
        """Messages since ``cursor`` (the feed's own per-connection bookkeeping, updated)."""
        ...


def _r(x: Any, nd: int = 2) -> Any:
    if x is None:
        return None
    f = float(x)
    return round(f, nd) if math.isfinite(f) else None


def _pts(a: Any, nd: int = 1) -> list[list[float]]:
    return np.round(np.asarray(a, dtype=float), nd).tolist() if a is not None else []


def scene_of(mission: Any, mode: str, rate_hz: float) -> dict[str, Any]:
    """The static part of the page: city, wind zones, scheduled pop-ups, vehicles."""
    w = mission.world
    return {
        "mode": mode,
        "mission": mission.name,
        "origin": {
            "lat_deg": mission.origin.lat_deg,
            "lon_deg": mission.origin.lon_deg,
            "alt_m": mission.origin.alt_m,
        },
        "rate_hz": rate_hz,
        "bounds_min_m": _pts(w.bounds_min_m),
        "bounds_max_m": _pts(w.bounds_max_m),
        "buildings": [{"f": _pts(b.footprint_m), "h": _r(b.height_m, 1)} for b in w.buildings],
        "wind_zones": [
            {
                "name": z.name,
                "center_m": _pts(z.center_m),
                "radius_m": z.radius_m,
                "safety_m": z.safety_m,
            }
            for z in w.wind_zones
        ],
        "scheduled": [
            {"at_s": ev.at_s, "kind": ev.kind, "zone": zone_to_json(ev.zone)}
            for ev in mission.events
            if ev.zone is not None
        ],
        "vehicles": [
            {
                "sysid": v.sysid,
                "name": v.name,
                "start_m": _pts(v.start_m),
                "goal_m": _pts(v.goal_m),
                "speed_max_mps": v.speed_max_mps,
            }
            for v in mission.vehicles
        ],
    }


def _thin(track: list[tuple[float, float, float, float]], step_m: float = 3.0) -> list[list[float]]:
    """A flown track (t, e, n, u) with points at least ``step_m`` apart, at most 2000 of them
    (the page keeps the same spacing for what it receives later)."""
    out: list[list[float]] = []
    last: tuple[float, float, float, float] | None = None
    for p in track:
        if last is None or math.dist(p[1:], last[1:]) >= step_m:
            out.append([round(x, 1) for x in p])
            last = p
    if track and (last is not track[-1]):
        out.append([round(x, 1) for x in track[-1]])
    return out[-2000:]


class _Radio:
    """Per vehicle, from the registry's raw messages: battery and how many messages arrive."""

    def __init__(self) -> None:
        self.count = 0
        self.battery_pct: int | None = None
        self.voltage_v: float | None = None
        self.rate_hz = 0.0
        self._last = (time.monotonic(), 0)

    def on_message(self, msg: Any) -> None:
        self.count += 1
        kind = msg.get_type()
        if kind == "SYS_STATUS":
            if msg.battery_remaining >= 0:
                self.battery_pct = int(msg.battery_remaining)
            if msg.voltage_battery != 65535:
                self.voltage_v = msg.voltage_battery / 1000.0
        elif kind == "BATTERY_STATUS" and msg.battery_remaining >= 0:
            self.battery_pct = int(msg.battery_remaining)

    def rate(self, now: float) -> float:
        t0, n0 = self._last
        if now - t0 >= 1.0:
            inst = (self.count - n0) / (now - t0)
            self.rate_hz = inst if self.rate_hz == 0.0 else 0.5 * self.rate_hz + 0.5 * inst
            self._last = (now, self.count)
        return self.rate_hz


class OrchestratorFeed:
    """Read-only views of a running orchestrator (its mission, plan, vehicles, history)."""

    def __init__(self, orch: Any, rate_hz: float = DEFAULT_RATE_HZ) -> None:
        self.orch = orch
        self.rate_hz = rate_hz
        self.radio = {s: _Radio() for s in orch.vehicles}
        self.derived: list[dict[str, Any]] = []  # events the history does not record
        self._marks: dict[int, tuple[Any, ...]] = {s: (0, 0, False, False) for s in orch.vehicles}
        for s, radio in self.radio.items():
            orch.registry.subscribe(s, radio.on_message)

    def scene(self) -> dict[str, Any]:
        return scene_of(self.orch.mission, "live", self.rate_hz)

    # -- pieces ------------------------------------------------------------------------------
    def _paths(self) -> dict[int, np.ndarray]:
        """Each vehicle's planned path: the mission on board, else the one wanted, else the plan."""
        o = self.orch
        out = {}
        for s, vc in o.vehicles.items():
            fm = vc.mission or vc.wanted
            if fm is not None:
                out[s] = np.asarray(fm.waypoints_m, dtype=float)
            elif o.team.plan is not None:
                out[s] = np.asarray(o.team.plan.vehicle(s).waypoints_m, dtype=float)
        return out

    def _plan_key(self) -> tuple[Any, ...]:
        o = self.orch
        return (
            o.team.plan_rev,
            *(id(vc.mission or vc.wanted) for vc in o.vehicles.values()),
        )

    def plan_msg(self) -> dict[str, Any]:
        o = self.orch
        paths = self._paths()
        vehicles = []
        for s, vc in o.vehicles.items():
            vp = o.team.plan.vehicle(s) if o.team.plan is not None else None
            vehicles.append(
                {
                    "sysid": s,
                    "waypoints_m": _pts(paths.get(s)),
                    "cruise_speed_mps": _r(self._cruise(vc, vp)),
                }
            )
        return {
            "type": "plan",
            "revision": o.team.plan_rev,
            "arrival_s": None
            if o.team.plan is None
            else _r(o.team.plan_t0_s + o.team.plan.arrival_time_s),
            "vehicles": vehicles,
        }

    @staticmethod
    def _cruise(vc: Any, vp: Any) -> float | None:
        if vc.mission is not None and vc.mission.speed_mps:
            return float(vc.mission.speed_mps)
        return None if vp is None else float(vp.cruise_speed_mps)

    def zones_msg(self) -> dict[str, Any]:
        return {
            "type": "zones",
            "zones": [{**zone_to_json(z), "since_s": _r(t)} for z, t in self.orch.team.zones],
        }

    def _replan_msg(self, r: dict[str, Any]) -> dict[str, Any]:
        before, after = r["before"], r["after"]
        return {
            "type": "replan",
            "at_s": _r(r["at_s"]),
            "zone": r["zone"].name,
            "before": {str(v.sysid): _pts(v.waypoints_m) for v in before.vehicles},
            "after": {str(v.sysid): _pts(v.waypoints_m) for v in after.vehicles},
            "positions_m": {str(k): _pts(v) for k, v in r["positions_m"].items()},
        }

    def tick(self) -> dict[str, Any]:
        o = self.orch
        now_wall = time.monotonic()
        t = o.mission_time_s()
        arrival = None if o.team.plan is None else o.team.plan_t0_s + o.team.plan.arrival_time_s
        vehicles = []
        for s, vc in o.vehicles.items():
            tr = vc.track
            radio = self.radio[s]
            vp = o.team.plan.vehicle(s) if o.team.plan is not None else None
            cruise = self._cruise(vc, vp)
            pos = tr.position_m
            fm = vc.mission
            # the plan waypoint it flies to, from the item the vehicle says is current
            next_wp = fm.next_waypoint_index(tr.current_seq) if fm and tr.current_seq >= 0 else None
            eta = None
            if vc.arrived:
                eta = vc.arrival_time_s
            elif not o.clock.launched:
                eta = arrival
            elif pos is not None and cruise and fm is not None and next_wp is not None:
                rest = np.vstack([np.asarray(pos, dtype=float)[None], fm.waypoints_m[next_wp:]])
                v = vc.vehicle  # steep legs at the climb / descent rate, as the planner counts
                eta = t + arrival_time_s(rest, cruise, v.climb_rate_mps, v.descent_rate_mps)
            hb_age = self._age(o, tr.last_heartbeat_s)
            link = o.hub.link_quality(s)
            vehicles.append(
                {
                    "sysid": s,
                    "name": vc.vehicle.name,
                    "p": None if pos is None else [round(float(x), 2) for x in pos],
                    "vel": [round(float(x), 2) for x in tr.velocity_mps],
                    "hdg": _r(tr.heading_deg, 1),
                    "mode": tr.mode_name,
                    "armed": tr.armed,
                    "conn": tr.connected,
                    "hb_age_s": _r(hb_age, 1),
                    "rx_hz": _r(radio.rate(now_wall), 1),
                    # the hub's estimates (the same as in status): round trip, loss each way
                    "rtt_ms": link.get("rtt_ms"),
                    "loss_dn": link.get("loss_down"),
                    "loss_up": link.get("loss_up"),
                    "batt_pct": radio.battery_pct,
                    "batt_v": _r(radio.voltage_v),
                    "seq": tr.current_seq,
                    "total": tr.mission_total,
                    "next_wp": next_wp,
                    "cruise_mps": _r(cruise),
                    "eta_s": _r(eta, 1),
                    "state": vc.state,
                    "held": vc.held,
                    "op_held": s in o.team.operator_held,
                    "arrived": vc.arrived,
                    # inside a zone now (the card's alarm), and ever in this flight (the report's)
                    "in_zone": bool(pos is not None and o.zone_check.inside(pos, t)),
                    "entered_zone": vc.entered_no_fly_zone,
                    "uploads": vc.uploads,
                    "replans": vc.replans,
                }
            )
        return {
            "type": "tick",
            "t_s": _r(t),
            "phase": o.phase,
            "launched": o.clock.launched,
            "arrival_s": _r(arrival),
            "vehicles": vehicles,
        }

    def _age(self, o: Any, stamp_s: float) -> float | None:
        if not math.isfinite(stamp_s):
            return None
        return float(o.registry.clock() - stamp_s)

    def _vehicle_marks(self) -> dict[int, tuple[Any, ...]]:
        return {
            s: (vc.uploads, vc.fence_uploads, vc.entered_no_fly_zone, vc.track.connected)
            for s, vc in self.orch.vehicles.items()
        }

    def poll(self) -> None:
        """Record what the history does not: verified uploads, breaches, link lost and back
        (called at the feed's rate whether or not a page is connected)."""
        o = self.orch
        t = _r(o.mission_time_s()) if o.clock.launched else None  # None: before launch
        out = self.derived
        marks = self._vehicle_marks()

        def tr_losses(s: int) -> int:
            return int(o.vehicles[s].track.losses)

        for s, now in marks.items():
            old = self._marks[s]
            if old == now:
                continue
            name = o.vehicles[s].vehicle.name
            if now[0] > old[0]:
                out.append({"at_s": t, "kind": "upload_verified", "affected": [s], "vehicle": name})
            if now[1] > old[1]:
                out.append({"at_s": t, "kind": "fence_verified", "affected": [s], "vehicle": name})
            if now[2] and not old[2]:
                out.append({"at_s": t, "kind": "breach", "affected": [s], "vehicle": name})
            if now[3] != old[3]:
                kind = "link_lost" if not now[3] else "link_back" if tr_losses(s) else "connected"
                out.append({"at_s": t, "kind": kind, "affected": [s], "vehicle": name})
        self._marks = marks

    # -- the protocol ------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        o = self.orch
        return {
            "type": "snapshot",
            "plan": self.plan_msg(),
            "zones": self.zones_msg(),
            "events": sorted(
                [*o.history, *self.derived],
                key=lambda e: -1.0 if e["at_s"] is None else float(e["at_s"]),
            ),
            "tracks": {str(s): _thin(tr) for s, tr in o.trajectories.items()},
            "replans": [self._replan_msg(r) for r in o.replans],
            "tick": self.tick(),
        }

    def cursor(self) -> dict[str, Any]:
        o = self.orch
        return {
            "plan": self._plan_key(),
            "zones": tuple(z.name for z, _ in o.team.zones),
            "events": len(o.history),
            "replans": len(o.replans),
            "derived": len(self.derived),
        }

    def changes(self, cursor: dict[str, Any]) -> list[dict[str, Any]]:
        o = self.orch
        if not cursor:
            cursor.update(self.cursor())
            return []
        out: list[dict[str, Any]] = []
        zones = tuple(z.name for z, _ in o.team.zones)
        if zones != cursor["zones"]:
            cursor["zones"] = zones
            out.append(self.zones_msg())
        for r in o.replans[cursor["replans"] :]:
            out.append(self._replan_msg(r))
        cursor["replans"] = len(o.replans)
        key = self._plan_key()
        if key != cursor["plan"]:
            cursor["plan"] = key
            out.append(self.plan_msg())
        for ev in o.history[cursor["events"] :]:
            out.append({"type": "event", "event": ev})
        cursor["events"] = len(o.history)
        for ev in self.derived[cursor["derived"] :]:
            out.append({"type": "event", "event": ev})
        cursor["derived"] = len(self.derived)
        out.append(self.tick())
        return out


__all__ = ["DEFAULT_RATE_HZ", "Feed", "OrchestratorFeed", "scene_of"]
