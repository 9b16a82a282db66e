"""Exporters: QGC .plan, Mission Planner WPL 110, JSON report, plots."""
