"""PURE path smoothing: clamped cubic B-splines over the pigeons' control points, vectorised.

The spline's basis (and its first and second derivatives) is computed once per problem as an
(S, n) matrix; the samples of every pigeon are then one matrix product ``B @ ctrl`` -> (P, S, 3).
A clamped B-spline starts and ends on its end control points, stays in the convex hull of its
control polygon and never overshoots, so smoothing cannot add the length an interpolating spline
would. A ground start/goal adds a vertical segment (takeoff / landing) sampled at the same spacing.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.interpolate import BSpline

FloatArray = NDArray[np.float64]


def clamped_knots(n_ctrl: int, degree: int) -> FloatArray:
    inner = np.linspace(0.0, 1.0, n_ctrl - degree + 1)[1:-1]
    return np.concatenate([np.zeros(degree + 1), inner, np.ones(degree + 1)])


def basis_matrices(n_ctrl: int, n_samples: int, degree: int = 3) -> tuple[FloatArray, ...]:
    """(B, dB/du, d2B/du2), each (S, n_ctrl), for a clamped B-spline sampled at uniform u in [0, 1]."""
    k = min(degree, n_ctrl - 1)
    t = clamped_knots(n_ctrl, k)
    u = np.linspace(0.0, 1.0, n_samples)
    spl = BSpline(t, np.eye(n_ctrl), k, extrapolate=False)
    b0 = spl(u)
    b0[-1] = 0.0
    b0[-1, -1] = 1.0  # the right end of a clamped basis evaluates to NaN/0 with extrapolate off
    b1 = spl.derivative(1)(np.clip(u, 0.0, 1.0 - 1e-12))
    b2 = spl.derivative(2)(np.clip(u, 0.0, 1.0 - 1e-12)) if k >= 2 else np.zeros_like(b0)
    return np.nan_to_num(b0), np.nan_to_num(b1), np.nan_to_num(b2)


@dataclass(frozen=True, eq=False)
class Smoother:
    """Samples (P, n, 3) control points into smoothed paths; precomputed basis (see module doc)."""

    b0: FloatArray
    b1: FloatArray
    b2: FloatArray
    n_vertical_start: int  # samples on the vertical takeoff segment (0 if starting in the air)
    n_vertical_goal: int

    @classmethod
    def build(
        cls, n_ctrl: int, n_samples: int, n_vertical_start: int = 0, n_vertical_goal: int = 0
    ) -> Smoother:
        b0, b1, b2 = basis_matrices(n_ctrl, n_samples)
        return cls(b0, b1, b2, n_vertical_start, n_vertical_goal)

    @property
    def n_spline(self) -> int:
        return int(self.b0.shape[0])

    def spline(self, ctrl: FloatArray) -> FloatArray:
        return np.matmul(self.b0, ctrl)  # BLAS, batched over pigeons

    def full_path(self, ctrl: FloatArray, start_m: FloatArray, goal_m: FloatArray) -> FloatArray:
        """(P, Kv + S + Kg, 3): vertical takeoff from ``start_m``, the spline, vertical descent."""
        return self.with_columns(self.spline(ctrl), start_m, goal_m)

    def with_columns(self, sp: FloatArray, start_m: FloatArray, goal_m: FloatArray) -> FloatArray:
        """The spline samples (P, S, 3) with the vertical columns added (see ``full_path``)."""
        if not (self.n_vertical_start or self.n_vertical_goal):
            return sp
        n_p = sp.shape[0]
        out = np.empty((n_p, self.n_vertical_start + sp.shape[1] + self.n_vertical_goal, 3))
        a = self.n_vertical_start
        out[:, a : a + sp.shape[1]] = sp
        if a:
            f = np.arange(a) / a
            s0 = np.asarray(start_m, dtype=float)
            out[:, :a] = s0 + f[None, :, None] * (sp[:, :1] - s0)
        if self.n_vertical_goal:
            f = np.arange(1, self.n_vertical_goal + 1) / self.n_vertical_goal
            g = np.asarray(goal_m, dtype=float)
            out[:, a + sp.shape[1] :] = sp[:, -1:] + f[None, :, None] * (g - sp[:, -1:])
        return out

    def curvature(self, ctrl: FloatArray) -> FloatArray:
        """Curvature 1/m (P, S) of the spline: |r' x r''| / |r'|^3 (0 where r' vanishes)."""
        d1 = np.matmul(self.b1, ctrl)
        d2 = np.matmul(self.b2, ctrl)
        cx = d1[..., 1] * d2[..., 2] - d1[..., 2] * d2[..., 1]
        cy = d1[..., 2] * d2[..., 0] - d1[..., 0] * d2[..., 2]
        cz = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
        cr = np.sqrt(cx * cx + cy * cy + cz * cz)
        sp = np.sqrt(np.einsum("psk,psk->ps", d1, d1))
        return np.where(sp > 1e-9, cr / np.maximum(sp, 1e-9) ** 3, 0.0)


def control_points_world(smoother: Smoother, ctrl: FloatArray) -> FloatArray:
    """World positions (P, n, 3) of the control points (identity except in the route frame)."""
    if isinstance(smoother, RouteSmoother):
        return smoother.offsets_to_world(ctrl)
    return ctrl


@dataclass(frozen=True, eq=False)
class RouteSmoother(Smoother):
    """Route frame: the smoothed *offsets* (lateral, -, altitude) are added to a fixed reference
    route sampled by arclength. The route's corners are waypoints the autopilot turns at, so the
    spline's curvature is not checked in this frame (``curvature`` returns zeros)."""

    route_xy: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))  # (S, 2)
    normal_xy: FloatArray = field(default_factory=lambda: np.zeros((0, 2)))  # (S, 2)

    @classmethod
    def along(
        cls,
        route_m: FloatArray,
        n_ctrl: int,
        n_samples: int,
        n_vertical_start: int = 0,
        n_vertical_goal: int = 0,
    ) -> RouteSmoother:
        b0, b1, b2 = basis_matrices(n_ctrl, n_samples)
        r = np.asarray(route_m, dtype=float)[:, :2]
        cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(r, axis=0), axis=1))]
        s = np.linspace(0.0, cum[-1], n_samples)
        xy = np.stack([np.interp(s, cum, r[:, 0]), np.interp(s, cum, r[:, 1])], axis=-1)
        # normals from a moving average of the tangent, so offsets turn smoothly at corners
        t = np.gradient(xy, axis=0)
        k = max(n_samples // 200, 1)
        kernel = np.ones(2 * k + 1) / (2 * k + 1)
        t = np.stack(
            [np.convolve(np.pad(t[:, i], k, mode="edge"), kernel, "valid") for i in range(2)],
            axis=-1,
        )
        t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
        nrm = np.stack([-t[:, 1], t[:, 0]], axis=-1)
        return cls(b0, b1, b2, n_vertical_start, n_vertical_goal, xy, nrm)

    def spline(self, ctrl: FloatArray) -> FloatArray:
        return self.world_from_offsets(np.matmul(self.b0, ctrl))

    def world_from_offsets(self, off: FloatArray) -> FloatArray:
        """World samples (P, S, 3) of smoothed offsets (P, S, 3): lateral, -, altitude."""
        lat = off[..., 0]
        out = np.empty_like(off)
        # component by component: broadcasting into strided (..., :2) views is several times slower
        out[..., 0] = self.route_xy[:, 0] + self.normal_xy[:, 0] * lat
        out[..., 1] = self.route_xy[:, 1] + self.normal_xy[:, 1] * lat
        out[..., 2] = off[..., 2]
        return out

    def curvature(self, ctrl: FloatArray) -> FloatArray:
        return np.zeros((ctrl.shape[0], self.n_spline))

    def offsets_to_world(self, ctrl: FloatArray) -> FloatArray:
        n = ctrl.shape[1]
        knots = clamped_knots(n, min(3, n - 1))
        k = min(3, n - 1)
        greville = np.array([knots[i + 1 : i + k + 1].mean() for i in range(n)])
        idx = np.clip(np.round(greville * (self.n_spline - 1)).astype(int), 0, self.n_spline - 1)
        xy = self.route_xy[idx][None] + self.normal_xy[idx][None] * ctrl[..., 0:1]
        return np.concatenate([xy, ctrl[..., 2:3]], axis=-1)
