"""PURE when a replan that failed is tried again, and when its vehicles are given up on.

A replan that fails (the planner finds no path, a worker dies, the vehicle's goal lies in a
zone) leaves the vehicles it was for holding. Nobody may leave them so: each failure is a
:class:`Failure` (journalled as an intent by the daemon, so that a restarted daemon retries it
too) that is due again after a backoff (``RetrySchedule``: 5 s, 10 s, 20 s, ... at most 60 s of
mission time: the vehicles' seconds, that their batteries count in), at once when the zones change (the operator removed or moved the zone that made it
impossible). After ``stranded_after`` failed attempts in a row its vehicles are *stranded*: they
keep holding where they stopped (outside every zone), the daemon says so loudly, and a daemon
told to exit when the flight is done counts them as unable to finish instead of waiting for
them; the retries go on at the longest backoff, and a later success ends it.

No clock, no I/O: times are given (seconds, any monotonic origin).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from dataclasses import replace as dc_replace
from typing import Any

from gcs_planner.mission.model import Mission


@dataclass(frozen=True)
class RetrySchedule:
    first_s: float = 5.0
    factor: float = 2.0
    max_s: float = 60.0
    stranded_after: int = 3  # failed attempts in a row (the first one counts)

    def delay_s(self, attempts: int) -> float:
        """Wait before the next attempt after ``attempts`` (>= 1) failed ones."""
        return float(min(self.max_s, self.first_s * self.factor ** max(0, attempts - 1)))


@dataclass
class Failure:
    """One failed replan: what it was (the daemon's event kind and zone), for which vehicles,
    why, how often it failed, and when it is due again."""

    id: str
    kind: str
    sysids: tuple[int, ...]
    reason: str
    attempts: int
    due_s: float
    zone: dict[str, Any] | None = None  # the zone it replanned around (journal vocabulary)
    running: bool = False  # an attempt is under way
    rerun: bool = False  # the zones changed during that attempt: due again at once if it fails

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "kind": self.kind,
            "sysids": list(self.sysids),
            "reason": self.reason,
            "attempts": self.attempts,
            "zone": self.zone,
        }


@dataclass
class FailedReplans:
    """The failed replans not yet retried with success, by intent id."""

    schedule: RetrySchedule = field(default_factory=RetrySchedule)
    failures: dict[str, Failure] = field(default_factory=dict)

    def failed(
        self,
        id: str,
        kind: str,
        sysids: tuple[int, ...] | list[int],
        reason: str,
        now_s: float,
        zone: dict[str, Any] | None = None,
        attempts: int | None = None,
    ) -> Failure:
        """Attempt number ``attempts`` (default: one more than before) of ``id`` failed now."""
        before = self.failures.get(id)
        n = attempts if attempts is not None else (before.attempts if before else 0) + 1
        keep = tuple(sorted(set(sysids) | (set(before.sysids) if before else set())))
        due_s = now_s if before is not None and before.rerun else now_s + self.schedule.delay_s(n)
        f = Failure(id, kind, keep, reason, n, due_s, zone)
        self.failures[id] = f
        return f

    def restored(self, f: dict[str, Any], now_s: float) -> Failure:
        """A failure journalled by a previous run: due at once (a restart retries it now), its
        count of attempts kept. KeyError, TypeError, ValueError when it is malformed."""
        out = Failure(
            str(f["id"]),
            str(f["kind"]),
            tuple(sorted({int(s) for s in f["sysids"]})),
            str(f.get("reason") or ""),
            int(f.get("attempts", 1)),
            now_s,
            f.get("zone"),
        )
        if not out.sysids or out.attempts < 1:
            raise ValueError(f"failed replan {out.id}: no vehicles or no attempt")
        self.failures[out.id] = out
        return out

    def succeeded(self, id: str) -> Failure | None:
        return self.failures.pop(id, None)

    def forget_vehicle(self, sysid: int) -> None:
        """The vehicle no longer needs it (it arrived, or another replan got it flying)."""
        for fid in list(self.failures):
            f = self.failures[fid]
            rest = tuple(s for s in f.sysids if s != sysid)
            if not rest:
                del self.failures[fid]
            elif rest != f.sysids:
                f.sysids = rest

    def zones_changed(self, now_s: float) -> None:
        """What made them fail may be gone: every one is due now."""
        for f in self.failures.values():
            f.due_s = min(f.due_s, now_s)
            f.rerun = f.running

    def due(self, now_s: float) -> list[Failure]:
        return [f for f in self.failures.values() if f.due_s <= now_s and not f.running]

    def taken(self, id: str) -> None:
        """An attempt starts: not due again until it has failed again (or succeeded)."""
        f = self.failures.get(id)
        if f is not None:
            f.running, f.rerun = True, False

    def stranded(self) -> dict[int, str]:
        """Vehicles given up on for now (``stranded_after`` failures in a row): sysid -> why."""
        out: dict[int, str] = {}
        for f in self.failures.values():
            if f.attempts >= self.schedule.stranded_after:
                for s in f.sysids:
                    out.setdefault(s, f.reason)
        return out

    def of_vehicle(self, sysid: int) -> Failure | None:
        """The failure that holds ``sysid``, if any (the first one)."""
        return next((f for f in self.failures.values() if sysid in f.sysids), None)

    def waiting(self) -> set[int]:
        """Vehicles held by a failed replan (stranded or not yet)."""
        return {s for f in self.failures.values() for s in f.sysids}


def relaxed(mission: Mission, attempts: int) -> Mission:
    """The mission a retry plans with after ``attempts`` failures: a larger search (pigeons and
    iterations doubled per failure, at most 4x), the same constraints (never a smaller safety
    distance)."""
    k = 2 ** min(max(attempts, 0), 2)
    if k == 1:
        return mission
    p = mission.planner
    return dc_replace(
        mission,
        planner=dc_replace(
            p,
            pigeons=p.pigeons * k,
            iterations_geomagnetic=p.iterations_geomagnetic * k,
            iterations_landmark=p.iterations_landmark * k,
        ),
    )
