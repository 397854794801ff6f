"""The study report (report.md + figures/*.png), rebuilt only from a result directory's files.

Figures are drawn on the Agg canvas directly (no pyplot, no global backend switch).

Per scenario: controllers x metrics tables (absolute, mean over seeds, with units; relative to
the baseline with the overall index J), and figures of every output (reference dashed), every
input and the disturbances, all controllers overlaid. Design-model fragments (models/*.md) are
included with their relative links rewritten for report.md's location.
"""

from __future__ import annotations

import math
import posixpath
import re
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from acstudy.atomic import atomic_path
from acstudy.traces import (
    Trace,
    column_unit,
    controller_color,
    exogenous_traces,
    load_manifest,
    ordered_signals,
    read_traces,
    scenario_names,
)

REPORT_FILE = "report.md"
FIGURES_DIR = "figures"
MODELS_DIR = "models"
DPI = 110
METRIC_COLUMNS = (
    "run_id", "controller", "scenario", "seed", "metric", "signal", "unit", "value", "relative",
)
OVERALL_INDEX = "J"


def read_metrics(result_dir: Path) -> pd.DataFrame:
    """The tidy metrics table of a result directory."""
    path = Path(result_dir) / "metrics.parquet"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no metrics table")
    metrics = pd.read_parquet(path)
    missing = [column for column in METRIC_COLUMNS if column not in metrics.columns]
    if missing:
        raise ValueError(f"{path}: missing columns {missing}")
    metrics["signal"] = metrics["signal"].fillna("").astype(str)
    metrics["unit"] = metrics["unit"].fillna("").astype(str)
    return metrics


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def markdown_table(header: list[str], rows: list[list[str]], align: list[str]) -> str:
    """A GitHub-flavoured markdown table; ``align`` holds "l" or "r" per column."""
    rule = ["---:" if a == "r" else "---" for a in align]
    lines = [header, rule, *rows]
    return "\n".join("| " + " | ".join(_cell(c) for c in line) + " |" for line in lines)


def _number(value: float, spec: str = ".4g") -> str:
    if value is None or math.isnan(value):
        return "—"
    return "∞" if math.isinf(value) else format(value, spec)


def _seconds(value: float) -> str:
    return f"{value:g} s"


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def _save(fig: Figure, path: Path) -> None:
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)


def _rgb(manifest: dict, controller: str) -> tuple[float, float, float]:
    return tuple(c / 255 for c in controller_color(manifest, controller))


def _once(seen: set[str], label: str) -> str | None:
    """``label`` the first time it is asked for, else None (one legend entry each)."""
    if label in seen:
        return None
    seen.add(label)
    return label


def _plot_runs(ax: Axes, manifest: dict, traces: list[Trace], column: str) -> None:
    """Every run's ``column`` on ``ax``, coloured by controller, failures marked with x."""
    seen: set[str] = set()
    for trace in traces:
        if column not in trace.columns:
            continue
        controller = trace.run["controller"]
        color = _rgb(manifest, controller)
        values = trace.columns[column]
        ax.plot(trace.time, values, color=color, lw=1.3, label=_once(seen, controller))
        if trace.run["status"] == "failed" and len(trace.time):
            label = _once(seen, f"{controller} failed")
            ax.plot(trace.time[-1], values[-1], "x", color=color, ms=8, mew=2, label=label)


def _plot_exogenous(
    ax: Axes, traces: list[Trace], column: str, label: str | None = None, **style
) -> None:
    """A reference or disturbance ``column``, once per seed, labelled once."""
    for index, trace in enumerate(exogenous_traces(traces).values()):
        if column in trace.columns:
            ax.plot(trace.time, trace.columns[column], label=label if index == 0 else None, **style)


def _figure(title: str, ylabel: str) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(7.0, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.set_title(title)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _label(signal: str, unit: str) -> str:
    return f"{signal} [{unit}]" if unit else signal


def _scenario_figures(
    result_dir: Path, manifest: dict, scenario: str, traces: list[Trace]
) -> list[str]:
    """Writes the scenario's figures; returns their markdown image lines."""
    tracked = manifest.get("scenarios", {}).get(scenario, {}).get("tracked", [])
    images = []

    def emit(fig: Figure, name: str, caption: str) -> None:
        relative = f"{FIGURES_DIR}/{_slug(scenario)}-{name}.png"
        _save(fig, result_dir / relative)
        images.append(f"![{caption}]({relative})")

    for signal in ordered_signals(traces, "output", tracked):
        column = f"output/{signal}"
        ylabel = _label(signal, column_unit(traces, column))
        fig, ax = _figure(f"{scenario}: output {signal}", ylabel)
        _plot_runs(ax, manifest, traces, column)
        _plot_exogenous(ax, traces, f"reference/{signal}", label="reference",
                        color="black", ls="--", lw=1.0)
        ax.legend(loc="best", fontsize="small")
        emit(fig, f"output-{_slug(signal)}", f"{scenario}: output {signal}")
    for signal in ordered_signals(traces, "input"):
        column = f"input/{signal}"
        ylabel = _label(signal, column_unit(traces, column))
        fig, ax = _figure(f"{scenario}: input {signal}", ylabel)
        _plot_runs(ax, manifest, traces, column)
        ax.legend(loc="best", fontsize="small")
        emit(fig, f"input-{_slug(signal)}", f"{scenario}: input {signal}")
    disturbances = ordered_signals(traces, "disturbance")
    if disturbances:
        fig = Figure(figsize=(7.0, 2.4 * len(disturbances)), layout="constrained")
        axes = fig.subplots(len(disturbances), 1, sharex=True, squeeze=False)[:, 0]
        for ax, signal in zip(axes, disturbances):
            column = f"disturbance/{signal}"
            _plot_exogenous(ax, traces, column, color="tab:gray", lw=1.3)
            ax.set_ylabel(_label(signal, column_unit(traces, column)))
            ax.grid(True, alpha=0.3)
        axes[0].set_title(f"{scenario}: disturbances")
        axes[-1].set_xlabel("time [s]")
        emit(fig, "disturbances", f"{scenario}: disturbances")
    return images


def _mean(values: pd.Series) -> float:
    """Mean over seeds; undefined (NaN) if any seed's value is (e.g. never settled)."""
    return float(values.mean(skipna=False))


def _metric_tables(manifest: dict, metrics: pd.DataFrame) -> list[str]:
    """Absolute and relative controllers x metrics tables of one scenario's metrics."""
    if metrics.empty:
        return ["No metrics for this scenario."]
    groups = metrics.groupby(["controller", "metric", "signal"], sort=False)
    means = groups.agg(value=("value", _mean), relative=("relative", _mean))
    units = metrics.groupby(["metric", "signal"], sort=False)["unit"].first()
    keys = list(units.index)
    kpis = [key for key in keys if key[0] != OVERALL_INDEX]
    overall = [key for key in keys if key[0] == OVERALL_INDEX]
    controllers = list(manifest["controllers"])
    controllers += [c for c in dict.fromkeys(metrics["controller"]) if c not in controllers]

    def mean(controller: str, key: tuple[str, str], field: str) -> float:
        index = (controller, *key)
        return float(means.loc[index, field]) if index in means.index else math.nan

    def name(key: tuple[str, str]) -> str:
        return f"{key[0]} {key[1]}" if key[1] else key[0]

    def table(keys: list[tuple[str, str]], header: list[str], field: str, spec: str) -> str:
        rows = [[c, *[_number(mean(c, key, field), spec) for key in keys]] for c in controllers]
        return markdown_table(["controller", *header], rows, ["l", *["r"] * len(keys)])

    out = [
        "Absolute values, mean over seeds:",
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
        f"Relative to the baseline `{baseline}` (value / baseline value, mean over seeds; "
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
    result_dir: Path, manifest: dict, scenario: str, metrics: pd.DataFrame, traces: list[Trace]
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
    out += ["### Metrics", "", *_metric_tables(manifest, metrics)]
    out += _design_table(runs)
    images = _scenario_figures(result_dir, manifest, scenario, traces)
    if images:
        out += ["", "### Figures"]
        for image in images:
            out += ["", image]
    return out


def _design_table(runs: list[dict]) -> list[str]:
    """Controllers' design figures (``design_summary``), one row per controller (first seed)."""
    designs: dict[str, dict[str, float]] = {}
    for run in runs:
        if run.get("design") and run["controller"] not in designs:
            designs[run["controller"]] = run["design"]
    if not designs:
        return []
    keys = list(dict.fromkeys(k for design in designs.values() for k in design))
    rows = [[f"`{c}`"] + [_number(d[k]) if k in d else "—" for k in keys]
            for c, d in designs.items()]
    return ["", "### Controller designs", "",
            markdown_table(["controller", *keys], rows, ["l"] + ["r"] * len(keys))]


def build_report(result_dir: Path) -> Path:
    """Rebuild ``result_dir``/report.md and its figures from the stored files; returns the
    report's path."""
    result_dir = Path(result_dir)
    manifest = load_manifest(result_dir)
    ok_runs = {run["run_id"] for run in manifest["runs"] if run["status"] == "ok"}
    metrics = read_metrics(result_dir)
    metrics = metrics[metrics["run_id"].isin(ok_runs)]
    traces = read_traces(result_dir, manifest)

    lines = [f"# Study `{manifest['study']}`", "", *_summary(manifest)]
    for scenario in scenario_names(manifest):
        lines += _scenario_section(
            result_dir, manifest, scenario,
            metrics[metrics["scenario"] == scenario],
            [trace for trace in traces if trace.run["scenario"] == scenario],
        )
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
