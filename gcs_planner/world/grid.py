"""PURE uniform 2D bucket grid over axis-aligned boxes, padded so a lookup is one gather.

``BucketGrid.build`` assigns each box, grown by a radius, to every cell it overlaps; a cell's row
of ``table`` lists those boxes and is padded with ``pad`` (the caller's far-away dummy), as is the
extra last row used for points outside the grid. ``candidates(x, y)`` then returns ``(N, Kmax)``
ids in one vectorised step; every box within the radius of a point is among its candidates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
MAX_CELLS = 4_000_000  # cells grow beyond the requested size rather than exceed this


@dataclass(frozen=True)
class BucketGrid:
    x0: float
    y0: float
    cell_m: float
    nx: int
    ny: int
    table: NDArray[np.int32]  # (nx * ny + 1, kmax); last row: empty (points outside the grid)

    @property
    def kmax(self) -> int:
        return int(self.table.shape[1])

    @classmethod
    def build(
        cls, lo: FloatArray, hi: FloatArray, radius_m: float, cell_m: float, pad: int
    ) -> BucketGrid:
        """Grid of boxes ``lo``..``hi`` ((n, 2) corners) grown by ``radius_m``."""
        n = len(lo)
        lo = np.asarray(lo, dtype=float) - radius_m
        hi = np.asarray(hi, dtype=float) + radius_m
        if n == 0:
            lo = hi = np.zeros((1, 2))
        x0, y0 = lo.min(axis=0)
        span = np.maximum(hi.max(axis=0) - lo.min(axis=0), 1e-6)
        cell = max(cell_m, math.sqrt(float(span[0] * span[1]) / MAX_CELLS))
        nx, ny = (int(v) for v in np.ceil(span / cell) + 1)
        ix0 = np.floor((lo[:n, 0] - x0) / cell).astype(np.int64)
        iy0 = np.floor((lo[:n, 1] - y0) / cell).astype(np.int64)
        ix1 = np.minimum(np.floor((hi[:n, 0] - x0) / cell).astype(np.int64), nx - 1)
        iy1 = np.minimum(np.floor((hi[:n, 1] - y0) / cell).astype(np.int64), ny - 1)
        wy = iy1 - iy0 + 1
        counts = (ix1 - ix0 + 1) * wy
        # one (box, cell) pair per overlap, then ranked within each cell to fill the padded rows
        box = np.repeat(np.arange(n), counts)
        local = np.arange(box.size) - np.repeat(np.cumsum(counts) - counts, counts)
        cells = (ix0[box] + local // wy[box]) * ny + (iy0[box] + local % wy[box])
        order = np.argsort(cells, kind="stable")
        cells, box = cells[order], box[order]
        per_cell = np.bincount(cells, minlength=nx * ny)
        kmax = max(int(per_cell.max(initial=0)), 1)
        rank = np.arange(cells.size) - np.repeat(np.cumsum(per_cell) - per_cell, per_cell)
        table = np.full((nx * ny + 1, kmax), pad, dtype=np.int32)
        table[cells, rank] = box
        return cls(float(x0), float(y0), float(cell), nx, ny, table)

    def candidates(self, x: FloatArray, y: FloatArray) -> NDArray[np.int32]:
        """``(N, Kmax)`` box ids (padded) for points ``x, y`` (N,)."""
        ix = np.floor((x - self.x0) / self.cell_m)
        iy = np.floor((y - self.y0) / self.cell_m)
        ok = (ix >= 0) & (ix < self.nx) & (iy >= 0) & (iy < self.ny)
        cell = np.where(ok, ix * self.ny + iy, self.nx * self.ny).astype(np.intp)
        return self.table[cell]
