"""``plan.png`` and the before/after replanning figure (matplotlib, Agg backend, files only).

``plan_figure``: the top view (buildings shaded by height with a colour bar, wind zones with their
safety rings, no-fly zones hatched, each vehicle's flown path in its own colour with start/goal
markers and waypoints, the smoothed curve faint underneath), the altitude profile along each path
over the roofs beneath it, and the convergence curves (best cost vs evaluations, log scale).
``replan_figure``: old paths dashed, new paths solid, the pop-up zone, positions and new starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from gcs_planner.mission.model import Mission  # noqa: E402
from gcs_planner.planning.result import Plan  # noqa: E402
from gcs_planner.world.model import NoFlyZone, World  # noqa: E402
from gcs_planner.world.query import PrismSet  # noqa: E402

FloatArray = NDArray[np.float64]
COLOURS = ["#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#17becf", "#e377c2", "#8c564b"]


def _draw_world(
    ax: plt.Axes, world: World, fig: Figure, extra_zones: Sequence[NoFlyZone] = ()
) -> None:
    if world.buildings:
        h = np.array([b.height_m for b in world.buildings])
        pc = PolyCollection(
            [b.footprint_m for b in world.buildings],
            array=h,
            cmap="Greys",
            edgecolors="none",
            linewidths=0,
            zorder=1,
        )
        pc.set_clim(0, max(float(h.max()), 1.0) * 1.15)
        ax.add_collection(pc)
        cb = fig.colorbar(pc, ax=ax, fraction=0.035, pad=0.01)
        cb.set_label("building height (m)")
    for z in world.wind_zones:
        c = np.asarray(z.center_m, dtype=float)
        ax.add_patch(Circle(c, z.radius_m, color="#4c72b0", alpha=0.35, zorder=2, lw=0))
        ax.add_patch(
            Circle(
                c, z.radius_m + z.safety_m, fill=False, ls=":", color="#4c72b0", lw=1.0, zorder=2
            )
        )
        ax.annotate(
            z.name or "wind", c, color="#274a7a", fontsize=7, ha="center", va="center", zorder=6
        )
    for z in (*world.no_fly_zones, *extra_zones):
        ax.add_patch(
            Polygon(
                z.outline_m(),
                closed=True,
                facecolor="#e8b0b0",
                edgecolor="#a02020",
                hatch="///",
                alpha=0.8,
                lw=1.2,
                zorder=3,
            )
        )
        cx, cy = np.asarray(z.outline_m()).mean(axis=0)
        ax.annotate(
            z.name, (cx, cy), color="#7a1010", fontsize=8, ha="center", weight="bold", zorder=6
        )


def _frame(ax: plt.Axes, world: World) -> None:
    lo, hi = np.asarray(world.bounds_min_m), np.asarray(world.bounds_max_m)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")


def roofs_under(world: World, points_m: FloatArray, prisms: PrismSet | None = None) -> FloatArray:
    """Roof height (K,) of the building under each point's footprint (0 over streets)."""
    out = np.zeros(len(points_m))
    if not world.buildings:
        return out
    ps = prisms or PrismSet.from_buildings(world.buildings)
    p = np.array(points_m, dtype=float)
    p[:, 2] = 0.5
    ip, ib, _ = ps.near_pairs(p, 0.0)
    h = np.array([b.height_m for b in world.buildings])
    np.maximum.at(out, ip, h[ib])
    return out


def _densify(w: FloatArray, step_m: float) -> tuple[FloatArray, FloatArray]:
    seg = np.linalg.norm(np.diff(w, axis=0), axis=1)
    cum = np.r_[0.0, np.cumsum(seg)]
    s = np.linspace(0.0, cum[-1], max(int(cum[-1] / step_m) + 2, 2))
    return s, np.stack([np.interp(s, cum, w[:, k]) for k in range(3)], axis=-1)


def plan_figure(mission: Mission, plan: Plan, *, title: str | None = None) -> Figure:
    world = mission.world
    fig = plt.figure(figsize=(17, 9.5), dpi=110)
    gs = fig.add_gridspec(
        2, 2, width_ratios=[1.35, 1.0], height_ratios=[1, 1], wspace=0.16, hspace=0.28
    )
    ax = fig.add_subplot(gs[:, 0])
    _draw_world(ax, world, fig)
    prisms = PrismSet.from_buildings(world.buildings) if world.buildings else None
    axp = fig.add_subplot(gs[0, 1])
    axc = fig.add_subplot(gs[1, 1])
    s = mission.planner
    span = float(np.max(np.asarray(world.bounds_max_m[:2]) - world.bounds_min_m[:2]))
    for k, vp in enumerate(plan.vehicles):
        col = COLOURS[k % len(COLOURS)]
        w = np.asarray(vp.waypoints_m)
        if len(vp.smoothed_m):
            ax.plot(
                vp.smoothed_m[:, 0],
                vp.smoothed_m[:, 1],
                color=col,
                lw=0.8,
                alpha=0.35,
                ls="--",
                zorder=4,
            )
        ax.plot(
            w[:, 0],
            w[:, 1],
            color=col,
            lw=2.0,
            zorder=5,
            label=f"{vp.name}: {vp.length_m / 1000:.2f} km @ {vp.cruise_speed_mps:.1f} m/s",
        )
        ax.plot(w[1:-1, 0], w[1:-1, 1], "o", color=col, ms=3.0, mec="white", mew=0.5, zorder=6)
        ax.plot(*w[0, :2], "^", color=col, ms=11, mec="black", mew=0.8, zorder=7)
        ax.plot(*w[-1, :2], "*", color=col, ms=16, mec="black", mew=0.8, zorder=7)
        # altitude profile with the roofs underneath
        dist, pts = _densify(w, max(span / 2000.0, 1.0))
        roofs = roofs_under(world, pts, prisms)
        axp.fill_between(dist / 1000, roofs, step="mid", color=col, alpha=0.18, lw=0)
        axp.plot(dist / 1000, pts[:, 2], color=col, lw=1.8, label=vp.name)
        # convergence
        if len(vp.convergence):
            xe = (
                vp.convergence_evaluations
                if len(vp.convergence_evaluations)
                else np.arange(len(vp.convergence))
            )
            axc.semilogy(
                np.maximum(xe, 1),
                vp.convergence,
                color=col,
                lw=1.6,
                label=f"{vp.name} (final {vp.cost:.3f})",
            )
    axp.axhspan(s.altitude_min_m, s.altitude_max_m, color="#2ca02c", alpha=0.05, zorder=0)
    for y in (s.altitude_min_m, s.altitude_max_m):
        axp.axhline(y, color="#2ca02c", ls=":", lw=1)
    axp.set_xlabel("distance along the flown path (km)")
    axp.set_ylabel("altitude (m)")
    axp.set_title("altitude profile over the roofs beneath each path (shaded)", fontsize=10)
    axp.legend(fontsize=8, loc="lower center", ncol=len(plan.vehicles))
    axp.set_ylim(0, max(s.altitude_max_m * 1.1, 10))
    axc.set_xlabel("cost evaluations")
    axc.set_ylabel("best cost (log)")
    axc.set_title("convergence (feasible costs are below the penalty plateau)", fontsize=10)
    axc.grid(True, which="both", alpha=0.25)
    axc.legend(fontsize=8)
    _frame(ax, world)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    head = title or (
        f"{mission.name}: {plan.algorithm}, seed {plan.seed}, {plan.evaluations} evaluations - "
        f"arrival {plan.arrival_time_s:.0f} s, min separation {plan.min_separation_m:.0f} m"
    )
    ax.set_title(head, fontsize=11)
    return fig


def write_plan_png(path: str | Path, mission: Mission, plan: Plan, **kw: object) -> None:
    fig = plan_figure(mission, plan, **kw)  # type: ignore[arg-type]
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)


def replan_figure(
    mission: Mission,
    before: Plan,
    after: Plan,
    zone: NoFlyZone,
    *,
    positions_m: dict[int, FloatArray] | None = None,
    new_starts_m: dict[int, FloatArray] | None = None,
    title: str | None = None,
) -> Figure:
    """Before (dashed) and after (solid) a pop-up no-fly zone; triangles: where the vehicles
    were, stars: the new starts one turning radius ahead (paper Figs. 4-5)."""
    world = mission.world
    fig, ax = plt.subplots(figsize=(11, 9.5), dpi=110)
    _draw_world(ax, world, fig, extra_zones=[zone] if zone not in world.no_fly_zones else [])
    for k, vp in enumerate(before.vehicles):
        col = COLOURS[k % len(COLOURS)]
        w = np.asarray(vp.waypoints_m)
        ax.plot(w[:, 0], w[:, 1], color=col, lw=1.4, ls="--", alpha=0.8, zorder=4)
        try:
            new = after.vehicle(vp.sysid)
        except KeyError:
            continue
        wn = np.asarray(new.waypoints_m)
        ax.plot(
            wn[:, 0],
            wn[:, 1],
            color=col,
            lw=2.2,
            zorder=5,
            label=f"{vp.name}: {new.length_m / 1000:.2f} km to go @ {new.cruise_speed_mps:.1f} m/s",
        )
        ax.plot(*wn[-1, :2], "*", color=col, ms=15, mec="black", mew=0.8, zorder=7)
        if positions_m and vp.sysid in positions_m:
            ax.plot(*positions_m[vp.sysid][:2], "^", color="#ff66cc", ms=12, mec="black", zorder=8)
        if new_starts_m and vp.sysid in new_starts_m:
            ax.plot(*new_starts_m[vp.sysid][:2], "P", color="#1f3fff", ms=12, mec="white", zorder=8)
    _frame(ax, world)
    ax.legend(loc="upper left", fontsize=8, framealpha=0.9)
    ax.set_title(
        title or f"replanning around {zone.name!r}: dashed before, solid after", fontsize=11
    )
    return fig


def write_replan_png(
    path: str | Path, mission: Mission, before: Plan, after: Plan, zone: NoFlyZone, **kw: object
) -> None:
    fig = replan_figure(mission, before, after, zone, **kw)  # type: ignore[arg-type]
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
