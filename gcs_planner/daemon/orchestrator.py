"""The daemon: plan, upload, launch, follow, and replan on geofence events.

One :class:`Orchestrator` owns the links, the registry, the control API, the journal and one
:class:`VehicleControl` per mission vehicle. Its life: plan (in the planner worker, off the loop)
or resume from the journal; wait for the vehicles; upload every mission and the no-fly zones as
exclusion fences, verified; with ``launch``, start the team together; then follow progress and
handle events one at a time (API zone, scheduled zone, fence breach, manual replan): test the zone
against every remaining path, replan with the planner's emergency function from where each vehicle
will be when the new mission lands, re-upload while flying, make the first new waypoint current and
confirm it through MISSION_CURRENT, then upload the new fence. A vehicle whose re-upload keeps
failing is told to hold rather than fly on into the zone.
"""

from __future__ import annotations

import asyncio
import contextlib
import importlib
import logging
import time
from dataclasses import dataclass, field
from dataclasses import replace as dc_replace
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.daemon import journal as jn
from gcs_planner.daemon.api import DEFAULT_API_PORT, ApiServer
from gcs_planner.daemon.link import DEFAULT_UDP_LISTEN, LinkHub
from gcs_planner.daemon.planner_pool import PlannerPool
from gcs_planner.daemon.progress import MissionClock, ZoneCheck, predict_state
from gcs_planner.daemon.registry import FENCE_MODES, Registry, VehicleTrack
from gcs_planner.daemon.vehicle import MODE_AUTO, MODE_BRAKE, FlownMission, VehicleControl
from gcs_planner.errors import GcsPlannerError, InfeasibleMissionError, LinkError
from gcs_planner.mavlink.fence import fence_items
from gcs_planner.mavlink.items import (
    ON_GROUND_BELOW_M,
    MissionItem,
    first_waypoint_seq,
    mission_items_from_waypoints,
    waypoint_seqs,
)
from gcs_planner.mission.model import Mission
from gcs_planner.planning.result import Plan
from gcs_planner.world.model import NoFlyZone

log = logging.getLogger(__name__)


@dataclass
class DaemonConfig:
    links: list[str] = field(default_factory=lambda: [DEFAULT_UDP_LISTEN])
    launch: bool = False
    api_port: int | None = DEFAULT_API_PORT  # None: no control API
    state_dir: Path = field(default_factory=jn.default_state_dir)
    token: str | None = None
    token_file: Path | None = None
    wait_vehicles_s: float = 60.0
    time_scale: float = 1.0  # mission seconds per wall second when no vehicle clock is heard
    planner: str = "process"  # or "thread"
    exit_when_done: bool = False
    upload_attempts: int = 3
    streams_hz: dict[int, float] | None = None
    fresh: bool = False  # ignore the journal
    hold_mode: int = MODE_BRAKE
    lost_after_s: float = 5.0
    replan_lead_s: float = 1.0  # wall seconds a replan is expected to take (grows with experience)
    replan_hold: bool = True  # affected vehicles hold (BRAKE) while their new paths are planned
    brake_decel_mps2: float = 2.5  # to predict where a braking vehicle stops (ArduCopter-like)
    arrival_control_s: float | None = 2.0  # wall period of the arrival-time speed trim (None: off)
    plan: Plan | None = None  # a precomputed plan (tests, benchmarks)


@dataclass
class DaemonEvent:
    kind: str  # add_no_fly_zone | remove_no_fly_zone | fence_breach | replan | resync
    zone: NoFlyZone | None = None
    sysid: int | None = None
    source: str = "api"
    raised_wall_s: float = field(default_factory=time.monotonic)
    at_s: float | None = None  # mission time it was raised
    done: asyncio.Future[dict[str, Any]] | None = None


def _items_json(items: list[MissionItem]) -> list[dict[str, Any]]:
    return [
        {k: (None if isinstance(v, float) and v != v else v) for k, v in it.__dict__.items()}
        for it in items
    ]


def _items_from_json(rows: list[dict[str, Any]]) -> list[MissionItem]:
    return [
        MissionItem(**{k: (float("nan") if v is None else v) for k, v in r.items()}) for r in rows
    ]


class Orchestrator:
    def __init__(self, mission: Mission, cfg: DaemonConfig) -> None:
        self.mission = mission
        self.cfg = cfg
        self.hub = LinkHub()
        self.registry = Registry(
            self.hub,
            {v.sysid: v.name for v in mission.vehicles},
            mission.origin,
            lost_after_s=cfg.lost_after_s,
            streams_hz=cfg.streams_hz,
        )
        self.journal = jn.Journal(cfg.state_dir)
        self.pool = PlannerPool(cfg.planner)
        self.api: ApiServer | None = None
        self.zones: list[tuple[NoFlyZone, float]] = [(z, -1.0) for z in mission.world.no_fly_zones]
        self.zone_check = ZoneCheck()
        self.plan: Plan | None = None
        self.initial_plan: Plan | None = None
        self.plan_rev = 0
        self.plan_t0_s = 0.0  # mission time the current plan's arrival time counts from
        self.fence_rev = 0
        self.clock = MissionClock(cfg.time_scale)
        self.phase = "starting"
        self.history: list[dict[str, Any]] = []
        self.replans: list[dict[str, Any]] = []  # before/after plans of each replan (figures)
        self.fired: set[int] = set()
        self.trajectories: dict[int, list[tuple[float, float, float, float]]] = {
            v.sysid: [] for v in mission.vehicles
        }
        self.vehicles = {
            v.sysid: VehicleControl(v, self.registry.tracks[v.sysid], self.hub, self.registry)
            for v in mission.vehicles
        }
        self.lead_s = cfg.replan_lead_s
        self._events: asyncio.Queue[DaemonEvent] = asyncio.Queue()
        self._stop = asyncio.Event()
        self._tasks: list[asyncio.Task[Any]] = []
        self.resumed = False
        self.started_wall_s = time.monotonic()

    # -- clock and state ----------------------------------------------------------------------
    def boot_s(self) -> dict[int, float]:
        return {s: t.time_boot_ms / 1000.0 for s, t in self.registry.tracks.items()}

    def mission_time_s(self) -> float:
        return self.clock.now(self.boot_s())

    def world(self) -> Any:
        w = self.mission.world
        for z, _ in self.zones:
            if all(z.name != e.name for e in w.no_fly_zones):
                w = w.with_no_fly_zone(z)
        return w

    def mission_now(self) -> Mission:
        return self.mission.with_world(self.world())

    def save(self) -> None:
        assert self.plan is not None
        self.journal.save(
            {
                "version": 1,
                "mission": {
                    "name": self.mission.name,
                    "source": self.mission.source,
                    "sysids": sorted(self.vehicles),
                },
                "plan": jn.plan_to_json(self.plan),
                "initial_plan": jn.plan_to_json(self.initial_plan or self.plan),
                "plan_rev": self.plan_rev,
                "plan_t0_s": self.plan_t0_s,
                "fence_rev": self.fence_rev,
                "zones": [{**jn.zone_to_json(z), "since_s": t} for z, t in self.zones],
                "fired": sorted(self.fired),
                "clock": self.clock.to_json(),
                "history": self.history,
                "vehicles": {str(s): self._vehicle_json(vc) for s, vc in self.vehicles.items()},
            }
        )

    def _vehicle_json(self, vc: VehicleControl) -> dict[str, Any]:
        fm = vc.mission or vc.wanted
        return {
            "mission": None
            if fm is None
            else {
                "rev": fm.rev,
                "items": _items_json(fm.items),
                "waypoints_m": fm.waypoints_m.tolist(),
                "wp_offset": fm.wp_offset,
                "in_flight": fm.in_flight,
            },
            "verified": vc.mission is not None and vc.mission is fm,
            "uploads": vc.uploads,
            "replans": vc.replans,
            "upload_failures": vc.upload_failures,
            "arrived": vc.arrived,
            "arrival_time_s": vc.arrival_time_s,
            "entered_no_fly_zone": vc.entered_no_fly_zone,
            "zones_entered": sorted(vc.zones_entered),
        }

    def restore(self) -> bool:
        st = None if self.cfg.fresh else self.journal.load()
        if (
            not st
            or st.get("mission", {}).get("name") != self.mission.name
            or st["mission"].get("sysids") != sorted(self.vehicles)
        ):
            return False
        self.plan = jn.plan_from_json(st["plan"])
        self.initial_plan = jn.plan_from_json(st.get("initial_plan") or st["plan"])
        self.plan_rev, self.plan_t0_s = int(st["plan_rev"]), float(st["plan_t0_s"])
        self.fence_rev = int(st.get("fence_rev", 0))
        self.zones = [(jn.zone_from_json(z), float(z.get("since_s", -1.0))) for z in st["zones"]]
        self.fired = set(st.get("fired", []))
        self.clock = MissionClock.from_json(st.get("clock") or {}, self.cfg.time_scale)
        self.history = list(st.get("history", []))
        for s, d in st.get("vehicles", {}).items():
            vc = self.vehicles[int(s)]
            m = d.get("mission")
            if m:
                vc.wanted = FlownMission(
                    int(m["rev"]),
                    _items_from_json(m["items"]),
                    np.asarray(m["waypoints_m"], dtype=float),
                    int(m["wp_offset"]),
                    bool(m.get("in_flight")),
                )
            vc.uploads, vc.replans = int(d.get("uploads", 0)), int(d.get("replans", 0))
            vc.upload_failures = int(d.get("upload_failures", 0))
            vc.arrived, vc.arrival_time_s = bool(d.get("arrived")), d.get("arrival_time_s")
            vc.entered_no_fly_zone = bool(d.get("entered_no_fly_zone"))
            vc.zones_entered = set(d.get("zones_entered", []))
        self.resumed = True
        self._zones_changed()
        log.info(
            "resumed from %s: plan revision %d, %d zones, launched=%s",
            self.journal.dir,
            self.plan_rev,
            len(self.zones),
            self.clock.launched,
        )
        return True

    def _zones_changed(self) -> None:
        self.zone_check.set(list(self.zones))

    # -- lifecycle ----------------------------------------------------------------------------
    async def start(self) -> None:
        self.pool.start()
        # the emergency module is used in the loop's process too (affected vehicles); import it
        # now rather than when the first zone pops up
        await asyncio.to_thread(importlib.import_module, "gcs_planner.planning.emergency")
        for url in self.cfg.links:
            await self.hub.add(url)
        self.hub.start()
        self.registry.start()
        self.registry.listen(self._on_vehicle_event)
        for s in self.vehicles:
            self.registry.subscribe(s, lambda msg, s=s: self._on_raw(s, msg))
        if self.cfg.api_port is not None:
            token_path = self.cfg.token_file or (self.journal.dir / jn.TOKEN_FILE)
            token = jn.ensure_token(Path(token_path), self.cfg.token)
            self.api = ApiServer(self, token, self.mission.origin, port=self.cfg.api_port)
            await self.api.start()
            jn.write_atomic(self.journal.dir / jn.API_FILE, f'{{"url": "{self.api.url}"}}\n')
        self._tasks += [
            asyncio.create_task(self._event_worker(), name="events"),
            asyncio.create_task(self._scheduler(), name="scheduler"),
        ]
        if self.cfg.arrival_control_s:
            self._tasks.append(asyncio.create_task(self._arrival_control(), name="arrival"))

    def stop(self) -> None:
        self._stop.set()

    async def close(self) -> None:
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await t
        if self.api is not None:
            await self.api.stop()
        await self.registry.close()
        await self.hub.close()
        self.pool.close()

    async def run(self) -> dict[str, Any]:
        """Run until stopped (or, with ``exit_when_done``, until every vehicle arrived)."""
        await self.start()
        return await self.serve()

    async def serve(self) -> dict[str, Any]:
        """The part of ``run`` after ``start`` (so a caller can start peers on our ports first)."""
        try:
            await self._main()
        finally:
            with contextlib.suppress(Exception):
                if self.plan is not None:
                    self.save()
            await self.close()
        return self.report()

    @property
    def gcs_port(self) -> int | None:
        """The local port of the first UDP link (the one simulators should send to)."""
        for link in self.hub.links:
            if link.local_port is not None:
                return link.local_port
        return None

    async def _main(self) -> None:
        if not self.restore():
            self.phase = "planning"
            t0 = time.monotonic()
            self.plan = self.cfg.plan or await self.pool.plan(
                self.mission_now(), self.mission.planner.seed
            )
            bad = [v for v in self.plan.vehicles if not v.feasible]
            if bad:
                raise InfeasibleMissionError(
                    bad[0].infeasible_reason or "no feasible path", vehicle=bad[0].name
                )
            self.initial_plan, self.plan_rev = self.plan, 1
            log.info(
                "planned in %.1f s: arrival %.1f s", time.monotonic() - t0, self.plan.arrival_time_s
            )
            for vc in self.vehicles.values():
                vp = self.plan.vehicle(vc.sysid)
                items = mission_items_from_waypoints(
                    vp.waypoints_m,
                    vp.cruise_speed_mps,
                    vc.vehicle,
                    self.mission.origin,
                    takeoff=bool(vp.waypoints_m[0, 2] < ON_GROUND_BELOW_M),
                )
                vc.wanted = FlownMission(
                    1,
                    items,
                    np.asarray(vp.waypoints_m, dtype=float),
                    1,
                    speed_mps=vp.cruise_speed_mps,
                )
            self.save()
        self.phase = "connecting"
        want = set(self.vehicles)
        found = await self.registry.wait_connected(want, self.cfg.wait_vehicles_s)
        if found != want and (self.cfg.launch and not self.clock.launched):
            missing = ", ".join(self.vehicles[s].vehicle.name for s in sorted(want - found))
            raise LinkError(f"no heartbeat from {missing} within {self.cfg.wait_vehicles_s:.0f} s")
        self.phase = "uploading"
        await asyncio.gather(
            *(self._sync(vc) for vc in self.vehicles.values() if vc.track.connected)
        )
        await self._upload_fences()
        if self.cfg.launch and not self.clock.launched:
            not_ready = [vc.vehicle.name for vc in self.vehicles.values() if vc.mission is None]
            if not_ready:
                raise GcsPlannerError(
                    f"not launching: no verified mission on {', '.join(not_ready)}"
                )
            self.phase = "launching"
            await asyncio.gather(*(vc.launch() for vc in self.vehicles.values()))
            self.clock.launch(self.boot_s())
            self._event_record("launch", affected=sorted(self.vehicles))
            self.save()
        self.phase = "flying" if self.clock.launched else "ready"
        while not self._stop.is_set():
            if self.cfg.exit_when_done and self.clock.launched and self._all_done():
                self.phase = "done"
                log.info("every vehicle arrived")
                break
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._stop.wait(), 0.2)

    def _all_done(self) -> bool:
        return all(vc.arrived for vc in self.vehicles.values()) and self._events.empty()

    # -- syncing missions to vehicles ---------------------------------------------------------
    async def _sync(self, vc: VehicleControl) -> bool:
        """Make sure the vehicle holds ``vc.wanted`` (download and compare first if it may)."""
        fm = vc.wanted
        if fm is None or vc.mission is fm:
            return True
        if self.resumed or vc.uploads:
            with contextlib.suppress(GcsPlannerError):
                async with vc.lock:
                    got = await vc.download()
                from gcs_planner.mavlink.verify import items_match

                if not items_match(fm.items, got, autopilot=vc.vehicle.autopilot):
                    vc.mission = fm
                    vc.state = "flying" if self.clock.launched and not vc.arrived else "ready"
                    log.info(
                        "vehicle %s already holds mission revision %d", vc.vehicle.name, fm.rev
                    )
                    return True
            if self.clock.launched and not vc.arrived:
                fm = self._remaining_mission(vc, fm)  # never re-fly a finished leg
        return await self._apply(vc, fm)

    def _remaining_mission(self, vc: VehicleControl, fm: FlownMission) -> FlownMission:
        t = vc.track
        if vc.next_wp is not None and vc.next_wp_rev == fm.rev:
            k = vc.next_wp
        else:
            k = fm.next_waypoint_index(t.current_seq) if t.current_seq >= 0 else fm.wp_offset
        pos = t.position_m if t.position_m is not None else fm.waypoints_m[0]
        wps = np.vstack([pos[None, :], fm.waypoints_m[k:]])
        return self._flown(
            vc, wps, fm.speed_mps or self.plan.vehicle(vc.sysid).cruise_speed_mps, fm.rev
        )  # type: ignore[union-attr]

    def _flown(self, vc: VehicleControl, wps: np.ndarray, speed: float, rev: int) -> FlownMission:
        airborne = vc.track.position_m is not None and vc.track.position_m[2] >= ON_GROUND_BELOW_M
        in_flight = self.clock.launched and vc.track.armed and airborne
        items = mission_items_from_waypoints(
            wps, speed, vc.vehicle, self.mission.origin, takeoff=not airborne
        )
        return FlownMission(rev, items, wps, 1, in_flight=in_flight, speed_mps=speed)

    async def _apply(self, vc: VehicleControl, fm: FlownMission, save: bool = True) -> bool:
        vc.wanted = fm
        async with vc.lock:
            if vc.wanted is not fm:
                return False  # superseded while waiting for the lock
            vc.state = "uploading"
            vc.mission = None
            try:
                await vc.upload_with_retries(fm.items, attempts=self.cfg.upload_attempts)
                if fm.in_flight:
                    await vc.set_current(first_waypoint_seq(fm.items))
                    if vc.held and not self._team_held:
                        await vc.set_mode(MODE_AUTO, confirm=False)
                        vc.held = False
                    # the current item is past the DO_CHANGE_SPEED item, and entering AUTO may
                    # reset the speed: say it as a command
                    await vc.set_speed(fm.speed_mps)
                vc.track.reached.clear()
                vc.track.last_reached = -1
                vc.mission = fm
                vc.uploads += 1
                vc.state = "flying" if self.clock.launched else "ready"
                log.info(
                    "vehicle %s: mission revision %d verified (%d items)",
                    vc.vehicle.name,
                    fm.rev,
                    len(fm.items),
                )
                ok = True
            except GcsPlannerError as exc:
                vc.state = "upload failed"
                log.error(
                    "vehicle %s: mission revision %d failed: %s", vc.vehicle.name, fm.rev, exc
                )
                self._event_record("upload_failed", affected=[vc.sysid], error=str(exc))
                if self.clock.launched and vc.track.armed and not vc.held:
                    with contextlib.suppress(GcsPlannerError):
                        await vc.hold(self.cfg.hold_mode)
                        log.warning("vehicle %s told to hold", vc.vehicle.name)
                ok = False
        if save:
            self.save()
        if not ok:
            self._tasks.append(asyncio.create_task(self._retry_later(vc, fm)))
        return ok

    async def _timed_apply(self, vc: VehicleControl, fm: FlownMission) -> tuple[bool, float]:
        ok = await self._apply(vc, fm, save=False)
        return ok, time.monotonic()

    async def _retry_later(self, vc: VehicleControl, fm: FlownMission) -> None:
        while vc.wanted is fm and vc.mission is not fm and not self._stop.is_set():
            await asyncio.sleep(3.0)
            if vc.wanted is fm and vc.track.connected:
                await self._apply(vc, fm)
                return

    async def _upload_fences(self, new_revision: bool = True) -> None:
        zones = [z for z, _ in self.zones]
        items = fence_items(zones, self.mission.origin)
        if new_revision:
            self.fence_rev += 1
        rev = self.fence_rev

        async def one(vc: VehicleControl) -> None:
            if vc.fence_rev == rev or not vc.track.connected:
                return
            async with vc.lock:
                try:
                    await vc.upload_with_retries(
                        items, mission_type=1, attempts=self.cfg.upload_attempts
                    )
                    vc.fence_items, vc.fence_rev = items, rev
                    vc.fence_uploads += 1
                    if items and not vc.fence_enabled:
                        await vc.enable_fence(self.mission.planner.altitude_max_m + 20.0)
                except GcsPlannerError as exc:
                    log.error("vehicle %s: fence upload failed: %s", vc.vehicle.name, exc)
                    self._event_record("fence_upload_failed", affected=[vc.sysid], error=str(exc))

        await asyncio.gather(*(one(vc) for vc in self.vehicles.values()))

    # -- telemetry ----------------------------------------------------------------------------
    def _on_raw(self, sysid: int, msg: Any) -> None:
        if msg.get_type() != "GLOBAL_POSITION_INT" or not self.clock.launched:
            return
        vc = self.vehicles[sysid]
        p = vc.track.position_m
        if p is None:
            return
        t = self.mission_time_s()
        traj = self.trajectories[sysid]
        if not traj or t - traj[-1][0] >= 0.2:
            traj.append((t, float(p[0]), float(p[1]), float(p[2])))
        hit = self.zone_check.inside(p, t)
        if hit and not vc.arrived:
            if not vc.entered_no_fly_zone:
                log.error("vehicle %s entered no-fly zone %s at %.1f s", vc.vehicle.name, hit, t)
            vc.entered_no_fly_zone = True
            vc.zones_entered.update(hit)
        self._check_arrival(vc)

    def _check_arrival(self, vc: VehicleControl) -> None:
        fm = vc.mission
        if vc.arrived or fm is None or vc.lock.locked() or not self.clock.launched:
            return
        t = vc.track
        if t.current_seq >= 0:
            vc.next_wp = fm.next_waypoint_index(t.current_seq)  # survives a reboot of the vehicle
            vc.next_wp_rev = fm.rev
        goal = fm.goal_seq
        if goal in t.reached or t.current_seq > goal:
            vc.arrived = True
            vc.arrival_time_s = round(self.mission_time_s(), 2)
            vc.state = "arrived"
            log.info("vehicle %s arrived at %.1f s", vc.vehicle.name, vc.arrival_time_s)
            self._event_record("arrival", affected=[vc.sysid])
            self.save()

    _team_held = False
    _busy = False  # an event is being handled

    def _on_vehicle_event(self, kind: str, t: VehicleTrack, info: dict[str, Any]) -> None:
        vc = self.vehicles[t.sysid]
        if kind in ("current", "reached"):
            self._check_arrival(vc)
        elif kind == "back" and self.phase not in ("starting", "planning", "connecting"):
            self._queue(DaemonEvent("resync", sysid=t.sysid, source="vehicle"))
        elif kind == "discovered" and self.phase in ("flying", "ready"):
            self._queue(DaemonEvent("resync", sysid=t.sysid, source="vehicle"))
        elif kind == "rebooted":
            self.clock.rebase(t.sysid, t.time_boot_ms / 1000.0, self.mission_time_s())
            vc.mission = None  # whatever it holds now, it is not what we verified
            vc.fence_rev = -1
            if self.phase in ("flying", "ready"):
                self._queue(DaemonEvent("resync", sysid=t.sysid, source="reboot"))
        elif kind == "fence_breach" or (
            kind == "mode" and info["new"] in FENCE_MODES and info["new"] != vc.commanded_mode
        ):
            if (
                self.clock.launched
                and not vc.arrived
                and self.phase == "flying"
                and not vc.breach_pending
            ):
                log.warning("vehicle %s: fence breach (%s)", vc.vehicle.name, kind)
                vc.breach_pending = True  # one replan per breach, however many ways it is reported
                self._queue(DaemonEvent("fence_breach", sysid=t.sysid, source="vehicle"))

    def _queue(self, ev: DaemonEvent) -> None:
        if ev.at_s is None:
            ev.at_s = self.mission_time_s()
        self._events.put_nowait(ev)

    def _event_record(self, kind: str, at_s: float | None = None, **fields: Any) -> dict[str, Any]:
        at = self.mission_time_s() if at_s is None else at_s
        rec = {"at_s": round(at, 2), "kind": kind, **fields}
        log.info("event %s at %.1f s", kind, at, extra={"fields": {"event": rec}})
        self.history.append(rec)
        with contextlib.suppress(OSError):
            self.journal.append_event(rec)
        return rec

    async def _scheduler(self) -> None:
        while True:
            await asyncio.sleep(0.05)
            if not self.clock.launched or self.phase != "flying":
                continue
            now = self.mission_time_s()
            for i, ev in enumerate(self.mission.events):
                if i not in self.fired and now >= ev.at_s:
                    self.fired.add(i)
                    log.info("scheduled event %d (%s) at %.1f s", i, ev.kind, now)
                    self._queue(DaemonEvent(ev.kind, zone=ev.zone, source="schedule", at_s=now))

    async def _arrival_control(self) -> None:
        """Closed-loop trim of each vehicle's speed towards the team's common arrival time:
        planned speeds assume ideal legs; turns, acceleration and wind make vehicles late or
        early, and a small DO_CHANGE_SPEED now and then keeps them arriving together."""
        assert self.cfg.arrival_control_s is not None
        while True:
            await asyncio.sleep(self.cfg.arrival_control_s)
            if (
                not self.clock.launched
                or self.phase != "flying"
                or self._team_held
                or self.plan is None
                or self._busy
                or not self._events.empty()
            ):
                continue
            arrival_s = self.plan_t0_s + self.plan.arrival_time_s
            now = self.mission_time_s()
            if arrival_s - now < 5.0:
                continue
            for vc in self.vehicles.values():
                fm = vc.mission
                if (
                    fm is None
                    or vc.arrived
                    or vc.held
                    or vc.lock.locked()
                    or vc.track.custom_mode != MODE_AUTO
                    or not fm.waypoints_m.size
                ):
                    continue
                seqs = waypoint_seqs(fm.items)
                if not seqs or vc.track.current_seq < seqs[0]:
                    continue  # still taking off: the mission's own speed item comes first
                v = vc.vehicle
                speed = float(
                    np.clip(
                        self._remaining_length_m(vc) / (arrival_s - now),
                        v.speed_min_mps,
                        v.speed_max_mps,
                    )
                )
                if abs(speed - fm.speed_mps) > 0.15:
                    async with vc.lock:
                        if await vc.set_speed(speed):
                            fm.speed_mps = speed

    async def _event_worker(self) -> None:
        while True:
            ev = await self._events.get()
            self._busy = True
            try:
                result = await self._handle(ev)
            except Exception as exc:  # one bad event must not stop the daemon
                log.exception("event %s failed", ev.kind)
                result = {"error": str(exc)}
            finally:
                self._busy = False
            if ev.done is not None and not ev.done.done():
                ev.done.set_result(result)

    async def _handle(self, ev: DaemonEvent) -> dict[str, Any]:
        if ev.kind == "resync":
            vc = self.vehicles[ev.sysid]  # type: ignore[index]
            ok = await self._sync(vc)
            if (
                ok
                and self.clock.launched
                and not vc.arrived
                and vc.mission is not None
                and not vc.track.armed
                and not self._team_held
            ):
                # it rebooted (on the ground, disarmed): take off again and fly what is left
                log.warning("vehicle %s: relaunching after a reboot", vc.vehicle.name)
                await vc.launch()
                if vc.mission.speed_mps:
                    await vc.set_speed(vc.mission.speed_mps)
                self._event_record("relaunch", affected=[vc.sysid])
            if vc.fence_rev != self.fence_rev:
                await self._upload_fences(new_revision=False)  # only to whoever lacks it
            return {"resynced": ev.sysid, "ok": ok}
        if ev.kind == "add_no_fly_zone":
            assert ev.zone is not None
            self.zones.append((ev.zone, self.mission_time_s()))
            self._zones_changed()
            return await self._replan(ev, ev.zone)
        if ev.kind == "remove_no_fly_zone":
            self.zones = [(z, t) for z, t in self.zones if z.name != ev.zone.name]  # type: ignore[union-attr]
            self._zones_changed()
            await self._upload_fences()
            self.save()
            return {"removed": ev.zone.name}  # type: ignore[union-attr]
        if ev.kind == "fence_breach":
            vc = self.vehicles[ev.sysid]  # type: ignore[index]
            try:
                zone = self._nearest_zone(vc)
                if zone is None:
                    return {"ignored": "no zone"}
                if vc.track.custom_mode != MODE_AUTO:
                    vc.held = True  # the fence stopped it: resume once the new mission is on board
                return await self._replan(ev, zone, force=[vc.sysid])
            finally:
                vc.breach_pending = False
        if ev.kind == "replan":
            zones = [z for z, _ in self.zones]
            if not zones:
                return {"ignored": "no zones to replan around"}
            return await self._replan(ev, zones[-1], force=sorted(self.vehicles))
        return {"ignored": ev.kind}

    def _nearest_zone(self, vc: VehicleControl) -> NoFlyZone | None:
        p = vc.track.position_m
        if p is None or not self.zones:
            return None

        def dist(z: NoFlyZone) -> float:
            c = z.center_m if z.is_circle else np.mean(z.polygon_m, axis=0)  # type: ignore[arg-type]
            return float(np.hypot(p[0] - c[0], p[1] - c[1]))

        return min((z for z, _ in self.zones), key=dist)

    def plan_view(self) -> Plan:
        """The plan as the vehicles fly it: each vehicle's waypoints are those of the mission on
        board (what ``next_waypoint_index`` in its state counts in)."""
        assert self.plan is not None
        p = self.plan
        for vc in self.vehicles.values():
            fm = vc.mission or vc.wanted
            if fm is not None:
                p = p.replace_vehicle(dc_replace(p.vehicle(vc.sysid), waypoints_m=fm.waypoints_m))
        return p

    def vehicle_states(
        self, lead_s: float, braking: set[int] | frozenset[int] = frozenset()
    ) -> list[Any]:
        """Planner states: vehicles in ``braking`` where they will come to rest (straight ahead,
        at ``brake_decel_mps2``), the others walked ``lead_s`` (wall) ahead along their paths."""
        from gcs_planner.planning.emergency import VehicleState

        assert self.plan is not None
        out = []
        for s, vc in self.vehicles.items():
            fm, t = vc.mission or vc.wanted, vc.track
            vp = self.plan.vehicle(s)
            if fm is None or t.position_m is None:
                wp0 = np.asarray(vp.waypoints_m[0], float)
                out.append(VehicleState(s, wp0, np.zeros(3), 1, arrived=vc.arrived))
                continue
            k = fm.next_waypoint_index(t.current_seq)
            if s in braking:
                v = np.asarray(t.velocity_mps, dtype=float)
                stop = t.position_m + v * np.linalg.norm(v) / (2.0 * self.cfg.brake_decel_mps2)
                out.append(VehicleState(s, stop, np.zeros(3), k, arrived=vc.arrived))
                continue
            speed = fm.speed_mps or vp.cruise_speed_mps
            lead = lead_s * self.cfg.time_scale
            pos, vel, idx = predict_state(
                t.position_m, t.velocity_mps, fm.waypoints_m, k, lead, speed
            )
            out.append(VehicleState(s, pos, vel, idx, arrived=vc.arrived))
        return out

    def _remaining_length_m(self, vc: VehicleControl) -> float:
        fm, t = vc.mission, vc.track
        if fm is None or t.position_m is None:
            return 0.0
        k = fm.next_waypoint_index(t.current_seq)
        w = np.vstack([t.position_m[None, :], fm.waypoints_m[k:]])
        return float(np.sum(np.linalg.norm(np.diff(w, axis=0), axis=1)))

    async def _wait_stopped(self, sysids: list[int], timeout_s: float) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if all(np.linalg.norm(self.vehicles[s].track.velocity_mps[:2]) < 0.5 for s in sysids):
                return
            await asyncio.sleep(0.02)

    async def _replan(
        self, ev: DaemonEvent, zone: NoFlyZone, force: list[int] | None = None
    ) -> dict[str, Any]:
        """Replan around ``zone`` (already in self.zones). See the module docstring."""
        from gcs_planner.planning import emergency

        assert self.plan is not None
        t_event = ev.raised_wall_s
        at_s = ev.at_s if ev.at_s is not None else self.mission_time_s()
        view = self.plan_view()
        now_states = self.vehicle_states(0.0)
        affected = set(emergency.affected_vehicles(view, now_states, zone, self.mission.planner))
        affected |= set(force or ())
        affected = {s for s in affected if not self.vehicles[s].arrived}
        if not affected:
            await self._upload_fences()
            log.info("zone %s crosses no remaining path; fence updated", zone.name)
            self.save()
            return self._event_record(
                ev.kind, at_s, zone=zone.name, source=ev.source, affected=[], replan_latency_s=None
            )
        held: set[int] = set()
        if self.cfg.replan_hold and self.clock.launched:
            # Stop the affected vehicles where they are, rather than let them fly on towards
            # the zone for however long planning takes; the new path starts where they stopped.
            targets = [self.vehicles[s] for s in sorted(affected) if self.vehicles[s].track.armed]
            res = await asyncio.gather(
                *(vc.hold(self.cfg.hold_mode, confirm=False) for vc in targets),
                return_exceptions=True,
            )
            held = {
                vc.sysid for vc, r in zip(targets, res, strict=True) if not isinstance(r, Exception)
            }
        t_snapshot_s = self.mission_time_s()
        states = self.vehicle_states(self.lead_s, frozenset(held))
        seed = self.mission.planner.seed * 1000 + self.plan_rev
        t0 = time.monotonic()
        try:
            _, result = await self.pool.replan(
                self.mission_now(), view, states, zone, seed, force=True
            )
        except GcsPlannerError as exc:
            log.error("replanning around %s failed: %s; holding the team", zone.name, exc)
            await self.hold()
            return self._event_record(
                ev.kind,
                at_s,
                zone=zone.name,
                source=ev.source,
                affected=sorted(affected),
                error=str(exc),
            )
        planning_s = time.monotonic() - t0
        new_plan: Plan = result.plan
        self.replans.append(
            {
                "at_s": at_s,
                "zone": zone,
                "before": view,
                "after": new_plan,
                "positions_m": {st.sysid: np.asarray(st.position_m) for st in states},
                "new_starts_m": dict(result.new_start_m),
            }
        )
        replanned = set(result.affected) | (affected & set(force or ()))
        self.plan_rev += 1
        rev = self.plan_rev
        applies = []
        for vc in self.vehicles.values():
            if vc.arrived or vc.sysid not in replanned:
                continue
            vc.replans += 1
            vp = new_plan.vehicle(vc.sysid)
            fm = self._flown(vc, np.asarray(vp.waypoints_m, dtype=float), vp.cruise_speed_mps, rev)
            applies.append((vc.sysid, self._timed_apply(vc, fm)))
        results = await asyncio.gather(*(a for _, a in applies))
        ok = {s: r[0] for (s, _), r in zip(applies, results, strict=True)}
        done_at = {s: r[1] for (s, _), r in zip(applies, results, strict=True)}
        latency_s = max(done_at.values(), default=time.monotonic()) - t_event
        # Held vehicles start their new paths now, not at the snapshot: the team's arrival moves
        # with them, and the others' speeds are set for it from where they really are.
        t_start_s = self.mission_time_s() if held else t_snapshot_s
        arrival_s = t_start_s + new_plan.arrival_time_s
        for s in held - replanned:
            await self.vehicles[s].set_mode(MODE_AUTO, confirm=False)
            self.vehicles[s].held = False
        speeds = await self._recoordinate(replanned, arrival_s, new_plan)
        self.plan, self.plan_t0_s = new_plan, arrival_s - new_plan.arrival_time_s
        self.lead_s = max(0.5 * self.lead_s + 0.5 * (time.monotonic() - t_event), 0.2)
        await self._upload_fences()
        rec = self._event_record(
            ev.kind,
            at_s,
            zone=zone.name,
            source=ev.source,
            affected=sorted(replanned),
            held=sorted(held),
            replan_latency_s=round(latency_s, 3),
            planning_s=round(planning_s, 3),
            uploads_ok={str(k): v for k, v in ok.items()},
            speeds_mps={str(k): round(v, 2) for k, v in speeds.items()},
            plan_revision=rev,
            arrival_time_s=round(arrival_s, 2),
            notes=list(result.notes),
        )
        log.info(
            "replanned around %s: affected %s, latency %.2f s (planning %.2f s)",
            zone.name,
            sorted(replanned),
            latency_s,
            planning_s,
        )
        self.save()
        return rec

    async def _recoordinate(
        self, replanned: set[int], arrival_s: float, new_plan: Plan
    ) -> dict[int, float]:
        """Vehicles whose path did not change keep their mission and get a new speed so that they
        arrive at ``arrival_s`` from where they are now (re-uploaded only if the planner changed
        their path, e.g. added a loiter)."""
        out: dict[int, float] = {}
        now = self.mission_time_s()
        for vc in self.vehicles.values():
            if vc.arrived or vc.sysid in replanned or vc.mission is None:
                continue
            vp = new_plan.vehicle(vc.sysid)
            fm = vc.mission
            k = fm.next_waypoint_index(vc.track.current_seq)
            same = len(vp.waypoints_m) - 1 == len(fm.waypoints_m) - k and np.allclose(
                vp.waypoints_m[1:], fm.waypoints_m[k:], atol=0.5
            )
            if not same:
                vc.replans += 1
                new_fm = self._flown(
                    vc, np.asarray(vp.waypoints_m, dtype=float), vp.cruise_speed_mps, self.plan_rev
                )
                await self._apply(vc, new_fm, save=False)
                out[vc.sysid] = vp.cruise_speed_mps
                continue
            v = vc.vehicle
            speed = float(
                np.clip(
                    self._remaining_length_m(vc) / max(arrival_s - now, 1e-3),
                    v.speed_min_mps,
                    v.speed_max_mps,
                )
            )
            if abs(speed - fm.speed_mps) > 0.05 and await vc.set_speed(speed):
                fm.speed_mps = speed
            out[vc.sysid] = fm.speed_mps
        return out

    # -- the controller the API calls ---------------------------------------------------------
    def status(self) -> dict[str, Any]:
        return {
            "mission": self.mission.name,
            "phase": self.phase,
            "plan_revision": self.plan_rev,
            "mission_time_s": round(self.mission_time_s(), 2),
            "launched": self.clock.launched,
            "planned_arrival_s": None
            if self.plan is None
            else round(self.plan_t0_s + self.plan.arrival_time_s, 2),
            "zones": [z.name for z, _ in self.zones],
            "vehicles": [vc.describe() for vc in self.vehicles.values()],
            "events": self.history[-20:],
            "links": self.hub.stats(),
        }

    def plan_json(self) -> dict[str, Any]:
        if self.plan is None:
            return {"revision": 0, "plan": None}
        return {
            "revision": self.plan_rev,
            "t0_s": self.plan_t0_s,
            "plan": jn.plan_to_json(self.plan),
        }

    def zones_json(self) -> list[dict[str, Any]]:
        return [{**jn.zone_to_json(z), "since_s": t} for z, t in self.zones]

    async def _submit(self, ev: DaemonEvent, wait_s: float) -> dict[str, Any]:
        ev.done = asyncio.get_running_loop().create_future()
        self._queue(ev)
        try:
            return await asyncio.wait_for(asyncio.shield(ev.done), wait_s)
        except asyncio.TimeoutError:
            return {"queued": True}

    async def add_zone(self, zone: NoFlyZone, source: str = "api") -> dict[str, Any]:
        out = await self._submit(DaemonEvent("add_no_fly_zone", zone=zone, source=source), 20.0)
        return {"zone": jn.zone_to_json(zone), "result": out}

    async def remove_zone(self, name: str) -> bool:
        zone = next((z for z, _ in self.zones if z.name == name), None)
        if zone is None:
            return False
        await self._submit(DaemonEvent("remove_no_fly_zone", zone=zone), 20.0)
        return True

    async def replan_now(self) -> dict[str, Any]:
        return await self._submit(DaemonEvent("replan"), 20.0)

    async def hold(self) -> dict[str, Any]:
        self._team_held = True
        targets = [vc for vc in self.vehicles.values() if vc.track.connected and not vc.arrived]
        res = await asyncio.gather(
            *(vc.hold(self.cfg.hold_mode) for vc in targets), return_exceptions=True
        )
        failed = [vc.sysid for vc, r in zip(targets, res, strict=True) if isinstance(r, Exception)]
        self._event_record("hold", affected=[vc.sysid for vc in targets], failed=failed)
        return {"held": [vc.sysid for vc in targets if vc.sysid not in failed], "failed": failed}

    async def resume(self) -> dict[str, Any]:
        self._team_held = False
        targets = [vc for vc in self.vehicles.values() if vc.held and vc.mission is not None]
        res = await asyncio.gather(
            *(vc.set_mode(MODE_AUTO) for vc in targets), return_exceptions=True
        )
        failed = []
        for vc, r in zip(targets, res, strict=True):
            if isinstance(r, Exception):
                failed.append(vc.sysid)
            else:
                vc.held = False
        self._event_record("resume", affected=[vc.sysid for vc in targets], failed=failed)
        return {"resumed": [vc.sysid for vc in targets if vc.sysid not in failed], "failed": failed}

    # -- results ------------------------------------------------------------------------------
    def report(self) -> dict[str, Any]:
        vehicles = []
        for s, vc in self.vehicles.items():
            vp0 = self.initial_plan.vehicle(s) if self.initial_plan else None
            vp = self.plan.vehicle(s) if self.plan else None
            traj = (
                np.asarray([p[1:] for p in self.trajectories[s]])
                if self.trajectories[s]
                else np.zeros((0, 3))
            )
            flown = (
                float(np.sum(np.linalg.norm(np.diff(traj, axis=0), axis=1)))
                if len(traj) > 1
                else 0.0
            )
            vehicles.append(
                {
                    "name": vc.vehicle.name,
                    "sysid": s,
                    "path_length_m": None if vp0 is None else round(vp0.length_m, 1),
                    "flown_length_m": round(flown, 1),
                    "cruise_speed_mps": None if vp is None else round(vp.cruise_speed_mps, 2),
                    "initial_cruise_speed_mps": None
                    if vp0 is None
                    else round(vp0.cruise_speed_mps, 2),
                    "planned_arrival_time_s": None
                    if self.plan is None
                    else round(self.plan_t0_s + self.plan.arrival_time_s, 2),
                    "initial_planned_arrival_time_s": None
                    if self.initial_plan is None
                    else round(self.initial_plan.arrival_time_s, 2),
                    "min_clearance_m": None
                    if vp0 is None
                    else round(min(vp0.min_clearance_m, vp.min_clearance_m if vp else 1e9), 2),
                    "arrived": vc.arrived,
                    "arrival_time_s": vc.arrival_time_s,
                    "entered_no_fly_zone": vc.entered_no_fly_zone,
                    "zones_entered": sorted(vc.zones_entered),
                    "replans": vc.replans,
                    "uploads": vc.uploads,
                    "fence_uploads": vc.fence_uploads,
                    "upload_failures": vc.upload_failures,
                    "upload_times_s": [round(x, 3) for x in vc.upload_times_s],
                }
            )
        return {
            "mission": self.mission.name,
            "phase": self.phase,
            "plan_revision": self.plan_rev,
            "vehicles": vehicles,
            "events": self.history,
            "links": self.hub.stats(),
        }
