"""The report's figures of one scenario, on the Agg canvas (no pyplot), in the recording's
display units (``acstudy.display``) and controller colours:

1. the comparison summary: each controller's relative indices (value / baseline value, mean
   over seeds; the compute metrics apart) as bars against the baseline's 1, J first;
2. each tracked output (reference dashed, the safety thresholds dotted on their signals);
3. the inputs, one panel each in one figure (a scenario's input bounds dashed);
4. the rest as one small-multiples figure: energy, the other outputs, the declared disturbances;
5. when a controller logs an internal signal ``mode`` (a switching controller's active mode,
   1-based): the mode sequences, with the switches marked on the tracked outputs;
6. per controller that records its switching partition (``acstudy.partition``): the switching
   sequence over the scheduling trajectory, on the partition (5 and 6:
   ``acstudy.figures_modes``);

and, in a study with several variants, the spread of J over the variants and seeds
(``variant_figure``). Legends sit outside the axes. Every figure is written as PNG (``DPI``)
and SVG beside it.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import matplotlib
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import NullLocator

from acstudy.atomic import atomic_path
from acstudy.display import DisplayUnit, ScenarioLayout
from acstudy.stored import Trace
from acstudy.figure_style import WIDTH, axis_label, legend_outside, rgb
from acstudy.figures_modes import mode_figure, partition_figure, partitioned_runs
from acstudy.traces import THRESHOLD_COLOR, controller_color, exogenous_traces

DPI = 150
OVERALL_INDEX = "J"  # the metric name of the overall relative index
COMPUTE_METRICS = ("time_ratio",)  # wall-clock figures: the report's compute section
MAX_TICKS = 7  # labelled ticks on the summary's log axis


def save_figure(fig: Figure, path: Path) -> None:
    """Write ``fig`` as PNG at ``DPI`` to ``path`` and as SVG beside it (same bytes for the same
    figure: no date; curves simplified within 0.5 px; the PNG's layout, computed once)."""
    FigureCanvasAgg(fig)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=DPI)
    fig.set_layout_engine("none")
    with matplotlib.rc_context({"svg.hashsalt": "acstudy", "path.simplify_threshold": 0.5}), \
            atomic_path(path.with_suffix(".svg")) as tmp:
        fig.savefig(tmp, format="svg", metadata={"Date": None})


VARIANT_STYLES = ("-", "--", ":", "-.", (0, (5, 1)), (0, (3, 1, 1, 1, 1, 1)))


def _plot_runs(ax: Axes, manifest: dict, traces: list[Trace], column: str,
               unit: DisplayUnit) -> None:
    """Every run's ``column`` on ``ax``, coloured by controller (traces of several variants:
    one line style per variant), failures marked with x; one legend entry per controller (and
    variant)."""
    variants = list(dict.fromkeys(trace.variant for trace in traces))
    seen: set[str] = set()
    for trace in traces:
        if column not in trace.columns:
            continue
        controller = trace.run["controller"]
        color = rgb(controller_color(manifest, controller))
        values = unit(trace.columns[column])
        name = controller if len(variants) < 2 else f"{controller} ({trace.variant})"
        style = VARIANT_STYLES[variants.index(trace.variant) % len(VARIANT_STYLES)]
        ax.plot(trace.time, values, color=color, lw=1.3, ls=style,
                label=None if name in seen else name)
        seen.add(name)
        if trace.run["status"] == "failed" and len(trace.time):
            failed = f"{name} failed"
            ax.plot(trace.time[-1], values[-1], "x", color=color, ms=8, mew=2,
                    label=None if failed in seen else failed)
            seen.add(failed)


def _plot_exogenous(ax: Axes, traces: list[Trace], column: str, unit: DisplayUnit,
                    label: str | None = None, **style) -> None:
    """A reference or disturbance ``column``, once per seed, labelled once."""
    for index, trace in enumerate(exogenous_traces(traces).values()):
        if column in trace.columns:
            ax.plot(trace.time, unit(trace.columns[column]),
                    label=label if index == 0 else None, **style)


def log_ticks(low: float, high: float) -> list[float]:
    """At most ``MAX_TICKS`` tick values of a log axis spanning [low, high] (> 0): 1-2-5 per
    decade, or 1-3, or the decades, or every n-th decade, whichever first fits."""
    first, last = math.floor(math.log10(low)), math.ceil(math.log10(high))
    for subs in ((1, 2, 5), (1, 3), (1,)):
        ticks = [m * 10.0 ** k for k in range(first, last + 1) for m in subs
                 if low <= m * 10.0 ** k <= high]
        if len(ticks) <= MAX_TICKS:
            return ticks
    step = math.ceil(len(ticks) / MAX_TICKS)
    return [10.0 ** k for k in range(first, last + 1) if (k - first) % step == 0
            and low <= 10.0 ** k <= high]


def summary_figure(manifest: dict, scenario: str, metrics: pd.DataFrame) -> Figure | None:
    """Relative indices per controller (horizontal bars from the baseline's 1, log scale when
    they span more than a factor 4) without the compute metrics; None without a baseline or
    relative values. A value a bar cannot show is a marker at the axis edge: 0 on a log axis
    (e.g. a settling time of 0) at the left, infinity at the right."""
    baseline = manifest.get("baseline")
    relative = metrics.dropna(subset=["relative"])
    relative = relative[(relative["controller"] != baseline)
                        & ~relative["metric"].isin(COMPUTE_METRICS)]
    if not baseline or relative.empty:
        return None
    means = relative.groupby(["metric", "signal", "controller"], sort=False)["relative"].mean()
    keys = list(dict.fromkeys((m, s) for m, s, _ in means.index))
    keys.sort(key=lambda key: key[0] != OVERALL_INDEX)  # J first, the rest in table order
    controllers = [c for c in manifest["controllers"] if c in set(relative["controller"])]
    height = 0.8 / max(len(controllers), 1)
    fig = Figure(figsize=(WIDTH, 0.9 + 0.28 * len(keys) * max(1, len(controllers)) ** 0.5),
                 layout="constrained")
    ax = fig.subplots()
    values = means.to_numpy(dtype=float)
    finite = [v for v in values if np.isfinite(v) and v > 0] + [1.0]
    log = max(finite) / min(finite) > 4 and not (values < 0).any()  # a negative ratio: linear
    low, high = min(finite) / 1.25, max(finite) * 1.25
    if log:
        ax.set_xscale("log")
        ticks = log_ticks(low, high)
        ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
        ax.xaxis.set_minor_locator(NullLocator())
    else:
        low = min(0.0, 1.1 * np.min(values[np.isfinite(values)], initial=0.0))
    ax.set_xlim(low, high)
    positions = np.arange(len(keys))
    edges: set[str] = set()
    for index, controller in enumerate(controllers):
        color = rgb(controller_color(manifest, controller))
        values = np.array([means.get((m, s, controller), math.nan) for m, s in keys])
        rows = positions - 0.4 + height * (index + 0.5)
        shown = np.isfinite(values) & ((values > 0) | (not log))
        ax.barh(rows[shown], values[shown] - 1.0, left=1.0, height=height * 0.9, color=color,
                label=controller)  # from the baseline's 1: left is less, right more
        for value, row in zip(values, rows):
            if value == math.inf or (log and value <= 0):
                x, marker = (high, ">") if value == math.inf else (low, "<")
                edges.add(marker)
                ax.plot(x, row, marker, color=color, ms=7, clip_on=False)
    ax.axvline(1.0, color="black", lw=1.0, label=f"baseline {baseline} = 1")
    for marker, text in (("<", "0, at the left edge (no bar on a log axis)"),
                         (">", "infinite, at the right edge")):
        if marker in edges:
            ax.add_line(Line2D([], [], color="black", marker=marker, ls="none", label=text))
    ax.set_yticks(positions, [f"{m} {s}".strip() for m, s in keys])
    ax.invert_yaxis()
    ax.set_xlabel(f"value / value of {baseline} (lower is better for J, errors, effort)")
    ax.set_title(f"{scenario}: relative to the baseline")
    ax.grid(True, axis="x", alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()  # below: the bars keep the width
    order = sorted(range(len(labels)), key=lambda i: labels[i] not in controllers)
    fig.legend([handles[i] for i in order], [labels[i] for i in order],
               loc="outside lower center", ncols=min(3, len(handles)), fontsize="small",
               frameon=False)
    return fig


def variant_figure(manifest: dict, scenario: str, metrics: pd.DataFrame) -> Figure | None:
    """J of every run (variant x seed) per controller as dots, the median as a bar, against
    the baseline's 1; None without J values."""
    overall = metrics[metrics["metric"] == OVERALL_INDEX].dropna(subset=["relative"])
    controllers = [c for c in manifest["controllers"] if c in set(overall["controller"])]
    if not controllers:
        return None
    fig = Figure(figsize=(WIDTH, 1.0 + 0.45 * len(controllers)), layout="constrained")
    ax = fig.subplots()
    for row, controller in enumerate(controllers):
        values = overall[overall["controller"] == controller]["relative"].to_numpy(float)
        color = rgb(controller_color(manifest, controller))
        ax.plot(values, np.full(len(values), row), "o", color=color, alpha=0.6, ms=5)
        ax.plot([np.median(values)] * 2, [row - 0.3, row + 0.3], color="black", lw=2)
    ax.axvline(1.0, color="black", lw=1.0, ls="--")
    ax.set_yticks(range(len(controllers)), controllers)
    ax.invert_yaxis()
    ax.set_xlabel(f"{OVERALL_INDEX} of each variant and seed (bar: median; lower is better)")
    ax.set_title(f"{scenario}: {OVERALL_INDEX} over the variants")
    ax.grid(True, axis="x", alpha=0.3)
    return fig


def scenario_figures(
    manifest: dict, scenario: str, traces: list[Trace], plan: ScenarioLayout,
    units: dict[str, DisplayUnit], metrics: pd.DataFrame,
    emit: Callable[[Figure, str, str], None],
) -> None:
    """Draws the scenario's figures, handing each to ``emit(figure, name, caption)``."""
    summary = summary_figure(manifest, scenario, metrics)
    if summary is not None:
        emit(summary, "summary", f"{scenario}: relative indices against the baseline")
    for signal in plan.tracked:
        column = f"output/{signal}"
        unit = units[column]
        fig = Figure(figsize=(WIDTH, 3.0), layout="constrained")
        ax = fig.subplots()
        ax.set(title=f"{scenario}: {signal}", xlabel="time [s]", ylabel=axis_label(signal, unit))
        ax.grid(True, alpha=0.3)
        _plot_runs(ax, manifest, traces, column, unit)
        _plot_exogenous(ax, traces, f"reference/{signal}", unit, label="reference",
                        color="black", ls="--", lw=1.0)
        for index, bound in enumerate(b for b in plan.bounds if b.signal == signal):
            ax.axhline(unit(np.array([bound.threshold]))[0], color=rgb(THRESHOLD_COLOR),
                       ls=":", lw=1.2, label=None if index else "safety threshold")
        legend_outside(ax)
        emit(fig, f"output-{signal}", f"{scenario}: output {signal}")
    if plan.inputs:
        emit(inputs_figure(manifest, scenario, traces, plan.inputs, units), "inputs",
             f"{scenario}: inputs")
    panels = [f"output/{s}" for s in plan.energy + plan.others]
    panels += [f"disturbance/{s}" for s in plan.disturbances]
    if panels:
        columns = 3 if len(panels) > 4 else min(2, len(panels))
        rows = math.ceil(len(panels) / columns)
        fig = Figure(figsize=(WIDTH * 1.4, 1.7 * rows + 0.6), layout="constrained")
        axes = fig.subplots(rows, columns, sharex=True, squeeze=False).ravel()
        for ax, column in zip(axes, panels):
            group, signal = column.split("/", 1)
            if group == "disturbance":
                _plot_exogenous(ax, traces, column, units[column], color="tab:gray", lw=1.2)
            else:
                _plot_runs(ax, manifest, traces, column, units[column])
            name = f"disturbance {signal}" if group == "disturbance" else signal
            ax.set_title(axis_label(name, units[column]), fontsize="small")
            ax.tick_params(labelsize="x-small")
            ax.grid(True, alpha=0.3)
            low, high = ax.get_ylim()  # flat within rounding: no offset notation on the noise
            if 0 < high - low <= 1e-9 * abs(low + high):
                ax.set_ylim(sorted((low + high) / 2 * np.array([0.99, 1.01])))
        for ax in axes[len(panels):]:
            ax.set_visible(False)
        for ax in axes[max(0, len(panels) - columns):len(panels)]:  # last in each column
            ax.set_xlabel("time [s]", fontsize="small")
            ax.tick_params(labelbottom=True)
        handles, labels = axes[0].get_legend_handles_labels()
        if handles:
            fig.legend(handles, labels, loc="outside upper center", ncols=len(handles),
                       fontsize="small", frameon=False)
        emit(fig, "others", f"{scenario}: energy, other outputs and disturbances")
    modes = mode_figure(manifest, scenario, traces, plan.tracked, units)
    if modes is not None:
        emit(modes, "modes", f"{scenario}: switching controllers' mode sequences")
    for controller, trace in partitioned_runs(manifest, traces).items():
        fig = partition_figure(manifest, scenario, trace, units)
        emit(fig, f"partition-{controller}",
             f"{scenario}: {controller}'s switching sequence on its partition")


def inputs_figure(manifest: dict, scenario: str, traces: list[Trace], inputs: list[str],
                  units: dict[str, DisplayUnit]) -> Figure:
    """The applied inputs, one panel each over a shared time axis, one legend; bounds dashed."""
    fig = Figure(figsize=(WIDTH, 0.8 + 2.0 * len(inputs)), layout="constrained")
    axes = fig.subplots(len(inputs), 1, sharex=True, squeeze=False)[:, 0]
    for ax, signal in zip(axes, inputs):
        column = f"input/{signal}"
        _plot_runs(ax, manifest, traces, column, units[column])
        ax.set_ylim(ax.get_ylim())  # the scenario's bounds drawn within the inputs' range
        for side, ls in (("max", "--"), ("min", "-.")):
            _plot_exogenous(ax, traces, f"input_{side}/{signal}", units[column],
                            label=f"{side} bound", color="black", ls=ls, lw=1.0)
        ax.set_ylabel(axis_label(signal, units[column]))
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"{scenario}: inputs")
    axes[-1].set_xlabel("time [s]")
    legend_outside(axes[0])
    return fig
