"""What the orchestrator writes to (and resumes from) its journal: the team supervisor's state
(``supervisor.team``: plan, zones, intents, holds, failed replans, through its own
``to_json``/``from_json``), per-vehicle missions and counters, the mission clock and the event
history. This module owns the file and the vehicles' part; restoring the team is a pure function
of the file (``Team.from_json``), whose drops are logged here, one line each.

Intents are written before acting: an accepted zone (or removal), a replan the daemon starts
after a breach of one of its zones (with the vehicle and the zone), a rejoin and the operator's
replan stay in ``pending`` until the replan is finished or has failed and been reported;
``launch_sent`` is written before the first launch command; the operator's holds
(``operator_held``) as they are set. A restart queues the pending operations again (the vehicles
they held stay held until the redone replan has their new missions on board), keeps the
operator's holds, and never launches a team whose launch was sent. A replan that failed (its
vehicles holding) is journalled in ``failed_replans`` with its vehicles, zone, reason and
attempts (``supervisor.replan_retry``): a restart retries it at once and keeps its vehicles held.
When the journal cannot be written (disk full, directory gone) the daemon keeps supervising from
memory, logs the failure loudly (and when it recovers), shows it in ``/status``, and the API
refuses new operations it could not journal (not a hold or resume: they go ahead and say they
were not journalled).
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from gcs_planner.daemon.events import EventKind
from gcs_planner.daemon.progress import MissionClock
from gcs_planner.daemon.state import DaemonState
from gcs_planner.daemon.vehicle import FlownMission, VehicleControl
from gcs_planner.mavlink.items import MissionItem
from gcs_planner.supervisor.team import IntentKind, Team

log = logging.getLogger("gcs_planner.daemon.orchestrator")


def _items_json(items: list[MissionItem]) -> list[dict[str, Any]]:
    return [
        {k: (None if isinstance(v, float) and v != v else v) for k, v in it.__dict__.items()}
        for it in items
    ]


def _items_from_json(rows: list[dict[str, Any]]) -> list[MissionItem]:
    return [
        MissionItem(**{k: (float("nan") if v is None else v) for k, v in r.items()})  # type: ignore[arg-type]
        for r in rows
    ]


class JournalMixin(DaemonState):
    def save(self) -> bool:
        """Write the snapshot; False (and the error logged, and kept in ``journal_error``) when
        it cannot be written. Never raises for the disk: supervising the flight comes first."""
        if self.team.plan is None:
            return False
        try:
            self.journal.save(self._snapshot())
        except (OSError, ValueError, TypeError) as exc:
            why = f"{type(exc).__name__}: {exc}"
            if self.journal_error is None:
                log.error(
                    "JOURNAL WRITE FAILED in %s (%s): supervising from memory; new operations "
                    "are refused until it can be written again",
                    self.journal.dir,
                    why,
                )
            self.journal_error = why
            return False
        if self.journal_error is not None:
            log.warning("the journal in %s can be written again", self.journal.dir)
            self.journal_error = None
        return True

    def _snapshot(self) -> dict[str, Any]:
        """The team supervisor's part (plan, zones, intents, holds, failed replans: its own
        ``to_json``) and the daemon's (mission identity, clock, history, the vehicles)."""
        return {
            "version": 1,
            "mission": {
                "name": self.mission.name,
                "source": self.mission.source,
                "sysids": sorted(self.vehicles),
            },
            **self.team.to_json(launched=self.clock.launched),
            "clock": self.clock.to_json(),
            "history": self.history,
            "vehicles": {str(s): self._vehicle_json(vc) for s, vc in self.vehicles.items()},
            "next_event": self._next_event,
        }

    def _vehicle_json(self, vc: VehicleControl) -> dict[str, Any]:
        # the mission the plan wants (the intent), not the one still on board: a daemon killed
        # between a replan's save and its uploads must restart wanting the new mission, never
        # re-upload the superseded one (it crosses the new zone, from where the vehicle was)
        fm = vc.wanted or vc.mission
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
            "held": vc.held,
        }

    def restore(self) -> bool:
        st = None if self.cfg.fresh else self.journal.load()
        if (
            not st
            or st.get("mission", {}).get("name") != self.mission.name
            or st["mission"].get("sysids") != sorted(self.vehicles)
        ):
            return False
        finished = bool(st.get("vehicles")) and all(
            d.get("arrived") for d in st["vehicles"].values()
        )
        if finished and not st.get("clock", {}).get("launched"):
            self.journal.clear()
            return False
        if finished:
            # the vehicles are sitting at their goals: never plan anew and launch them again
            # from a journal; flying the mission again is an explicit --fresh
            log.warning(
                "the journalled mission in %s was flown to the end; use --fresh to fly it again",
                self.journal.dir,
            )
        self.team, dropped = Team.from_json(
            st, self.vehicles, schedule=self.team.failed_replans.schedule
        )
        for why in dropped:
            log.error("journal: %s", why)
        self._next_event = int(st.get("next_event", 0))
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
            vc.held = (
                bool(d.get("held"))
                or vc.sysid in self.team.operator_held
                or vc.sysid in self.team.failed_replans.waiting()
            )
        self.resumed = True
        self._zones_changed()
        log.info(
            "resumed from %s: plan revision %d, %d zones, launched=%s, %d pending operation(s), "
            "%d failed replan(s) to retry",
            self.journal.dir,
            self.team.plan_rev,
            len(self.team.zones),
            self.clock.launched,
            len(self.team.pending),
            len(self.team.failed_replans.failures),
        )
        return True

    def requeue_pending(self) -> None:
        """Queue the operations a previous run accepted or started but did not finish (after a
        restart): zones added or removed, replans after a breach or asked by the operator. The
        vehicles they held stay held until the redone replan has their new missions on board."""
        from gcs_planner.daemon.config import DaemonEvent, EventSource

        for p in self.team.pending:
            log.warning(
                "completing %s%s accepted before the restart",
                p.kind,
                f" ({p.reason})" if p.reason else f" of zone {p.zone.name}" if p.zone else "",
            )
            self.tickets[p.id] = {"id": p.id, "kind": p.kind, "state": "queued", "result": None}
            if p.sysid is not None and p.kind is IntentKind.FENCE_BREACH:
                self.vehicles[p.sysid].mission_state.breach_pending = True  # one replan, not two
            self._queue(
                DaemonEvent(
                    EventKind(p.kind),
                    zone=p.zone,
                    sysid=p.sysid,
                    source=EventSource.JOURNAL,
                    id=p.id,
                )
            )
