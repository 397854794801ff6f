"""Statistics of a study over its plants (variants) and noise seeds: spread of an index,
failure rates, paired comparisons with bootstrap intervals, a ranking that shows ties, the mean
over seeds with its 95 % interval, and the parameter an index depends on most.

Everything takes the tidy metrics table (``metrics.parquet``: one row per run, metric and signal)
and, where it needs them, the run records and ``variants.parquet``. A *plant* is a variant; an
index of a plant is its mean over the seeds run on it. Lower is better for every index used here
(J, IAE).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from acstudy.criteria import FailureCriterion

PERCENTILES = (50, 90, 99)
#: the bootstrap's seed (results are reproducible)
BOOTSTRAP_SEED = 0


def index_values(metrics: pd.DataFrame, metric: str, signal: str | None = None) -> pd.DataFrame:
    """One row per run of ``metric`` (averaged over its signals unless ``signal`` is given):
    controller, scenario, variant, seed, value."""
    rows = metrics[metrics["metric"] == metric]
    if signal is not None:
        rows = rows[rows["signal"] == signal]
    keys = ["controller", "scenario", "variant", "seed"]
    return rows.groupby(keys, sort=False, as_index=False)["value"].mean()


def per_plant(values: pd.DataFrame) -> pd.DataFrame:
    """The index of each plant: the mean over its seeds (controller, scenario, variant)."""
    return values.groupby(["controller", "scenario", "variant"], sort=False,
                          as_index=False)["value"].mean()


def spread(values: pd.DataFrame) -> pd.DataFrame:
    """Per controller and scenario over every run: median, 90th and 99th percentile, worst
    (largest) value and the number of runs with a finite value."""
    def summary(group: pd.Series) -> pd.Series:
        finite = group[np.isfinite(group)]
        out = {f"p{q}": np.percentile(finite, q) if len(finite) else np.nan
               for q in PERCENTILES}
        out["worst"] = finite.max() if len(finite) else np.nan
        out["runs"] = len(finite)
        return pd.Series(out)
    table = values.groupby(["controller", "scenario"], sort=False)["value"].apply(summary)
    return table.unstack().reset_index().rename(columns={"p50": "median"})


def mean_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """Mean of ``values`` and the half-width of its ``level`` Student-t interval (NaN for one
    value)."""
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if len(values) == 0:
        return np.nan, np.nan
    mean = float(values.mean())
    if len(values) < 2:
        return mean, np.nan
    half = stats.t.ppf(0.5 + level / 2, len(values) - 1) * values.std(ddof=1) / np.sqrt(
        len(values))
    return mean, float(half)


def paired(values: pd.DataFrame, level: float = 0.95, samples: int = 2000) -> pd.DataFrame:
    """For each scenario and ordered pair of controllers (a, b): over the plants both ran on,
    ``wins`` = the fraction where a's index is lower than b's (a tie counts one half), with the
    percentile bootstrap ``level`` interval over plants (``samples`` resamples; ``low``,
    ``high``), and ``plants``."""
    plants = per_plant(values)
    rows = []
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    for scenario, group in plants.groupby("scenario", sort=False):
        wide = group.pivot(index="variant", columns="controller", values="value")
        controllers = list(dict.fromkeys(group["controller"]))
        for a in controllers:
            for b in controllers:
                if a == b:
                    continue
                both = wide[[a, b]].dropna()
                if both.empty:
                    continue
                score = np.where(both[a] < both[b], 1.0, np.where(both[a] == both[b], 0.5, 0.0))
                draws = rng.integers(0, len(score), size=(samples, len(score)))
                boot = score[draws].mean(axis=1)
                tail = 50 * (1 - level)
                rows.append({"scenario": scenario, "a": a, "b": b, "wins": score.mean(),
                             "low": np.percentile(boot, tail),
                             "high": np.percentile(boot, 100 - tail), "plants": len(score)})
    return pd.DataFrame(rows, columns=["scenario", "a", "b", "wins", "low", "high", "plants"])


def ranking(values: pd.DataFrame, comparison: pd.DataFrame) -> pd.DataFrame:
    """Per scenario, each controller's rank = 1 + the number of controllers that beat it on
    significantly more than half of the plants (interval above 0.5): controllers whose intervals
    overlap 0.5 share a rank (a tie). Sorted by rank, then by median index."""
    medians = per_plant(values).groupby(["scenario", "controller"], sort=False)["value"].median()
    rows = []
    for scenario, group in comparison.groupby("scenario", sort=False):
        controllers = list(dict.fromkeys(list(group["a"]) + list(group["b"])))
        for c in controllers:
            beaten_by = group[(group["b"] == c) & (group["low"] > 0.5)]["a"].tolist()
            rows.append({"scenario": scenario, "controller": c, "rank": 1 + len(beaten_by),
                         "median": medians.get((scenario, c), np.nan),
                         "beaten_by": ", ".join(beaten_by)})
    table = pd.DataFrame(rows, columns=["scenario", "controller", "rank", "median", "beaten_by"])
    return table.sort_values(["scenario", "rank", "median"], kind="stable").reset_index(drop=True)


def most_influential(values: pd.DataFrame, variants: pd.DataFrame) -> pd.DataFrame:
    """Per controller and scenario, the varied quantity whose Spearman rank correlation with
    the plants' index is largest in magnitude (columns ``plant.*``, ``disturbances.*``,
    ``bias.*`` of variants.parquet; variants that keep a quantity nominal are left out)."""
    quantities = [c for c in variants.columns if c not in ("variant", "kind")
                  and pd.api.types.is_numeric_dtype(variants[c])]
    plants = per_plant(values).merge(variants, on="variant", how="left")
    rows = []
    for (controller, scenario), group in plants.groupby(["controller", "scenario"], sort=False):
        best = None
        for q in quantities:
            both = group[["value", q]].dropna()
            if len(both) < 3 or both[q].nunique() < 2 or both["value"].nunique() < 2:
                continue
            rho = stats.spearmanr(both[q], both["value"]).statistic
            if np.isfinite(rho) and (best is None or abs(rho) > abs(best[1])):
                best = (q, float(rho))
        if best is not None:
            rows.append({"controller": controller, "scenario": scenario, "quantity": best[0],
                         "spearman": best[1]})
    return pd.DataFrame(rows, columns=["controller", "scenario", "quantity", "spearman"])


def failures(runs: pd.DataFrame, metrics: pd.DataFrame,
             criteria: list[FailureCriterion]) -> pd.DataFrame:
    """Per run: whether it failed and why. ``runs`` has run_id, controller, scenario, variant,
    seed, status (the manifest's runs); a run fails when its status is not "ok", or when a
    criterion holds for its value (a missing value fails the criterion: the run did not show
    it holds). ``why`` names the first reason."""
    table = runs[["run_id", "controller", "scenario", "variant", "seed", "status"]].copy()
    why = np.where(table["status"] != "ok", "run failed", "")
    for c in criteria:
        rows = metrics[(metrics["metric"] == c.metric) & (metrics["signal"] == c.signal)]
        value = table["run_id"].map(rows.set_index("run_id")["value"])
        if c.below is not None:
            hit, text = ~(value >= c.below), f"below {c.below:g}"
        else:
            hit, text = ~(value <= c.above), f"above {c.above:g}"
        label = c.metric + (f" of {c.signal}" if c.signal else "") + f" {text}"
        why = np.where((why == "") & hit.to_numpy(), label, why)
    table["failed"] = why != ""
    table["why"] = why
    return table


def failure_rates(table: pd.DataFrame) -> pd.DataFrame:
    """Per controller and scenario: runs, failed, rate, and the count of each reason."""
    def summary(group: pd.DataFrame) -> pd.Series:
        reasons = group.loc[group["failed"], "why"].value_counts()
        return pd.Series({"runs": len(group), "failed": int(group["failed"].sum()),
                          "rate": float(group["failed"].mean()),
                          "reasons": "; ".join(f"{r} ({n})" for r, n in reasons.items())})
    return table.groupby(["controller", "scenario"], sort=False).apply(
        summary, include_groups=False).reset_index()
