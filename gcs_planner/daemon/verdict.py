"""The daemon's end-of-flight verdict (``run --exit-when-done``, ``demo``, the flight sweeps).

The flown tracks the daemon recorded (``trajectories``: every vehicle's telemetry in mission
time, restored from ``flown_tracks`` after a restart) are checked exactly by ``analysis.flown``
against every no-fly zone that was in force, each over the mission time it was: the team's zone
history (``supervisor.team.Team.zone_history``, journalled: the mission's own zones, the ones the
schedule or the operator's API added, each from when the daemon put it in force, and those
removed, until then). The daemon's own sampled zone test (``daemon.progress.ZoneCheck``, the
``zones_entered`` of each vehicle) is the cross-check: a vehicle it saw inside a zone in force is
unsafe unless the exact check explains that (it found the entry itself, or the vehicle was
inside when the zone took effect and was leaving it), so the verdict is never weaker than the
daemon's live flag.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from gcs_planner.analysis import flown
from gcs_planner.analysis.flown import FlownSafety, ZoneWindow

if TYPE_CHECKING:
    from gcs_planner.daemon.orchestrator import Orchestrator


def zone_timeline(orch: Orchestrator) -> list[ZoneWindow]:
    """Every zone in force during the flight with its window (mission seconds)."""
    return [ZoneWindow(z, since, until) for z, since, until in orch.team.zone_history()]


def flown_verdict(orch: Orchestrator) -> FlownSafety:
    """The exact flown safety of what the daemon recorded (see the module docstring)."""
    fs = flown.flown_safety(orch.mission, orch.trajectories, zones=zone_timeline(orch))
    for sid, vc in sorted(orch.vehicles.items()):
        explained = {
            p.window.zone.name
            for p in fs.zone_passes
            if p.sysid == sid and (p.inside_at_activation or p.entries)
        }
        for name in sorted(vc.zones_entered - explained):
            fs.violations.append(
                f"{vc.vehicle.name} was seen inside no-fly zone '{name}' by the daemon's "
                "telemetry while it was in force (a position between the recorded ones)"
            )
    return fs
