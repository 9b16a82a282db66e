"""Local ENU <-> WGS84 conversions for the simulator (pure, vectorised, pymap3d underneath).

The simulator keeps positions in East-North-Up metres about its own origin and converts only
at the MAVLink edge (degE7 integers and AMSL/relative altitudes). It deliberately does not import
``gcs_planner``'s geodesy so that both sides of the protocol stay independent implementations.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the simulator's ENU frame (altitude in metres AMSL)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


def enu_to_lla(enu_m: ArrayLike, origin: GeoOrigin) -> NDArray[np.float64]:
    """ENU metres ``(..., 3)`` -> latitude deg, longitude deg, altitude m AMSL ``(..., 3)``."""
    enu = np.asarray(enu_m, dtype=float)
    lat, lon, alt = pymap3d.enu2geodetic(
        enu[..., 0], enu[..., 1], enu[..., 2], origin.lat_deg, origin.lon_deg, origin.alt_m
    )
    return np.stack([np.asarray(lat), np.asarray(lon), np.asarray(alt)], axis=-1)


def lla_to_enu(lla: ArrayLike, origin: GeoOrigin) -> NDArray[np.float64]:
    """Latitude deg, longitude deg, altitude m AMSL ``(..., 3)`` -> ENU metres ``(..., 3)``."""
    g = np.asarray(lla, dtype=float)
    e, n, u = pymap3d.geodetic2enu(
        g[..., 0], g[..., 1], g[..., 2], origin.lat_deg, origin.lon_deg, origin.alt_m
    )
    return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1)
