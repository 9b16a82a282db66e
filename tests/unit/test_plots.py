"""plan.png and the replan figure: every kind of line and marker drawn has a legend entry, the
building colour bar sits under the map (not beside the next panel), and 20 vehicles get 20 colours
that are far apart."""

from __future__ import annotations

import itertools

import matplotlib.colors as mc
import numpy as np
import pytest
from matplotlib.legend import Legend
from matplotlib.lines import Line2D

from gcs_planner.export.plots import (
    COLOURS,
    penalty_plateau,
    plan_figure,
    replan_figure,
    vehicle_colour,
)


def _lab(hex_colour: str) -> np.ndarray:
    """CIE L*a*b* (D65) of an sRGB colour."""
    rgb = np.array(mc.to_rgb(hex_colour))
    lin = np.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
    m = np.array([[0.4124, 0.3576, 0.1805], [0.2126, 0.7152, 0.0722], [0.0193, 0.1192, 0.9505]])
    xyz = m @ lin / np.array([0.95047, 1.0, 1.08883])
    f = np.where(xyz > 0.008856, np.cbrt(xyz), 7.787 * xyz + 16 / 116)
    return np.array([116 * f[1] - 16, 500 * (f[0] - f[1]), 200 * (f[1] - f[2])])


def test_twenty_vehicles_get_twenty_distinct_colours() -> None:
    colours = [vehicle_colour(k) for k in range(20)]
    assert len(set(colours)) == 20
    worst = min(np.linalg.norm(_lab(a) - _lab(b)) for a, b in itertools.combinations(colours, 2))
    assert worst > 25.0  # CIE76 Delta-E: ~2.3 is just noticeable; 25 is clearly another colour
    white = _lab("#ffffff")
    assert all(np.linalg.norm(_lab(c) - white) > 30.0 for c in colours)  # none vanishes on white
    assert len(COLOURS) == 20


def _style(line: Line2D) -> tuple[str, str]:
    marker = str(line.get_marker())
    return ("" if marker in ("None", "none", "") else marker, str(line.get_linestyle()))


def _legend_styles(ax) -> set[tuple[str, str]]:  # type: ignore[no-untyped-def]
    legends = [a for a in ax.get_children() if isinstance(a, Legend)]
    handles = [h for lg in legends for h in lg.legend_handles]
    return {_style(h) for h in handles if isinstance(h, Line2D)}


def test_every_line_and_marker_on_the_map_is_in_a_legend(small_plan) -> None:  # type: ignore[no-untyped-def]
    mission, p = small_plan
    fig = plan_figure(mission, p)
    ax = fig.axes[0]
    drawn = {_style(line) for line in ax.lines}
    assert {("^", "None"), ("*", "None"), ("o", "None"), ("", "-"), ("", "--")} <= drawn
    assert drawn <= _legend_styles(ax), drawn - _legend_styles(ax)
    labels = {t.get_text() for lg in ax.get_children() if isinstance(lg, Legend) for t in lg.texts}
    assert {"wind zone", "wind zone safety ring", "start", "goal", "waypoint"} <= labels
    (profile,) = [a for a in fig.axes if a.get_title().startswith("altitude profile")]
    profile_labels = {t.get_text() for t in profile.get_legend().texts}
    assert any(s.startswith("altitude band") for s in profile_labels)
    assert "roofs beneath (path colour)" in profile_labels


def test_colour_bar_is_under_the_map(small_plan) -> None:  # type: ignore[no-untyped-def]
    mission, p = small_plan
    fig = plan_figure(mission, p)
    fig.canvas.draw()
    ax = fig.axes[0]
    (axc,) = [a for a in fig.axes if a.get_title().startswith("optimiser's progress")]
    (bar,) = [a for a in fig.axes if "building height" in a.get_xlabel()]
    box, mapbox = bar.get_position(), ax.get_position()
    assert box.y1 < mapbox.y0 and box.width > box.height  # horizontal, below the map
    assert box.x1 < axc.get_position().x0  # nowhere near the convergence panel's y-axis


def test_progress_panel_shows_each_vehicles_gain_over_its_best_seed(small_plan) -> None:  # type: ignore[no-untyped-def]
    mission, p = small_plan
    fig = plan_figure(mission, p)
    (axc,) = [a for a in fig.axes if a.get_title().startswith("optimiser's progress")]
    plateau = penalty_plateau(mission, p)
    curves = [ln for ln in axc.lines if ln.get_label().startswith("uav")]
    assert len(curves) == len(p.vehicles)
    for vp, ln in zip(p.vehicles, curves, strict=True):
        c = np.asarray(vp.convergence)
        if not (c < plateau).any():  # kept for its legs by a separation replan: labelled so
            assert len(ln.get_ydata()) == 0 and "no feasible spline" in ln.get_label()
            continue
        ref = c[np.flatnonzero(c < plateau)[0]]  # the first feasible best
        y = np.asarray(ln.get_ydata())
        assert y[0] == 0.0 and np.all(np.diff(y) >= 0.0)  # best-so-far only improves
        assert y[-1] == pytest.approx(100.0 * (ref - vp.cost) / ref)
    assert {t.get_text() for t in axc.texts} == {"geomagnetic stage ends", "landmark ends, polish"}


def test_replan_figure_explains_its_symbols(small_plan) -> None:  # type: ignore[no-untyped-def]
    mission, p = small_plan
    zone = mission.events[0].zone
    positions = {vp.sysid: np.asarray(vp.waypoints_m[1]) for vp in p.vehicles}
    fig = replan_figure(mission, p, p, zone, positions_m=positions, new_starts_m=positions)
    ax = fig.axes[0]
    drawn = {_style(line) for line in ax.lines}
    assert {("^", "None"), ("P", "None"), ("", "--")} <= drawn
    assert drawn <= _legend_styles(ax), drawn - _legend_styles(ax)
