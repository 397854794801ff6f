"""The report's figures of switching controllers (``acstudy.figures`` items 5 and 6): the mode
sequences of a controller that logs an internal signal ``mode``, with the switches marked on
the tracked outputs, and the switching sequence over the scheduling trajectory on the
partition a controller records (``acstudy.partition``)."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from acstudy.display import DisplayUnit
from acstudy.figure_style import WIDTH, axis_label, legend_outside, rgb
from acstudy.partition import SwitchingPartition
from acstudy.stored import Trace
from acstudy.traces import controller_color


MODE_COLUMN = "internal/mode"  # a switching controller's active mode (1-based), if it logs one


def mode_figure(manifest: dict, scenario: str, traces: list[Trace], tracked: list[str],
                units: dict[str, DisplayUnit]) -> Figure | None:
    """The runs whose controller logs an internal signal ``mode``: the mode against time, and
    below it each tracked output with a dot at every switch (the switching sequence over the
    scheduling trajectory); None when no run logs one."""
    runs = [trace for trace in traces if MODE_COLUMN in trace.columns]
    if not runs:
        return None
    fig = Figure(figsize=(WIDTH, 1.7 * (1 + len(tracked)) + 0.6), layout="constrained")
    axes = fig.subplots(1 + len(tracked), 1, sharex=True, squeeze=False).ravel()
    for trace in runs:
        color = rgb(controller_color(manifest, trace.run["controller"]))
        mode = np.asarray(trace.columns[MODE_COLUMN], dtype=float)
        axes[0].step(trace.time, mode, where="post", color=color, lw=1.3,
                     label=trace.run["controller"])
        switches = np.flatnonzero(np.diff(mode) != 0) + 1
        for ax, signal in zip(axes[1:], tracked):
            column = f"output/{signal}"
            values = units[column](trace.columns[column])
            ax.plot(trace.time, values, color=color, lw=1.1)
            ax.plot(trace.time[switches], values[switches], "o", color=color, ms=4)
    axes[0].yaxis.get_major_locator().set_params(integer=True)
    axes[0].set_title(f"{scenario}: mode sequence, switches marked on the tracked outputs",
                      fontsize="medium")
    for ax, name in zip(axes, ["mode", *(axis_label(s, units[f"output/{s}"]) for s in tracked)]):
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    legend_outside(axes[0])
    return fig


MODE_COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def partitioned_runs(manifest: dict, traces: list[Trace]) -> dict[str, Trace]:
    """Per controller that records a partition and logs ``mode`` and the partition's scheduling
    columns: its first run (lowest seed)."""
    out: dict[str, Trace] = {}
    for trace in sorted(traces, key=lambda tr: tr.run["seed"]):
        record = trace.run.get("partition")
        if not record or MODE_COLUMN not in trace.columns:
            continue
        partition = SwitchingPartition.from_record(record)
        if all(partition.column(n) in trace.columns for n in partition.signals):
            out.setdefault(trace.run["controller"], trace)
    return out


def partition_figure(manifest: dict, scenario: str, trace: Trace,
                     units: dict[str, DisplayUnit]) -> Figure:
    """One run of a switching controller on its partition (the run record's ``partition``):
    per switching signal, the scheduling value against time over every mode's interval (shaded
    bands, overlaps darker) and the switching thresholds (dashed), coloured by the active mode,
    the switches marked (^ up, v down); with two or more scheduling signals also the scheduling
    plane (the first switching signal against another) with every mode's box."""
    partition = SwitchingPartition.from_record(trace.run["partition"])
    signals = partition.switching_signals or partition.signals[:1]
    others = [n for n in partition.signals if n not in signals]
    mode = np.asarray(trace.columns[MODE_COLUMN], dtype=float)
    switches = np.flatnonzero(np.diff(mode) != 0) + 1
    rows = len(signals)
    fig = Figure(figsize=(WIDTH * (1.55 if others else 1.0), 1.2 + 2.6 * rows),
                 layout="constrained")
    grid = fig.add_gridspec(rows + 1, 2 if others else 1, height_ratios=[0.45] + [1.0] * rows,
                            width_ratios=[1.6, 1.0] if others else None)
    top = fig.add_subplot(grid[0, 0])
    top.step(trace.time, mode, where="post", color="black", lw=1.1)
    top.set_ylabel("mode")
    top.set_yticks(range(1, len(partition.modes) + 1))
    top.set_ylim(0.5, len(partition.modes) + 0.5)
    top.grid(True, alpha=0.3)
    top.set_title(f"{scenario}: {trace.run['controller']} (seed {trace.run['seed']}), "
                  "switching sequence on the partition", fontsize="medium")
    for row, signal in enumerate(signals):
        ax = fig.add_subplot(grid[row + 1, 0], sharex=top)
        unit = _schedule_unit(partition, signal, units)
        _draw_bands(ax, partition, signal, unit)
        values = unit(trace.columns[partition.column(signal)])
        _draw_by_mode(ax, trace.time, values, mode)
        _draw_switches(ax, trace.time[switches], values[switches], mode, switches)
        ax.set_ylabel(axis_label(f"{signal} (scheduling)", unit))
        ax.grid(True, alpha=0.3)
        if row == rows - 1:
            ax.set_xlabel("time [s]")
    if not others:
        legend_outside(fig.axes[1])
    else:
        ax = fig.add_subplot(grid[:, 1])
        y, x = signals[0], others[0]
        ux, uy = _schedule_unit(partition, x, units), _schedule_unit(partition, y, units)
        for i, box in enumerate(partition.modes):
            (x0, x1), (y0, y1) = ux(np.array(box[x])), uy(np.array(box[y]))
            color = MODE_COLORS[i % len(MODE_COLORS)]
            ax.fill([x0, x1, x1, x0], [y0, y0, y1, y1], color=color, alpha=0.15, lw=0)
            ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color=color, lw=1.0)
        _draw_thresholds(ax, partition, y, uy, labels=False)
        xs = ux(trace.columns[partition.column(x)])
        ys = uy(trace.columns[partition.column(y)])
        _draw_by_mode(ax, xs, ys, mode, legend=False)
        _draw_switches(ax, xs[switches], ys[switches], mode, switches, legend=False)
        ax.set_xlabel(axis_label(x, ux))
        ax.set_ylabel(axis_label(y, uy))
        ax.set_title("scheduling plane", fontsize="small")
        ax.grid(True, alpha=0.3)
        handles, labels = fig.axes[1].get_legend_handles_labels()
        if handles:
            fig.legend(handles, labels, loc="outside lower center", ncols=min(4, len(handles)),
                       fontsize="small", frameon=False)
    return fig


def _schedule_unit(partition: SwitchingPartition, signal: str,
                   units: dict[str, DisplayUnit]) -> DisplayUnit:
    return units.get(partition.column(signal)) or units.get(f"output/{signal}") \
        or DisplayUnit("")


def _draw_bands(ax: Axes, partition: SwitchingPartition, signal: str,
                unit: DisplayUnit) -> None:
    """Every mode's interval of ``signal`` as a shaded band, the thresholds as dashed lines."""
    for i, box in enumerate(partition.modes):
        lower, upper = unit(np.array(box[signal]))
        ax.axhspan(lower, upper, color=MODE_COLORS[i % len(MODE_COLORS)], alpha=0.15, lw=0,
                   label=f"mode {i + 1}: {lower:g} to {upper:g}")
    _draw_thresholds(ax, partition, signal, unit)


def _draw_thresholds(ax: Axes, partition: SwitchingPartition, signal: str,
                     unit: DisplayUnit, labels: bool = True) -> None:
    """The thresholds on ``signal`` as dashed horizontal lines (up grey, down black)."""
    for t in (t for t in partition.thresholds if t.signal == signal):
        value = unit(np.array([t.value]))[0]
        ax.axhline(value, color="tab:gray" if t.target > t.source else "black", ls="--", lw=1.0,
                   label=f"switch {t.source} -> {t.target} at {value:g}" if labels else None)


def _draw_by_mode(ax: Axes, x: np.ndarray, y: np.ndarray, mode: np.ndarray,
                  legend: bool = True) -> None:
    """The curve (x, y) in pieces coloured by the active mode."""
    edges = np.concatenate([[0], np.flatnonzero(np.diff(mode) != 0) + 1, [len(mode)]])
    seen: set[int] = set()
    for a, b in zip(edges[:-1], edges[1:]):
        m = int(mode[a])
        color = MODE_COLORS[(m - 1) % len(MODE_COLORS)]
        label = f"active mode {m}" if legend and m not in seen else None
        seen.add(m)
        ax.plot(x[a:b + 1], y[a:b + 1], color=color, lw=1.4, label=label)


def _draw_switches(ax: Axes, x: np.ndarray, y: np.ndarray, mode: np.ndarray,
                   switches: np.ndarray, legend: bool = True) -> None:
    up = mode[switches] > mode[switches - 1]
    for mask, marker, name in ((up, "^", "switch up"), (~up, "v", "switch down")):
        if mask.any():
            ax.plot(x[mask], y[mask], marker, color="black", ms=7, ls="none",
                    label=name if legend else None)
