"""The live page over a ``report.json`` instead of a flight: planning without flying.

:class:`ReportController` answers the control API's reads from a report (of ``gcs-planner plan``
or ``gcs-planner demo``) and the mission it names, refuses every change with a clear error, and
feeds the live page a static snapshot: the city, the zones, each vehicle's planned path and
speed, the common arrival; for a demo report also its events and the final plan as the "after"
of a replan.
"""

from __future__ import annotations

from typing import Any

from gcs_planner.daemon.api import HttpError
from gcs_planner.daemon.journal import zone_to_json
from gcs_planner.daemon.live_feed import DEFAULT_RATE_HZ, scene_of
from gcs_planner.errors import ApiError
from gcs_planner.mission.model import Mission
from gcs_planner.world.model import NoFlyZone


def _paths(doc: dict[str, Any]) -> dict[int, list[list[float]]]:
    return {int(v["sysid"]): v.get("waypoints_enu_m") or [] for v in doc.get("vehicles", [])}


class ReportController:
    """A read-only controller: what a report says, nothing to change."""

    def __init__(self, mission: Mission, report: dict[str, Any]) -> None:
        if not report.get("vehicles"):
            raise ApiError("the report has no vehicles")
        known = {v.sysid for v in mission.vehicles}
        missing = [v["sysid"] for v in report["vehicles"] if int(v["sysid"]) not in known]
        if missing:
            raise ApiError(f"the report's vehicles {missing} are not in mission '{mission.name}'")
        self.mission = mission
        self.report = report

    # -- the control API's reads and (refused) writes -----------------------------------------
    def status(self) -> dict[str, Any]:
        return {
            "mission": self.mission.name,
            "phase": "report",
            "plan_revision": 1,
            "mission_time_s": 0.0,
            "launched": False,
            "planned_arrival_s": self.report.get("arrival_time_s"),
            "zones": [z.name for z in self.mission.world.no_fly_zones],
            "vehicles": [
                {"sysid": v["sysid"], "name": v["name"], "connected": False, "state": "planned"}
                for v in self.report["vehicles"]
            ],
            "events": self.report.get("events", []),
        }

    def plan_json(self) -> dict[str, Any]:
        return {"revision": 1, "report": self.report}

    def zones_json(self) -> list[dict[str, Any]]:
        return [zone_to_json(z) for z in self.mission.world.no_fly_zones]

    def _refuse(self) -> ApiError:
        return HttpError(409, "this is a report viewer: there is no daemon here to change")

    def next_zone_name(self) -> str:
        return "zone-1"

    def submit_zone(self, zone: NoFlyZone) -> str:
        raise self._refuse()

    def submit_remove_zone(self, name: str) -> str | None:
        raise self._refuse()

    def submit_replan(self) -> str:
        raise self._refuse()

    def event_json(self, event_id: str) -> dict[str, Any] | None:
        return None  # nothing was ever submitted here

    def submit_hold(self, sysid: int | None) -> str:
        raise self._refuse()

    def submit_resume(self, sysid: int | None) -> str:
        raise self._refuse()

    def live_feed(self) -> ReportFeed:
        return ReportFeed(self)


class ReportFeed:
    rate_hz = DEFAULT_RATE_HZ

    def __init__(self, ctl: ReportController) -> None:
        self.ctl = ctl

    def scene(self) -> dict[str, Any]:
        return scene_of(self.ctl.mission, "report", self.rate_hz)

    def snapshot(self) -> dict[str, Any]:
        doc = self.ctl.report
        # the launched plan's common arrival (a demo's final plan counts from its last replan)
        arrival = doc.get("arrival_time_s")
        final = doc.get("final_plan")
        replans = []
        initial = _paths(doc)
        shown = dict(initial)
        if final:
            replanned = {int(v["sysid"]) for v in doc["vehicles"] if v.get("replans", 1)}
            after = _paths(final)
            changed = {s: p for s, p in after.items() if s in replanned and p != initial.get(s)}
            shown.update(changed)
            before = initial
            if changed:
                replans.append(
                    {
                        "type": "replan",
                        "at_s": None,
                        "zone": "",
                        "before": {str(s): before[s] for s in changed if s in before},
                        "after": {str(s): p for s, p in changed.items()},
                        "positions_m": {},
                    }
                )
        vehicles = [
            {
                "sysid": int(v["sysid"]),
                "waypoints_m": shown[int(v["sysid"])],
                "cruise_speed_mps": v.get("final_cruise_speed_mps") or v.get("cruise_speed_mps"),
            }
            for v in doc["vehicles"]
        ]
        tick = {
            "type": "tick",
            "t_s": 0.0,
            "phase": "report",
            "launched": False,
            "arrival_s": arrival,
            "vehicles": [
                {
                    "sysid": int(v["sysid"]),
                    "name": v["name"],
                    "p": None,
                    "vel": [0.0, 0.0, 0.0],
                    "hdg": None,
                    "mode": "planned",
                    "armed": False,
                    "conn": False,
                    "hb_age_s": None,
                    "rx_hz": None,
                    "batt_pct": None,
                    "batt_v": None,
                    "seq": -1,
                    "total": len(v.get("waypoints_enu_m") or []),
                    "next_wp": 0,
                    "cruise_mps": v.get("cruise_speed_mps"),
                    "eta_s": v.get("arrival_time_s") or arrival,
                    "state": f"{v.get('length_m', 0):.0f} m path"
                    + ("" if v.get("feasible", True) else " INFEASIBLE"),
                    "held": False,
                    "arrived": bool(v.get("arrived")),
                    "in_zone": bool(v.get("entered_no_fly_zone")),
                    "clearance_m": v.get("min_clearance_m"),
                    "uploads": v.get("uploads", 0),
                    "replans": v.get("replans", 0),
                }
                for v in doc["vehicles"]
            ],
        }
        return {
            "type": "snapshot",
            "plan": {
                "type": "plan",
                "revision": 2 if replans else 1,
                "arrival_s": arrival,
                "vehicles": vehicles,
            },
            "zones": {"type": "zones", "zones": self.ctl.zones_json()},
            "events": [e for e in doc.get("events", []) if isinstance(e, dict) and "at_s" in e],
            "tracks": {},
            "replans": replans,
            "tick": tick,
        }

    def changes(self, cursor: dict[str, Any]) -> list[dict[str, Any]]:
        return []  # a report does not change
