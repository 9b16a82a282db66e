"""PURE signed-distance kernels for vertical prisms, elementwise over NumPy arrays.

A prism is a 2D footprint (axis-aligned box, simple polygon or circle) extruded between a floor and
a ceiling. The 3D signed distance combines the horizontal signed distance ``d_h`` (negative inside
the footprint) and the vertical one ``d_v = max(floor - z, z - ceiling)``:
outside ``hypot(max(d_h, 0), max(d_v, 0))``, inside ``max(d_h, d_v)``. That is the exact Euclidean
distance to the prism outside and minus the distance to its surface inside, so it is 1-Lipschitz,
which ``query.segment_clearance`` relies on.

These functions hold no state; ``world.query`` gathers the per-prism parameters and calls them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def combine_3d(dh: FloatArray, dv: FloatArray) -> FloatArray:
    """Signed 3D distance from the horizontal and vertical signed distances (same shapes)."""
    oh = np.maximum(dh, 0.0)
    ov = np.maximum(dv, 0.0)
    return np.sqrt(oh * oh + ov * ov) + np.minimum(np.maximum(dh, dv), 0.0)


def vertical_sd(z: FloatArray, floor: FloatArray, ceiling: FloatArray) -> FloatArray:
    """Signed distance to the slab ``floor <= z <= ceiling`` (negative inside)."""
    return np.maximum(floor - z, z - ceiling)


def box_sd(
    x: FloatArray, y: FloatArray, cx: FloatArray, cy: FloatArray, hx: FloatArray, hy: FloatArray
) -> FloatArray:
    """Signed 2D distance to the axis-aligned box with centre ``(cx, cy)`` and half sizes ``(hx, hy)``.

    Also a lower bound of the signed distance to anything contained in the box (a footprint's
    bounding box), which is how the query prunes candidates before the exact polygon test.
    """
    qx = np.abs(x - cx) - hx
    qy = np.abs(y - cy) - hy
    ox = np.maximum(qx, 0.0)
    oy = np.maximum(qy, 0.0)
    return np.sqrt(ox * ox + oy * oy) + np.minimum(np.maximum(qx, qy), 0.0)


def circle_sd(
    x: FloatArray, y: FloatArray, cx: FloatArray, cy: FloatArray, r: FloatArray
) -> FloatArray:
    """Signed 2D distance to a disc."""
    return np.hypot(x - cx, y - cy) - r


def polygon_sd(
    x: FloatArray, y: FloatArray, a: FloatArray, e: FloatArray, inv_len2: FloatArray
) -> FloatArray:
    """Signed 2D distance from points ``(K,)`` to their polygons given as padded edges.

    ``a`` (K, E, 2) are edge start vertices, ``e`` (K, E, 2) edge vectors and ``inv_len2`` (K, E)
    ``1/|e|^2`` (0 for padding edges, which are points repeating a vertex: harmless for the
    minimum and never counted as a crossing). Inside by the even-odd crossing rule.
    """
    px = x[:, None] - a[..., 0]
    py = y[:, None] - a[..., 1]
    ex = e[..., 0]
    ey = e[..., 1]
    t = np.clip((px * ex + py * ey) * inv_len2, 0.0, 1.0)
    dx = px - t * ex
    dy = py - t * ey
    dist = np.sqrt(np.min(dx * dx + dy * dy, axis=1))
    # edge (a, a+e) crosses the horizontal ray to +x from the point
    straddle = (py < 0.0) != (py - ey < 0.0)
    # a huge ratio (subnormal ey) only arises where the edge does not straddle: masked below
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        x_cross = ex * (py / np.where(ey == 0.0, 1.0, ey))
    crossings = np.count_nonzero(straddle & (px < x_cross), axis=1)
    inside = (crossings & 1).astype(bool)
    return np.where(inside, -dist, dist)
