"""PURE world model: geodesy, buildings, zones, bounds and distance queries (no I/O)."""
