"""The study report's study-wide tables: the verdict across scenarios (J per controller and
scenario, the mean over the scenarios and a rank that shows ties) and the compute section
(wall time and time ratio per controller)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from acstudy.figures import COMPUTE_METRICS, OVERALL_INDEX
from acstudy.results import ResultError
from acstudy.robustness import mean_interval
from acstudy.tables import markdown_table


def number(value: float, spec: str = ".4g") -> str:
    """``value`` formatted by ``spec``; — for None or NaN, ∞ for infinity."""
    if value is None or math.isnan(value):
        return "—"
    return "∞" if math.isinf(value) else format(value, spec)


def with_interval(mean: float, half: float, spec: str) -> str:
    """``mean ± half`` (the half-width left out when undefined)."""
    text = number(mean, spec)
    return text if math.isnan(half) or math.isnan(mean) else f"{text} ± {number(half, spec)}"


def controller_order(manifest: dict, metrics: pd.DataFrame) -> list[str]:
    """The manifest's controllers, then any other the metrics name."""
    controllers = list(manifest["controllers"])
    return controllers + [c for c in dict.fromkeys(metrics["controller"]) if c not in controllers]


def _interval(values: np.ndarray) -> tuple[float, float]:
    """Mean and 95 % Student-t half-width over seeds; both NaN when a value is not finite."""
    values = np.asarray(values, dtype=float)
    if len(values) == 0 or not np.isfinite(values).all():
        return math.nan, math.nan
    return mean_interval(values)


def partial_controllers(manifest: dict) -> list[str]:
    """The controllers declared to run only some of the study's scenarios and seeds
    (``acstudy.run_on``), in the manifest's order."""
    pairs = {(r["scenario"], r["seed"]) for r in manifest["runs"]}
    ran: dict[str, set] = {}
    for r in manifest["runs"]:
        ran.setdefault(r["controller"], set()).add((r["scenario"], r["seed"]))
    return [c for c in ran if ran[c] != pairs]


def verdict(manifest: dict, metrics: pd.DataFrame) -> pd.DataFrame:
    """Per controller that runs every scenario and seed (not the :func:`partial_controllers`): per
    scenario the mean of J over its seeds (each seed's J the mean over the variants) with the
    half-width of its 95 % interval, the count of failed runs, and over the scenarios the mean
    of those means with the interval over the seeds that every scenario ran; ``rank`` = 1 + the
    number of controllers whose interval lies wholly below (one seed: whose mean is lower),
    ``tied`` the controllers whose interval overlaps. Sorted by rank."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in manifest["runs"]))
    overall = metrics[metrics["metric"] == OVERALL_INDEX]
    per_seed = overall.groupby(["controller", "scenario", "seed"])["relative"].mean()
    failed: dict[tuple[str, str], int] = {}
    for r in manifest["runs"]:
        if r["status"] != "ok":
            failed[(r["controller"], r["scenario"])] = failed.get(
                (r["controller"], r["scenario"]), 0) + 1
    by_seed = {key: group.droplevel([0, 1])
               for key, group in per_seed.groupby(level=[0, 1], sort=False)}
    rows = []
    partial = set(partial_controllers(manifest))
    for c in controller_order(manifest, overall):
        if c in partial:
            continue
        row: dict = {"controller": c}
        seeds = None
        for s in scenarios:
            values = by_seed.get((c, s), pd.Series(dtype=float))
            row[(s, "mean")], row[(s, "half")] = _interval(values.to_numpy())
            row[(s, "failed")] = int(failed.get((c, s), 0))
            seeds = set(values.index) if seeds is None else seeds & set(values.index)
        means = [row[(s, "mean")] for s in scenarios]
        complete = not np.isnan(means).any() and not any(row[(s, "failed")] for s in scenarios)
        row["mean"] = float(np.mean(means)) if scenarios and complete else math.nan
        common = sorted(seeds or [])
        across = [np.mean([per_seed[(c, s, seed)] for s in scenarios]) for seed in common]
        row["half"] = _interval(np.array(across))[1] if complete and len(common) > 1 \
            else math.nan
        rows.append(row)
    table = pd.DataFrame(rows)
    low, high = table["mean"] - table["half"], table["mean"] + table["half"]
    ranks, tied = [], []
    for i in range(len(table)):
        if math.isnan(table["mean"][i]):
            ranks.append(math.nan)
            tied.append([])
            continue
        intervals = not math.isnan(table["half"][i])
        better = (high < low[i]) if intervals else (table["mean"] < table["mean"][i])
        ranks.append(1 + int(better.sum()))
        overlap = (low <= high[i]) & (high >= low[i]) & (table.index != i)
        tied.append(list(table["controller"][overlap]) if intervals else [])
    table["rank"], table["tied"] = ranks, tied
    return table.sort_values(["rank", "mean"], kind="stable", na_position="last") \
        .reset_index(drop=True)


def verdict_section(manifest: dict, metrics: pd.DataFrame, declaration: dict | None = None
                    ) -> list[str]:
    """Markdown lines of the cross-scenario summary; [] without a J (no baseline)."""
    if metrics[metrics["metric"] == OVERALL_INDEX].empty:
        return []
    table = verdict(manifest, metrics)
    scenarios = list(dict.fromkeys(r["scenario"] for r in manifest["runs"]))
    seeds = len({r["seed"] for r in manifest["runs"]})
    variants = len({r.get("variant", "nominal") for r in manifest["runs"]}) > 1
    rows = []
    for row in table.to_dict("records"):
        cells = []
        for s in scenarios:
            cell = with_interval(row[(s, "mean")], row[(s, "half")], ".3f")
            failures = row[(s, "failed")]
            cells.append(cell + (f" ({failures} failed)" if failures else ""))
        rows.append([number(row["rank"], ".0f"), f"`{row['controller']}`", *cells,
                     with_interval(row["mean"], row["half"], ".3f"),
                     ", ".join(f"`{c}`" for c in row["tied"]) or "—"])
    over = "the seeds" + (" (each seed's J the mean over the variants)" if variants else "")
    rule = ("rank: 1 + the number of controllers whose 95 % interval of the mean J lies wholly "
            "below this one's; controllers whose intervals overlap share a rank (tied with)"
            if seeds > 1 else "one seed, so no intervals: rank by the mean alone")
    return ["", "## Verdict across scenarios", "",
            f"{OVERALL_INDEX} (lower is better, the baseline's is 1) per controller and "
            f"scenario, mean over {over} ± the 95 % interval of the mean, and its mean over "
            f"the scenarios (interval over the seeds every scenario ran); {rule}. A "
            "controller with failed runs has no mean over the scenarios and no rank."
            + _partial_note(manifest, declaration or {}), "",
            markdown_table(["rank", "controller", *[f"{OVERALL_INDEX} `{s}`" for s in scenarios],
                            f"mean {OVERALL_INDEX}", "tied with"], rows,
                           ["r", "l", *["r"] * (len(scenarios) + 1), "l"])]


def named_controllers(controllers: list[str], declaration: dict) -> str:
    """The controllers as a list for the text, a sweep's points (``acstudy.sweeps``) all
    there as "`NAME`'s N points"."""
    names, sweeps = [], (declaration.get("sweeps") or {}).items()
    for c in controllers:
        family = next((f for f, sweep in sweeps if c in sweep["points"]), None)
        if family is None:
            names.append(f"`{c}`")
            continue
        points = [p for p in declaration["sweeps"][family]["points"] if p in controllers]
        label = (f"`{family}`'s {len(points)} points" if len(points) > 1 else f"`{c}`")
        if label not in names:
            names.append(label)
    return ", ".join(names)


def _partial_note(manifest: dict, declaration: dict) -> str:
    partial = partial_controllers(manifest)
    if not partial:
        return ""
    return (" Not ranked, as they run only part of the scenarios and seeds (`run_on`; their "
            f"scenarios' sections give them): {named_controllers(partial, declaration)}.")


def _loop_seconds(result_dir: Path, run: dict) -> dict:
    """A run's trace metadata ``run`` (controller_seconds, plant_seconds, ...); {} without."""
    path = result_dir / (run.get("trace") or "")
    if not run.get("trace") or not path.is_file():
        return {}
    try:
        metadata = pq.read_schema(path).metadata or {}
        return json.loads(metadata.get(b"acstudy", b"{}")).get("run") or {}
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ResultError(f"{path}: unreadable trace of run {run['run_id']!r}: {exc}") from None


def compute_section(result_dir: Path, manifest: dict, metrics: pd.DataFrame) -> list[str]:
    """Markdown lines of the compute section: per controller over its finished runs, the wall
    time in the controller (and its estimators) and in the plant simulator per run, and the
    time ratio (``COMPUTE_METRICS``); [] when no run has either."""
    ratios = metrics[metrics["metric"].isin(COMPUTE_METRICS)]
    runs = [r for r in manifest["runs"] if r["status"] == "ok"]
    seconds = {r["run_id"]: _loop_seconds(Path(result_dir), r) for r in runs}
    rows = []
    for c in controller_order(manifest, ratios):
        mine = [seconds[r["run_id"]] for r in runs if r["controller"] == c]
        timed = [s for s in mine if "controller_seconds" in s]
        ratio = ratios[ratios["controller"] == c]["value"].to_numpy(dtype=float)
        if not timed and not len(ratio):
            continue
        rows.append([f"`{c}`", str(len(mine)),
                     number(np.mean([s["controller_seconds"] for s in timed]) if timed
                            else math.nan, ".3g"),
                     number(np.mean([s.get("plant_seconds", math.nan) for s in timed])
                            if timed else math.nan, ".3g"),
                     with_interval(*_interval(ratio), ".3g") if len(ratio) else "—",
                     number(ratio.max() if len(ratio) else math.nan, ".3g")])
    if not rows:
        return []
    return ["", "## Compute", "",
            "Wall time per finished run (mean over the runs of every scenario) spent in the "
            "controller's steps (with its estimators) and in the plant simulator, and the time "
            "ratio: controller wall time per step / sample time (below 1: faster than real "
            "time), mean ± the 95 % interval over the runs, and the largest. Wall-clock "
            "figures depend on the machine and its load; they are not quality indices.", "",
            markdown_table(["controller", "runs", "controller [s/run]", "plant [s/run]",
                            "time ratio", "largest time ratio"], rows,
                           ["l", "r", "r", "r", "r", "r"])]


MAX_COMPARED_VARIANTS = 6  # up to this many variants, every metric is given per variant


def variant_comparison(manifest: dict, metrics: pd.DataFrame, variants: list[str],
                       label) -> list[str]:
    """Per controller, every metric of the scenario (``metrics``) per variant, the mean over
    seeds, for a study on at most ``MAX_COMPARED_VARIANTS`` plants ([] beyond); ``label``
    names a variant with what it changes."""
    if not 1 < len(variants) <= MAX_COMPARED_VARIANTS or metrics.empty:
        return []
    values = metrics[metrics["metric"] != OVERALL_INDEX]
    means = values.groupby(["controller", "metric", "signal", "unit", "variant"], sort=False)[
        "value"].agg(lambda v: v.astype(float).mean(skipna=False)).unstack("variant")
    out = []
    for controller in controller_order(manifest, values):
        if controller not in means.index.get_level_values("controller"):
            continue
        rows = [[" ".join(filter(None, (m, s))) + (f" [{u}]" if u else ""),
                 *[number(row.get(v, math.nan)) for v in variants]]
                for (m, s, u), row in means.loc[controller].iterrows()]
        out += ["", f"Every metric of `{controller}` per variant (mean over seeds):", "",
                markdown_table(["metric", *[label(v) for v in variants]], rows,
                               ["l", *["r"] * len(variants)])]
    return out
