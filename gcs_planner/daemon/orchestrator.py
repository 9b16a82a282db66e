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

Before ``launch`` every vehicle must be ready to arm (SYS_STATUS pre-arm bit, EKF, home) within
``--wait``; the autopilots' STATUSTEXT reasons are logged meanwhile and arming is retried with
backoff. Only breaches of the daemon's own zones are replanned around (``supervisor.breach``); a
reboot is told from a link loss by the boot clock; a vehicle that came down away from its goal is
never launched again without an operator's confirmation (``POST /vehicles/{sysid}/relaunch``).

Who owns what. The team-level state is the team supervisor's alone (``supervisor.team``,
``self.team``): the plan and its revision, the zones in force and the fence revision, the
journalled intents (zones accepted or removed, replans started after a breach or by the operator,
rejoins), whether the launch was sent, the scheduled events fired, the operator's and the team's
holds, the rejoin counts and the failed replans being retried; every part below reads it and
changes it only through its methods. The per-vehicle decisions are each vehicle's pure
supervisor's (``supervisor.vehicle_mission``, ``VehicleControl.mission_state``):
``_on_vehicle_event``, ``_check_arrival`` and the uploads turn what happens into its typed events
(``_feed``), and ``_execute`` carries out the commands it answers (resync, hold, retry an upload,
replan around a breach, ask the operator, record an arrival); ``_supervise`` fires its timers.
What is left here (``daemon.state`` declares it) is the runtime: links, registry, planner pool,
journal, the event queue and its tickets, the mission clock, the history, the trajectories.
The parts: ``persistence`` (the journal), ``sync`` (uploads), ``replanning``, ``controller``
(the control API and the report).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import importlib
import logging
import time
from pathlib import Path
from typing import Any

import numpy as np

from gcs_planner.autopilots import FlightRole
from gcs_planner.daemon import journal as jn
from gcs_planner.daemon.api import ApiServer
from gcs_planner.daemon.config import DaemonConfig, DaemonEvent, EventKind, EventSource
from gcs_planner.daemon.controller import ControllerMixin
from gcs_planner.daemon.events import Record
from gcs_planner.daemon.flown_tracks import FlownTracks
from gcs_planner.daemon.forward import Forwarder
from gcs_planner.daemon.link import LinkHub
from gcs_planner.daemon.persistence import JournalMixin
from gcs_planner.daemon.planner_pool import PlannerPool
from gcs_planner.daemon.progress import MissionClock, ZoneCheck
from gcs_planner.daemon.registry import Registry, VehicleTrack
from gcs_planner.daemon.replanning import ReplanMixin
from gcs_planner.daemon.sync import SyncMixin
from gcs_planner.daemon.vehicle import FlownMission, VehicleControl
from gcs_planner.daemon.yielding import YieldMixin
from gcs_planner.errors import GcsPlannerError, InfeasibleMissionError, LinkError
from gcs_planner.mavlink.items import (
    ON_GROUND_BELOW_M,
)
from gcs_planner.mission.model import Mission
from gcs_planner.supervisor import breach
from gcs_planner.supervisor import vehicle_mission as vm
from gcs_planner.supervisor.lifecycle import LaunchRefused, Observation, Phase
from gcs_planner.supervisor.team import Intent, IntentKind, Team
from gcs_planner.world.model import NoFlyZone

log = logging.getLogger(__name__)

__all__ = ["DaemonConfig", "DaemonEvent", "Orchestrator"]


class Orchestrator(JournalMixin, SyncMixin, ReplanMixin, YieldMixin, ControllerMixin):
    def __init__(self, mission: Mission, cfg: DaemonConfig) -> None:
        self.mission = mission
        self.cfg = cfg
        self.hub = LinkHub(
            signing_key=cfg.signing_key,
            signing_keys=cfg.signing_keys,
            signing_require=cfg.signing_require,
            signing_provision=cfg.signing_provision,
        )
        self.registry = Registry(
            self.hub,
            {v.sysid: v.name for v in mission.vehicles},
            mission.origin,
            lost_after_s=cfg.lost_after_s,
            streams_hz=cfg.streams_hz,
            autopilots={v.sysid: v.autopilot_override for v in mission.vehicles},
        )
        self.journal = jn.Journal(cfg.state_dir)
        self.pool = PlannerPool(
            cfg.planner,
            memory_limit_bytes=cfg.planner_memory_limit_bytes,
            time_limit_s=cfg.planner_time_limit_s,
            ray=cfg.ray,
            ray_connect_timeout_s=cfg.ray_connect_timeout_s,
        )
        self.api: ApiServer | None = None
        # the plan, the zones, the intents, the operator's holds, the failed replans: the team
        # supervisor's alone (supervisor.team); the parts read and change them through it
        self.team = Team(mission.world.no_fly_zones)
        self.zone_check = ZoneCheck()
        self.clock = MissionClock(cfg.time_scale)
        self.phase = "starting"
        self.history: list[dict[str, Any]] = []
        self.replans: list[dict[str, Any]] = []  # before/after plans of each replan (figures)
        self.trajectories: dict[int, list[tuple[float, float, float, float]]] = {
            v.sysid: [] for v in mission.vehicles
        }
        self.flown_tracks = FlownTracks(self.journal.dir)  # the trajectories, across restarts
        self.vehicles = {
            v.sysid: VehicleControl(
                v,
                self.registry.tracks[v.sysid],
                self.hub,
                self.registry,
                hold_mode_name=cfg.hold_mode,
            )
            for v in mission.vehicles
        }
        self.foreign_breaches = 0  # breaches of fences that are not our zones (reported only)
        self.lead_s = cfg.replan_lead_s
        self.stop_limits_read: dict[int, tuple[float, float]] = {}  # braking accel, top speed
        self.yielding: dict[int, asyncio.Task[None]] = {}
        self._events: asyncio.Queue[DaemonEvent] = asyncio.Queue()
        self._stop = asyncio.Event()
        self._worker_idle = asyncio.Event()  # no event being handled (an operator's resume waits)
        self._worker_idle.set()
        self._tasks: list[asyncio.Task[Any]] = []
        self.resumed = False
        self.started_wall_s = time.monotonic()
        self.tickets: dict[str, dict[str, Any]] = {}  # event id -> state for GET /events/{id}
        self._ticket_changed = asyncio.Event()
        self._next_event = 0
        self.journal_error: str | None = None  # why the journal cannot be written now

    # -- clock and state ----------------------------------------------------------------------
    def boot_s(self) -> dict[int, float]:
        return {s: t.time_boot_ms / 1000.0 for s, t in self.registry.tracks.items()}

    def mission_time_s(self) -> float:
        return self.clock.now(self.boot_s())

    def world(self) -> Any:
        w = self.mission.world
        for z, _ in self.team.zones:
            if all(z.name != e.name for e in w.no_fly_zones):
                w = w.with_no_fly_zone(z)
        return w

    def mission_now(self) -> Mission:
        return self.mission.with_world(self.world())

    def _zones_changed(self) -> None:
        self.zone_check.set(list(self.team.zones))
        # what made the failed replans fail may be gone
        self.team.failed_replans.zones_changed(self.mission_time_s())

    # -- lifecycle ----------------------------------------------------------------------------
    async def start(self) -> None:
        self.journal.lock()  # before anything else: one daemon per state directory
        self.pool.start()
        # the emergency module is used in the loop's process too (affected vehicles); import it
        # now rather than when the first zone pops up
        await asyncio.to_thread(importlib.import_module, "gcs_planner.planning.emergency")
        for url in self.cfg.links:
            await self.hub.add(url)
        if self.cfg.forward:
            forwarder = Forwarder(self.cfg.forward)
            await forwarder.open()
            self.hub.add_forwarder(forwarder)
        self.hub.start()
        self.registry.start()
        self.registry.listen(self._on_vehicle_event)
        for s in self.vehicles:
            self.registry.subscribe(s, functools.partial(self._on_raw, s))
        if self.cfg.api_port is not None:
            token_path = self.cfg.token_file or (self.journal.dir / jn.TOKEN_FILE)
            token = jn.ensure_token(Path(token_path), self.cfg.token)
            w = self.mission.world
            self.api = ApiServer(
                self,
                token,
                self.mission.origin,
                port=self.cfg.api_port,
                bounds_m=(np.asarray(w.bounds_min_m), np.asarray(w.bounds_max_m)),
            )
            await self.api.start()
            jn.write_atomic(self.journal.dir / jn.API_FILE, f'{{"url": "{self.api.url}"}}\n')
        self._tasks += [
            asyncio.create_task(self._event_worker(), name="events"),
            asyncio.create_task(self._scheduler(), name="scheduler"),
        ]
        if self.cfg.arrival_control_s:
            self._tasks.append(asyncio.create_task(self._arrival_control(), name="arrival"))

    def stop(self) -> None:
        if not self._stop.is_set():
            log.info("stopping")
        self._stop.set()

    async def close(self) -> None:
        # cancelled until done: a cancellation can be lost (Python 3.11's asyncio.wait_for drops
        # one that arrives as its inner future completes), and a task that lost one would keep
        # the daemon from stopping for ever; it is sent again every half second
        pending = {t for t in self._tasks if not t.done()}
        while pending:
            for t in pending:
                t.cancel()
            _, pending = await asyncio.wait(pending, timeout=0.5)
        for t in self._tasks:
            if not t.cancelled() and t.exception() is not None:
                log.debug("task %s ended with %r", t.get_name(), t.exception())
        if self.api is not None:
            await self.api.stop()
        await self.registry.close()
        await self.hub.close()
        self.pool.close()
        self.flown_tracks.close()
        self.journal.unlock()
        log.info("stopped; state in %s", self.journal.dir)

    async def run(self) -> dict[str, Any]:
        """Run until stopped (or, with ``exit_when_done``, until every vehicle arrived)."""
        await self.start()
        return await self.serve()

    async def serve(self) -> dict[str, Any]:
        """The part of ``run`` after ``start`` (so a caller can start peers on our ports first)."""
        main = asyncio.create_task(self._main(), name="main")
        stop = asyncio.create_task(self._stop.wait(), name="stop")
        try:
            # a stop ends whatever phase the daemon is in (planning, waiting for vehicles,
            # uploading) at once; the vehicles keep what is on board (see README, "Stopping")
            await asyncio.wait({main, stop}, return_when=asyncio.FIRST_COMPLETED)
            if not main.done():
                main.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await main
        finally:
            for t in (main, stop):
                t.cancel()
            self.save()
            await self.close()
        report = self.report()
        report["not_finished"] = self.not_finished()
        return report

    def not_finished(self) -> list[dict[str, Any]]:
        """Every vehicle that has not arrived, and why (a failed replan's reason when it holds
        for one, else what it was doing)."""
        stranded = self.team.failed_replans.stranded()
        waiting = {
            s: f.reason for f in self.team.failed_replans.failures.values() for s in f.sysids
        }
        out = []
        for s, vc in self.vehicles.items():
            if vc.arrived:
                continue
            p = vc.track.position_m
            out.append(
                {
                    "name": vc.vehicle.name,
                    "sysid": s,
                    "stranded": s in stranded,
                    "reason": stranded.get(s) or waiting.get(s) or vc.state,
                    "held": vc.held,
                    "position_m": None if p is None else np.round(p, 1).tolist(),
                }
            )
        return out

    @property
    def gcs_port(self) -> int | None:
        """The local port of the first UDP link (the one simulators should send to)."""
        for link in self.hub.links:
            if link.local_port is not None:
                return link.local_port
        return None

    async def _main(self) -> None:
        restored = self.restore()
        if restored:
            # what was flown before the restart stays in the report
            for s, before in self.flown_tracks.load(set(self.vehicles)).items():
                self.trajectories[s][:0] = before
        else:
            self.flown_tracks.reset()
        if restored and self.clock.launched:
            for vc in self.vehicles.values():
                # its first telemetry says landed (arrived or away) or flying
                vc.mission_state.handle(vm.Resumed(time.monotonic()))
        if not restored:
            self.phase = "planning"
            t0 = time.monotonic()
            plan = self.cfg.plan or await self.pool.plan(
                self.mission_now(), self.mission.planner.seed
            )
            bad = [v for v in plan.vehicles if not v.feasible]
            if bad:
                raise InfeasibleMissionError(
                    bad[0].infeasible_reason or "no feasible path", vehicle=bad[0].name
                )
            self.team.start(plan)
            log.info(
                "planned in %.1f s: arrival %.1f s", time.monotonic() - t0, plan.arrival_time_s
            )
            self.save()
        self.phase = "connecting"
        want = set(self.vehicles)
        deadline_s = time.monotonic() + self.cfg.wait_vehicles_s
        found = await self.registry.wait_connected(want, self.cfg.wait_vehicles_s)
        if found != want and not self.clock.launched:
            missing = ", ".join(self.vehicles[s].vehicle.name for s in sorted(want - found))
            raise LinkError(f"no heartbeat from {missing} within {self.cfg.wait_vehicles_s:g} s")
        if restored and self.clock.launched:
            self._adopt_holds()
        if not restored:
            # built once the vehicles are heard: the autopilot decides the home placeholder
            assert self.team.plan is not None
            for vc in self.vehicles.values():
                vp = self.team.plan.vehicle(vc.sysid)
                vc.wanted = self._build(
                    vc,
                    np.asarray(vp.waypoints_m, dtype=float),
                    vp.cruise_speed_mps,
                    1,
                    takeoff=bool(vp.waypoints_m[0, 2] < ON_GROUND_BELOW_M),
                    in_flight=False,
                    # the start delay the team's arrival time was planned with
                    start_hold_s=vp.start_hold_s,
                )
        self.phase = "uploading"
        for vc in self.vehicles.values():  # from now on a vehicle back or rebooted is resynced
            vc.mission_state.handle(vm.Syncing(time.monotonic()))
        await asyncio.gather(
            *(self._sync(vc) for vc in self.vehicles.values() if vc.track.connected)
        )
        await self._upload_fences()
        await self._keep_operator_holds()
        connected = [vc for vc in self.vehicles.values() if vc.track.connected]
        rates_set: set[int] = set()
        if self.cfg.set_vertical_rates and not self.clock.launched:
            # the plan is timed with the mission's climb and descent rates: make them the
            # autopilot's (ArduCopter flies missions at its own WPNAV_SPEED_UP/DN otherwise)
            done = await asyncio.gather(
                *(
                    vc.set_vertical_limits(vc.vehicle.climb_rate_mps, vc.vehicle.descent_rate_mps)
                    for vc in connected
                )
            )
            rates_set = {vc.sysid for vc, ok in zip(connected, done, strict=True) if ok}
        self._tasks += [  # in the background: an autopilot without them must not delay anything
            asyncio.create_task(vc.read_vertical_limits(), name=f"limits {vc.sysid}")
            for vc in connected
            if vc.sysid not in rates_set
        ] + [
            asyncio.create_task(self._read_stop_limits(vc), name=f"stop limits {vc.sysid}")
            for vc in self.vehicles.values()
            if vc.track.connected
        ]
        if self.cfg.launch and not self.clock.launched and not self._launch_would_repeat():
            not_ready = [vc.vehicle.name for vc in self.vehicles.values() if vc.mission is None]
            if not_ready:
                raise GcsPlannerError(
                    f"not launching: no verified mission on {', '.join(not_ready)}"
                )
            self.phase = "waiting for readiness"
            await self._wait_ready(deadline_s)
            self.phase = "launching"
            self.team.launching()
            if not self.save():
                raise GcsPlannerError(
                    f"not launching: the journal cannot record the launch ({self.journal_error})"
                )
            # each vehicle's boot clock when its own launch was confirmed: the mission starts
            # with the first to go (MissionClock.now is the longest time since a launch); from
            # the last one's, at 30 % loss the first ones flew 30-60 s ahead of the clock, were
            # slowed to it, and those at their lowest speed arrived 40-57 s early
            started: dict[int, float] = {}

            async def launch(vc: VehicleControl) -> None:
                await vc.launch(deadline_s)
                started[vc.sysid] = self.boot_s().get(vc.sysid, 0.0)

            res = await asyncio.gather(
                *(launch(vc) for vc in self.vehicles.values()), return_exceptions=True
            )
            failed = [(vc, r) for vc, r in zip(self.vehicles.values(), res, strict=True) if r]
            if failed:
                # never leave a partial team flying without saying so: the launched ones hold
                for vc in self.vehicles.values():
                    if vc.track.armed:
                        with contextlib.suppress(GcsPlannerError):
                            await vc.hold()
                raise GcsPlannerError(
                    "launch failed: " + "; ".join(f"{vc.vehicle.name}: {r}" for vc, r in failed)
                )
            self.clock.launch({**self.boot_s(), **started})
            self._event_record(Record.LAUNCH, affected=sorted(self.vehicles))
            self.save()
        self.phase = "flying" if self.clock.launched else "ready"
        self.requeue_pending()
        if restored and self.clock.launched and not self.team.pending:
            # held by the run before for nothing left to redo (its journal closed the replan,
            # or never learnt the hold): back to the mission through each one's gate
            self._tasks.append(
                asyncio.create_task(self._resume_when_idle(), name="resume after restart")
            )
        while not self._stop.is_set():
            if self.cfg.exit_when_done and self.clock.launched and self._all_done():
                self.phase = "done"
                stranded = self.team.failed_replans.stranded()
                if stranded:
                    for s, why in sorted(stranded.items()):
                        log.error(
                            "done, but vehicle %s could not finish (left holding): %s",
                            self.vehicles[s].vehicle.name,
                            why,
                        )
                else:
                    log.info("every vehicle arrived")
                break
            with contextlib.suppress(asyncio.TimeoutError):
                await asyncio.wait_for(self._stop.wait(), 0.2)

    async def _resume_when_idle(self) -> None:
        """``_resume_after_restart`` once no event is being handled or waiting (a zone or a
        breach the restart heard first may cross the path or hold the vehicle for a new one)."""
        if await self._events_done(self.cfg.planner_time_limit_s + 60.0):
            await self._resume_after_restart()

    def _adopt_holds(self) -> None:
        """After a restart: a vehicle found in its hold mode was held by the run before (its
        journal may not have learnt it: killed between the hold and the next save). It stays
        held, and only its resume gate sends it on (``_resume_after_restart``, or the redone
        replan's gated apply); it is never taken for one flying its mission."""
        for vc in self.vehicles.values():
            t = vc.track
            if vc.held or vc.arrived or not (t.connected and t.armed):
                continue
            if vc.autopilot.is_role(t.custom_mode, FlightRole.HOLD):
                vc.held = True
                log.warning(
                    "vehicle %s is holding (%s) as the previous run left it: it resumes only "
                    "through its gate",
                    vc.vehicle.name,
                    t.mode_name,
                )

    def _begin_zone(self, zone: NoFlyZone) -> None:
        """The zone is in force (fence, checks, journal) before its replan starts."""
        self.team.add_zone(zone, self.mission_time_s())  # not again when completing one
        self._zones_changed()
        self.save()

    def _launch_would_repeat(self) -> bool:
        """True (and the team adopted or left alone, loudly) when launching now could launch a
        team again: the journal says a launch was sent, or a vehicle is already armed or in the
        air although the journal has no launch (a journal gap). Never launch twice."""
        armed = [
            vc for vc in self.vehicles.values() if vc.track.armed or vc.track.landed_state >= 2
        ]
        if not self.team.launch_sent and not armed:
            return False
        if armed:
            log.error(
                "not launching: %s already armed or airborne (a launch the journal missed); "
                "following the team as launched now",
                ", ".join(vc.vehicle.name for vc in armed),
            )
            self.clock.launch(self.boot_s())
            self._event_record(Record.LAUNCH_ADOPTED, affected=[vc.sysid for vc in armed])
        else:
            log.error(
                "not launching: a launch was sent before the restart and the team is on the "
                "ground (landed, or the launch failed); check the vehicles, then run with --fresh"
            )
            self._event_record(Record.LAUNCH_REFUSED, affected=sorted(self.vehicles))
        self.save()
        return True

    async def _wait_ready(self, deadline_s: float) -> None:
        """Until every vehicle is ready to arm (or ``deadline_s``), saying what each waits for."""
        said: dict[int, str] = {}
        while True:
            waiting = {
                vc.sysid: vc.track.readiness.reasons()
                for vc in self.vehicles.values()
                if not vc.track.readiness.ready()
            }
            if not waiting:
                log.info("every vehicle is ready to arm")
                return
            for s, reasons in waiting.items():
                text = ", ".join(reasons)
                if said.get(s) != text:
                    said[s] = text
                    log.info("vehicle %s not ready to arm: %s", self.vehicles[s].vehicle.name, text)
            if time.monotonic() >= deadline_s:
                # arming itself is the final judge: try anyway, its refusals are reported
                log.warning(
                    "vehicles %s still not ready after --wait; trying to arm regardless",
                    sorted(waiting),
                )
                return
            await asyncio.sleep(0.2)

    def _all_done(self) -> bool:
        """Every vehicle arrived, or holds after a replan that kept failing (stranded: the
        report says which and why), and no event is waiting or being handled."""
        stranded = self.team.failed_replans.stranded()
        return (
            all(vc.arrived or s in stranded for s, vc in self.vehicles.items())
            and self._events.empty()
            and not self._busy
        )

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
            self.flown_tracks.append(sysid, traj[-1])
        hit = self.zone_check.inside(p, t)
        if hit and not vc.arrived:
            if not vc.entered_no_fly_zone:
                log.error("vehicle %s entered no-fly zone %s at %.1f s", vc.vehicle.name, hit, t)
            vc.entered_no_fly_zone = True
            vc.zones_entered.update(hit)
        self._check_arrival(vc)

    def _check_arrival(self, vc: VehicleControl) -> None:
        if vc.arrived or not self.clock.launched or vc.track.position_m is None:
            return
        fm = vc.mission
        t = vc.track
        reached = False
        if fm is not None and not vc.lock.locked():
            if t.current_seq >= 0:
                vc.next_wp = fm.next_waypoint_index(t.current_seq)  # survives a reboot
                vc.next_wp_of = fm
            goal = fm.goal_seq
            reached = goal in t.reached or t.current_seq > goal
        p, g = t.position_m, vc.vehicle.goal_m
        assert p is not None  # checked on entry
        on_ground = t.landed_state == 1 if t.landed_state else float(p[2]) < ON_GROUND_BELOW_M
        seen = Observation(
            armed=t.armed,
            on_ground=on_ground,
            near_goal=float(np.hypot(p[0] - g[0], p[1] - g[1])) < self.cfg.landed_near_goal_m,
            reached_goal=reached,
        )
        self._feed(vc, vm.Observed(time.monotonic(), seen))

    # -- the vehicles' pure supervisors (supervisor.vehicle_mission) ---------------------------
    def _feed(self, vc: VehicleControl, ev: vm.Event) -> list[vm.Command]:
        """One typed event into the vehicle's supervisor; its commands are carried out here
        (the asynchronous ones queued or started as tasks) and returned."""
        cmds = vc.mission_state.handle(ev)
        self._execute(vc, cmds)
        return cmds

    def _execute(self, vc: VehicleControl, cmds: list[vm.Command]) -> None:
        for c in cmds:
            if isinstance(c, vm.Resync):
                if self.phase in ("starting", "planning", "connecting"):
                    continue  # the team's own uploads come next
                source = (
                    EventSource.REBOOT
                    if c.reason is vm.ResyncReason.REBOOT
                    else EventSource.VEHICLE
                )
                self._queue(DaemonEvent(EventKind.RESYNC, sysid=vc.sysid, source=source))
            elif isinstance(c, vm.ReplanBreach):
                self._start_breach_replan(vc)
            elif isinstance(c, vm.NeedsOperator):
                self._landed_away(vc)
            elif isinstance(c, vm.Arrived):
                vc.arrival_time_s = round(self.mission_time_s(), 2)
                vc.state = "arrived"
                log.info("vehicle %s arrived at %.1f s", vc.vehicle.name, vc.arrival_time_s)
                self._event_record(Record.ARRIVAL, affected=[vc.sysid], landed=not vc.track.armed)
                self.team.failed_replans.forget_vehicle(vc.sysid)
                self.save()
            elif isinstance(c, vm.RetryUpload):
                fm = vc.wanted
                if fm is not None and fm.serial == c.serial and vc.mission is not fm:
                    self._tasks.append(asyncio.create_task(self._retry_upload(vc, fm)))
            elif isinstance(c, vm.Hold):
                vc.hold_task = asyncio.create_task(self._hold_ordered(vc))
                self._tasks.append(vc.hold_task)
            # ForeignBreach is reported by _on_breach, which knows the fence's words

    async def _retry_upload(self, vc: VehicleControl, fm: FlownMission) -> bool:
        """The supervisor's RetryUpload. In flight, never ``fm`` as it was built at the first
        failure (its first waypoint is where the vehicle stood then): what is left of it from
        where the vehicle is now, through the sync path's ``_remaining_mission`` (the connecting
        leg from here checked). ``fm`` never was on board, so the vehicle is still on its way to
        ``fm``'s first target."""
        if fm.in_flight and self.clock.launched and not vc.arrived:
            vc.next_wp, vc.next_wp_of = fm.wp_offset, fm
            return await self._apply_remaining(vc, fm)
        return await self._apply(vc, fm)

    async def _hold_ordered(self, vc: VehicleControl) -> None:
        """The supervisor's Hold: confirmed by the heartbeat, or an error logged and journalled
        (it may still be flying its mission); the supervisor hears which."""
        try:
            await vc.hold()
        except GcsPlannerError as exc:
            log.error("vehicle %s: HOLD FAILED, it may still be flying: %s", vc.vehicle.name, exc)
            self._event_record(Record.HOLD_FAILED, affected=[vc.sysid], error=str(exc))
            vc.mission_state.handle(vm.HoldResult(time.monotonic(), confirmed=False))
            return
        log.warning("vehicle %s told to hold (confirmed)", vc.vehicle.name)
        vc.mission_state.handle(vm.HoldResult(time.monotonic(), confirmed=True))

    def _supervise(self) -> None:
        """Timers of the vehicles' supervisors (upload retries)."""
        now = time.monotonic()
        for vc in self.vehicles.values():
            due = vc.mission_state.deadline()
            if due is not None and now >= due:
                self._execute(vc, vc.mission_state.on_timer(now))

    def _landed_away(self, vc: VehicleControl) -> None:
        vc.state = "on the ground: needs confirmation"
        log.error(
            "vehicle %s is on the ground away from its goal; it is not launched again until an "
            "operator confirms (POST /vehicles/%d/relaunch)",
            vc.vehicle.name,
            vc.sysid,
        )
        self._event_record(Record.NEEDS_CONFIRMATION, affected=[vc.sysid])

    _busy = False  # an event is being handled

    def _on_vehicle_event(self, kind: str, t: VehicleTrack, info: dict[str, Any]) -> None:
        vc = self.vehicles[t.sysid]
        if kind == "text":
            level = logging.WARNING if info["severity"] <= 4 else logging.INFO
            log.log(level, "vehicle %s says: %s", vc.vehicle.name, info["text"])
            return
        if kind in ("current", "reached", "armed"):
            self._check_arrival(vc)
        now = time.monotonic()
        if kind == "mission_lost":
            vc.mission = None
            self._feed(vc, vm.MissionLost(now))
        elif kind == "back":
            self._feed(vc, vm.LinkBack(now))
        elif kind == "lost":
            self._feed(vc, vm.LinkLost(now))
        elif kind == "discovered":
            self._feed(vc, vm.Discovered(now))
        elif kind == "rebooted":
            self.clock.rebase(t.sysid, t.time_boot_ms / 1000.0, self.mission_time_s())
            vc.mission = None  # whatever it holds now, it is not what we verified
            vc.fence_rev = -1
            vc.fence_enabled = False
            p = t.position_m
            self._event_record(Record.REBOOT, affected=[t.sysid])
            on_ground = not t.armed or p is None or p[2] < ON_GROUND_BELOW_M
            self._feed(vc, vm.Rebooted(now, on_ground=on_ground))
        elif kind == "fence_breach":
            self._on_breach(vc, int(info.get("breach_type", 0)))
        elif (
            kind == "mode"
            and info["new"] in vc.autopilot.autonomous_stop_modes()
            and info["new"] != vc.commanded_mode
            and self.clock.launched
            and not vc.arrived
        ):
            # the autopilot changed mode by itself (failsafe, fence, pilot): say so; only a
            # FENCE_STATUS breach of our own zone is replanned around
            log.warning(
                "vehicle %s switched to %s by itself",
                vc.vehicle.name,
                t.personality.mode_name(info["new"]),
            )
            self._event_record(
                Record.MODE_TAKEN, affected=[t.sysid], mode=t.mode_name, text=t.last_text
            )

    def _on_breach(self, vc: VehicleControl, breach_type: int) -> None:
        t = vc.track
        if not self.clock.launched or vc.arrived or self.phase != "flying":
            return
        recent = t.last_text if self.registry.clock() - t.last_text_s < 3.0 else None
        dist = None if t.position_m is None else self.zone_check.distance_m(t.position_m)
        near = self.mission.planner.no_fly_margin_m + 15.0
        kind = breach.classify(breach_type, recent, dist, near)
        for c in self._feed(vc, vm.BreachReported(time.monotonic(), kind)):
            if isinstance(c, vm.ForeignBreach):
                self.foreign_breaches += 1
                log.error(
                    "vehicle %s breached a fence that is not one of our zones (%s; %s): "
                    "not replanning",
                    vc.vehicle.name,
                    kind.value,
                    recent or f"breach_type {breach_type}",
                )
                self._event_record(
                    Record.FOREIGN_FENCE_BREACH, affected=[vc.sysid], fence=kind.value, text=recent
                )

    def _start_breach_replan(self, vc: VehicleControl) -> str:
        """Journal (with the zone it breached, as the reason) and queue the replan of a vehicle
        that breached one of our zones (its supervisor says so once per breach); its event id."""
        log.warning("vehicle %s: breach of zone fence", vc.vehicle.name)
        zone = self._nearest_zone(vc)
        ev = DaemonEvent(
            EventKind.FENCE_BREACH, zone=zone, sysid=vc.sysid, source=EventSource.VEHICLE
        )
        reason = f"{vc.vehicle.name} breached {zone.name if zone else 'a zone fence'}"
        self._intend(ev, zone=zone, sysid=vc.sysid, reason=reason)
        self._queue(ev)
        assert ev.id is not None
        return ev.id

    def _intend(
        self,
        ev: DaemonEvent,
        *,
        zone: NoFlyZone | None = None,
        sysid: int | None = None,
        reason: str | None = None,
    ) -> None:
        """Journal a replan the daemon starts by itself (a breach, a rejoin) before acting on it
        (an intent of the team supervisor's): a restart redoes it. Never refused: a breach is
        handled whether or not the disk can record it."""
        ev.id = self._ticket(ev.kind)
        self.team.open(Intent(ev.id, IntentKind(ev.kind), zone, sysid, reason))
        self.save()

    async def _keep_operator_holds(self, vcs: list[VehicleControl] | None = None) -> None:
        """A vehicle the operator holds that flies its mission anyway (it was out of reach when
        the hold went out, or it came back from a reboot or a restart) is told to hold again."""
        for vc in vcs if vcs is not None else list(self.vehicles.values()):
            if vc.sysid not in self.team.operator_held or vc.arrived or not vc.track.connected:
                continue
            if vc.track.armed and vc.flying_mission:
                log.warning("vehicle %s: the operator holds it; holding it again", vc.vehicle.name)
                with contextlib.suppress(GcsPlannerError):
                    await vc.hold(confirm=False)
            vc.held = True

    def _queue(self, ev: DaemonEvent) -> None:
        if ev.at_s is None:
            ev.at_s = self.mission_time_s()
        self._events.put_nowait(ev)

    def _event_record(
        self, kind: Record | EventKind, at_s: float | None = None, **fields: Any
    ) -> dict[str, Any]:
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
            self._supervise()
            self._queue_due_retries()
            self._check_yields()
            if not self.clock.launched or self.phase != "flying":
                continue
            now = self.mission_time_s()
            events = self.mission.events
            for i in self.team.fire_due([e.at_s for e in events], now):
                e = events[i]
                log.info("scheduled event %d (%s) at %.1f s", i, e.kind, now)
                self._queue(
                    DaemonEvent(
                        EventKind(e.kind), zone=e.zone, source=EventSource.SCHEDULE, at_s=now
                    )
                )

    async def _event_worker(self) -> None:
        while True:
            ev = await self._events.get()
            self._busy = True
            self._worker_idle.clear()
            ticket = self.tickets.get(ev.id or "")
            if ticket is not None:
                ticket["state"] = "running"
            try:
                result = await self._handle(ev)
            except Exception as exc:  # one bad event must not stop the daemon
                log.exception("event %s failed", ev.kind)
                result = {"error": str(exc)}
            finally:
                self._busy = False
                self._worker_idle.set()
            self._finish_event(ev, result)

    def _finish_event(self, ev: DaemonEvent, result: dict[str, Any]) -> None:
        """An event is done (or failed and reported, its vehicles held): no longer an intent."""
        if self.team.close(ev.id) is not None:
            self.save()
        ticket = self.tickets.get(ev.id or "")
        if ticket is not None:
            ticket["state"] = "failed" if result.get("error") else "done"
            ticket["result"] = result
            self._ticket_changed.set()
        if ev.done is not None and not ev.done.done():
            ev.done.set_result(result)

    async def _handle(self, ev: DaemonEvent) -> dict[str, Any]:
        if ev.kind is EventKind.RESYNC:
            vc = self.vehicles[ev.sysid]  # type: ignore[index]
            if vc.arrived:
                return {"resynced": ev.sysid, "ok": True, "arrived": True}
            ok = await self._sync(vc)  # never launches: see "relaunch"
            if vc.fence_rev != self.team.fence_rev:
                await self._upload_fences(new_revision=False)  # only to whoever lacks it
            await self._keep_operator_holds([vc])
            return {"resynced": ev.sysid, "ok": ok}
        if ev.kind is EventKind.RELAUNCH:
            vc = self.vehicles[ev.sysid]  # type: ignore[index]
            if vc.lifecycle.phase is not Phase.CONFIRMED:
                return {"error": f"vehicle {vc.vehicle.name} is {vc.lifecycle.phase.value}"}
            if vc.wanted is None:
                return {"error": "no mission for it"}
            # what is left of its path, from where it stands (never the start: it flew that)
            ok = await self._apply(vc, self._remaining_mission(vc, vc.wanted))
            if vc.fence_rev != self.team.fence_rev:
                await self._upload_fences(new_revision=False)
            if not ok or vc.mission is None:
                return {"error": "its remaining mission could not be uploaded"}
            try:
                await vc.launch(time.monotonic() + self.cfg.wait_vehicles_s)
            except (GcsPlannerError, LaunchRefused) as exc:
                return {"error": str(exc)}
            if vc.mission.speed_mps:
                await vc.set_speed(vc.mission.speed_mps)
            self._event_record(Record.RELAUNCH, affected=[vc.sysid])
            return {"relaunched": vc.sysid}
        if ev.kind is EventKind.ADD_ZONE:
            assert ev.zone is not None
            self._begin_zone(ev.zone)
            return await self._replan(ev, ev.zone)
        if ev.kind is EventKind.REMOVE_ZONE:
            assert ev.zone is not None
            self.team.remove_zone(ev.zone.name, self.mission_time_s())
            self._zones_changed()
            await self._upload_fences()
            self.save()
            return {"removed": ev.zone.name}
        if ev.kind is EventKind.FENCE_BREACH:
            vc = self.vehicles[ev.sysid]  # type: ignore[index]
            try:
                named = ev.zone.name if ev.zone is not None else None
                zone = self.team.zone(named) or self._nearest_zone(vc)
                if zone is None:
                    return {"ignored": "no zone"}
                if not vc.flying_mission:
                    vc.held = True  # the fence stopped it: resume once the new mission is on board
                return await self._replan(ev, zone, force=[vc.sysid])
            finally:
                vc.mission_state.handle(vm.BreachHandled(time.monotonic()))
        if ev.kind is EventKind.REJOIN:  # its way back was refused: a new path from where it holds
            vc = self.vehicles[ev.sysid]  # type: ignore[index]
            if vc.arrived or not vc.held or not vc.track.armed:
                return {"ignored": f"vehicle {vc.vehicle.name} is not holding in flight"}
            if not self.team.may_resume(vc.sysid):
                return {"ignored": "held by the operator: the operator's resume decides"}
            zone = self._nearest_zone(vc)
            if zone is None:
                return {"ignored": "no zones to replan around"}
            return await self._replan(ev, zone, force=[vc.sysid])
        if ev.kind is EventKind.RETRY_REPLAN:
            return await self._retry_replan(ev)
        if ev.kind is EventKind.REPLAN:
            last = self.team.latest_zone()
            if last is None:
                return {"ignored": "no zones to replan around"}
            return await self._replan(ev, last, force=sorted(self.vehicles))
        return {"ignored": ev.kind}
