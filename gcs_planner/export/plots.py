"""``plan.png`` and the before/after replanning figure (matplotlib, Agg backend, files only).

``plan_figure``: the top view (buildings shaded by height with a colour bar, wind zones with their
safety rings, no-fly zones hatched, each vehicle's flown path in its own colour with start/goal
markers and waypoints, the smoothed curve faint underneath), the altitude profile along each path
over the roofs beneath it, and the optimiser's progress: each vehicle's best cost against evaluations
as the percentage below its best seed, with where the landmark stage and the polish begin.
``replan_figure``: old paths dashed, new paths solid, the pop-up zone, positions and new starts.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.artist import Artist  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.legend import Legend  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Patch, Polygon  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from gcs_planner.mission.model import Mission  # noqa: E402
from gcs_planner.planning.result import Plan  # noqa: E402
from gcs_planner.world.model import NoFlyZone, World  # noqa: E402
from gcs_planner.world.query import PrismSet  # noqa: E402

FloatArray = NDArray[np.float64]
# One colour per vehicle, 20 before any repeats: the first eight are matplotlib's tab10 hues, the
# rest were picked greedily to keep every pair at least 27 CIE76 Delta-E apart (no greys, no colour
# so light it vanishes on white); tests/unit/test_plots.py checks both.
COLOURS = [
    "#d62728", "#1f77b4", "#2ca02c", "#ff7f0e", "#9467bd", "#17becf", "#e377c2", "#8c564b",
    "#2929cc", "#ccb829", "#006640", "#000d66", "#cc29cc", "#660040", "#666600", "#f0027f",
    "#ff9896", "#f2aa61", "#29cca3", "#660000",
]  # fmt: skip
NO_FLY_STYLE: dict[str, Any] = dict(
    facecolor="#e8b0b0", edgecolor="#a02020", hatch="///", alpha=0.8, lw=1.2
)
WIND_COLOUR = "#4c72b0"


def vehicle_colour(k: int) -> str:
    """The colour of the k-th vehicle (0-based); distinct for the first 20."""
    return COLOURS[k % len(COLOURS)]


def _draw_world(
    ax: plt.Axes, world: World, fig: Figure, extra_zones: Sequence[NoFlyZone] = ()
) -> list[Artist]:
    """Buildings (with a horizontal height colour bar under the map), wind zones, no-fly zones;
    returns legend handles for the kinds of thing drawn."""
    handles: list[Artist] = []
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
        # under the map, not beside it: beside, its label reads as the next panel's y-label
        cb = fig.colorbar(pc, ax=ax, orientation="horizontal", fraction=0.035, pad=0.07)
        cb.set_label("building height (m), shade of each footprint")
        handles.append(Patch(facecolor="#8c8c8c", label="building (shade: height)"))
    for z in world.wind_zones:
        c = (float(z.center_m[0]), float(z.center_m[1]))
        ax.add_patch(Circle(c, z.radius_m, color=WIND_COLOUR, alpha=0.35, zorder=2, lw=0))
        ax.add_patch(
            Circle(
                c, z.radius_m + z.safety_m, fill=False, ls=":", color=WIND_COLOUR, lw=1.0, zorder=2
            )
        )
        ax.annotate(
            z.name or "wind", c, color="#274a7a", fontsize=7, ha="center", va="center", zorder=6
        )
    if world.wind_zones:
        handles.append(Patch(color=WIND_COLOUR, alpha=0.35, lw=0, label="wind zone"))
        handles.append(
            Line2D([], [], color=WIND_COLOUR, ls=":", lw=1.0, label="wind zone safety ring")
        )
    zones = (*world.no_fly_zones, *extra_zones)
    for nz in zones:
        ax.add_patch(Polygon(nz.outline_m(), closed=True, zorder=3, **NO_FLY_STYLE))
        cx, cy = np.asarray(nz.outline_m()).mean(axis=0)
        ax.annotate(
            nz.name, (cx, cy), color="#7a1010", fontsize=8, ha="center", weight="bold", zorder=6
        )
    if zones:
        handles.append(Patch(label="no-fly zone", **NO_FLY_STYLE))
    return handles


def _marker(marker: str, label: str, ms: float, **kw: Any) -> Line2D:
    """A legend entry for a marker drawn in each vehicle's colour (shown in grey)."""
    style: dict[str, Any] = dict(color="#777777", mec="black", mew=0.8, ls="none")
    style.update(kw)
    return Line2D([], [], marker=marker, ms=ms, label=label, **style)


def _two_legends(ax: plt.Axes, vehicles: list[Artist], symbols: list[Artist]) -> None:
    """Left of the map, outside it (so nothing drawn is covered, whatever the team size): the
    vehicles at the top (columns of ten), what the symbols mean at the bottom."""
    first = ax.legend(
        handles=vehicles,
        loc="upper right",
        bbox_to_anchor=(-0.1, 1.0),
        fontsize=7 if len(vehicles) > 8 else 8,
        ncol=max(1, -(-len(vehicles) // 10)),
        title="vehicles",
        title_fontsize=8,
    )
    ax.add_artist(first)
    ax.legend(
        handles=symbols,
        loc="lower right",
        bbox_to_anchor=(-0.1, 0.0),
        fontsize=7,
        title="symbols",
        title_fontsize=8,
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
    world_handles = _draw_world(ax, world, fig)
    prisms = PrismSet.from_buildings(world.buildings) if world.buildings else None
    axp = fig.add_subplot(gs[0, 1])
    axc = fig.add_subplot(gs[1, 1])
    s = mission.planner
    plateau = penalty_plateau(mission, plan)
    iters = tuple(
        int(plan.settings.get(k, getattr(s, k)))  # type: ignore[call-overload]
        for k in ("iterations_geomagnetic", "iterations_landmark")
    )
    marks: dict[float, str] = {}
    span = float(np.max(np.asarray(world.bounds_max_m[:2]) - world.bounds_min_m[:2]))
    vehicle_lines: list[Artist] = []
    for k, vp in enumerate(plan.vehicles):
        col = vehicle_colour(k)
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
        (line,) = ax.plot(
            w[:, 0],
            w[:, 1],
            color=col,
            lw=2.0,
            zorder=5,
            label=f"{vp.name}: {vp.length_m / 1000:.2f} km @ {vp.cruise_speed_mps:.1f} m/s",
        )
        vehicle_lines.append(line)
        ax.plot(w[1:-1, 0], w[1:-1, 1], "o", color=col, ms=3.0, mec="white", mew=0.5, zorder=6)
        ax.plot(*w[0, :2], "^", color=col, ms=11, mec="black", mew=0.8, zorder=7)
        ax.plot(*w[-1, :2], "*", color=col, ms=16, mec="black", mew=0.8, zorder=7)
        # altitude profile with the roofs underneath
        dist, pts = _densify(w, max(span / 2000.0, 1.0))
        roofs = roofs_under(world, pts, prisms)
        axp.fill_between(dist / 1000, roofs, step="mid", color=col, alpha=0.18, lw=0)
        axp.plot(dist / 1000, pts[:, 2], color=col, lw=1.8, label=vp.name)
        # convergence: what the optimiser gained over its seeded swarm
        if len(vp.convergence) > 1:
            _progress_curve(axc, vp, plateau, iters, col, marks)
    axp.axhspan(s.altitude_min_m, s.altitude_max_m, color="#2ca02c", alpha=0.05, zorder=0)
    for y in (s.altitude_min_m, s.altitude_max_m):
        axp.axhline(y, color="#2ca02c", ls=":", lw=1)
    axp.set_xlabel("distance along the flown path (km)")
    axp.set_ylabel("altitude (m)")
    axp.set_title("altitude profile over the roofs beneath each path (shaded)", fontsize=10)
    profile_extra = [
        Patch(color="#777777", alpha=0.3, lw=0, label="roofs beneath (path colour)"),
        Line2D(
            [],
            [],
            color="#2ca02c",
            ls=":",
            lw=1,
            label=f"altitude band {s.altitude_min_m:g}-{s.altitude_max_m:g} m",
        ),
    ]
    n = len(plan.vehicles)
    # up to 8 vehicles each gets an entry here too; more are told apart by the map's legend
    per_vehicle = axp.get_legend_handles_labels()[0] if n <= 8 else []
    axp.legend(
        handles=[*per_vehicle, *profile_extra],
        title=None if per_vehicle else "path colours as in the map",
        title_fontsize=7,
        fontsize=7,
        loc="lower center",
        ncol=min(len(per_vehicle) + 2, 4),
    )
    axp.set_ylim(0, max(s.altitude_max_m * 1.1, 10))
    axc.set_xlabel("cost evaluations (of that vehicle's last optimisation)")
    axc.set_ylabel("best cost below the best seed (%)")
    axc.set_title("optimiser's progress over its seeded swarm (0 % = the best seed)", fontsize=10)
    axc.grid(True, alpha=0.25)
    for k, (e, label) in enumerate(sorted(marks.items())):
        axc.axvline(e, color="#555555", ls=":", lw=1.0)
        axc.annotate(
            label,
            (e, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(-3, -10 - 10 * k),
            textcoords="offset points",
            ha="right",
            fontsize=7,
            color="#555555",
        )
    axc.legend(fontsize=7 if n > 8 else 8, ncol=max(1, -(-n // 10)), loc="lower right")
    _frame(ax, world)
    symbols = [
        _marker("^", "start", 9),
        _marker("*", "goal", 12),
        _marker("o", "waypoint", 4, mec="white", mew=0.5),
        Line2D([], [], color="#777777", lw=2.0, label="flown path (waypoint legs)"),
        Line2D([], [], color="#777777", lw=0.8, alpha=0.6, ls="--", label="smoothed B-spline"),
        *world_handles,
    ]
    _two_legends(ax, vehicle_lines, symbols)
    head = title or (
        f"{mission.name}: {plan.algorithm}, seed {plan.seed}, {plan.evaluations} evaluations - "
        f"arrival {plan.arrival_time_s:.0f} s, min separation {plan.min_separation_m:.0f} m"
    )
    ax.set_title(head, fontsize=11)
    return fig


def _save(fig: Figure, path: str | Path) -> None:
    """Save with a tight box that includes every legend (those outside the axes too)."""
    legends = [a for ax in fig.axes for a in ax.get_children() if isinstance(a, Legend)]
    fig.savefig(path, bbox_inches="tight", bbox_extra_artists=legends)
    plt.close(fig)


def penalty_plateau(mission: Mission, plan: Plan) -> float:
    """The cost above which a path is infeasible (``PathCost.bound``: every feasible cost is
    below it, every infeasible one above it plus one)."""
    st = plan.settings
    eps = float(st.get("epsilon_m", 0.5))  # type: ignore[arg-type]
    k1, k2, k3 = (float(st.get(k, 1.0)) for k in ("k1", "k2", "k3"))  # type: ignore[arg-type]
    nb = max(len(mission.world.buildings), 1)
    nw = max(len(mission.world.wind_zones), 1)
    return k1 * nb / eps + k2 * nw / eps + k3


def _progress_curve(
    axc: Any,
    vp: Any,
    plateau: float,
    iters: tuple[int, ...],
    col: Any,
    marks: dict[float, str],
) -> None:
    """One vehicle's best cost against evaluations as the percentage below its best seed (the
    first feasible best when the seeds were all infeasible), with where the stages end."""
    c = np.asarray(vp.convergence, dtype=float)
    e = (
        np.asarray(vp.convergence_evaluations, dtype=float)
        if len(vp.convergence_evaluations)
        else np.arange(len(c), dtype=float)
    )
    ok = np.flatnonzero(c < plateau)
    if not ok.size:  # a separation replan kept for its legs (vehicle_path.legs_pass): no curve
        axc.plot(
            [], [], color=col, lw=1.6, label=f"{vp.name}: no feasible spline; its flown legs pass"
        )
        return
    i0 = int(ok[0])
    ref = c[i0]
    gain = 100.0 * (ref - c) / abs(ref)
    label = f"{vp.name}: {ref:.3f} -> {c[-1]:.3f} ({gain[-1]:.2f} % below the best seed)"
    if i0 > 0:
        label += f"; feasible after {int(e[i0])} evaluations"
    axc.step(e[i0:], gain[i0:], where="post", color=col, lw=1.6, label=label)
    # history: the seeds, one point per geomagnetic then per landmark iteration, then the polish
    n1, n2 = iters
    if len(c) >= n1 + n2 + 2:
        marks.setdefault(float(e[n1]), "geomagnetic stage ends")
        marks.setdefault(float(e[n1 + n2]), "landmark ends, polish")


def write_plan_png(path: str | Path, mission: Mission, plan: Plan, **kw: Any) -> None:
    _save(plan_figure(mission, plan, **kw), path)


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
    fig, ax = plt.subplots(figsize=(11, 10.5), dpi=110)
    extra = [zone] if zone not in world.no_fly_zones else []
    world_handles = _draw_world(ax, world, fig, extra_zones=extra)
    vehicle_lines: list[Artist] = []
    for k, vp in enumerate(before.vehicles):
        col = vehicle_colour(k)
        w = np.asarray(vp.waypoints_m)
        ax.plot(w[:, 0], w[:, 1], color=col, lw=1.4, ls="--", alpha=0.8, zorder=4)
        try:
            new = after.vehicle(vp.sysid)
        except KeyError:
            continue
        wn = np.asarray(new.waypoints_m)
        (line,) = ax.plot(
            wn[:, 0],
            wn[:, 1],
            color=col,
            lw=2.2,
            zorder=5,
            label=f"{vp.name}: {new.length_m / 1000:.2f} km to go @ {new.cruise_speed_mps:.1f} m/s",
        )
        vehicle_lines.append(line)
        ax.plot(*wn[-1, :2], "*", color=col, ms=15, mec="black", mew=0.8, zorder=7)
        if positions_m and vp.sysid in positions_m:
            ax.plot(*positions_m[vp.sysid][:2], "^", color="#ff66cc", ms=12, mec="black", zorder=8)
        if new_starts_m and vp.sysid in new_starts_m:
            ax.plot(*new_starts_m[vp.sysid][:2], "P", color="#1f3fff", ms=12, mec="white", zorder=8)
    _frame(ax, world)
    symbols = [
        Line2D([], [], color="#777777", lw=1.4, ls="--", label="path before the zone"),
        Line2D([], [], color="#777777", lw=2.2, label="path after the zone"),
        _marker("*", "goal", 12),
    ]
    if positions_m:
        symbols.append(_marker("^", "where the vehicle was", 9, color="#ff66cc"))
    if new_starts_m:
        symbols.append(
            _marker("P", "new start (a turn radius ahead)", 9, color="#1f3fff", mec="white")
        )
    _two_legends(ax, vehicle_lines, [*symbols, *world_handles])
    ax.set_title(
        title or f"replanning around {zone.name!r}: dashed before, solid after", fontsize=11
    )
    return fig


def write_replan_png(
    path: str | Path, mission: Mission, before: Plan, after: Plan, zone: NoFlyZone, **kw: Any
) -> None:
    _save(replan_figure(mission, before, after, zone, **kw), path)
