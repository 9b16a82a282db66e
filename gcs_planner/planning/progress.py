"""PURE progress events the planner emits (the CLI draws them, the daemon logs them)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass


@dataclass(frozen=True)
class ProgressEvent:
    stage: (
        str  # "geomagnetic" | "landmark" | "polish" | "flown" | "coordinate" | "separation" | ...
    )
    vehicle: str | None
    iteration: int
    iterations: int
    best_cost: float
    evaluations: int
    message: str = ""


Progress = Callable[[ProgressEvent], None]
