"""Input-size guards: the planner refuses work whose size follows from its input before it
allocates anything for it.

Grid cells, path samples and corridor nodes all scale with distances in the input (a zone's
radius, a start far from the city, the world's bounds). Positions and zones must lie within
``MAX_OUTSIDE_BOUNDS_M`` of the world's bounds, and a grid may hold at most ``MAX_GRID_CELLS``
cells; anything bigger is a :class:`WorkTooLargeError` with a one-line reason, not an allocation the
host cannot satisfy. Pure: no I/O.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import NDArray

from gcs_planner.errors import GcsPlannerError
from gcs_planner.world.model import NoFlyZone, World

MAX_OUTSIDE_BOUNDS_M = 10_000.0
MAX_GRID_CELLS = 8_000_000
MAX_PATH_M = 1_000_000.0  # sampled paths (clearance checks) longer than this are refused


class WorkTooLargeError(GcsPlannerError):
    """The input would make the planner's work (memory, time) unbounded; nothing was allocated."""


def check_points(world: World, points_m: NDArray[np.float64], what: str) -> None:
    """Every (x, y[, z]) of ``points_m`` finite and within the margin of the world's bounds."""
    p = np.asarray(points_m, dtype=float).reshape(-1, np.shape(points_m)[-1])[:, :2]
    lo = np.asarray(world.bounds_min_m[:2], dtype=float) - MAX_OUTSIDE_BOUNDS_M
    hi = np.asarray(world.bounds_max_m[:2], dtype=float) + MAX_OUTSIDE_BOUNDS_M
    if not np.all(np.isfinite(p)) or np.any(p < lo) or np.any(p > hi):
        raise WorkTooLargeError(
            f"{what} lies more than {MAX_OUTSIDE_BOUNDS_M:.0f} m outside the world's bounds "
            "(or is not finite): refusing to plan over that extent"
        )


def check_zones(world: World, zones: Iterable[NoFlyZone]) -> None:
    for z in zones:
        if z.radius_m is not None and not np.isfinite(z.radius_m):
            raise WorkTooLargeError(f"no-fly zone '{z.name}' has a radius that is not finite")
        check_points(world, z.outline_m(), f"no-fly zone '{z.name}'")


def check_grid(nx: float, ny: float, what: str) -> None:
    """A grid of nx x ny cells is small enough to allocate."""
    if not (np.isfinite(nx) and np.isfinite(ny)) or nx * ny > MAX_GRID_CELLS:
        raise WorkTooLargeError(
            f"{what} would need {nx:.3g} x {ny:.3g} cells (at most {MAX_GRID_CELLS:,}): "
            "refusing to allocate it"
        )


def check_path(points_m: NDArray[np.float64], what: str) -> None:
    """A polyline short (and finite) enough to sample along."""
    p = np.asarray(points_m, dtype=float)
    length = float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))) if len(p) > 1 else 0.0
    if not np.all(np.isfinite(p)) or not length <= MAX_PATH_M:
        raise WorkTooLargeError(
            f"{what} is {length:.3g} m long (at most {MAX_PATH_M:.0f} m, finite): refusing to "
            "sample it"
        )
