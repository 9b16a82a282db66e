"""What the orchestrator's parts share: the attributes ``Orchestrator.__init__`` sets and the
methods one part calls on another, declared once so that each part (sync, replanning, the
controller, the journal) type-checks on its own. Declarations only: nothing here runs.

The team-level state is not here: it is ``team`` (``supervisor.team.Team``), which alone owns
the plan, the zones, the journalled intents, the operator's holds, the rejoin counts and the
failed replans; the parts go through its methods. What is declared here is the runtime around
it (links, registry, planner pool, journal, clock, event queue, tickets, history) and the
vehicles (each with its own pure supervisor, ``VehicleControl.mission_state``)."""

from __future__ import annotations

import asyncio
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from gcs_planner.daemon import journal as jn
    from gcs_planner.daemon.config import DaemonConfig, DaemonEvent
    from gcs_planner.daemon.events import EventKind, Record
    from gcs_planner.daemon.link import LinkHub
    from gcs_planner.daemon.planner_pool import PlannerPool
    from gcs_planner.daemon.progress import MissionClock, ZoneCheck
    from gcs_planner.daemon.registry import Registry
    from gcs_planner.daemon.vehicle import FlownMission, VehicleControl
    from gcs_planner.mission.model import Mission
    from gcs_planner.supervisor import vehicle_mission as vm
    from gcs_planner.supervisor.team import Team
    from gcs_planner.world.model import NoFlyZone, World


class DaemonState:
    mission: Mission
    cfg: DaemonConfig
    hub: LinkHub
    registry: Registry
    journal: jn.Journal
    pool: PlannerPool
    team: Team  # the plan, zones, intents, holds, rejoins, failed replans (supervisor.team)
    zone_check: ZoneCheck
    clock: MissionClock
    phase: str
    history: list[dict[str, Any]]
    replans: list[dict[str, Any]]
    trajectories: dict[int, list[tuple[float, float, float, float]]]
    vehicles: dict[int, VehicleControl]
    lead_s: float
    stop_limits_read: dict[int, tuple[float, float]]  # per sysid: braking accel, top speed
    resumed: bool
    _events: asyncio.Queue[DaemonEvent]
    _stop: asyncio.Event
    _tasks: list[asyncio.Task[Any]]
    _busy: bool
    _worker_idle: asyncio.Event
    yielding: dict[int, asyncio.Task[None]]  # vehicles holding for one held on their path
    tickets: dict[str, dict[str, Any]]
    _ticket_changed: asyncio.Event
    _next_event: int
    journal_error: str | None

    if TYPE_CHECKING:

        def mission_time_s(self) -> float: ...
        def world(self) -> World: ...
        def mission_now(self) -> Mission: ...
        def save(self) -> bool: ...
        def _queue(self, ev: DaemonEvent) -> None: ...
        def _intend(
            self,
            ev: DaemonEvent,
            *,
            zone: NoFlyZone | None = None,
            sysid: int | None = None,
            reason: str | None = None,
        ) -> None: ...
        def _nearest_zone(self, vc: VehicleControl) -> NoFlyZone | None: ...
        def _request_rejoin(self, vc: VehicleControl, reason: str | None) -> None: ...
        def _feed(self, vc: VehicleControl, ev: vm.Event) -> list[vm.Command]: ...
        def _event_record(
            self, kind: Record | EventKind, at_s: float | None = None, **fields: Any
        ) -> dict[str, Any]: ...
        async def _submit(self, ev: DaemonEvent, wait_s: float) -> dict[str, Any]: ...
        async def _upload_fences(self, new_revision: bool = True) -> None: ...
        async def _apply(self, vc: VehicleControl, fm: FlownMission, save: bool = True) -> bool: ...
        async def _timed_apply(
            self, vc: VehicleControl, fm: FlownMission
        ) -> tuple[bool, float]: ...
        def _flown(
            self, vc: VehicleControl, wps: np.ndarray, speed: float, rev: int
        ) -> FlownMission: ...
        def _from_here(self, vc: VehicleControl, wps: np.ndarray) -> np.ndarray | None: ...
        async def _wait_position(self, vc: VehicleControl, timeout_s: float = ...) -> bool: ...
        def _stop_limits(self, vc: VehicleControl) -> Any: ...
        def _leg_check(self, vc: VehicleControl, speed_mps: float) -> Any: ...
        async def _through_gate(
            self, vc: VehicleControl, fm: FlownMission, *, upload: bool = True
        ) -> Any: ...
        async def _gated_once(
            self, vc: VehicleControl, fm: FlownMission, lim: Any, speed_mps: float
        ) -> Any: ...
        async def _apply_remaining(self, vc: VehicleControl, fm: FlownMission) -> bool: ...
        def _zones_changed(self) -> None: ...
        def _geometry(self) -> Any: ...
        def _ticket(self, kind: str) -> str: ...
