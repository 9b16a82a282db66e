"""The before/after replanning figure (like the paper's Fig. 5), drawn from a daemon run.

Left: the plan as launched, with the pop-up zone where it appeared. Right: what was flown (the
telemetry tracks), the replanned remaining paths and the zone. Top views in ENU metres.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Circle, Patch  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from gcs_planner.export.plots import COLOURS  # noqa: E402
from gcs_planner.planning.result import Plan  # noqa: E402
from gcs_planner.world.model import NoFlyZone, World  # noqa: E402

_COLOURS = COLOURS  # one colour per vehicle across every figure the project writes


def _world(ax: plt.Axes, world: World) -> None:
    for b in world.buildings:
        ax.add_patch(
            MplPolygon(np.asarray(b.footprint_m), closed=True, fc="0.75", ec="0.55", lw=0.4)
        )
    for w in world.wind_zones:
        ax.add_patch(
            Circle(tuple(w.center_m), w.radius_m, fc="#9ecae1", ec="#3182bd", alpha=0.5, lw=0.8)
        )


def _zone(ax: plt.Axes, z: NoFlyZone, label: bool) -> None:
    kw = dict(
        fc="#fb6a4a", ec="#a50f15", alpha=0.45, lw=1.2, label=f"no-fly: {z.name}" if label else None
    )
    if z.is_circle:
        ax.add_patch(Circle(tuple(z.center_m), z.radius_m, **kw))  # type: ignore[arg-type]
    else:
        ax.add_patch(MplPolygon(np.asarray(z.polygon_m), closed=True, **kw))  # type: ignore[arg-type]


def replan_figure(
    path: Path,
    world: World,
    initial: Plan,
    final: Plan,
    zones: Sequence[NoFlyZone],
    tracks: dict[int, np.ndarray],
    replan_points: dict[int, np.ndarray] | None = None,
    title: str = "",
) -> Path:
    """Write the two-panel figure to ``path`` (PNG) and return it."""
    fig, axes = plt.subplots(1, 2, figsize=(13, 6.3), sharex=True, sharey=True)
    lo, hi = np.asarray(world.bounds_min_m), np.asarray(world.bounds_max_m)
    for ax, heading in zip(
        axes, ("planned at launch", "flown, with the replanned paths"), strict=True
    ):
        _world(ax, world)
        ax.set_title(heading)
        ax.set_aspect("equal")
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_xlabel("east (m)")
    axes[0].set_ylabel("north (m)")
    vehicle_lines = []
    for i, vp in enumerate(initial.vehicles):
        c = _COLOURS[i % len(_COLOURS)]
        w = np.asarray(vp.waypoints_m)
        (line,) = axes[0].plot(w[:, 0], w[:, 1], "-", color=c, lw=1.8, label=vp.name)
        vehicle_lines.append(line)
        axes[0].plot(w[0, 0], w[0, 1], "o", color=c)
        axes[0].plot(w[-1, 0], w[-1, 1], "*", color=c, ms=12)
        axes[1].plot(w[:, 0], w[:, 1], ":", color=c, lw=1.0, alpha=0.8)
    for i, vp in enumerate(final.vehicles):
        c = _COLOURS[i % len(_COLOURS)]
        w = np.asarray(vp.waypoints_m)
        axes[1].plot(w[:, 0], w[:, 1], "--", color=c, lw=1.6)
        tr = tracks.get(vp.sysid)
        if tr is not None and len(tr):
            axes[1].plot(tr[:, 0], tr[:, 1], "-", color=c, lw=2.2, alpha=0.9)
        if replan_points and vp.sysid in replan_points:
            p = replan_points[vp.sysid]
            axes[1].plot(p[0], p[1], "x", color="k", ms=9, mew=2)
    for z in zones:
        _zone(axes[0], z, label=False)
        _zone(axes[1], z, label=False)
    grey = "#777777"
    common = [
        Patch(fc="0.75", ec="0.55", lw=0.4, label="building"),
        *(
            [Patch(fc="#9ecae1", ec="#3182bd", alpha=0.5, label="wind zone")]
            if world.wind_zones
            else []
        ),
        *([Patch(fc="#fb6a4a", ec="#a50f15", alpha=0.45, label="no-fly zone")] if zones else []),
    ]
    left = [
        Line2D([], [], color=grey, marker="o", ls="none", label="start"),
        Line2D([], [], color=grey, marker="*", ms=12, ls="none", label="goal"),
        Line2D([], [], color=grey, lw=1.8, label="planned path"),
        *common,
    ]
    right = [
        Line2D([], [], color=grey, lw=1.0, ls=":", label="planned at launch"),
        Line2D([], [], color=grey, lw=1.6, ls="--", label="final plan (after any replan)"),
        Line2D([], [], color=grey, lw=2.2, label="flown (telemetry)"),
        *(
            [Line2D([], [], color="k", marker="x", mew=2, ls="none", label="replanned from here")]
            if replan_points
            else []
        ),
        *common,
    ]
    first = axes[0].legend(handles=vehicle_lines, loc="upper left", fontsize=8, title="vehicles")
    axes[0].add_artist(first)
    axes[0].legend(handles=left, loc="lower right", fontsize=7)
    axes[1].legend(handles=right, loc="lower right", fontsize=7)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
