"""vehicles_sim: SITL-style kinematic UAVs, each a MAVLink endpoint over UDP. Imports nothing from gcs_planner.

Pure core: ``model`` (vectorised kinematics), ``autopilot`` (ArduCopter-like modes, mission
executor, fence), ``mission_store`` (vehicle side of the mission protocol), ``fence``, ``params``,
``items``, ``geo``, ``codec``. Edge: ``endpoint`` (asyncio UDP), ``vehicle`` (MAVLink handlers
and telemetry), ``runner`` (in-process API: ``SimConfig``, ``SimVehicleSpec``, ``Simulation``),
``cli`` (the ``vehicles-sim`` command).
"""
