"""gcs-planner: cooperative ECM-PIO path planning for UAV teams, flown through MAVLink autopilots."""

__version__ = "0.1.0"
