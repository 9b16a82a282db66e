"""PURE GeoJSON export of a world: building footprints, wind zones, no-fly zones and the bounds.

The output is a plain dict (the caller writes it) in lon/lat (RFC 7946 order, WGS84), readable by
any GIS tool and by ``importers.buildings_from_geojson`` (which keeps only ``kind: building``).
Every feature has ``properties.kind`` (``building``, ``wind_zone``, ``no_fly_zone``, ``bounds``);
heights and zone limits are metres above ground, ``null`` meaning unbounded.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_planner.world.geodesy import Origin, en_to_lonlat
from gcs_planner.world.model import World

CIRCLE_SEGMENTS = 64


def _num(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else float(v)


def _ring(en_m: NDArray[np.float64], origin: Origin) -> list[list[float]]:
    ll = en_to_lonlat(np.asarray(en_m, dtype=float), origin)
    return [[float(lon), float(lat)] for lon, lat in ll] + [[float(ll[0, 0]), float(ll[0, 1])]]


def _feature(ring: list[list[float]], props: dict[str, Any]) -> dict[str, Any]:
    return {
        "type": "Feature",
        "geometry": {"type": "Polygon", "coordinates": [ring]},
        "properties": props,
    }


def _circle(center_m: NDArray[np.float64], radius_m: float) -> NDArray[np.float64]:
    a = np.linspace(0.0, 2 * np.pi, CIRCLE_SEGMENTS, endpoint=False)
    return np.asarray(center_m, dtype=float) + radius_m * np.stack([np.cos(a), np.sin(a)], axis=-1)


def world_to_geojson(world: World, origin: Origin) -> dict[str, Any]:
    """The world as a GeoJSON FeatureCollection dict (see module docstring)."""
    feats: list[dict[str, Any]] = []
    for i, b in enumerate(world.buildings):
        props = {"kind": "building", "name": b.name or f"building{i}", "height": float(b.height_m)}
        feats.append(_feature(_ring(b.footprint_m, origin), props))
    for w in world.wind_zones:
        props = {
            "kind": "wind_zone",
            "name": w.name,
            "radius_m": float(w.radius_m),
            "safety_m": float(w.safety_m),
            "floor_m": _num(w.floor_m),
            "ceiling_m": _num(w.ceiling_m),
        }
        feats.append(_feature(_ring(_circle(w.center_m, w.radius_m), origin), props))
    for z in world.no_fly_zones:
        props = {
            "kind": "no_fly_zone",
            "name": z.name,
            "radius_m": _num(z.radius_m),
            "floor_m": _num(z.floor_m),
            "ceiling_m": _num(z.ceiling_m),
        }
        if z.is_circle:
            assert z.center_m is not None and z.radius_m is not None
            outline = _circle(z.center_m, z.radius_m)
        else:
            outline = z.outline_m()
        feats.append(_feature(_ring(outline, origin), props))
    lo = np.asarray(world.bounds_min_m, dtype=float)
    hi = np.asarray(world.bounds_max_m, dtype=float)
    box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
    feats.append(
        _feature(
            _ring(box, origin),
            {"kind": "bounds", "name": "bounds", "floor_m": _num(lo[2]), "ceiling_m": _num(hi[2])},
        )
    )
    ll = np.asarray(feats[-1]["geometry"]["coordinates"][0])
    return {
        "type": "FeatureCollection",
        "bbox": [
            float(ll[:, 0].min()),
            float(ll[:, 1].min()),
            float(ll[:, 0].max()),
            float(ll[:, 1].max()),
        ],
        "properties": {
            "origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg, "alt_m": origin.alt_m}
        },
        "features": feats,
    }
