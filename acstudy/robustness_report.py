"""The report's robustness section, for a study run on several plants (variants): which
controller is most robust, per scenario.

A ranking from paired comparisons over the plants (each plant's J the mean over its seeds; a run
that failed counts as J = inf on its plant, so a controller loses on every plant where it
fails), with 95 % bootstrap intervals and ties where an interval holds one half; the spread of
J and IAE (median, 90th and 99th percentile, worst); failure rates by the study's
``[robustness]`` criteria; the varied quantity each controller's J depends on most (Spearman);
figures of J against that quantity and of each controller's worst plant.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure
from matplotlib.ticker import FormatStrFormatter, NullFormatter

from acstudy.display import MAX_SHOWN_VARIANTS, display_unit
from acstudy.figure_style import WIDTH, rgb
from acstudy.figures import OVERALL_INDEX, save_figure
from acstudy.results import read_run_trace
from acstudy.criteria import FailureCriterion
from acstudy.robustness import (failure_rates, failures, index_values, most_influential, paired,
                                ranking, spread)
from acstudy.tables import markdown_table
from acstudy.traces import controller_color

VARIANTS_FILE = "variants.parquet"


def _fmt(value: float, spec: str = ".3f") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "—"
    return "∞" if math.isinf(value) else format(value, spec)


def _md(header: list[str], rows: list[list[str]]) -> str:
    """A table whose first column is left-aligned, the others right-aligned."""
    return markdown_table(header, rows, ["l"] + ["r"] * (len(header) - 1))


def _criterion(c: FailureCriterion) -> str:
    side = f"below {c.below:g}" if c.below is not None else f"above {c.above:g}"
    return f"{c.metric}{' of ' + c.signal if c.signal else ''} {side}"


def _j_values(manifest: dict, metrics: pd.DataFrame, scenario: str) -> pd.DataFrame:
    """J of every run of ``scenario``: its value, inf for a run that failed."""
    values = index_values(metrics[metrics["scenario"] == scenario], OVERALL_INDEX)
    failed = [{"controller": r["controller"], "scenario": scenario,
               "variant": r.get("variant", "nominal"), "seed": r["seed"], "value": math.inf}
              for r in manifest["runs"] if r["scenario"] == scenario and r["status"] != "ok"]
    return pd.concat([values, pd.DataFrame(failed)], ignore_index=True) if failed else values


def robustness_section(result_dir: Path, manifest: dict, metrics: pd.DataFrame,
                       declaration: dict) -> list[str]:
    """Markdown lines of the section (figures written under ``figures/``); [] for a study on
    one plant, of one controller (nothing to rank) or without a baseline (no J)."""
    variants = list(dict.fromkeys(r.get("variant", "nominal") for r in manifest["runs"]))
    controllers = {r["controller"] for r in manifest["runs"]}
    if len(variants) < 2 or len(controllers) < 2 \
            or metrics[metrics["metric"] == OVERALL_INDEX].empty:
        return []
    settings = declaration.get("robustness") or {}
    criteria = [FailureCriterion(**c) for c in settings.get("failure", [])]
    table_path = result_dir / VARIANTS_FILE
    varied = pd.read_parquet(table_path) if table_path.is_file() else pd.DataFrame(
        {"variant": variants})
    seeds = len({r["seed"] for r in manifest["runs"]})
    rule = "; ".join(_criterion(c) for c in criteria) or "none declared"
    out = ["", "## Robustness", "",
           f"{len(variants)} plants, {seeds} noise seed{'s' if seeds > 1 else ''} each. A plant's "
           f"{OVERALL_INDEX} is the mean over its seeds; a failed run counts as {OVERALL_INDEX} = "
           "∞ on its plant. Failure criteria besides a run that stopped: " + rule + "."]
    if len(variants) > MAX_SHOWN_VARIANTS:
        out += ["", f"With more than {MAX_SHOWN_VARIANTS} plants, the recording and the trace "
                    "figures show the main and the declared ones and, per scenario and "
                    "controller, the plant of the largest and of the median J."]
    runs = pd.DataFrame([{k: r.get(k, "nominal" if k == "variant" else None)
                          for k in ("run_id", "controller", "scenario", "variant", "seed",
                                    "status")} for r in manifest["runs"]])
    rates = failure_rates(failures(runs, metrics, criteria)).set_index(
        ["controller", "scenario"])
    samples = int(settings.get("bootstrap", 2000))
    for scenario in dict.fromkeys(runs["scenario"]):
        values = _j_values(manifest, metrics, scenario)
        if values.empty:
            continue
        comparison = paired(values, samples=samples)
        ranks = ranking(values, comparison)
        spreads = spread(values).set_index("controller")
        out += ["", f"### Scenario `{scenario}`", "",
                f"Ranking by paired comparison over the plants (a shared rank is a tie: the 95 % "
                f"interval of the fraction of plants on which one is better holds one half); "
                f"spread of {OVERALL_INDEX} over every run:", ""]
        rows = []
        for _, row in ranks.iterrows():
            c = row["controller"]
            s = spreads.loc[c] if c in spreads.index else None
            rate = rates.loc[(c, scenario)] if (c, scenario) in rates.index else None
            rows.append([str(row["rank"]), f"`{c}`", _fmt(row["median"]),
                         *([_fmt(s["p90"]), _fmt(s["p99"]), _fmt(s["worst"])] if s is not None
                           else ["—"] * 3),
                         _fmt(rate["rate"] * 100, ".1f") + " %" if rate is not None else "—",
                         row["beaten_by"] or "—"])
        out += [_md(["rank", "controller", f"median {OVERALL_INDEX} over plants",
                        "p90", "p99", "worst", "failure rate", "beaten by"], rows)]
        out += _paired_table(comparison, list(ranks["controller"]))
        out += _failure_lines(rates, scenario)
        out += _iae_table(metrics[metrics["scenario"] == scenario], list(ranks["controller"]))
        influence = most_influential(values[np.isfinite(values["value"])], varied)
        if not influence.empty:
            out += ["", "Varied quantity with the largest rank correlation with each "
                        f"controller's {OVERALL_INDEX}:", "",
                    _md(["controller", "quantity", "Spearman rho"],
                           [[f"`{r.controller}`", f"`{r.quantity}`", _fmt(r.spearman, ".2f")]
                            for r in influence.itertuples()])]
        out += _figures(result_dir, manifest, scenario, values, varied, influence,
                        list(ranks["controller"]))
    return out


def _paired_table(comparison: pd.DataFrame, order: list[str]) -> list[str]:
    cells = {(r.a, r.b): f"{r.wins:.2f} [{r.low:.2f}, {r.high:.2f}]"
             for r in comparison.itertuples()}
    rows = [[f"`{a}`", *[cells.get((a, b), "—") for b in order]] for a in order]
    return ["", "Fraction of plants on which the row's controller has the lower "
                f"{OVERALL_INDEX} than the column's, [95 % bootstrap interval]:", "",
            _md(["", *[f"`{b}`" for b in order]], rows)]


def _failure_lines(rates: pd.DataFrame, scenario: str) -> list[str]:
    rows = [[f"`{c}`", str(int(r["runs"])), str(int(r["failed"])), r["reasons"] or "—"]
            for (c, s), r in rates.iterrows() if s == scenario and r["failed"]]
    if not rows:
        return ["", "No run failed."]
    return ["", "Failed runs by reason:", "", _md(["controller", "runs", "failed", "reasons"],
                                                     rows)]


def _iae_table(metrics: pd.DataFrame, order: list[str]) -> list[str]:
    rows = []
    for signal in dict.fromkeys(metrics[metrics["metric"] == "IAE"]["signal"]):
        table = spread(index_values(metrics, "IAE", signal)).set_index("controller")
        unit = metrics[(metrics["metric"] == "IAE") & (metrics["signal"] == signal)]["unit"]
        for c in order:
            if c in table.index:
                s = table.loc[c]
                rows.append([f"IAE {signal} [{unit.iloc[0]}]", f"`{c}`",
                             *[_fmt(s[k], ".4g") for k in ("median", "p90", "p99", "worst")]])
    if not rows:
        return []
    return ["", "Spread of IAE over the runs that finished:", "",
            _md(["metric", "controller", "median", "p90", "p99", "worst"], rows)]


def _figures(result_dir: Path, manifest: dict, scenario: str, values: pd.DataFrame,
             varied: pd.DataFrame, influence: pd.DataFrame, order: list[str]) -> list[str]:
    images = []
    slug = scenario.replace(" ", "-")
    path = f"figures/{slug}-robustness-spread.png"
    save_figure(_spread_figure(manifest, scenario, values, order), result_dir / path)
    images.append(f"![{scenario}: {OVERALL_INDEX} per plant and controller]({path})")
    if not influence.empty:
        fig = _influence_figure(manifest, scenario, values, varied, influence)
        path = f"figures/{slug}-robustness-influence.png"
        save_figure(fig, result_dir / path)
        images.append(f"![{scenario}: {OVERALL_INDEX} against the most influential varied "
                      f"quantity]({path})")
    fig = _worst_figure(result_dir, manifest, scenario, values)
    if fig is not None:
        path = f"figures/{slug}-robustness-worst.png"
        save_figure(fig, result_dir / path)
        images.append(f"![{scenario}: each controller's worst plant]({path})")
    return ["", *[line for image in images for line in (image, "")]][:-1] if images else []


def _spread_figure(manifest: dict, scenario: str, values: pd.DataFrame,
                   order: list[str]) -> Figure:
    """A box per controller (in ``order``, the ranking's) of its plants' J (mean over seeds;
    box: quartiles of the plants that finished, whiskers: 5th and 95th percentiles, every
    plant a dot); the plants where a run failed are counted under a cross above them."""
    plants = values.groupby(["controller", "variant"], as_index=False)["value"].mean()
    fig = Figure(figsize=(WIDTH, 3.6), layout="constrained")
    ax = fig.subplots()
    finite = [plants[(plants["controller"] == c) & np.isfinite(plants["value"])]["value"]
              for c in order]
    ax.boxplot([f.to_numpy() for f in finite], whis=(5, 95), showfliers=False,
               tick_labels=order, medianprops={"color": "black"})
    rng = np.random.default_rng(0)  # a fixed jitter: the figure is the same on every rebuild
    top = max((f.max() for f in finite if len(f)), default=1.0)
    for i, (c, f) in enumerate(zip(order, finite), start=1):
        colour = rgb(controller_color(manifest, c))
        ax.plot(i + rng.uniform(-0.18, 0.18, len(f)), f, "o", ms=2.5, alpha=0.5, color=colour)
        failed = int((~np.isfinite(plants[plants["controller"] == c]["value"])).sum())
        if failed:
            ax.plot([i], [top * 1.15], "x", ms=8, color=colour)
            ax.annotate(f"{failed} failed", (i, top * 1.15), textcoords="offset points",
                        xytext=(0, 7), ha="center", fontsize=8)
    ax.set_yscale("log")
    ax.yaxis.set_major_formatter(FormatStrFormatter("%g"))
    low = min((f.min() for f in finite if len(f)), default=1.0)
    if top < 10 * low:  # within a decade the minor ticks carry the only labels
        ax.yaxis.set_minor_formatter(FormatStrFormatter("%g"))
        ax.tick_params(axis="y", which="minor", labelsize=7)
    else:
        ax.yaxis.set_minor_formatter(NullFormatter())
    ax.axhline(1.0, color="black", lw=0.8, ls="--")
    ax.set_ylabel(f"{OVERALL_INDEX} per plant (baseline = 1)")
    ax.grid(True, axis="y", alpha=0.3)
    ax.set_title(f"{scenario}: {OVERALL_INDEX} over the plants (lower is better)")
    return fig


def _influence_figure(manifest: dict, scenario: str, values: pd.DataFrame,
                      varied: pd.DataFrame, influence: pd.DataFrame) -> Figure:
    """Per controller, each plant's J against the quantity its J depends on most."""
    fig = Figure(figsize=(WIDTH, 2.2 * len(influence)), layout="constrained")
    axes = fig.subplots(len(influence), 1, squeeze=False)[:, 0]
    plants = values[np.isfinite(values["value"])].groupby(
        ["controller", "variant"], as_index=False)["value"].mean().merge(varied, on="variant")
    for ax, row in zip(axes, influence.itertuples()):
        mine = plants[plants["controller"] == row.controller].dropna(subset=[row.quantity])
        ax.plot(mine[row.quantity], mine["value"], "o", ms=4, alpha=0.7,
                color=rgb(controller_color(manifest, row.controller)))
        ax.set_xlabel(row.quantity)
        ax.set_ylabel(OVERALL_INDEX)
        ax.set_title(f"{row.controller}: Spearman rho {row.spearman:.2f}", fontsize=9)
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{scenario}: {OVERALL_INDEX} of each plant against its most influential "
                 "quantity")
    return fig


def _worst_figure(result_dir: Path, manifest: dict, scenario: str,
                  values: pd.DataFrame) -> Figure | None:
    """The tracked outputs of each controller's worst finished run (largest J)."""
    finite = values[np.isfinite(values["value"])]
    if finite.empty:
        return None
    worst = finite.loc[finite.groupby("controller")["value"].idxmax()]
    by_id = {(r["controller"], r.get("variant", "nominal"), r["seed"]): r
             for r in manifest["runs"] if r["scenario"] == scenario}
    traces = []
    for row in worst.itertuples():
        run = by_id.get((row.controller, row.variant, row.seed))
        if run and run.get("trace") and (result_dir / run["trace"]).is_file():
            traces.append((row, read_run_trace(result_dir / run["trace"])))
    traces = [(row, trace) for row, trace in traces if trace is not None]
    if not traces:
        return None
    tracked = list(traces[0][1].tracked)
    fig = Figure(figsize=(WIDTH, 2.4 * max(len(tracked), 1)), layout="constrained")
    axes = fig.subplots(max(len(tracked), 1), 1, squeeze=False, sharex=True)[:, 0]
    for ax, signal in zip(axes, tracked):
        column = f"output/{signal}"
        sample = traces[0][1]
        unit = display_unit(sample.units.get(column, ""),
                            float(np.median(np.abs(sample.columns[column]))))
        for row, trace in traces:
            ax.plot(trace.time, unit(trace.columns[column]), lw=1.0,
                    color=rgb(controller_color(manifest, row.controller)),
                    label=f"{row.controller} on {row.variant} (J {row.value:.3f})")
            ax.plot(trace.time, unit(trace.columns[f"reference/{signal}"]), "k--", lw=0.8)
        ax.set_ylabel(f"{signal} [{unit.unit}]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=7)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{scenario}: each controller's worst plant (reference dashed)")
    return fig
