"""Offline tools that are not the planner: exact validation of exported flights and of flown tracks."""
