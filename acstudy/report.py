"""The study report (report.md + figures/*.png, with an SVG beside each), rebuilt only from a
result directory's files.

Figures are drawn on the Agg canvas directly (no pyplot, no global backend switch).

After the study's summary: the verdict across scenarios (J per controller and scenario, mean
and rank, ``acstudy.report_tables``), the energy beside J (``acstudy.report_energy``) and
every controller's parameters
(``acstudy.report_designs``). Per scenario: controllers x metrics tables (absolute, mean over
seeds ± the 95 % interval, with units; relative to the baseline with the overall index J;
the compute metrics apart), the design figures the runs recorded, and the figures of
``acstudy.figures`` (the comparison summary first, then tracked outputs, the inputs, and the
rest as one small-multiples figure). In a study with several variants these are the main
variant's (``acstudy.display.main_variant``), followed by J per variant and controller and the
spread over variants and seeds (median and worst of J and of the index's metrics). Then the
compute section (wall time and time ratio per controller) and the design-model fragments
(models/*.md) with their relative links rewritten for report.md's location.
"""

from __future__ import annotations

import math
import posixpath
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa

from acstudy.atomic import atomic_path
from acstudy.display import NOMINAL, main_variant, variant_names
from acstudy.figures import (COMPUTE_METRICS, OVERALL_INDEX, save_figure, scenario_figures,
                              variant_figure)
from acstudy.metrics import DEFAULT_INDEX_WEIGHTS
from acstudy.results import ResultError
from acstudy.robustness import mean_interval
from acstudy.report_designs import design_table, parameters_section
from acstudy.report_energy import energy_section
from acstudy.report_pareto import pareto_section
from acstudy.report_tables import (MAX_COMPARED_VARIANTS, compute_section, named_controllers,
                                   number, partial_controllers, variant_comparison,
                                   verdict_section)
from acstudy.report_tuning import tuning_section
from acstudy.robustness_report import robustness_section
from acstudy.stored import Trace, load_manifest, read_declaration, read_traces
from acstudy.tables import markdown_table
from acstudy.traces import layout, scenario_names, study_units

REPORT_FILE = "report.md"
FIGURES_DIR = "figures"
MODELS_DIR = "models"
METRIC_COLUMNS = (
    "run_id", "controller", "scenario", "seed", "metric", "signal", "unit", "value", "relative",
)


def read_metrics(result_dir: Path) -> pd.DataFrame:
    """The tidy metrics table of a result directory."""
    path = Path(result_dir) / "metrics.parquet"
    if not path.is_file():
        raise ResultError(f"{path}: no metrics table")
    try:
        metrics = pd.read_parquet(path)
    except (pa.ArrowException, OSError, ValueError) as exc:
        raise ResultError(f"{path}: unreadable (damaged or truncated): {exc}") from None
    missing = [column for column in METRIC_COLUMNS if column not in metrics.columns]
    if missing:
        raise ResultError(f"{path}: missing columns {missing}")
    if "variant" not in metrics.columns:  # written before studies had variants
        metrics["variant"] = NOMINAL
    metrics["variant"] = metrics["variant"].fillna(NOMINAL).astype(str)
    metrics["signal"] = metrics["signal"].fillna("").astype(str)
    metrics["unit"] = metrics["unit"].fillna("").astype(str)
    return metrics


def _seconds(value: float) -> str:
    return f"{value:g} s"


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def _label(signal: str, unit: str) -> str:
    return f"{signal} [{unit}]" if unit else signal


def _scenario_figures(
    result_dir: Path, manifest: dict, scenario: str, traces: list[Trace], metrics: pd.DataFrame,
    units: dict, declaration: dict, variant_metrics: pd.DataFrame | None = None,
) -> list[str]:
    """Writes the scenario's figures (``acstudy.figures``; with ``variant_metrics``, every
    variant's, the spread of J over them first); returns their markdown image lines."""
    images = []

    def emit(fig, name: str, caption: str) -> None:
        relative = f"{FIGURES_DIR}/{_slug(scenario)}-{_slug(name)}.png"
        save_figure(fig, result_dir / relative)
        images.append(f"![{caption}]({relative})")

    spread = variant_figure(manifest, scenario, variant_metrics) \
        if variant_metrics is not None else None
    if spread is not None:
        emit(spread, "variants", f"{scenario}: J over the variants and seeds")
    if traces or not metrics.empty:
        plan = layout(manifest, declaration, scenario, traces)
        scenario_figures(manifest, scenario, traces, plan, units, metrics, emit)
    return images


def _mean(values: pd.Series) -> float:
    """Mean over seeds; undefined (NaN) if any seed's value is (e.g. never settled)."""
    return float(values.mean(skipna=False))


def _half_width(values: pd.Series) -> float:
    """Half-width of the 95 % Student-t interval of the mean over seeds (NaN for one seed or
    an undefined value)."""
    if values.isna().any() or np.isinf(values.to_numpy(dtype=float)).any():
        return math.nan
    return mean_interval(values.to_numpy(dtype=float))[1]


def _metric_tables(manifest: dict, metrics: pd.DataFrame) -> list[str]:
    """Absolute and relative controllers x metrics tables of one scenario's metrics."""
    metrics = metrics[~metrics["metric"].isin(COMPUTE_METRICS)]
    if metrics.empty:
        return ["No metrics for this scenario."]
    groups = metrics.groupby(["controller", "metric", "signal"], sort=False)
    means = groups.agg(value=("value", _mean), relative=("relative", _mean),
                       value_half=("value", _half_width),
                       relative_half=("relative", _half_width))
    seeds = metrics["seed"].nunique()
    units = metrics.groupby(["metric", "signal"], sort=False)["unit"].first()
    keys = list(units.index)
    kpis = [key for key in keys if key[0] != OVERALL_INDEX]
    overall = [key for key in keys if key[0] == OVERALL_INDEX]
    controllers = list(manifest["controllers"])
    controllers += [c for c in dict.fromkeys(metrics["controller"]) if c not in controllers]

    def mean(controller: str, key: tuple[str, str], field: str) -> float:
        index = (controller, *key)
        return float(means.loc[index, field]) if index in means.index else math.nan

    def cell(controller: str, key: tuple[str, str], field: str, spec: str) -> str:
        half = mean(controller, key, f"{field}_half")
        text = number(mean(controller, key, field), spec)
        return text if math.isnan(half) else f"{text} ± {number(half, spec)}"

    def name(key: tuple[str, str]) -> str:
        return f"{key[0]} {key[1]}" if key[1] else key[0]

    def table(keys: list[tuple[str, str]], header: list[str], field: str, spec: str) -> str:
        rows = [[c, *[cell(c, key, field, spec) for key in keys]] for c in controllers]
        return markdown_table(["controller", *header], rows, ["l", *["r"] * len(keys)])

    over = "mean over seeds" + (f" ± the 95 % interval of the mean ({seeds} seeds)"
                                if seeds > 1 else "")
    out = [
        f"Absolute values, {over}:",
        "",
        table(kpis, [_label(name(key), units[key]) for key in kpis], "value", ".4g"),
    ]
    if np.isinf(means["value"].to_numpy(dtype=float)).any():
        out += ["", "∞: unbounded on some run (settling_time: the error was still outside the "
                "band when the reference changed again or the run ended: never settled)."]
    baseline = manifest.get("baseline")
    if not baseline:
        return [*out, "", "No baseline controller: no relative indices."]
    out += [
        "",
        f"Relative to the baseline `{baseline}` (value / baseline value, {over}; "
        f"{OVERALL_INDEX} is the weighted overall index, lower is better):",
        "",
        table(kpis + overall, [name(key) for key in kpis + overall], "relative", ".3f"),
    ]
    index = {c: mean(c, (OVERALL_INDEX, ""), "relative") for c in controllers}
    ranked = sorted((value, c) for c, value in index.items() if not math.isnan(value))
    if ranked:
        ranking = ", ".join(f"{c} ({value:.3f})" for value, c in ranked)
        out += ["", f"Ranking by {OVERALL_INDEX}: {ranking}."]
    return out


def _failure(run: dict) -> str:
    at = f" at {_seconds(run['failed_at'])}" if run.get("failed_at") is not None else ""
    reason = run.get("reason") or "no reason given"
    return f"`{run['controller']}` seed {run['seed']} failed{at}: {reason}"


def _summary(manifest: dict) -> list[str]:
    runs = manifest["runs"]
    failed = [run for run in runs if run["status"] == "failed"]
    baseline = manifest.get("baseline")
    controllers = [
        f"`{c}`" + (" (baseline)" if c == baseline else "") for c in manifest["controllers"]
    ]
    scenarios = []
    for name in scenario_names(manifest):
        spec = manifest.get("scenarios", {}).get(name, {})
        details = [
            _seconds(spec["duration"]) if "duration" in spec else None,
            f"sample time {_seconds(spec['sample_time'])}" if "sample_time" in spec else None,
            "tracked: " + ", ".join(spec["tracked"]) if spec.get("tracked") else None,
        ]
        scenarios.append(f"`{name}` (" + "; ".join(d for d in details if d) + ")")
    seeds = sorted({run["seed"] for run in runs})
    out = [
        f"{len(runs)} runs, {len(runs) - len(failed)} ok, {len(failed)} failed.",
        "",
        "- Controllers: " + ", ".join(controllers),
        "- Scenarios: " + ", ".join(scenarios),
        "- Seeds: " + ", ".join(str(s) for s in seeds),
    ]
    variants = variant_names(manifest)
    if len(variants) > 1:
        kinds = [((manifest.get("variants") or {}).get(v) or {}).get("kind") for v in variants]
        counts = ", ".join(f"{kinds.count(k)} {k}" for k in dict.fromkeys(kinds) if k)
        out.append(f"- Variants ({counts or len(variants)}): "
                   + ", ".join(f"`{v}`" for v in variants))
    if failed:
        rows = [
            [run["run_id"], run["controller"], run["scenario"], str(run["seed"]),
             "—" if run.get("failed_at") is None else f"{run['failed_at']:g}",
             run.get("reason") or "—"]
            for run in failed
        ]
        header = ["run", "controller", "scenario", "seed", "failed at [s]", "reason"]
        align = ["l", "l", "l", "r", "r", "l"]
        out += ["", "Failed runs:", "", markdown_table(header, rows, align)]
    return out


_LINK = re.compile(r"(!?\[[^\]]*\]\()([^)\s]+)")
_LINK_DEFINITION = re.compile(r"^(\s*\[[^\]]+\]:\s*)(\S+)")
_FENCE = re.compile(r"^\s*(```|~~~)")
_HEADING = re.compile(r"^(#{1,6})(?=\s)")


def _rebase(target: str) -> str:
    """A link target of a models/ fragment, relative to the result directory instead."""
    if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", target) or target.startswith(("/", "#")):
        return target
    return posixpath.normpath(posixpath.join(MODELS_DIR, target))


def include_fragment(text: str, levels: int = 2) -> str:
    """A models/ fragment ready for report.md: relative links rebased, headings demoted by
    ``levels`` (fenced code untouched)."""
    lines, fenced = [], False
    for line in text.splitlines():
        if _FENCE.match(line):
            fenced = not fenced
        elif not fenced:
            line = _HEADING.sub(lambda m: "#" * min(6, len(m.group(1)) + levels), line)
            line = _LINK.sub(lambda m: m.group(1) + _rebase(m.group(2)), line)
            line = _LINK_DEFINITION.sub(lambda m: m.group(1) + _rebase(m.group(2)), line)
        lines.append(line)
    return "\n".join(lines).strip()


def _scenario_section(
    result_dir: Path, manifest: dict, scenario: str, metrics: pd.DataFrame, traces: list[Trace],
    units: dict, declaration: dict,
) -> list[str]:
    spec = manifest.get("scenarios", {}).get(scenario, {})
    runs = [run for run in manifest["runs"] if run["scenario"] == scenario]
    failed = [run for run in runs if run["status"] == "failed"]
    out = ["", f"## Scenario `{scenario}`", ""]
    if spec.get("tracked"):
        out += ["Tracked outputs: " + ", ".join(spec["tracked"]) + ".", ""]
    if failed:
        failures = "; ".join(_failure(run) for run in failed)
        out += [f"Failed runs (their metrics are not in the means): {failures}.", ""]
    variants, spread, every = variant_names(manifest), [], None
    if len(variants) > 1:
        every = metrics
        main = main_variant(manifest)
        spread = _variant_tables(manifest, metrics, variants, declaration)
        every_trace = len(variants) <= MAX_COMPARED_VARIANTS
        out += [f"Metrics {'' if every_trace else 'and figures '}of variant `{main}`"
                + ("; every variant under Variants" if spread else "")
                + ("; the figures draw every variant, a line style each." if every_trace
                   else "."), ""]
        metrics = metrics[metrics["variant"] == main]
        if not every_trace:
            traces = [trace for trace in traces if trace.variant == main]
    out += ["### Metrics", "", *_metric_tables(manifest, metrics)]
    out += design_table(runs)
    out += spread
    here = {run["controller"] for run in runs}
    partial = [c for c in partial_controllers(manifest) if c in here]
    if partial and len(partial) < len(here):
        traces = [trace for trace in traces if trace.run["controller"] not in partial]
        metrics = metrics[~metrics["controller"].isin(partial)]
        every = None if every is None else every[~every["controller"].isin(partial)]
        out += ["", "The figures leave out the controllers that run only part of the study "
                f"(`run_on`; in the tables above): {named_controllers(partial, declaration)}."]
    images = _scenario_figures(result_dir, manifest, scenario, traces, metrics, units,
                               declaration, every)
    if images:
        out += ["", "### Figures"]
        for image in images:
            out += ["", image]
    return out


def _variant_label(manifest: dict, variant: str) -> str:
    """A variant with what it varies (``manifest["variants"]``): ``mc003 (plant.UA_e 1.1)``."""
    spec = (manifest.get("variants") or {}).get(variant) or {}
    varied = [f"{group}.{name} {value:.4g}" if isinstance(value, (int, float)) else
              f"{group}.{name} {value}"
              for group in ("plant", "disturbances", "bias", "plant_params")
              for name, value in (spec.get(group) or {}).items()]
    return f"`{variant}` ({', '.join(varied)})" if varied else f"`{variant}`"


def _variant_tables(manifest: dict, metrics: pd.DataFrame, variants: list[str],
                    declaration: dict) -> list[str]:
    """J per variant and controller (mean over seeds), and per controller the median and worst
    (largest) over variants and seeds of J and of the index's metrics."""
    if metrics.empty:
        return []
    controllers = list(manifest["controllers"])
    controllers += [c for c in dict.fromkeys(metrics["controller"]) if c not in controllers]
    out = ["", "### Variants", ""]
    overall = metrics[metrics["metric"] == OVERALL_INDEX]
    if not overall.empty:
        means = overall.groupby(["variant", "controller"])["relative"].agg(_mean)
        rows = [[_variant_label(manifest, v), *[number(means.get((v, c), math.nan), ".3f")
                                                 for c in controllers]]
                for v in variants if v in set(overall["variant"])]
        out += [f"{OVERALL_INDEX} per variant (mean over seeds; lower is better):", "",
                markdown_table(["variant", *controllers], rows, ["l", *["r"] * len(controllers)]),
                ""]
    weights = declaration.get("index") or DEFAULT_INDEX_WEIGHTS
    keys = [(OVERALL_INDEX, "")] if not overall.empty else []
    keys += list(dict.fromkeys(
        (m, s) for m, s in zip(metrics["metric"], metrics["signal"]) if m in weights))
    field = {key: "relative" if key[0] == OVERALL_INDEX else "value" for key in keys}
    units = metrics.groupby(["metric", "signal"])["unit"].first()
    rows = []
    for key in keys:
        label = f"{key[0]} {key[1]}".strip()
        label = _label(label, units.get(key, "")) if key[0] != OVERALL_INDEX else label
        row = [label]
        for c in controllers:
            values = metrics[(metrics["controller"] == c) & (metrics["metric"] == key[0])
                             & (metrics["signal"] == key[1])][field[key]].astype(float)
            spec = ".3f" if key[0] == OVERALL_INDEX else ".4g"
            row.append(f"{number(values.median(), spec)} / "
                       f"{number(values.max(skipna=False), spec)}" if len(values) else "—")
        rows.append(row)
    if rows:
        out += [f"Spread over the {len(variants)} variants and the seeds, median / worst "
                "(largest):", "",
                markdown_table(["metric", *controllers], rows,
                               ["l", *["r"] * len(controllers)])]
    else:
        out += [f"No overall index {OVERALL_INDEX} (no baseline, or none of the index's "
                "metrics): no spread over the variants."]
    return out + variant_comparison(manifest, metrics, variants,
                                    lambda v: _variant_label(manifest, v))


def build_report(result_dir: Path) -> Path:
    """Rebuild ``result_dir``/report.md and its figures from the stored files; returns the
    report's path."""
    result_dir = Path(result_dir)
    manifest = load_manifest(result_dir)
    ok_runs = {run["run_id"] for run in manifest["runs"] if run["status"] == "ok"}
    metrics = read_metrics(result_dir)
    metrics = metrics[metrics["run_id"].isin(ok_runs)]
    traces = read_traces(result_dir, manifest)
    units = study_units(traces)
    declaration = read_declaration(result_dir)

    signals = {column.split("/", 1)[1]: unit for trace in traces
               for column, unit in trace.units.items() if "/" in column}
    lines = [f"# Study `{manifest['study']}`", "", *_summary(manifest)]
    lines += tuning_section(result_dir, manifest, declaration)
    lines += verdict_section(manifest, metrics, declaration)
    lines += pareto_section(result_dir, manifest, metrics, declaration, FIGURES_DIR)
    lines += energy_section(manifest, metrics, declaration)
    lines += parameters_section(result_dir, manifest, declaration, signals)
    lines += robustness_section(result_dir, manifest, metrics, declaration)
    for scenario in scenario_names(manifest):
        lines += _scenario_section(
            result_dir, manifest, scenario,
            metrics[metrics["scenario"] == scenario],
            [trace for trace in traces if trace.run["scenario"] == scenario],
            units, declaration,
        )
    lines += compute_section(result_dir, manifest, metrics)
    fragments = sorted((result_dir / MODELS_DIR).glob("*.md"))
    if fragments:
        lines += ["", "## Design models"]
        for fragment in fragments:
            text = include_fragment(fragment.read_text(encoding="utf-8"))
            lines += ["", f"### {fragment.stem}", "", text]

    path = result_dir / REPORT_FILE
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
