"""The study report's Pareto section: tracking against effort for every swept controller.

Each run is one point: its tracking, the mean over the tracked outputs of IAE / the baseline's
IAE, against its effort, the mean over the inputs of IAVU / the baseline's IAVU (the relative
indices RI_IAE and RI_IAVU that J averages, so the baseline sits at (1, 1) and outputs and
inputs of different units weigh alike); a controller's point is the mean over its seeds (on the
report's main variant). A swept controller (``acstudy.sweeps``) is a family of points; its
front is its non-dominated points (no other point of the family has less or equal effort and
tracking, one of them less), sorted by effort. Its tracking at a given effort is interpolated
on the front linearly in log(effort) -> log(tracking) (exact for a power law, the shape of a
weight sweep), and undefined outside the swept effort range (no extrapolation): at the
baseline's effort (1) and at a common effort, the geometric mean of the range every family's
front covers (when they share none, the range the most fronts share). Past the front's end, up
to the family's largest swept effort, it is the front's last point (the designs that spend more
track no better). docs/pareto.md.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from acstudy.display import main_variant
from acstudy.figures import save_figure
from acstudy.figures_pareto import pareto_figure
from acstudy.report_tables import number
from acstudy.tables import markdown_table
from acstudy.traces import scenario_names

TRACKING, EFFORT = "IAE", "IAVU"  # the metrics the two axes average
SECTION = "Pareto fronts: tracking against effort"


def non_dominated(effort, tracking) -> np.ndarray:
    """Boolean mask of the points (effort_i, tracking_i) that no other point dominates (less
    or equal in both, less in one); NaN points are never non-dominated."""
    x, y = np.asarray(effort, float), np.asarray(tracking, float)
    finite = np.isfinite(x) & np.isfinite(y)
    keep = finite.copy()
    for i in np.flatnonzero(finite):
        others = finite & (x <= x[i]) & (y <= y[i]) & ((x < x[i]) | (y < y[i]))
        keep[i] = not others.any()
    return keep


def front(effort, tracking) -> tuple[np.ndarray, np.ndarray]:
    """The non-dominated points sorted by effort (tracking then decreases), duplicates once."""
    x, y = np.asarray(effort, float), np.asarray(tracking, float)
    mask = non_dominated(x, y)
    points = sorted(set(zip(x[mask], y[mask])))
    return np.array([p[0] for p in points]), np.array([p[1] for p in points])


def tracking_at(front_effort, front_tracking, effort: float, reach: float = math.nan
                ) -> float:
    """Tracking on the front at ``effort``: linear in log-log between the neighbouring front
    points; the last point's from the front's end up to ``reach`` (the family's largest swept
    effort: its points there track no better, so that much effort buys the front's last
    design); NaN outside, or for non-positive values."""
    x, y = np.asarray(front_effort, float), np.asarray(front_tracking, float)
    if not len(x) or not (effort > 0) or (x <= 0).any() or (y <= 0).any():
        return math.nan
    if x[-1] < effort <= reach:
        return float(y[-1])
    if not x[0] <= effort <= x[-1]:
        return math.nan
    return float(np.exp(np.interp(math.log(effort), np.log(x), np.log(y))))


def common_effort(fronts: dict[str, tuple[np.ndarray, np.ndarray]],
                  reach: dict[str, float] | None = None) -> tuple[float, list[str]]:
    """The geometric mean of the effort range shared by the most fronts (every front's when
    they share one), with those fronts' families in ``fronts``' order; (NaN, []) when no two
    share a range. A front's range runs from its first point to its family's largest swept
    effort (``reach``, default its last point), as :func:`tracking_at`'s; of two sets as
    large, the wider range (in log effort)."""
    spans = {f: (x[0], max(x[-1], (reach or {}).get(f, x[-1])))
             for f, (x, _) in fronts.items() if len(x) >= 2}
    edges = sorted({e for span in spans.values() for e in span})
    best = None  # (count, log width, low, high, the fronts sharing it)
    for a, b in zip(edges, edges[1:]):
        inside = [f for f, (low, high) in spans.items() if low <= a and b <= high]
        if len(inside) < 2 or a <= 0:
            continue
        low, high = max(spans[f][0] for f in inside), min(spans[f][1] for f in inside)
        candidate = (len(inside), math.log(high / low), low, high, inside)
        if best is None or candidate[:2] > best[:2]:
            best = candidate
    if best is None:
        return math.nan, []
    return math.sqrt(best[2] * best[3]), best[4]


def run_points(metrics: pd.DataFrame) -> pd.DataFrame:
    """Per run (controller, seed): tracking and effort, each the mean of its metric's relative
    values over its signals (NaN when one is undefined)."""
    rows = metrics[metrics["metric"].isin((TRACKING, EFFORT))]
    per_run = rows.groupby(["controller", "seed", "metric"])["relative"].agg(
        lambda values: float(values.mean(skipna=False)))
    table = per_run.unstack("metric").reindex(columns=[TRACKING, EFFORT])
    return table.rename(columns={TRACKING: "tracking", EFFORT: "effort"}).reset_index()


def scenario_points(manifest: dict, declaration: dict, metrics: pd.DataFrame) -> pd.DataFrame:
    """One row per controller of one scenario's ``metrics``: family (a swept controller's
    name, else the controller's own), point (1-based in its sweep, 0 when not swept), label
    (its first swept path's value), parameter (that path), tracking and effort (mean over the
    seeds), non_dominated (within its family)."""
    main = main_variant(manifest)
    metrics = metrics[metrics["variant"] == main] if "variant" in metrics else metrics
    means = run_points(metrics).groupby("controller")[["tracking", "effort"]].agg(
        lambda values: float(values.mean(skipna=False)))
    member = {}
    for family, sweep in (declaration.get("sweeps") or {}).items():
        first = sweep["paths"][0]
        for k, (point, values) in enumerate(sweep["points"].items(), start=1):
            member[point] = (family, k, f"{values[first]:g}" if isinstance(
                values[first], (int, float)) else str(values[first]), first)
    rows = []
    for controller in manifest["controllers"]:
        if controller not in means.index:
            continue
        family, k, label, parameter = member.get(controller, (controller, 0, "", ""))
        rows.append({"controller": controller, "family": family, "point": k, "label": label,
                     "parameter": parameter,
                     "tracking": means.loc[controller, "tracking"],
                     "effort": means.loc[controller, "effort"]})
    table = pd.DataFrame(rows, columns=["controller", "family", "point", "label", "parameter",
                                        "tracking", "effort"])
    table["non_dominated"] = False
    for _, group in table.groupby("family", sort=False):
        table.loc[group.index, "non_dominated"] = non_dominated(group["effort"],
                                                                group["tracking"])
    return table


def family_fronts(points: pd.DataFrame) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Each swept family's front (effort, tracking), in the points' order of families."""
    swept = points[points["point"] > 0]
    return {family: front(group["effort"], group["tracking"])
            for family, group in swept.groupby("family", sort=False)}


def _equal_effort_table(fronts, reach: dict[str, float], efforts: list[tuple[str, float]]
                        ) -> list[str]:
    """Rows: per family its front's effort range and its tracking at each effort, with its
    ratio to the least tracking of any family there; a note when a value is a front's last
    point (an effort past the front's end)."""
    at = {e: {f: tracking_at(x, y, e, reach[f]) for f, (x, y) in fronts.items()}
          for _, e in efforts}
    best = {e: min((v for v in values.values() if math.isfinite(v)), default=math.nan)
            for e, values in at.items()}
    header = ["family", "front points", "front's effort range", "largest swept effort"]
    for name, effort in efforts:
        header += [f"tracking at effort {effort:.3g} ({name})", "x the least"]
    rows, past = [], False
    for family, (x, _) in fronts.items():
        row = [f"`{family}`", str(len(x)), f"{x[0]:.3g} – {x[-1]:.3g}" if len(x) else "—",
               f"{reach[family]:.3g}"]
        for _, effort in efforts:
            value = at[effort][family]
            mark = "†" if math.isfinite(value) and effort > x[-1] else ""
            past = past or bool(mark)
            row += [number(value, ".3f") + mark, number(value / best[effort], ".2f")
                    if math.isfinite(value) else "outside its front"]
        rows.append(row)
    out = [markdown_table(header, rows, ["l", "r", "r", "r"] + ["r", "r"] * len(efforts))]
    if past:
        out += ["", "†: past the front's end, the front's last point: the family's designs "
                    "with more effort track no better."]
    return out


def pareto_section(result_dir: Path, manifest: dict, metrics: pd.DataFrame,
                   declaration: dict, figures_dir: str) -> list[str]:
    """Markdown lines, with a figure per scenario written to ``result_dir/figures_dir``
    (``acstudy.figures_pareto``); [] for a study without a sweep or without a baseline."""
    baseline = manifest.get("baseline")
    if not declaration.get("sweeps") or not baseline:
        return []
    lines = ["", f"## {SECTION}", "",
             f"Per scenario, each controller's tracking (the mean over the tracked outputs of "
             f"{TRACKING} / `{baseline}`'s) against its effort (the mean over the inputs of "
             f"{EFFORT} / `{baseline}`'s), mean over the seeds; `{baseline}` is at (1, 1). "
             "Each swept controller is a line through its points in sweep order, labelled by "
             "its first swept parameter's value; filled markers are its non-dominated points "
             "(its front). The table interpolates each front (log-log, never extrapolated) at "
             f"`{baseline}`'s effort and at a common effort inside every front's range (or the "
             "most fronts'), so "
             "routes compare at equal effort: \"x the least\" is a family's tracking over the "
             "least there (1.00: the best at that effort). docs/pareto.md."]
    for scenario in scenario_names(manifest):
        points = scenario_points(manifest, declaration,
                                 metrics[metrics["scenario"] == scenario])
        fronts = family_fronts(points)
        if not fronts:
            continue
        reach = points[points["point"] > 0].groupby("family")["effort"].max().to_dict()
        common, sharing = common_effort(fronts, reach)
        efforts = [("the baseline's", 1.0)]
        if math.isfinite(common) and not math.isclose(common, 1.0, rel_tol=1e-3):
            efforts.append(("common" if len(sharing) == len(fronts)
                            else f"common to {len(sharing)} of {len(fronts)}", common))
        relative = f"{figures_dir}/{scenario}-pareto.png"  # scenario: a Name, file-safe
        save_figure(pareto_figure(scenario, points, fronts, baseline,
                                  [e for _, e in efforts]), Path(result_dir) / relative)
        singles = points[(points["point"] == 0) & (points["controller"] != baseline)]
        lines += ["", f"### `{scenario}`", "", *_equal_effort_table(fronts, reach, efforts)]
        if not math.isfinite(common):
            lines += ["", "No two fronts' effort ranges share an interval: no common effort."]
        elif len(sharing) < len(fronts):
            lines += ["", f"No effort range is every front's; {common:.3g} is inside the most "
                      f"(their ranges' shared part): {', '.join(f'`{f}`' for f in sharing)}."]
        if not singles.empty:
            lines += ["", "Controllers not swept: " + ", ".join(
                f"`{r.controller}` (effort {r.effort:.3g}, tracking {r.tracking:.3f})"
                for r in singles.itertuples()) + "."]
        lines += ["", f"![{scenario}: tracking against effort per family]({relative})"]
    return lines
