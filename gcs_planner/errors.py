"""The one error hierarchy of gcs-planner.

Every error a user can see derives from GcsPlannerError and carries structured fields, so the CLI can
print one actionable line and tools can read the fields. The str() of each error is that line.
"""

from __future__ import annotations


class GcsPlannerError(Exception):
    """Root of every error gcs-planner raises on purpose."""


class MissionFileError(GcsPlannerError):
    """A mission (or world) file is malformed or inconsistent.

    str() reads ``file:line: field: message`` (line and field omitted when unknown). When a file
    has several errors, str() names the first and ends ``(and N more)``; ``each`` holds every one of
    them as its own error (``check -v`` prints them all).
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        line: int | None = None,
        field: str | None = None,
        each: tuple[MissionFileError, ...] = (),
    ) -> None:
        self.message = message
        self.file = file
        self.line = line
        self.field = field
        self.each = each
        super().__init__(str(self))

    def all_errors(self) -> list[MissionFileError]:
        """Every error found in the file, one line each, the one ``str()`` names first."""
        return list(self.each) or [self]

    def __str__(self) -> str:
        where = self.file or "<mission>"
        if self.line is not None:
            where += f":{self.line}"
        head = f"{where}: {self.field}: " if self.field else f"{where}: "
        return head + self.message


class InfeasibleMissionError(GcsPlannerError):
    """No feasible plan exists (or none was found): says which vehicle and why."""

    def __init__(self, reason: str, *, vehicle: str | None = None) -> None:
        self.reason = reason
        self.vehicle = vehicle
        super().__init__(str(self))

    def __str__(self) -> str:
        return (
            f"infeasible: vehicle {self.vehicle}: {self.reason}"
            if self.vehicle
            else f"infeasible: {self.reason}"
        )


class LinkError(GcsPlannerError):
    """A MAVLink link cannot be opened, or a peer is gone."""


class MissionTransferError(GcsPlannerError):
    """A mission/fence/rally transfer failed; ``result`` is the MAV_MISSION_RESULT when there was one."""

    def __init__(self, reason: str, *, result: int | None = None, sysid: int | None = None) -> None:
        self.reason = reason
        self.result = result
        self.sysid = sysid
        super().__init__(str(self))

    def __str__(self) -> str:
        who = f"vehicle {self.sysid}: " if self.sysid is not None else ""
        code = f" (MAV_MISSION_RESULT {self.result})" if self.result is not None else ""
        return f"{who}mission transfer failed: {self.reason}{code}"


class ParameterError(GcsPlannerError):
    """A parameter could not be read or set: no PARAM_VALUE confirmed it (``sysid``: whose)."""

    def __init__(self, reason: str, *, sysid: int | None = None) -> None:
        self.reason = reason
        self.sysid = sysid
        super().__init__(str(self))

    def __str__(self) -> str:
        who = f"vehicle {self.sysid}: " if self.sysid is not None else ""
        return f"{who}parameter transfer failed: {self.reason}"


class CommandError(GcsPlannerError):
    """A MAVLink command was refused or never acknowledged."""


class ApiError(GcsPlannerError):
    """The control API refused a request or cannot be reached."""


class UnsafeMissionError(GcsPlannerError):
    """A mission the daemon will not upload: one of its legs is not clear (why in the message)."""
