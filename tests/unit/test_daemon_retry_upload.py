"""The supervisor's RetryUpload in flight re-uploads what is left of the wanted mission from where
the vehicle is now (through the sync path, connecting leg checked), never the mission built at the
first failure (review finding 4). The orchestrator's own methods on a bare instance: no sockets."""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import numpy as np
from test_daemon_vehicle import ORIGIN, _setup

from gcs_planner.daemon.orchestrator import Orchestrator
from gcs_planner.daemon.vehicle import FlownMission
from gcs_planner.supervisor import vehicle_mission as vm


def test_retry_in_flight_starts_from_where_the_vehicle_is_now() -> None:
    async def main() -> None:
        _, _, _, vc = _setup()
        orch = Orchestrator.__new__(Orchestrator)
        orch.clock = SimpleNamespace(launched=True)  # type: ignore[assignment]
        orch.mission = SimpleNamespace(origin=ORIGIN)  # type: ignore[assignment]
        orch.cfg = SimpleNamespace(max_leg_climb_m=0.0)  # type: ignore[assignment]
        orch.team = SimpleNamespace(plan=SimpleNamespace())  # type: ignore[assignment]
        # no world here: the check of a mission's legs is test_unsafe_upload's
        orch._unsafe_leg = lambda vc_, wps: None  # type: ignore[method-assign]
        legs: list[tuple[np.ndarray, np.ndarray]] = []
        orch.leg_clear = lambda a, b: legs.append((a, b)) or True  # type: ignore[method-assign]
        applied: list[FlownMission] = []

        async def apply(vc_, fm, save=True):  # type: ignore[no-untyped-def]
            applied.append(fm)
            return True

        orch._apply = apply  # type: ignore[method-assign]
        # built at the first failure, from where it stood then (0, 0, 40), never on board
        then = np.array([[0.0, 0.0, 40.0], [100.0, 0.0, 40.0], [200.0, 100.0, 40.0]])
        vc.track.position_m, vc.track.armed = then[0].copy(), True
        stale = orch._flown(vc, then, 9.0, 3)
        assert stale.in_flight and np.array_equal(stale.waypoints_m[0], then[0])
        vc.wanted = stale
        vc.track.position_m = np.array([60.0, 5.0, 40.0])  # it flew on, then was held here
        vc.track.current_seq = 2  # of the truncated mission it holds: means nothing for stale
        orch._tasks = []
        orch._execute(vc, [vm.RetryUpload(stale.serial)])  # what the supervisor's timer says
        assert await asyncio.gather(*orch._tasks) == [True]
        (sent,) = applied
        assert sent is not stale
        assert np.array_equal(sent.waypoints_m[0], vc.track.position_m)  # from here...
        assert np.array_equal(sent.waypoints_m[1:], then[1:])  # ...to the same targets
        assert sent.rev == stale.rev and sent.in_flight
        (leg,) = legs  # the connecting leg from here was checked
        assert np.array_equal(leg[0], vc.track.position_m) and np.array_equal(leg[1], then[1])

    asyncio.run(main())


def test_retry_with_an_unclear_leg_from_here_holds_and_goes_through_the_gate() -> None:
    """The leg from where the vehicle is to its next waypoint is not clear: it is told to hold
    and the mission goes through its resume gate (a checked leg from where it comes to rest, or
    it keeps holding), never straight to ``_apply`` that would fly it across that leg."""

    async def main() -> None:
        _, _, _, vc = _setup()
        orch = Orchestrator.__new__(Orchestrator)
        orch.clock = SimpleNamespace(launched=True)  # type: ignore[assignment]
        orch.mission = SimpleNamespace(origin=ORIGIN)  # type: ignore[assignment]
        orch.cfg = SimpleNamespace(max_leg_climb_m=0.0, replan_hold=True)  # type: ignore[assignment]
        orch.team = SimpleNamespace(plan=SimpleNamespace())  # type: ignore[assignment]
        # no world here: the check of a mission's legs is test_unsafe_upload's
        orch._unsafe_leg = lambda vc_, wps: None  # type: ignore[method-assign]
        orch.leg_clear = lambda a, b: False  # type: ignore[method-assign]
        orch._event_record = lambda *a, **k: {}  # type: ignore[method-assign]
        orch._stop_limits = lambda vc_: "limits"  # type: ignore[method-assign]
        calls: list[str] = []

        async def apply(vc_, fm, save=True):  # type: ignore[no-untyped-def]
            calls.append("apply")
            return True

        async def hold(confirm=True):  # type: ignore[no-untyped-def]
            calls.append("hold")

        async def gated(vc_, fm, lim, speed_mps):  # type: ignore[no-untyped-def]
            calls.append("gate")
            assert lim == "limits" and np.array_equal(fm.waypoints_m[0], vc.track.position_m)
            return SimpleNamespace(ok=False)

        orch._apply = apply  # type: ignore[method-assign]
        orch._gated_once = gated  # type: ignore[method-assign]
        vc.hold = hold  # type: ignore[method-assign]
        then = np.array([[0.0, 0.0, 40.0], [100.0, 0.0, 40.0], [200.0, 100.0, 40.0]])
        vc.track.position_m, vc.track.armed = then[0].copy(), True
        stale = orch._flown(vc, then, 9.0, 3)
        vc.wanted = stale
        vc.track.position_m = np.array([60.0, 5.0, 40.0])
        orch._tasks = []
        orch._execute(vc, [vm.RetryUpload(stale.serial)])
        assert await asyncio.gather(*orch._tasks) == [False]  # it keeps holding: not resumed
        assert calls == ["hold", "gate"]

    asyncio.run(main())


def test_the_launch_upload_carries_the_planned_start_hold() -> None:
    """The plan's start delay (the wait at the takeoff column's top that times the team's
    arrival) is the hold time of that NAV_WAYPOINT in what the daemon uploads: without it the
    vehicle sets off at once and arrives that much early (generated family-9: 82 s)."""
    from pymavlink.dialects.v20 import common as mav

    _, _, _, vc = _setup()
    orch = Orchestrator.__new__(Orchestrator)
    orch.mission = SimpleNamespace(origin=ORIGIN)  # type: ignore[assignment]
    orch.cfg = SimpleNamespace(max_leg_climb_m=0.0)  # type: ignore[assignment]
    orch._unsafe_leg = lambda vc_, wps: None  # type: ignore[method-assign]  (no world here)
    wps = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 40.0], [100.0, 0.0, 40.0], [200.0, 100.0, 40.0]])
    fm = orch._build(vc, wps, 9.0, 1, takeoff=True, in_flight=False, start_hold_s=37.0)
    # (seq 0: ArduPilot's home placeholder)
    holds = [it.param1 for it in fm.items if it.command == mav.MAV_CMD_NAV_WAYPOINT and it.seq]
    assert holds[0] == 37.0 and 37.0 not in holds[1:]
    plain = orch._build(vc, wps, 9.0, 1, takeoff=True, in_flight=False)
    assert 37.0 not in [it.param1 for it in plain.items]
