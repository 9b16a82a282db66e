"""PURE building importers: GeoJSON footprints (OpenStreetMap conventions) and triangle meshes.

Nothing here reads files: callers parse the JSON or load the mesh (``trimesh.load``) and pass the
result in, so this module stays testable and the file errors stay at the edge.

GeoJSON: a FeatureCollection (or one Feature) of Polygon / MultiPolygon footprints in lon/lat.
Height from ``height`` (metres; ``"12"``, ``"12 m"``, ``"40 ft"``), else ``building:levels`` times
the level height, else the default. Outer rings only (courtyards are filled: a drone cannot use
them anyway). Features of other geometry types, and features whose ``kind`` property says they are
not a building (zones in our own export), are skipped.

Meshes: ``mesh_to_enu`` bakes a loaded file's scene graph (node transforms) into one mesh and
turns it into ENU metres, z up: glTF / GLB are Y-up by specification (+Y up, +Z toward the
viewer), so file (x, y, z) becomes (east, north, up) = (x, -z, y); OBJ / STL / PLY carry no
convention and are read as z up unless told otherwise. Each connected body then becomes one
building that keeps its triangles (``Building.solid``, flown as a mesh by ``world.mesh``) and is
described, for the prism-only parts, by the enclosing prism: the outline of its projection
(union of projected triangles) and its highest vertex as the roof.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping
from typing import Any, Literal

import numpy as np
import shapely
import trimesh
from numpy.typing import NDArray
from shapely.geometry import MultiPolygon, Polygon

from gcs_planner.errors import MissionFileError
from gcs_planner.world.geodesy import Origin, lonlat_to_en
from gcs_planner.world.model import Building, Solid

FloatArray = NDArray[np.float64]

_HEIGHT_RE = re.compile(r"^\s*([-+]?\d+(?:\.\d+)?)\s*(m|meters?|metres?|ft|feet|')?\s*$", re.I)
_FT_M = 0.3048


def parse_height_m(value: Any) -> float:
    """An OSM ``height`` value in metres: a number or a string with an optional unit."""
    if isinstance(value, bool):
        raise ValueError(f"not a height: {value!r}")
    if isinstance(value, int | float):
        h = float(value)
    else:
        m = _HEIGHT_RE.match(str(value))
        if m is None:
            raise ValueError(f"not a height: {value!r} (expected e.g. 12, '12 m' or '40 ft')")
        h = float(m.group(1)) * (
            _FT_M if (m.group(2) or "").lower() in ("ft", "feet", "'") else 1.0
        )
    if not math.isfinite(h) or h <= 0:
        raise ValueError(f"height must be a positive number of metres, got {value!r}")
    return h


def _ccw(fp: FloatArray) -> FloatArray:
    x, y = fp[:, 0], fp[:, 1]
    signed = np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))
    return fp if signed > 0 else fp[::-1].copy()


def _ring_m(ring: Any, origin: Origin, field: str) -> FloatArray:
    try:
        ll = np.asarray(ring, dtype=float)
    except (TypeError, ValueError):
        raise MissionFileError("coordinates must be [lon, lat] number pairs", field=field) from None
    if ll.ndim != 2 or ll.shape[1] < 2 or not np.all(np.isfinite(ll)):
        raise MissionFileError("coordinates must be [lon, lat] number pairs", field=field)
    ll = ll[:, :2]
    if np.any(np.abs(ll[:, 0]) > 180) or np.any(np.abs(ll[:, 1]) > 90):
        raise MissionFileError(
            "coordinates out of range (GeoJSON order is [lon, lat])", field=field
        )
    if len(ll) > 1 and np.array_equal(ll[0], ll[-1]):
        ll = ll[:-1]
    keep = np.r_[True, np.any(np.diff(ll, axis=0) != 0, axis=1)]  # drop repeated vertices
    ll = ll[keep]
    if len(ll) < 3:
        raise MissionFileError("a footprint needs at least 3 distinct vertices", field=field)
    en = lonlat_to_en(ll, origin)
    poly = Polygon(en)
    if not poly.is_valid or poly.area <= 0:
        raise MissionFileError(
            f"footprint is not a simple polygon ({shapely.is_valid_reason(poly)})", field=field
        )
    return _ccw(en)


def _feature_height_m(
    props: Mapping[str, Any], default_m: float, level_m: float, field: str
) -> float:
    if props.get("height") is not None:
        try:
            return parse_height_m(props["height"])
        except ValueError as exc:
            raise MissionFileError(str(exc), field=f"{field}.properties.height") from None
    if props.get("building:levels") is not None:
        try:
            levels = float(str(props["building:levels"]).strip())
        except ValueError:
            levels = float("nan")
        if not math.isfinite(levels) or levels <= 0:
            raise MissionFileError(
                f"building:levels must be a positive number, got {props['building:levels']!r}",
                field=f"{field}.properties.building:levels",
            )
        return levels * level_m
    return default_m


def buildings_from_geojson(
    data: Mapping[str, Any],
    origin: Origin,
    *,
    default_height_m: float = 10.0,
    level_height_m: float = 3.0,
) -> tuple[Building, ...]:
    """Buildings from parsed GeoJSON (see module docstring). Raises ``MissionFileError`` with
    ``field="features[i]..."`` for a malformed feature."""
    if not isinstance(data, Mapping):
        raise MissionFileError("GeoJSON must be an object (a FeatureCollection)")
    if data.get("type") == "Feature":
        features: Any = [data]
    elif data.get("type") == "FeatureCollection":
        features = data.get("features")
        if not isinstance(features, list):
            raise MissionFileError("FeatureCollection needs a features list", field="features")
    else:
        raise MissionFileError(
            f"expected a GeoJSON FeatureCollection, got type {data.get('type')!r}", field="type"
        )
    out: list[Building] = []
    for i, feat in enumerate(features):
        field = f"features[{i}]"
        if not isinstance(feat, Mapping) or feat.get("type") != "Feature":
            raise MissionFileError("not a GeoJSON Feature", field=field)
        props = feat.get("properties") or {}
        if not isinstance(props, Mapping):
            raise MissionFileError("properties must be an object", field=f"{field}.properties")
        if props.get("kind", "building") != "building":
            continue
        geom = feat.get("geometry")
        if not isinstance(geom, Mapping):
            continue  # features without geometry carry no footprint
        gtype = geom.get("type")
        coords = geom.get("coordinates")
        if gtype == "Polygon":
            rings = [coords[0] if isinstance(coords, list) and coords else None]
        elif gtype == "MultiPolygon":
            if not isinstance(coords, list) or not coords:
                raise MissionFileError("empty MultiPolygon", field=f"{field}.geometry")
            rings = [p[0] if isinstance(p, list) and p else None for p in coords]
        else:
            continue  # points, lines: not footprints
        height = _feature_height_m(props, default_height_m, level_height_m, field)
        name = str(props.get("name") or feat.get("id") or props.get("@id") or f"feature{i}")
        for j, ring in enumerate(rings):
            where = f"{field}.geometry.coordinates" + (f"[{j}]" if gtype == "MultiPolygon" else "")
            if ring is None:
                raise MissionFileError("polygon without an outer ring", field=where)
            fp = _ring_m(ring, origin, where)
            out.append(Building(fp, height, name if len(rings) == 1 else f"{name}#{j}"))
    return tuple(out)


def _cross2(u: FloatArray, v: FloatArray) -> FloatArray:
    """z of the cross product of 2-D vectors (np.cross on 2-D input is deprecated in NumPy 2)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _outline_parts(vertices_xy: FloatArray, faces: NDArray[np.int64]) -> list[FloatArray]:
    """Outer rings of the union of a body's projected triangles (walls project to nothing)."""
    tri = vertices_xy[faces]
    area2 = np.abs(_cross2(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]))
    tri = tri[area2 > 1e-9]
    if len(tri) == 0:
        return []
    union = shapely.union_all(shapely.polygons(np.concatenate([tri, tri[:, :1]], axis=1)))
    union = shapely.set_precision(union, 1e-6).simplify(1e-6)
    polys = list(union.geoms) if isinstance(union, MultiPolygon) else [union]
    out = []
    for p in polys:
        if isinstance(p, Polygon) and p.area > 1e-6:
            out.append(_ccw(np.asarray(p.exterior.coords, dtype=float)[:-1]))
    return out


UpAxis = Literal["y", "z"]

# glTF (x, y, z) -> ENU (x, -z, y): a rotation of +90 degrees about x (determinant +1)
_Y_UP_TO_ENU = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])


def mesh_up_axis(file_name: str) -> UpAxis:
    """The up axis a mesh file's format implies: y for glTF / GLB, z for the others."""
    return "y" if file_name.lower().endswith((".glb", ".gltf")) else "z"


def mesh_to_enu(
    loaded: trimesh.Trimesh | trimesh.Scene, *, up_axis: UpAxis = "z", unit_m: float = 1.0
) -> trimesh.Trimesh:
    """One mesh in ENU metres, z up, from what ``trimesh.load`` returned: a scene's node
    transforms applied (every instance baked in), Y-up rotated to z up, scaled by ``unit_m``
    metres per file unit. Raises ``ValueError`` when it holds no triangles."""
    if isinstance(loaded, trimesh.Scene):
        mesh = loaded.to_mesh()
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded.copy()
    else:
        raise ValueError(f"holds no triangle mesh (a {type(loaded).__name__})")
    if not len(mesh.faces):
        raise ValueError("holds no triangles")
    if not (math.isfinite(unit_m) and unit_m > 0):
        raise ValueError(f"unit must be a positive number of metres, got {unit_m!r}")
    if up_axis == "y":
        mesh.apply_transform(_Y_UP_TO_ENU)
    elif up_axis != "z":
        raise ValueError(f"up axis must be 'y' or 'z', got {up_axis!r}")
    if unit_m != 1.0:
        mesh.apply_scale(unit_m)
    return mesh


def buildings_from_mesh(
    mesh: trimesh.Trimesh, *, min_height_m: float = 1.0
) -> tuple[Building, ...]:
    """One building per connected body of ``mesh`` (ENU metres, z up) whose top is at least
    ``min_height_m`` (so a ground plane is dropped): its triangles as the ``solid``, the outline
    of its projection as the footprint and its highest vertex as the height."""
    out: list[Building] = []
    bodies = mesh.split(only_watertight=False) if len(mesh.faces) else []
    for k, body in enumerate(bodies):
        v = np.asarray(body.vertices, dtype=float)
        top = float(v[:, 2].max())
        if top < min_height_m:
            continue
        solid = Solid(v, np.asarray(body.faces, dtype=np.int64))
        for j, fp in enumerate(_outline_parts(v[:, :2], np.asarray(body.faces))):
            out.append(Building(fp, top, f"mesh{k}" + (f"#{j}" if j else ""), solid))
    return tuple(out)


def _extrude(fp: FloatArray, height_m: float) -> tuple[FloatArray, NDArray[np.int64]]:
    """Vertices and outward-facing triangles of one extruded CCW footprint."""
    n = len(fp)
    verts = np.concatenate([np.c_[fp, np.zeros(n)], np.c_[fp, np.full(n, height_m)]])
    i = np.arange(n)
    j = (i + 1) % n
    sides = np.concatenate([np.c_[i, j, j + n], np.c_[i, j + n, i + n]])
    tris = shapely.constrained_delaunay_triangles(Polygon(fp))
    lookup = {(float(x), float(y)): idx for idx, (x, y) in enumerate(fp)}
    caps = [
        [lookup[(float(x), float(y))] for x, y in np.asarray(t.exterior.coords)[:3]]
        for t in tris.geoms
    ]
    cap = np.asarray(caps, dtype=np.int64).reshape(-1, 3)
    a, b, c = fp[cap[:, 0]], fp[cap[:, 1]], fp[cap[:, 2]]
    cw = _cross2(b - a, c - a) < 0
    cap[cw] = cap[cw][:, [0, 2, 1]]  # every cap triangle counter-clockwise seen from above
    faces = np.concatenate([sides, cap + n, cap[:, ::-1]])
    return verts, faces


def prism_solid(building: Building) -> Solid:
    """A prism building's extrusion as a closed triangle body."""
    v, f = _extrude(_ccw(np.asarray(building.footprint_m, dtype=float)), float(building.height_m))
    return Solid(v, f)


def world_to_mesh(buildings: Iterable[Building]) -> trimesh.Trimesh:
    """Extrude every footprint into a closed prism (ENU metres, z up) in one mesh."""
    all_v, all_f, offset = [], [], 0
    for b in buildings:
        v, f = _extrude(_ccw(np.asarray(b.footprint_m, dtype=float)), float(b.height_m))
        all_v.append(v)
        all_f.append(f + offset)
        offset += len(v)
    if not all_v:
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64))
    return trimesh.Trimesh(np.concatenate(all_v), np.concatenate(all_f), process=False)
