"""vehicles_sim: SITL-style kinematic UAVs, each a MAVLink endpoint over UDP. Imports nothing from gcs_planner."""
