"""One vehicle's mission state and lifecycle decisions as a pure machine (typed events in, typed
commands out, virtual time; no I/O, no clock).

The asyncio runtime (``daemon/orchestrator.py``, ``daemon/sync.py``) feeds it what the registry
hears about the vehicle (discovered, link lost and back, a reboot, a lost mission, a fence
breach already classified by ``supervisor.breach``, telemetry as a lifecycle ``Observation``)
and what its own actions ended in (an upload verified or failed), and executes what it answers:

* ``Resync``: check what the vehicle holds and upload what is left of its path (after it came
  back from a link loss, rebooted, lost its mission, or was discovered late). A link loss is a
  loss, not a reboot: only a ``Rebooted`` event (the boot clock, ``supervisor.liveness``) resets
  what it is known to hold, and nothing here ever launches a vehicle;
* ``Hold``: an airborne vehicle whose safe mission could not be uploaded stops where it is (on
  the first failed attempt already when the autopilot truncates its mission at MISSION_COUNT);
  one order at a time, and ordered again at the next failure when it was not confirmed;
* ``RetryUpload``: the mission it still wants, again, on the one retry policy's backoff
  (``mavlink.retry``), for as long as it is wanted and not on board;
* ``ReplanBreach`` once per breach of one of our zones (however many ways it is reported), and
  ``ForeignBreach`` for any other fence (reported, never replanned around);
* ``NeedsOperator`` when it came down away from its goal (or rebooted on the ground) and
  ``Arrived`` at its goal, from the flight lifecycle (``supervisor.lifecycle``) it owns: that
  lifecycle is what ``VehicleControl.launch`` asks before arming anything.

It owns which mission (by the runtime's serial number) the vehicle should hold and whether that
one is verified on board. Duplicated and stale events (a second "back", the verification of a
mission superseded meanwhile) change nothing.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

from gcs_planner.mavlink.retry import UPLOADS, RetryPolicy
from gcs_planner.supervisor.breach import BreachKind
from gcs_planner.supervisor.lifecycle import Lifecycle, Observation, Phase


class Sync(Enum):
    """What the daemon knows of the mission on board."""

    UNKNOWN = "unknown"  # never uploaded, or a reboot / lost mission since
    UPLOADING = "uploading"
    VERIFIED = "verified"  # holds the wanted mission (verified by id or download)
    FAILED = "failed"  # the wanted mission could not be uploaded: retried later


class ResyncReason(Enum):
    BACK = "back"  # heard again after a link loss
    REBOOT = "reboot"
    MISSION_LOST = "mission lost"
    DISCOVERED = "discovered"  # first heard after the team's uploads


# -- events in ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Syncing:
    """The team is past planning and connecting: resyncs may go out (``active``)."""

    t_s: float
    active: bool = True


@dataclass(frozen=True)
class Discovered:
    t_s: float


@dataclass(frozen=True)
class LinkLost:
    t_s: float


@dataclass(frozen=True)
class LinkBack:
    t_s: float


@dataclass(frozen=True)
class Rebooted:
    t_s: float
    on_ground: bool


@dataclass(frozen=True)
class MissionLost:
    t_s: float


@dataclass(frozen=True)
class Wanted:
    """The plan wants mission ``serial`` on board (a new revision, or what is left of one)."""

    t_s: float
    serial: int


@dataclass(frozen=True)
class UploadStarted:
    t_s: float
    serial: int


@dataclass(frozen=True)
class UploadVerified:
    t_s: float
    serial: int


@dataclass(frozen=True)
class UploadFailed:
    t_s: float
    serial: int
    airborne: bool  # launched, armed and flying: it must not fly on with what it holds
    held: bool  # already held (by a replan or the operator)


@dataclass(frozen=True)
class UploadRetrying:
    """An attempt at the wanted mission failed and will be tried again. ``truncated``: the
    autopilot drops its old mission at MISSION_COUNT (ArduPilot: uploads are not atomic), so
    from now on it holds a partial mission."""

    t_s: float
    serial: int
    airborne: bool
    held: bool
    truncated: bool


@dataclass(frozen=True)
class HoldResult:
    """What an ordered Hold ended in: confirmed by the heartbeat, or not (refused, lost)."""

    t_s: float
    confirmed: bool


@dataclass(frozen=True)
class BreachReported:
    t_s: float
    kind: BreachKind


@dataclass(frozen=True)
class BreachHandled:
    t_s: float


@dataclass(frozen=True)
class Observed:
    t_s: float
    observation: Observation


@dataclass(frozen=True)
class OperatorConfirmed:
    t_s: float


@dataclass(frozen=True)
class Resumed:
    """A restarted daemon whose journal says the team was launched."""

    t_s: float


Event = (
    Syncing
    | Discovered
    | LinkLost
    | LinkBack
    | Rebooted
    | MissionLost
    | Wanted
    | UploadStarted
    | UploadVerified
    | UploadFailed
    | UploadRetrying
    | HoldResult
    | BreachReported
    | BreachHandled
    | Observed
    | OperatorConfirmed
    | Resumed
)


# -- commands out ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Resync:
    reason: ResyncReason


@dataclass(frozen=True)
class Hold:
    pass


@dataclass(frozen=True)
class RetryUpload:
    serial: int


@dataclass(frozen=True)
class ReplanBreach:
    pass


@dataclass(frozen=True)
class ForeignBreach:
    kind: BreachKind


@dataclass(frozen=True)
class NeedsOperator:
    pass


@dataclass(frozen=True)
class Arrived:
    pass


Command = Resync | Hold | RetryUpload | ReplanBreach | ForeignBreach | NeedsOperator | Arrived


@dataclass
class VehicleMission:
    policy: RetryPolicy = UPLOADS
    lifecycle: Lifecycle = field(default_factory=Lifecycle)
    sync: Sync = Sync.UNKNOWN
    wanted: int | None = None  # serial of the mission it should hold
    connected: bool = False
    syncing: bool = False
    breach_pending: bool = False
    failures: int = 0  # consecutive failed uploads of the wanted mission
    retry_at_s: float | None = None
    reboots: int = 0
    losses: int = 0
    holding: bool = False  # a Hold is ordered and its result not known yet

    @property
    def verified(self) -> bool:
        return self.sync is Sync.VERIFIED

    def deadline(self) -> float | None:
        return self.retry_at_s if self.sync is Sync.FAILED else None

    def on_timer(self, now_s: float) -> list[Command]:
        """Due retries: the wanted mission again, if the vehicle can be reached."""
        if (
            self.sync is not Sync.FAILED
            or self.retry_at_s is None
            or now_s < self.retry_at_s
            or self.wanted is None
        ):
            return []
        if not self.connected:
            return []  # LinkBack resyncs it
        self.retry_at_s = None
        self.sync = Sync.UPLOADING
        return [RetryUpload(self.wanted)]

    def handle(self, ev: Event) -> list[Command]:  # noqa: C901 - one branch per event type
        if isinstance(ev, Syncing):
            self.syncing = ev.active
            return []
        if isinstance(ev, Discovered):
            first = not self.connected
            self.connected = True
            return self._resync(ResyncReason.DISCOVERED) if first else []
        if isinstance(ev, LinkLost):
            if self.connected:
                self.losses += 1
            self.connected = False
            return []
        if isinstance(ev, LinkBack):
            if self.connected:
                return []  # a duplicate
            self.connected = True
            return self._resync(ResyncReason.BACK)
        if isinstance(ev, Rebooted):
            self.reboots += 1
            self.connected = True
            self.sync = Sync.UNKNOWN  # whatever it holds now is not what we verified
            before = self.lifecycle.phase
            self.lifecycle.rebooted(on_ground=ev.on_ground)
            out: list[Command] = []
            if self.lifecycle.phase is Phase.LANDED_AWAY and before is not Phase.LANDED_AWAY:
                out.append(NeedsOperator())
            return out + self._resync(ResyncReason.REBOOT)
        if isinstance(ev, MissionLost):
            self.sync = Sync.UNKNOWN
            return self._resync(ResyncReason.MISSION_LOST)
        if isinstance(ev, Wanted):
            if ev.serial != self.wanted:
                self.wanted, self.failures, self.retry_at_s = ev.serial, 0, None
                if self.sync is not Sync.UPLOADING:
                    self.sync = Sync.UNKNOWN
            return []
        if isinstance(ev, UploadStarted):
            if ev.serial == self.wanted:
                self.sync = Sync.UPLOADING
            return []
        if isinstance(ev, UploadVerified):
            if ev.serial == self.wanted:
                self.sync, self.failures, self.retry_at_s = Sync.VERIFIED, 0, None
            return []
        if isinstance(ev, UploadFailed):
            if ev.serial != self.wanted:
                return []  # superseded meanwhile: the newer one decides
            self.sync = Sync.FAILED
            self.failures += 1
            self.retry_at_s = ev.t_s + self.policy.delay_s(self.failures)
            return self._hold() if ev.airborne and not ev.held else []
        if isinstance(ev, UploadRetrying):
            # flying on a truncated mission until the retries are spent (~20 s) is not safe
            if ev.serial != self.wanted or not (ev.airborne and ev.truncated) or ev.held:
                return []
            return self._hold()
        if isinstance(ev, HoldResult):
            self.holding = False  # not confirmed: the next failure of the upload orders it again
            return []
        if isinstance(ev, BreachReported):
            if self.lifecycle.phase is not Phase.AIRBORNE or not self.syncing:
                return []
            if ev.kind is not BreachKind.OWN_ZONE:
                return [ForeignBreach(ev.kind)]
            if self.breach_pending:
                return []  # one replan per breach, however many ways it is reported
            self.breach_pending = True
            return [ReplanBreach()]
        if isinstance(ev, BreachHandled):
            self.breach_pending = False
            return []
        if isinstance(ev, Observed):
            before = self.lifecycle.phase
            after = self.lifecycle.observe(ev.observation)
            if after is before:
                return []
            if after is Phase.ARRIVED:
                return [Arrived()]
            if after is Phase.LANDED_AWAY:
                return [NeedsOperator()]
            return []
        if isinstance(ev, OperatorConfirmed):
            self.lifecycle.confirm()
            return []
        if isinstance(ev, Resumed):
            self.lifecycle.resumed_in_flight()
            return []
        raise TypeError(f"not a vehicle event: {ev!r}")

    def _hold(self) -> list[Command]:
        if self.holding:
            return []  # one order at a time: its result comes as HoldResult
        self.holding = True
        return [Hold()]

    def _resync(self, why: ResyncReason) -> list[Command]:
        if not self.syncing or self.lifecycle.arrived:
            return []
        return [Resync(why)]
