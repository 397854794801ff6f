"""The report's Pareto figure of one scenario, on the Agg canvas (no pyplot): tracking against
effort on log axes (``acstudy.report_pareto`` defines both), each swept family a line through
its points in sweep order, its non-dominated points filled and the others hollow, each point
labelled with its first swept parameter's value (at the first of six places around the point
where the label covers no other label and no marker); the baseline a black star, other
controllers gray, a marker shape each; dotted verticals at the efforts the report's table
compares at."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.text import Annotation
from matplotlib.transforms import Bbox
from matplotlib.ticker import NullLocator

from acstudy.figures import WIDTH, log_ticks, rgb
from acstudy.traces import PALETTE

#: the marker shapes of the controllers not swept (gray: the colours are the sweeps')
SINGLE_MARKERS = ("D", "s", "^", "v", "P", "X", "p", "h", "<", ">")


def _log_axis(axis, values: np.ndarray) -> tuple[float, float]:
    """Log limits padded around ``values`` (> 0), ticks labelled plainly: 1-2-5 per decade,
    or 1-1.5-2-3-5-7 when that gives fewer than 3 (a span of less than a decade)."""
    low, high = values.min() / 1.3, values.max() * 1.3
    ticks = log_ticks(low, high)
    if len(ticks) < 3:
        ticks = [m * 10.0 ** k for k in range(math.floor(math.log10(low)),
                                               math.ceil(math.log10(high)) + 1)
                 for m in (1, 1.5, 2, 3, 5, 7) if low <= m * 10.0 ** k <= high]
    axis.set_ticks(ticks, [f"{t:g}" for t in ticks])
    axis.set_minor_locator(NullLocator())
    return low, high


#: where a point's label may sit: offset from the point (points), horizontal, vertical alignment
LABEL_PLACES = ((4, 4, "left", "bottom"), (4, -4, "left", "top"), (-4, 4, "right", "bottom"),
                (-4, -4, "right", "top"), (0, 6, "center", "bottom"), (0, -6, "center", "top"))


def _place_labels(fig: Figure, ax, labels: list[Annotation], markers: np.ndarray) -> None:
    """Move each of ``labels`` (in order) to the first of ``LABEL_PLACES`` where it stays in
    the axes and overlaps no label placed before it and no marker other than its own
    (``markers``: n x 3, data x, data y, marker size in points); the first place if none is."""
    FigureCanvasAgg(fig)
    fig.draw_without_rendering()  # the layout fixes the axes' position
    renderer = fig.canvas.get_renderer()
    centres = ax.transData.transform(markers[:, :2])
    half = markers[:, 2] * fig.dpi / 72 / 2
    boxes = [Bbox.from_extents(x - r, y - r, x + r, y + r)
             for (x, y), r in zip(centres, half)]
    placed: list[Bbox] = []
    for label in labels:
        own = ax.transData.transform(label.xy)
        others = placed + [box for box, centre in zip(boxes, centres)
                           if not np.allclose(centre, own)]
        for dx, dy, ha, va in (*LABEL_PLACES, LABEL_PLACES[0]):  # none free: the first
            label.xyann = (dx, dy)
            label.set_horizontalalignment(ha)
            label.set_verticalalignment(va)
            extent = label.get_window_extent(renderer)
            if (ax.bbox.contains(extent.x0, extent.y0) and ax.bbox.contains(extent.x1, extent.y1)
                    and not any(extent.overlaps(box) for box in others)):
                break
        placed.append(extent)


def pareto_figure(scenario: str, points: pd.DataFrame, fronts: dict, baseline: str,
                  efforts: list[float]) -> Figure:
    """``points``: ``report_pareto.scenario_points``; ``fronts``: family -> its front;
    ``efforts``: where the report interpolates (vertical dotted lines)."""
    shown = points[(points["effort"] > 0) & (points["tracking"] > 0)]
    fig = Figure(figsize=(WIDTH, 4.8), layout="constrained")
    ax = fig.subplots()
    ax.set_xscale("log")
    ax.set_yscale("log")
    families = list(dict.fromkeys(shown["family"]))
    labels: list[Annotation] = []
    markers = []  # data x, data y, size in points
    swept = [f for f in families if f in fronts]
    singles = [f for f in families if f not in fronts and f != baseline]
    for family in families:
        group = shown[shown["family"] == family]
        if family == baseline:
            ax.plot(group["effort"], group["tracking"], "*", color="black", ms=14, zorder=4,
                    label=f"{baseline} (baseline)")
            markers += [(x, y, 14) for x, y in zip(group["effort"], group["tracking"])]
            continue
        if family not in fronts:  # a controller not swept: gray, a marker shape each
            shape = SINGLE_MARKERS[singles.index(family) % len(SINGLE_MARKERS)]
            ax.plot(group["effort"], group["tracking"], shape, color="0.2", ms=7, zorder=3,
                    markerfacecolor="0.75", label=family)
            markers += [(x, y, 7) for x, y in zip(group["effort"], group["tracking"])]
            continue
        color = rgb(PALETTE[swept.index(family) % len(PALETTE)])
        group = group.sort_values("point")
        ax.plot(group["effort"], group["tracking"], "-", color=color, lw=1.4,
                label=f"{family}, labels {group['parameter'].iloc[0]} "
                      f"({len(fronts[family][0])} on its front)")
        for row in group.itertuples():
            ax.plot(row.effort, row.tracking, "o", ms=7, mew=1.5, color=color, zorder=3,
                    markerfacecolor=color if row.non_dominated else "white")
            labels.append(ax.annotate(row.label, (row.effort, row.tracking), xytext=(4, 4),
                                      textcoords="offset points", fontsize="x-small",
                                      color=color))
            markers.append((row.effort, row.tracking, 7))
    for i, effort in enumerate(efforts):
        ax.axvline(effort, color="gray", ls=":", lw=1.0,
                   label=None if i else "efforts the table compares at")
    ax.add_line(Line2D([], [], color="gray", marker="o", ls="none", markerfacecolor="white",
                       label="dominated point"))
    if len(shown):
        ax.set_xlim(*_log_axis(ax.xaxis, np.append(shown["effort"].to_numpy(float), efforts)))
        ax.set_ylim(*_log_axis(ax.yaxis, shown["tracking"].to_numpy(float)))
    ax.set_xlabel(f"effort: IAVU / {baseline}'s, mean over the inputs")
    ax.set_ylabel(f"tracking: IAE / {baseline}'s,\nmean over the tracked outputs")
    ax.set_title(f"{scenario}: tracking against effort (lower left is better)")
    ax.grid(True, which="major", alpha=0.3)
    fig.legend(loc="outside lower center", ncols=2, fontsize="small", frameon=False)
    if labels:
        _place_labels(fig, ax, labels, np.array(markers, dtype=float))
    return fig
