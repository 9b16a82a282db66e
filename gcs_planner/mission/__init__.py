"""Mission files: the YAML schema (pydantic) and the plain domain objects it produces.

Nothing else in gcs_planner reads YAML. ``load(path)`` is the entry point.
"""

from gcs_planner.mission.model import Mission, PlannerSettings, ScheduledEvent, Vehicle

__all__ = ["Mission", "PlannerSettings", "ScheduledEvent", "Vehicle", "load"]


def load(path: str):  # noqa: ANN201 - re-exported lazily to keep import light
    from gcs_planner.mission.loader import load_mission

    return load_mission(path)
