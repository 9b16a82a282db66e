"""PURE the team's state, owned by one object: the plan, the zones, the journalled intents, the
operator's holds and the rejoin counters.

:class:`Team` alone holds

- the plan the vehicles fly (``plan``, the first one as ``initial_plan``), its revision
  (``plan_rev``: only ever grows, one step per replan) and the mission time its arrival time
  counts from (``plan_t0_s``);
- the no-fly zones in force, each with the mission time it was added (``zones``), the ones
  removed in flight with the times they were in force (``zone_history``: what the flown-safety
  verdict checks the telemetry against), and the revision of the fence that carries them
  (``fence_rev``);
- the intents (:class:`Intent`): operations accepted or started and not yet done (a zone to add
  or remove, a replan after a breach, the operator's replan, a rejoin), written to the journal
  before they are acted on and closed once finished or failed and reported; a restarted daemon
  redoes the ones still open;
- whether the team's launch was sent (``launch_sent``: never launch twice) and which of the
  mission's scheduled events fired;
- the operator's holds (``operator_held``, and ``team_held`` for the whole team): only the
  operator's resume lets those vehicles go;
- the rejoin replans in a row per vehicle (not journalled: a restart counts afresh) and the
  failed replans being retried (``supervisor.replan_retry``).

The asyncio daemon (``daemon.orchestrator`` and its parts) reads these and changes them only
through the small methods here; ``to_json``/``from_json`` are what its journal writes and reads
(``daemon.persistence``; the keys of ``state.json`` it always had), so a restart's restore is a
pure function of the file. No asyncio, no clock, no I/O: mission times are given.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import Any

from gcs_planner.planning.result import Plan
from gcs_planner.supervisor.codec import plan_from_json, plan_to_json, zone_from_json, zone_to_json
from gcs_planner.supervisor.replan_retry import FailedReplans, RetrySchedule
from gcs_planner.world.model import NoFlyZone


class IntentKind(StrEnum):
    """The operations journalled until done (their values are the daemon's event kinds)."""

    ADD_ZONE = "add_no_fly_zone"  # a zone accepted: in force, and its replan to do
    REMOVE_ZONE = "remove_no_fly_zone"
    FENCE_BREACH = "fence_breach"  # a vehicle breached one of our zones: its replan
    REPLAN = "replan"  # the operator's replan of every vehicle
    REJOIN = "rejoin"  # a held vehicle's way back was refused: a new path from where it holds


ZONE_INTENTS = frozenset({IntentKind.ADD_ZONE, IntentKind.REMOVE_ZONE})  # carry their zone
VEHICLE_INTENTS = frozenset({IntentKind.FENCE_BREACH, IntentKind.REJOIN})  # of one vehicle


class ZoneNameTaken(ValueError):
    """A zone of that name is in force or accepted (one-line reason)."""


@dataclass(frozen=True)
class Intent:
    """One operation accepted or started and not yet done, by event id."""

    id: str
    kind: IntentKind
    zone: NoFlyZone | None = None  # the zone added or removed, or the one a breach was of
    sysid: int | None = None  # the vehicle of a breach or rejoin
    reason: str | None = None  # what the log says when a restart completes it

    def __post_init__(self) -> None:
        # KeyError, as for a journalled intent that lacks the field (the reader's one line)
        if self.kind in ZONE_INTENTS and self.zone is None:
            raise KeyError("zone")
        if self.kind in VEHICLE_INTENTS and self.sysid is None:
            raise KeyError("sysid")

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "id": self.id,
            "kind": self.kind.value,
            "zone": None if self.zone is None else zone_to_json(self.zone),
        }
        if self.sysid is not None:
            out["sysid"] = self.sysid
        if self.reason is not None:
            out["reason"] = self.reason
        return out

    @classmethod
    def from_json(cls, d: Mapping[str, Any], sysids: Iterable[int]) -> Intent:
        """One journalled intent, checked against the mission's vehicles (KeyError, TypeError,
        ValueError when it is bad)."""
        kind = str(d["kind"])
        try:
            k = IntentKind(kind)
        except ValueError:
            raise ValueError(f"unknown operation {kind!r}") from None
        zone = None if d.get("zone") is None else zone_from_json(dict(d["zone"]))
        sysid = None
        if k in VEHICLE_INTENTS:
            sysid = int(d["sysid"])
            if sysid not in set(sysids):
                raise ValueError(f"no vehicle {sysid}")
        reason = None if d.get("reason") is None else str(d["reason"])
        return cls(str(d["id"]), k, zone, sysid, reason)


class Team:
    """The team-level state of one mission (see the module docstring)."""

    def __init__(
        self,
        zones: Iterable[NoFlyZone] = (),
        schedule: RetrySchedule | None = None,
    ) -> None:
        self._plan: Plan | None = None
        self._initial_plan: Plan | None = None
        self._plan_rev = 0
        self._plan_t0_s = 0.0
        # the mission's own zones count from before the start (-1)
        self._zones: list[tuple[NoFlyZone, float]] = [(z, -1.0) for z in zones]
        self._removed: list[tuple[NoFlyZone, float, float]] = []  # (zone, since_s, until_s)
        self._fence_rev = 0
        self._pending: dict[str, Intent] = {}  # by id, in the order they were opened
        self._launch_sent = False
        self._fired: set[int] = set()
        self._operator_held: set[int] = set()
        self._team_held = False
        self._rejoins: dict[int, int] = {}
        self.failed_replans = FailedReplans(schedule or RetrySchedule())

    # -- the plan ------------------------------------------------------------------------------
    @property
    def plan(self) -> Plan | None:
        return self._plan

    @property
    def initial_plan(self) -> Plan | None:
        return self._initial_plan

    @property
    def plan_rev(self) -> int:
        return self._plan_rev

    @property
    def plan_t0_s(self) -> float:
        return self._plan_t0_s

    def start(self, plan: Plan) -> int:
        """The first plan (revision 1): the one the team takes off with."""
        if self._plan is not None:
            raise ValueError(f"the team already has a plan (revision {self._plan_rev})")
        self._plan, self._initial_plan, self._plan_rev = plan, plan, 1
        return 1

    def new_revision(self) -> int:
        """The revision of a replan's missions, before they are uploaded (the plan they come
        from is adopted once they are on board: :meth:`adopt`)."""
        if self._plan is None:
            raise ValueError("no plan to revise")
        self._plan_rev += 1
        return self._plan_rev

    def adopt(self, plan: Plan, t0_s: float) -> int:
        """``plan`` is now the team's, its arrival time counted from mission time ``t0_s``;
        the current revision (that of the missions built from it)."""
        if self._plan is None:
            raise ValueError("adopting a replan before the first plan")
        self._plan, self._plan_t0_s = plan, float(t0_s)
        return self._plan_rev

    @property
    def planned_arrival_s(self) -> float | None:
        """Mission time the current plan has the team arrive."""
        return None if self._plan is None else self._plan_t0_s + self._plan.arrival_time_s

    # -- zones ---------------------------------------------------------------------------------
    @property
    def zones(self) -> tuple[tuple[NoFlyZone, float], ...]:
        """The zones in force with the mission time each was added (-1: the mission's own)."""
        return tuple(self._zones)

    def zones_in_force(self) -> list[NoFlyZone]:
        return [z for z, _ in self._zones]

    def zone(self, name: str | None) -> NoFlyZone | None:
        return next((z for z, _ in self._zones if z.name == name), None)

    def latest_zone(self) -> NoFlyZone | None:
        return self._zones[-1][0] if self._zones else None

    @property
    def fence_rev(self) -> int:
        return self._fence_rev

    def new_fence_revision(self) -> int:
        """The revision of a fence about to be uploaded (only ever grows)."""
        self._fence_rev += 1
        return self._fence_rev

    def names_taken(self) -> set[str]:
        """Zone names in force or in an accepted zone not yet added."""
        return {z.name for z, _ in self._zones} | {
            i.zone.name
            for i in self._pending.values()
            if i.kind is IntentKind.ADD_ZONE and i.zone is not None
        }

    def next_zone_name(self) -> str:
        taken = self.names_taken()
        n = len(taken) + 1
        while f"zone-{n}" in taken:
            n += 1
        return f"zone-{n}"

    def check_new_zone(self, zone: NoFlyZone) -> None:
        """ZoneNameTaken when a zone of that name is in force or accepted."""
        if zone.name in self.names_taken():
            raise ZoneNameTaken(
                f"a zone named '{zone.name}' exists; remove it first or pick another name"
            )

    def add_zone(self, zone: NoFlyZone, now_s: float) -> bool:
        """The zone is in force from mission time ``now_s``; False (nothing changed) when one
        of that name already is (a restart completing its replan)."""
        if self.zone(zone.name) is not None:
            return False
        self._zones.append((zone, float(now_s)))
        return True

    def remove_zone(self, name: str, now_s: float) -> NoFlyZone | None:
        """The zone of that name is no longer in force from mission time ``now_s`` (kept in the
        history); None when there was none."""
        gone = [(z, t) for z, t in self._zones if z.name == name]
        self._zones = [(z, t) for z, t in self._zones if z.name != name]
        self._removed += [(z, t, float(now_s)) for z, t in gone]
        return gone[0][0] if gone else None

    def zone_history(self) -> list[tuple[NoFlyZone, float, float]]:
        """Every zone that was in force in this mission, (zone, since_s, until_s) in the order
        they took effect: the removed ones, and those in force (until_s inf). Since -1: the
        mission's own (before the start)."""
        now = [(z, t, float("inf")) for z, t in self._zones]
        return sorted([*self._removed, *now], key=lambda x: x[1])

    # -- intents -------------------------------------------------------------------------------
    @property
    def pending(self) -> tuple[Intent, ...]:
        """The open intents, oldest first."""
        return tuple(self._pending.values())

    def open(self, intent: Intent) -> bool:
        """Record an intent before acting on it; False (the first kept) when it is already open."""
        if intent.id in self._pending:
            return False
        self._pending[intent.id] = intent
        return True

    def close(self, intent_id: str | None) -> Intent | None:
        """The operation is done (or failed and reported): no longer an intent. The intent, or
        None when none of that id was open (closed twice, never journalled)."""
        return None if intent_id is None else self._pending.pop(intent_id, None)

    # -- launch and schedule -------------------------------------------------------------------
    @property
    def launch_sent(self) -> bool:
        return self._launch_sent

    def launching(self) -> None:
        """The launch commands are about to go out (journalled first: never launched twice)."""
        self._launch_sent = True

    @property
    def fired(self) -> frozenset[int]:
        return frozenset(self._fired)

    def fire_due(self, at_s: Iterable[float], now_s: float) -> list[int]:
        """The scheduled events (by index, their mission times ``at_s``) due at ``now_s`` and
        not fired yet; they are fired now (each once)."""
        due = [i for i, t in enumerate(at_s) if i not in self._fired and now_s >= t]
        self._fired.update(due)
        return due

    # -- the operator's holds ------------------------------------------------------------------
    @property
    def operator_held(self) -> frozenset[int]:
        return frozenset(self._operator_held)

    @property
    def team_held(self) -> bool:
        return self._team_held

    def hold(self, sysids: Iterable[int], *, team: bool) -> None:
        """The operator holds these vehicles (``team``: the whole team)."""
        if team:
            self._team_held = True
        self._operator_held |= set(sysids)

    def release(self, sysids: Iterable[int]) -> None:
        """The operator resumes these vehicles; the team as a whole is no longer held."""
        self._team_held = False
        self._operator_held -= set(sysids)

    def may_resume(self, sysid: int) -> bool:
        """Neither the team nor that vehicle is held by the operator."""
        return not self._team_held and sysid not in self._operator_held

    # -- rejoins -------------------------------------------------------------------------------
    def rejoins(self, sysid: int) -> int:
        """Rejoin replans of ``sysid`` in a row since it last resumed."""
        return self._rejoins.get(sysid, 0)

    def count_rejoin(self, sysid: int) -> int:
        self._rejoins[sysid] = self._rejoins.get(sysid, 0) + 1
        return self._rejoins[sysid]

    def rejoined(self, sysid: int) -> None:
        """It resumed its path: its rejoins count from zero again."""
        self._rejoins.pop(sysid, None)

    # -- journal -------------------------------------------------------------------------------
    def to_json(self, *, launched: bool = False) -> dict[str, Any]:
        """What the journal's ``state.json`` keeps of the team (its own keys of that file).
        ``launched``: the mission clock says the team flies (a launch adopted counts as sent)."""
        if self._plan is None:
            raise ValueError("no plan to journal")
        return {
            "plan": plan_to_json(self._plan),
            "initial_plan": plan_to_json(self._initial_plan or self._plan),
            "plan_rev": self._plan_rev,
            "plan_t0_s": self._plan_t0_s,
            "fence_rev": self._fence_rev,
            "zones": [{**zone_to_json(z), "since_s": t} for z, t in self._zones],
            "removed_zones": [
                {**zone_to_json(z), "since_s": t0, "until_s": t1} for z, t0, t1 in self._removed
            ],
            "fired": sorted(self._fired),
            "pending": [i.to_json() for i in self._pending.values()],
            "launch_sent": self._launch_sent or launched,
            "team_held": self._team_held,
            "operator_held": sorted(self._operator_held),
            "failed_replans": [f.to_json() for f in self.failed_replans.failures.values()],
        }

    @classmethod
    def from_json(
        cls,
        st: Mapping[str, Any],
        sysids: Iterable[int],
        schedule: RetrySchedule | None = None,
    ) -> tuple[Team, list[str]]:
        """The team as journalled, for the mission's vehicles ``sysids``, and what had to be
        dropped from it (one line each: invalid zones or intents, holds or failed replans of
        unknown vehicles). The plan itself must be readable (KeyError, ValueError otherwise).
        Failed replans are due at once: a restart retries them now."""
        known = set(sysids)
        dropped: list[str] = []
        t = cls(schedule=schedule)
        t._plan = plan_from_json(st["plan"])
        t._initial_plan = plan_from_json(st.get("initial_plan") or st["plan"])
        t._plan_rev, t._plan_t0_s = int(st["plan_rev"]), float(st["plan_t0_s"])
        t._fence_rev = int(st.get("fence_rev", 0))
        for z in st["zones"]:
            try:
                t._zones.append((zone_from_json(z), float(z.get("since_s", -1.0))))
            except ValueError as exc:
                dropped.append(f"dropping an invalid zone: {exc}")
        for z in st.get("removed_zones", []):  # journals before 2026-12-17 have none
            try:
                t._removed.append(
                    (zone_from_json(z), float(z.get("since_s", -1.0)), float(z["until_s"]))
                )
            except (KeyError, TypeError, ValueError) as exc:
                dropped.append(f"dropping an invalid removed zone: {exc}")
        for p in st.get("pending", []):
            try:
                t.open(Intent.from_json(p, known))
            except (KeyError, TypeError, ValueError) as exc:
                dropped.append(f"dropping an invalid pending operation: {exc}")
        t._launch_sent = bool(st.get("launch_sent"))
        t._team_held = bool(st.get("team_held"))
        for s in st.get("operator_held", []):
            if isinstance(s, int) and s in known:
                t._operator_held.add(s)
            else:
                dropped.append(f"dropping an operator hold of unknown vehicle {s!r}")
        for f in st.get("failed_replans", []):
            try:
                got = t.failed_replans.restored(f, -float("inf"))  # due at once
            except (KeyError, TypeError, ValueError, AttributeError) as exc:
                dropped.append(f"dropping an invalid failed replan: {exc}")
                continue
            unknown = [s for s in got.sysids if s not in known]
            if unknown:
                t.failed_replans.succeeded(got.id)
                dropped.append(f"dropping failed replan {got.id} of unknown vehicles {unknown}")
        t._fired = set(st.get("fired", []))
        return t, dropped
