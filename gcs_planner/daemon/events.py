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


class Record(StrEnum):
    """What the daemon records in its history (besides the events it handles): the journal's
    ``events.jsonl``, the report and the live page read these kinds."""

    ARRIVAL = "arrival"  # a vehicle reached its goal
    FENCE_UPLOAD_FAILED = "fence_upload_failed"  # a fence upload failed (retried)
    HOLD_FAILED = "hold_failed"  # a hold before a re-upload was not confirmed
    LAUNCH = "launch"  # the team was launched
    LAUNCH_ADOPTED = "launch_adopted"  # a restarted daemon found the team airborne
    LAUNCH_REFUSED = "launch_refused"  # a vehicle refused to arm or start
    MODE_TAKEN = "mode_taken"  # the pilot (or a failsafe) took a vehicle out of the mission mode
    NEEDS_CONFIRMATION = (
        "needs_confirmation"  # a vehicle came down away from its goal: an operator decides
    )
    REBOOT = "reboot"  # a vehicle rebooted (from its boot clock)
    RELAUNCH = "relaunch"  # a vehicle launched again on the operator's go-ahead
    RELAUNCH_CONFIRMED = "relaunch_confirmed"  # the operator's go-ahead for a relaunch
    REPLAN_REFUSED = "replan_refused"  # a held vehicle's way back was refused: it holds
    REPLAN_RETRY_SUCCEEDED = "replan_retry_succeeded"  # a failed replan succeeded when tried again
    RESUME_DEFERRED = (
        "resume_deferred"  # a vehicle's new mission is on board; the team or the operator holds it
    )
    UNCLEAR_REJOIN_LEG = (
        "unclear_rejoin_leg"  # a re-upload's connecting leg could not be checked: it holds
    )
    UPLOAD_FAILED = "upload_failed"  # a mission upload failed: it holds, the upload is retried
    FOREIGN_FENCE_BREACH = "foreign_fence_breach"  # a breach of a fence that is not one of our zones (reported, not replanned)
    NO_WAY_OUT = "no_way_out"  # a vehicle in a zone has no safe leg out of it: it holds there
    STRANDED = "stranded"  # a vehicle cannot finish: it holds for an operator
    YIELD = "yield"  # a vehicle holds: another one holds in the air on its path ahead
    YIELD_END = "yield_end"  # ... and goes on: the way is clear again
    HOLD = "hold"  # the operator's hold (team or vehicle)
    RESUME = "resume"  # the operator's resume (team or vehicle)
