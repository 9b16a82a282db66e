"""The ``vehicles_sim`` configuration that flies a mission's team (the demo edge: ``demo`` and
the sweep's flight cells build their simulator here, with each vehicle's limits from the
mission, so the two fly the same vehicles)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from gcs_planner.mission.model import Mission

if TYPE_CHECKING:
    from vehicles_sim.runner import SimConfig


def team_sim_config(
    mission: Mission, gcs_port: int, speedup: float, loss: float, seed: int = 0
) -> SimConfig:
    """Every vehicle of ``mission`` at its start, talking to a daemon on 127.0.0.1:``gcs_port``,
    ``speedup`` times real time, ``loss`` of the datagrams dropped each way (seeded)."""
    from vehicles_sim.runner import SimConfig, SimVehicleSpec

    o = mission.origin
    return SimConfig(
        origin_lat_deg=o.lat_deg,
        origin_lon_deg=o.lon_deg,
        origin_alt_m=o.alt_m,
        vehicles=[
            SimVehicleSpec(
                sysid=v.sysid,
                start_enu_m=tuple(float(x) for x in v.start_m),
                name=v.name,
                speed_max_mps=v.speed_max_mps,
                turn_radius_m=v.turn_radius_m,
                climb_rate_mps=v.climb_rate_mps,
                descent_rate_mps=v.descent_rate_mps,
            )
            for v in mission.vehicles
        ],
        gcs_host="127.0.0.1",
        gcs_port=gcs_port,
        base_port=0,
        speedup=speedup,
        loss=loss,
        seed=seed,
    )
