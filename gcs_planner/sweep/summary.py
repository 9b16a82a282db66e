"""The sweep's Markdown summary: the benchmarks' statistics over the result rows.

Per scenario, settings variant and method: feasibility, best / mean / std / worst cost, flown
length and (with ``reference:``) its mean ratio to the vehicle's certified upper and lower bounds;
for a team sweep the team's total length, arrival time and separations. Then the Wilcoxon
signed-rank test of the baseline method against every other method on the paired runs (same
scenario, variant, vehicle and seed): the cost for a vehicle sweep, the total flown length of the
feasible pairs for a team sweep. The last section, timing, is the only part that depends on where
and when the cells ran.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from gcs_planner.sweep.spec import REFERENCE_SETTINGS, Scalar, Sweep

Row = dict[str, Scalar]


def table(rows: Sequence[Sequence[object]], head: Sequence[str]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _f(x: float, fmt: str = ".4f") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, fmt)


def wilcoxon_row(
    a: np.ndarray, b: np.ndarray, lower: str = "baseline lower", higher: str = "baseline higher"
) -> tuple[int, str, str, str, str]:
    """(pairs, share where a < b, median of a - b, p, verdict) of a two-sided signed-rank test;
    the verdict is ``lower`` or ``higher`` (a against b) where it is significant."""
    from scipy.stats import wilcoxon

    d = a - b
    p = float(wilcoxon(a, b).pvalue) if np.any(d != 0) else 1.0
    verdict = lower if np.median(d) < 0 else higher
    if p >= 0.05 or np.median(d) == 0:
        verdict = "no significant difference"
    return len(d), f"{100 * np.mean(d < 0):.0f} %", f"{np.median(d):+.4g}", f"{p:.3g}", verdict


def _reference_variant(sweep: Sweep) -> dict[str, str]:
    out = {}
    for label, settings in sweep.variants:
        rel = [
            (k, v) for k, v in settings if k in REFERENCE_SETTINGS or k == "wind_inside_infeasible"
        ]
        out[label] = ",".join(f"{k}={v}" for k, v in rel) or "default"
    return out


def _groups(sweep: Sweep) -> list[tuple[str, str]]:
    return [(sc.name, label) for sc in sweep.scenarios for label, _ in sweep.variants]


def _paired_tests(
    sweep: Sweep,
    rows: list[Row],
    scn: str,
    var: str,
    pair_by: tuple[str, ...],
    value: str,
    *,
    feasible: bool,
) -> list[tuple[object, ...]]:
    """Rows (scenario, variant, method, *wilcoxon_row) of the baseline against every other method
    on one group's runs paired by the ``pair_by`` columns, comparing the ``value`` column (of the
    feasible runs only with ``feasible``); a method with fewer than two pairs gets no row."""

    def runs(meth: str) -> list[Row]:
        return [
            r
            for r in rows
            if r["scenario"] == scn
            and r["variant"] == var
            and r["method"] == meth
            and (r["feasible"] or not feasible)
        ]

    def key(r: Row) -> tuple[Scalar, ...]:
        return tuple(r[c] for c in pair_by)

    base = {key(r): float(r[value]) for r in runs(sweep.baseline)}  # type: ignore[arg-type]
    out: list[tuple[object, ...]] = []
    for meth in sweep.methods:
        if meth == sweep.baseline:
            continue
        pairs = [(base[key(r)], float(r[value])) for r in runs(meth) if key(r) in base]  # type: ignore[arg-type]
        if len(pairs) >= 2:
            a, b = np.array(pairs).T
            out.append((scn, var, meth, *wilcoxon_row(a, b)))
    return out


def _tests_md(sweep: Sweep, tests: list[tuple[object, ...]], paired: str) -> str:
    """The Wilcoxon section: ``paired`` says what was paired and what d is."""
    return (
        f"### Wilcoxon signed-rank test, {sweep.baseline} against each method\n\n{paired}\n\n"
        + table(
            tests,
            (
                "scenario",
                "variant",
                "method",
                "pairs",
                "baseline lower",
                "median d",
                "p",
                "verdict",
            ),
        )
    )


def vehicle_md(sweep: Sweep, rows: list[Row], refs: list[Row]) -> str:
    ref = {(r["scenario"], r["variant"], r["vehicle"]): r for r in refs}
    rv = _reference_variant(sweep)
    out, tests = [], []
    for scn, var in _groups(sweep):
        for meth in sweep.methods:
            rs = [
                r
                for r in rows
                if r["scenario"] == scn and r["variant"] == var and r["method"] == meth
            ]
            if not rs:
                continue
            c = np.array([float(r["cost"]) for r in rs])  # type: ignore[arg-type]
            ok = [r for r in rs if r["feasible"]]
            ratios_u, ratios_l = [], []
            for r in ok:
                b = ref.get((scn, rv[var], r["vehicle"]))
                if b is not None:
                    ratios_u.append(float(r["length_m"]) / float(b["upper_m"]))  # type: ignore[arg-type]
                    ratios_l.append(float(r["length_m"]) / float(b["lower_m"]))  # type: ignore[arg-type]
            out.append(
                (
                    scn,
                    var,
                    meth,
                    len(rs),
                    f"{100 * len(ok) / len(rs):.0f} %",
                    _f(c.min()),
                    _f(c.mean()),
                    _f(c.std()),
                    _f(c.max()),
                    _f(float(np.mean([r["length_m"] for r in ok])), ".0f") if ok else "-",
                    _f(float(np.mean(ratios_u))) if ratios_u else "-",
                    _f(float(np.mean(ratios_l))) if ratios_l else "-",
                    _f(min(float(r["min_clearance_m"]) for r in ok), ".2f") if ok else "-",  # type: ignore[arg-type]
                    f"{np.mean([r['evaluations'] for r in rs]):.0f}",
                )
            )
        tests += _paired_tests(sweep, rows, scn, var, ("vehicle", "seed"), "cost", feasible=False)
    head = (
        "scenario",
        "variant",
        "method",
        "runs",
        "feasible",
        "best",
        "mean",
        "std",
        "worst",
        "length m",
        "len/upper",
        "len/lower",
        "min clear m",
        "evals",
    )
    parts = [
        "### Per scenario, variant and method\n\nCosts: eq. 12 plus penalties (lower is better); "
        "length: flown legs of the feasible runs; len/upper, len/lower: mean over the feasible runs "
        "of the flown length over the vehicle's certified reference bounds (`reference:`).\n\n"
        + table(out, head)
    ]
    if tests:
        parts.append(
            _tests_md(
                sweep,
                tests,
                f"Paired runs (same vehicle, same seed); d = cost({sweep.baseline}) - cost(method).",
            )
        )
    return "\n\n".join(parts)


def team_md(sweep: Sweep, rows: list[Row]) -> str:
    out, tests = [], []
    for scn, var in _groups(sweep):
        for meth in sweep.methods:
            rs = [
                r
                for r in rows
                if r["scenario"] == scn and r["variant"] == var and r["method"] == meth
            ]
            if not rs:
                continue
            ok = [r for r in rs if r["feasible"]]
            out.append(
                (
                    scn,
                    var,
                    meth,
                    len(rs),
                    f"{100 * len(ok) / len(rs):.0f} %",
                    _f(float(np.mean([r["total_length_m"] for r in ok])) / 1000, ".3f")
                    if ok
                    else "-",
                    _f(float(np.mean([r["arrival_s"] for r in ok])), ".1f") if ok else "-",
                    _f(max(float(r["arrival_spread_s"]) for r in ok), ".2g") if ok else "-",  # type: ignore[arg-type]
                    "yes" if ok and all(r["speeds_ok"] for r in ok) else "NO",
                    _f(min(float(r["min_separation_m"]) for r in ok), ".1f") if ok else "-",  # type: ignore[arg-type]
                    _f(min(float(r["min_approach_4d_m"]) for r in ok), ".1f") if ok else "-",  # type: ignore[arg-type]
                    f"{np.mean([r['evaluations'] for r in rs]):.0f}",
                )
            )
        tests += _paired_tests(sweep, rows, scn, var, ("seed",), "total_length_m", feasible=True)
    head = (
        "scenario",
        "variant",
        "method",
        "runs",
        "feasible",
        "total length km",
        "arrival s",
        "max arrival spread s",
        "speeds in limits",
        "min sep m",
        "min 4D m",
        "evals",
    )
    parts = ["### Per scenario, variant and method (whole team)\n\n" + table(out, head)]
    if tests:
        parts.append(
            _tests_md(
                sweep,
                tests,
                "Paired feasible runs (same seed); "
                f"d = total length({sweep.baseline}) - total length(method), m.",
            )
        )
    return "\n\n".join(parts)


def reference_md(refs: list[Row]) -> str:
    rows = [
        (
            r["scenario"],
            r["variant"],
            r["vehicle"],
            _f(float(r["straight_m"]), ".0f"),  # type: ignore[arg-type]
            _f(float(r["lower_m"]), ".1f"),  # type: ignore[arg-type]
            _f(float(r["upper_m"]), ".1f"),  # type: ignore[arg-type]
            _f(100 * float(r["gap"]), ".2f"),  # type: ignore[arg-type]
            "yes" if r["lower_exact"] else "no",
        )
        for r in refs
    ]
    head = (
        "scenario",
        "variant",
        "vehicle",
        "straight m",
        "lower m",
        "upper m",
        "gap %",
        "lower exact",
    )
    return "### Reference optimum (certified bracket on the shortest flyable path)\n\n" + table(
        rows, head
    )


def flight_md(sweep: Sweep, rows: list[Row]) -> str:
    """Per scenario, variant, method and link loss: how the planned missions flew."""
    assert sweep.flight is not None
    out = []
    for scn, var in _groups(sweep):
        for meth in sweep.methods:
            for loss in sweep.flight[1]:
                rs = [
                    r
                    for r in rows
                    if (r["scenario"], r["variant"], r["method"]) == (scn, var, meth)
                    and r["loss"] == loss
                ]
                if not rs:
                    continue
                flown = [r for r in rs if r["planned"]]

                def worst(col: str, rs: list[Row] = flown) -> str:
                    vals = [float(r[col]) for r in rs if r[col] == r[col]]  # type: ignore[arg-type]
                    return _f(min(vals), ".2f") if vals else "-"

                spreads = [float(r["flown_arrival_spread_s"]) for r in flown]  # type: ignore[arg-type]
                spreads = [x for x in spreads if x == x]
                out.append(
                    (
                        scn,
                        var,
                        meth,
                        f"{100 * loss:.0f} %",
                        len(rs),
                        f"{100 * len(flown) / len(rs):.0f} %",
                        f"{sum(int(r['arrived']) == int(r['vehicles']) for r in flown)}/{len(flown)}",  # type: ignore[call-overload]
                        f"{sum(bool(r['flown_ok']) for r in flown)}/{len(flown)}",
                        worst("flown_clearance_m"),
                        worst("flown_separation_m"),
                        worst("planned_min_separation_m"),
                        _f(max(spreads), ".1f") if spreads else "-",
                        _f(float(np.median(spreads)), ".1f") if spreads else "-",
                    )
                )
    head = (
        "scenario",
        "variant",
        "method",
        "loss",
        "runs",
        "planned",
        "all arrived",
        "flown safe",
        "min flown clear m",
        "min flown sep m",
        "min planned sep m",
        "max arrival spread s",
        "median spread s",
    )
    s = sweep.flight
    return (
        f"### Flights (vehicles_sim at {s[0]:g}x, the daemon flying each plan)\n\n"
        "Flown clearance and separation from telemetry (`analysis.flown`); arrival spread: "
        "first to last arrival of a run, mission seconds; inf: nothing within the safety distance "
        "+ 2 m of any telemetry point. Flown numbers vary between runs "
        "(timing), the planned ones do not.\n\n" + table(out, head)
    )


def summary_md(
    sweep: Sweep,
    rows: list[Row],
    refs: list[Row],
    *,
    timing: str,
    missing: int,
    failed: int,
) -> str:
    head = f"## Sweep {sweep.name}\n\n"
    if sweep.description:
        head += sweep.description.strip() + "\n\n"
    head += (
        f"{len(sweep.cells)} cells ({sweep.kind}): {len(sweep.scenarios)} scenarios x "
        f"{len(sweep.variants)} variants x {len(sweep.seeds)} seeds x {len(sweep.methods)} methods"
        + (" x their vehicles" if sweep.kind == "vehicle" else "")
        + (f" x {len(sweep.flight[1])} link losses" if sweep.flight else "")
        + f"; {len(rows)} in the table"
        + (f", {missing} still to run" if missing else "")
        + (f", {failed} failed (errors.csv)" if failed else "")
        + "."
    )
    parts = [head]
    if refs:
        parts.append(reference_md(refs))
    kinds = {
        "vehicle": lambda: vehicle_md(sweep, rows, refs),
        "flight": lambda: flight_md(sweep, rows),
    }
    parts.append(kinds.get(sweep.kind, lambda: team_md(sweep, rows))())
    parts.append("### Timing\n\n" + timing)
    return "\n\n".join(parts) + "\n"
