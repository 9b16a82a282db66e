"""The kinds and sources of the events the orchestrator's worker handles one at a time (typed;
the journal keeps their string values)."""

from __future__ import annotations

from enum import StrEnum


class EventKind(StrEnum):
    """What the orchestrator's worker does, one event at a time (the journal keeps the value)."""

    ADD_ZONE = "add_no_fly_zone"  # a zone from the API or the schedule: replan who it crosses
    REMOVE_ZONE = "remove_no_fly_zone"
    FENCE_BREACH = "fence_breach"  # a vehicle breached one of our zones: fly it out and on
    REPLAN = "replan"  # the operator's: every vehicle around the zones in force
    REJOIN = "rejoin"  # a held vehicle's way back was refused: a new path from where it holds
    RETRY_REPLAN = "retry_replan"  # a failed replan, due again (supervisor.replan_retry)
    RESYNC = "resync"  # a vehicle back from a loss or a reboot: its mission checked, redone
    RELAUNCH = "relaunch"  # the operator's go-ahead for a vehicle that came down


class EventSource(StrEnum):
    """Who raised an event."""

    API = "api"
    SCHEDULE = "schedule"  # the mission's scheduled events
    VEHICLE = "vehicle"  # its telemetry (a breach, a link back)
    REBOOT = "reboot"  # its boot clock went back
    JOURNAL = "journal"  # accepted before a restart, completed after it
    DAEMON = "daemon"  # the daemon's own follow-up (a rejoin)
    RETRY = "retry"  # a failed replan tried again
