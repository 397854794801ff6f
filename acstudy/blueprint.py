"""The Rerun blueprint of a study recording, built for comparing controllers.

One tab per scenario, holding tabs of time-series views:

- ``tracking``: each tracked output, every controller with the reference (and the safety
  threshold on the safety metric's signal), one view per output stacked full width;
- ``inputs``: each input with its commands, then the disturbances the scenario declares;
- ``energy``: Q_e, W_c, COP where the plant has them;
- ``internals``: each controller's internal signals, one view per name-prefix group (estimates
  with their true values);
- ``outputs``: the other outputs, the measurements, and any other logged group, as small
  multiples without legends;
- ``variants`` (a study with several variants): one tab per controller, each tracked output and
  input overlaying its run of the main variant with its runs of every other variant (in shades
  of its colour, without legend: the entity names the variant).

Every view shows the whole run (0 to the scenario's duration). A view with a legend gets the
corner its curves leave free (at the expected size of the view in a 1400 x 900 window); if no
corner is free, the y range grows on the side that needs the least room, so the legend never
covers a curve at the opening zoom.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from acstudy.display import DisplayUnit, ScenarioLayout

WINDOW = (1400, 900)  # px, the window the opening layout is laid out for
CHROME_HEIGHT = 150  # px of the window not given to views: menu, two tab bars, time panel
VIEW_MARGINS = (60, 55)  # px of a view not plotted: y-axis labels; title bar and x-axis
LEGEND_ROW, LEGEND_PAD, CHAR_WIDTH = 18, 14, 7.5  # px, egui's legend at the default font
CORNERS = ("LeftTop", "RightTop", "LeftBottom", "RightBottom")
VARIANTS = "variants"  # the entity level of the runs of the other variants than the main one


def entity_path(*parts: str) -> str:
    """An absolute entity path from unescaped parts."""
    return "/" + "/".join(rr.escape_entity_path_part(str(part)) for part in parts)


@dataclass(frozen=True)
class Series:
    """One logged entity: its trace group and signal, path, time (s), values (display unit),
    legend name, style."""

    group: str
    signal: str
    path: str
    time: np.ndarray
    values: np.ndarray
    name: str
    color: tuple[int, int, int]
    width: float


@dataclass(frozen=True)
class Placement:
    """A legend corner and the y range (display unit) that keeps it off the curves."""

    corner: str
    y_range: tuple[float, float]


def _data_range(series: Sequence[Series]) -> tuple[float, float]:
    values = np.concatenate([s.values[np.isfinite(s.values)] for s in series] or [np.zeros(0)])
    if not len(values):
        return 0.0, 1.0
    lo, hi = float(values.min()), float(values.max())
    span = hi - lo if hi > lo else max(abs(hi), 1.0) * 0.1
    return lo - 0.05 * span, hi + 0.05 * span


def legend_placement(
    series: Sequence[Series], duration: float, size: tuple[float, float]
) -> Placement:
    """Where the legend of a view of ``series`` goes, for a plot of ``size`` px: the corner
    needing the least extra y range to keep the legend box clear of every curve."""
    lo, hi = _data_range(series)
    names = list(dict.fromkeys(s.name for s in series))
    width, height = size
    box_w = min(0.9, (max(map(len, names)) * CHAR_WIDTH + 40) / width)
    box_h = min(0.6, (len(names) * LEGEND_ROW + LEGEND_PAD) / height)
    best = None
    for corner in CORNERS:
        left, top = corner.startswith("Left"), corner.endswith("Top")
        inside = []
        for s in series:
            fraction = s.time / duration if duration > 0 else s.time * 0
            mask = (fraction <= box_w) if left else (fraction >= 1 - box_w)
            values = s.values[mask & np.isfinite(s.values)]
            inside.append(values)
        values = np.concatenate(inside) if inside else np.zeros(0)
        new_lo, new_hi = lo, hi
        if len(values):
            if top:  # need (hi' - max) >= box_h (hi' - lo)
                new_hi = max(hi, (float(values.max()) - box_h * lo) / (1 - box_h))
            else:
                new_lo = min(lo, (float(values.min()) - box_h * hi) / (1 - box_h))
        growth = (new_hi - new_lo) - (hi - lo)
        if best is None or growth < best[0] - 1e-12 * (hi - lo):
            best = (growth, Placement(corner, (new_lo, new_hi)))
    return best[1]


def _time_axis(duration: float) -> rrb.TimeAxis:
    return rrb.TimeAxis(view_range=rr.TimeRange(
        start=rrb.TimeRangeBoundary.absolute(seconds=0.0),
        end=rrb.TimeRangeBoundary.absolute(seconds=float(duration)),
    ))


class _Scenario:
    """Builds the views of one scenario from its series."""

    def __init__(self, name: str, duration: float, series: list[Series]):
        self.name, self.duration, self.series = name, duration, series

    def prefix(self, *parts: str) -> str:
        return entity_path(self.name, *parts)

    def contents(self, *prefixes: str) -> list[str]:
        """View contents: the prefixes (entity subtrees) that hold at least one series."""
        return [p + "/**" for p in prefixes
                if any(s.path == p or s.path.startswith(p + "/") for s in self.series)]

    def members(self, contents: list[str]) -> list[Series]:
        roots = [c.removesuffix("/**") for c in contents]
        return [s for s in self.series
                if any(s.path == r or s.path.startswith(r + "/") for r in roots)]

    def view(
        self, title: str, contents: list[str], size: tuple[float, float] | None
    ) -> rrb.TimeSeriesView:
        """A view of ``contents``; with a legend placed off the curves if ``size`` (px of the
        plot) is given, without a legend otherwise."""
        options = {"axis_x": _time_axis(self.duration)}
        if size is None:
            options["plot_legend"] = rrb.PlotLegend(visible=False)
        else:
            placement = legend_placement(self.members(contents), self.duration, size)
            options["plot_legend"] = rrb.PlotLegend(corner=placement.corner, visible=True)
            options["axis_y"] = rrb.ScalarAxis(range=placement.y_range)
        return rrb.TimeSeriesView(origin="/", contents=contents, name=title, **options)


def _title(signal: str, unit: DisplayUnit | None) -> str:
    return f"{signal} [{unit.unit}]" if unit is not None and unit.unit not in ("", "-") \
        else signal


def _stack_size(count: int) -> tuple[float, float]:
    """Plot size (px) of each of ``count`` views stacked full width."""
    height = (WINDOW[1] - CHROME_HEIGHT) / max(count, 1) - VIEW_MARGINS[1]
    return WINDOW[0] - VIEW_MARGINS[0], max(height, 40.0)


def _grid_size(count: int) -> tuple[float, float]:
    """Plot size (px) of each of ``count`` views in a near-square grid."""
    columns = max(1, math.ceil(math.sqrt(count)))
    rows = max(1, math.ceil(count / columns))
    width = WINDOW[0] / columns - VIEW_MARGINS[0]
    height = (WINDOW[1] - CHROME_HEIGHT) / rows - VIEW_MARGINS[1]
    return max(width, 40.0), max(height, 40.0)


def _arrange(name: str, views: list[rrb.TimeSeriesView], stacked: bool) -> rrb.Container:
    return rrb.Vertical(*views, name=name) if stacked else rrb.Grid(*views, name=name)


def scenario_tabs(
    name: str, duration: float, plan: ScenarioLayout, series: list[Series],
    units: dict[str, DisplayUnit], controllers: Sequence[str] = (),
) -> rrb.Tabs:
    """The tabs of one scenario; ``controllers`` in declaration order (for ``variants``)."""
    sc = _Scenario(name, duration, series)
    tabs = []

    tracking = [(s, sc.contents(sc.prefix("output", s), sc.prefix("reference", s),
                                sc.prefix("threshold", s))) for s in plan.tracked]
    if tracking:
        size = _stack_size(len(tracking))
        views = [sc.view(_title(s, units.get(f"output/{s}")), c, size) for s, c in tracking]
        tabs.append(_arrange("tracking", views, stacked=True))

    exogenous = [(_title(s, units.get(f"input/{s}")),
                  sc.contents(sc.prefix("input", s), sc.prefix("command", s)))
                 for s in plan.inputs]
    exogenous += [(_title(f"disturbance {s}", units.get(f"disturbance/{s}")),
                   sc.contents(sc.prefix("disturbance", s))) for s in plan.disturbances]
    if exogenous:
        stacked = len(exogenous) <= 3
        size = _stack_size(len(exogenous)) if stacked else _grid_size(len(exogenous))
        views = [sc.view(title, c, size) for title, c in exogenous]
        tab = "inputs, disturbances" if plan.disturbances else "inputs"
        tabs.append(_arrange(tab, views, stacked))

    if plan.energy:
        size = _stack_size(len(plan.energy))
        views = [sc.view(_title(s, units.get(f"output/{s}")), sc.contents(sc.prefix("output", s)),
                         size) for s in plan.energy]
        tabs.append(_arrange("energy", views, stacked=True))

    internal = []
    for controller, groups in plan.internals.items():
        for group in groups:
            first = units.get(f"internal/{group.signals[0]}")
            title = f"{controller}: " + _title(group.prefix, first)
            prefixes = [sc.prefix("internal", s, controller) for s in group.signals]
            prefixes += [sc.prefix(*truth.split("/", 1), controller) for truth in group.truths]
            internal.append((title, sc.contents(*prefixes)))
    if internal:
        size = _grid_size(len(internal))
        tabs.append(_arrange("internals", [sc.view(t, c, size) for t, c in internal], False))

    rest = [(_title(s, units.get(f"output/{s}")),
             sc.contents(sc.prefix("output", s), sc.prefix("measurement", s)))
            for s in plan.others]
    rest += [(_title(f"{s} measured", units.get(f"measurement/{s}")),
              sc.contents(sc.prefix("measurement", s))) for s in plan.tracked]
    shown = {"output", "measurement", "reference", "threshold", "input", "command",
             "disturbance", "internal"}  # variants' series are in these groups too
    for group, signal in _other_groups(series, shown):
        rest.append((_title(f"{group} {signal}", units.get(f"{group}/{signal}")),
                     sc.contents(sc.prefix(group, signal))))
    rest = [(title, c) for title, c in rest if c]
    if rest:
        tabs.append(_arrange("outputs", [sc.view(t, c, None) for t, c in rest], False))
    variants = _variant_tabs(sc, plan, controllers, units)
    if variants:
        tabs.append(rrb.Tabs(*variants, name=VARIANTS))
    return rrb.Tabs(*tabs, name=name)


def _variant_tabs(sc: _Scenario, plan: ScenarioLayout, controllers: Sequence[str],
                  units: dict[str, DisplayUnit]) -> list[rrb.Container]:
    """Per controller with runs of other variants: its tracked outputs and inputs, each one view
    overlaying the main variant's run, the other variants' runs and the reference."""
    tabs = []
    for controller in controllers:
        views = []
        for group, signals in (("output", plan.tracked), ("input", plan.inputs)):
            for s in signals:
                if not sc.contents(sc.prefix(VARIANTS, group, s, controller)):
                    continue
                contents = sc.contents(sc.prefix(group, s, controller),
                                       sc.prefix(VARIANTS, group, s, controller))
                if group == "output":
                    contents += sc.contents(sc.prefix("reference", s), sc.prefix("threshold", s))
                views.append(sc.view(_title(s, units.get(f"{group}/{s}")), contents, None))
        if views:
            tabs.append(rrb.Vertical(*views, name=controller))
    return tabs


def _other_groups(series: list[Series], shown: set[str]) -> list[tuple[str, str]]:
    """(group, signal) of series in groups the tabs above do not place (e.g. true states)."""
    return list(dict.fromkeys((s.group, s.signal) for s in series if s.group not in shown))


def study_blueprint(
    manifest: dict, scenarios: list[tuple[str, ScenarioLayout, list[Series]]],
    units: dict[str, DisplayUnit],
) -> rrb.Blueprint:
    """The study's blueprint: a tab per scenario (``scenario_tabs``), side panels collapsed so
    the plots get the window."""
    tabs = []
    for name, plan, series in scenarios:
        duration = manifest.get("scenarios", {}).get(name, {}).get("duration") or max(
            (float(s.time[-1]) for s in series if len(s.time)), default=1.0)
        tabs.append(scenario_tabs(name, duration, plan, series, units,
                                  list(manifest["controllers"])))
    return rrb.Blueprint(
        rrb.Tabs(*tabs) if tabs else rrb.Grid(),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="time", play_state="paused"),
    )
