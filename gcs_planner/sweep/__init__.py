"""Sweeps: many planning experiments (missions or generated families x seeds x settings x methods).

``spec`` reads and validates a sweep file and expands it into cells (pure: no I/O beyond reading
the files it names); ``families`` builds generated missions; ``cells`` runs one cell;
``table`` streams the result rows to disk and resumes; ``summary`` computes the statistics and
writes the Markdown; ``executors`` runs cells in this process, in a process pool or on Ray.
The ``gcs-planner sweep`` command (``commands/sweep.py``) wires them together.
"""
