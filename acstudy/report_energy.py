"""The study report's energy table: per scenario and controller, the overall index J beside the
energy metric's mean COP and compressor work (and that work relative to the baseline's)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from acstudy.figures import OVERALL_INDEX
from acstudy.metrics import DEFAULT_INDEX_WEIGHTS, ENERGY_INDEX
from acstudy.report_tables import controller_order, with_interval
from acstudy.robustness import mean_interval
from acstudy.tables import markdown_table

COP = "mean_COP"


def _per_seed(metrics: pd.DataFrame, metric: str, field: str) -> pd.Series:
    """``field`` of ``metric`` per (controller, scenario, seed), the mean over the variants."""
    rows = metrics[metrics["metric"] == metric]
    return rows.groupby(["controller", "scenario", "seed"])[field].mean()


def _cell(values: pd.Series, key: tuple[str, str], spec: str, scale: float = 1.0) -> str:
    """Mean over the seeds ± the 95 % interval of ``values`` at (controller, scenario)."""
    if key not in values.index.droplevel(2):
        return "—"
    seeds = values.loc[key].to_numpy(dtype=float) / scale
    if not np.isfinite(seeds).all():
        return "—"
    return with_interval(*mean_interval(seeds), spec)


def _weights(declaration: dict) -> str:
    weights = declaration.get("index") or dict(DEFAULT_INDEX_WEIGHTS)
    listed = ", ".join(f"{name} {weight:g}" for name, weight in weights.items())
    if weights.get(ENERGY_INDEX, 0) > 0:
        return f"J's weights: {listed}; the relative compressor work is in J."
    return (f"J's weights: {listed}; energy is not in J (a weight `index.{ENERGY_INDEX}` "
            "would put the relative compressor work in it).")


def energy_section(manifest: dict, metrics: pd.DataFrame, declaration: dict) -> list[str]:
    """Markdown lines of the energy table (finished runs' ``metrics``); [] when no run has a
    compressor work."""
    if metrics[metrics["metric"] == ENERGY_INDEX].empty:
        return []
    index = _per_seed(metrics, OVERALL_INDEX, "relative")
    cop = _per_seed(metrics, COP, "value")
    work = _per_seed(metrics, ENERGY_INDEX, "value")
    relative = _per_seed(metrics, ENERGY_INDEX, "relative")
    scenarios = list(dict.fromkeys(r["scenario"] for r in manifest["runs"]))
    rows = []
    for scenario in scenarios:
        for c in controller_order(manifest, metrics):
            key = (c, scenario)
            if key not in work.index.droplevel(2):
                continue
            rows.append([f"`{scenario}`", f"`{c}`", _cell(index, key, ".3f"),
                         _cell(cop, key, ".3f"), _cell(work, key, ".4g", 1e3),
                         _cell(relative, key, ".3f")])
    seeds = len({r["seed"] for r in manifest["runs"]})
    over = "mean over the seeds" + (" ± the 95 % interval of the mean" if seeds > 1 else "")
    baseline = manifest.get("baseline")
    ratio = f"compressor work / `{baseline}`'s" if baseline else "compressor work / baseline's"
    return ["", "## Energy beside J", "",
            f"Per scenario and controller, {over} (each seed's value the mean over the "
            f"variants): {OVERALL_INDEX} (lower is better), the mean COP (useful heat / "
            "compressor work over the run) and the compressor work. " + _weights(declaration),
            "", markdown_table(["scenario", "controller", OVERALL_INDEX, "mean COP",
                                "compressor work [kJ]", ratio], rows,
                               ["l", "l", "r", "r", "r", "r"])]

