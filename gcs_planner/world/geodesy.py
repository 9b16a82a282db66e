"""ENU <-> WGS84 about a mission origin, vectorised (pymap3d does the geodesy).

Local frame: East-North-Up metres about the origin; altitudes in the geodetic triples are metres
above the WGS84 ellipsoid as given by the mission origin's ``alt_m`` (AMSL in practice: the same
offset cancels out for relative-altitude waypoints).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Origin:
    """Geodetic origin of the local ENU frame."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


def enu_to_lla(enu_m: ArrayLike, origin: Origin) -> NDArray[np.float64]:
    """ENU metres ``(..., 3)`` -> ``(..., 3)`` of latitude deg, longitude deg, altitude m."""
    enu = np.asarray(enu_m, dtype=float)
    lat, lon, alt = pymap3d.enu2geodetic(
        enu[..., 0], enu[..., 1], enu[..., 2], origin.lat_deg, origin.lon_deg, origin.alt_m
    )
    return np.stack([np.asarray(lat), np.asarray(lon), np.asarray(alt)], axis=-1)


def lla_to_enu(lla: ArrayLike, origin: Origin) -> NDArray[np.float64]:
    """Latitude deg, longitude deg, altitude m ``(..., 3)`` -> ENU metres ``(..., 3)``."""
    g = np.asarray(lla, dtype=float)
    e, n, u = pymap3d.geodetic2enu(
        g[..., 0], g[..., 1], g[..., 2], origin.lat_deg, origin.lon_deg, origin.alt_m
    )
    return np.stack([np.asarray(e), np.asarray(n), np.asarray(u)], axis=-1)


def lonlat_to_en(lonlat_deg: ArrayLike, origin: Origin) -> NDArray[np.float64]:
    """GeoJSON-order ``(..., 2)`` lon/lat degrees on the origin's altitude -> ``(..., 2)`` east/north m."""
    ll = np.asarray(lonlat_deg, dtype=float)
    lla = np.stack([ll[..., 1], ll[..., 0], np.full(ll.shape[:-1], origin.alt_m)], axis=-1)
    return lla_to_enu(lla, origin)[..., :2]


def en_to_lonlat(en_m: ArrayLike, origin: Origin) -> NDArray[np.float64]:
    """East/north metres ``(..., 2)`` at ground level -> GeoJSON-order ``(..., 2)`` lon/lat degrees."""
    en = np.asarray(en_m, dtype=float)
    enu = np.concatenate([en, np.zeros(en.shape[:-1] + (1,))], axis=-1)
    lla = enu_to_lla(enu, origin)
    return np.stack([lla[..., 1], lla[..., 0]], axis=-1)
