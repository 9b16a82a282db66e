"""What the orchestrator writes to (and resumes from) its journal: plan, zones, per-vehicle
missions and counters, the mission clock, the event history."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from gcs_planner.daemon import journal as jn
from gcs_planner.daemon.progress import MissionClock
from gcs_planner.daemon.vehicle import FlownMission, VehicleControl
from gcs_planner.mavlink.items import MissionItem

if TYPE_CHECKING:
    from gcs_planner.daemon.orchestrator import Orchestrator

import logging

log = logging.getLogger("gcs_planner.daemon.orchestrator")


def _items_json(items: list[MissionItem]) -> list[dict[str, Any]]:
    return [
        {k: (None if isinstance(v, float) and v != v else v) for k, v in it.__dict__.items()}
        for it in items
    ]


def _items_from_json(rows: list[dict[str, Any]]) -> list[MissionItem]:
    return [
        MissionItem(**{k: (float("nan") if v is None else v) for k, v in r.items()}) for r in rows
    ]


class JournalMixin:
    def save(self: Orchestrator) -> None:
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

    def restore(self: Orchestrator) -> bool:
        st = None if self.cfg.fresh else self.journal.load()
        if (
            not st
            or st.get("mission", {}).get("name") != self.mission.name
            or st["mission"].get("sysids") != sorted(self.vehicles)
        ):
            return False
        if st.get("vehicles") and all(d.get("arrived") for d in st["vehicles"].values()):
            log.info("the journalled mission in %s was finished: planning anew", self.journal.dir)
            self.journal.clear()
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
