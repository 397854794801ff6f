"""A study result directory's stored runs, and their Rerun recording (blueprint in
``acstudy.blueprint``).

Entity paths (every part escaped with ``rr.escape_entity_path_part``)::

    /{scenario}/{group}/{signal}/{controller}/seed{seed}   per run: output, measurement,
                                                           input, command, internal, state, ...
    /{scenario}/{group}/{signal}/seed{seed}                per scenario: reference, disturbance
    /{scenario}/threshold/{signal}                         the safety metric's threshold
                                                           (.../{side} when a signal has two)
    /{scenario}/variants/{group}/{signal}/{controller}/{variant}/seed{seed}
    /{scenario}/variants/disturbance/{signal}/{variant}/seed{seed}

The runs of the study's main variant (``nominal``, or the first when there is no nominal one)
have the paths of a study without variants; the other variants' runs go under ``variants``,
one subtree per signal and controller, so that a view overlays every variant of a controller.
References and disturbances are exogenous, identical for every controller of a scenario,
variant and seed, so they are logged once, from the longest trace of that scenario and seed
(references from the main variant's runs, like their disturbances). Values are logged in
display units (``acstudy.display``; the traces stay SI). Every entity carries a static
``SeriesLines`` with its legend name (the controller name for every seed of it, so the legend
has one entry per controller; ``reference``; the signal name; ``CONTROLLER VARIANT`` for the
other variants) and a colour fixed per controller (its internal signals, and its other
variants' runs, in shades of it). The signals' roles (energy group, display units, safety
bounds) come from the traces' metadata, never from the plant. The single timeline ``time`` is
a duration in seconds of simulated time; the SDK's wall-clock ``log_time`` and ``log_tick``
timelines and the recording start time are disabled, so two builds from the same data compare
equal with ``rerun rrd compare``.
"""

from __future__ import annotations

import uuid
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import rerun as rr
from pydantic import ValidationError

from acstudy.atomic import atomic_write_bytes
from acstudy.blueprint import VARIANTS, Series, entity_path, study_blueprint
from acstudy.display import (DisplayUnit, ScenarioLayout, display_units, energy_signals,
                             internal_groups, main_variant, scenario_layout, variant_names)
from acstudy.metrics import SafetyParams, safety_bounds
from acstudy.plantsignals import SafetyBound, SignalRoles
from acstudy.results import ResultError
from acstudy.stored import Trace, load_manifest, read_declaration, read_traces

APPLICATION_ID = "acstudy"
RECORDING_FILE = "recording.rrd"
TIMELINE = "time"

SCENARIO_GROUPS = ("reference", "disturbance")

# matplotlib's "tab10" palette, so the recording and the report's figures agree.
PALETTE = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)
REFERENCE_COLOR = (120, 120, 120)  # readable on the viewer's light and dark themes
THRESHOLD_COLOR = (200, 0, 200)  # magenta: not a tab10 colour (red is the 4th controller's)


def scenario_names(manifest: dict) -> list[str]:
    """Scenarios in declaration order, then any that only runs mention."""
    names = list(manifest.get("scenarios", {}))
    names += [run["scenario"] for run in manifest["runs"] if run["scenario"] not in names]
    return list(dict.fromkeys(names))


def exogenous_traces(traces: list[Trace]) -> dict[int, Trace]:
    """Per seed, the longest trace (first in manifest order on ties): the source of the
    references and disturbances of one scenario."""
    chosen: dict[int, Trace] = {}
    for trace in traces:
        seed = trace.run["seed"]
        if seed not in chosen or len(trace.time) > len(chosen[seed].time):
            chosen[seed] = trace
    return dict(sorted(chosen.items()))


def controller_color(manifest: dict, controller: str) -> tuple[int, int, int]:
    """A controller's colour, fixed by its declaration order."""
    names = list(manifest["controllers"])
    index = names.index(controller) if controller in names else len(names)
    return PALETTE[index % len(PALETTE)]


def recording_id(study: str) -> str:
    """A recording id derived from the study name only."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, f"acstudy:study:{study}"))


def _seconds_to_durations(time: np.ndarray) -> np.ndarray:
    """Seconds to nanosecond durations, rounded (not truncated) to the nanosecond."""
    return np.round(time * 1e9).astype(np.int64).astype("timedelta64[ns]")


def ordered_signals(traces: list[Trace], group: str, first: Sequence[str] = ()) -> list[str]:
    """The signals of a group in any of the traces: those in ``first`` (in that order), then
    the others in order of appearance."""
    found = list(dict.fromkeys(signal for trace in traces for signal in trace.signals(group)))
    return [s for s in first if s in found] + [s for s in found if s not in first]


def column_unit(traces: list[Trace], column: str) -> str:
    """A column's unit, from the first trace that gives one."""
    return next((trace.units[column] for trace in traces if trace.units.get(column)), "")


def study_roles(traces: list[Trace]) -> SignalRoles:
    """The plant's signal roles, from the first trace that carries any (every run of a study
    has the same plant)."""
    return next((trace.roles for trace in traces if trace.roles != SignalRoles()), SignalRoles())


def shown_bounds(declaration: dict, roles: SignalRoles) -> list[SafetyBound]:
    """The safety metric's bounds (``acstudy.metrics.safety_bounds``) with the study's params:
    none when the study's metric set leaves the safety metric out, or when they name a signal
    without a threshold (the runs' metrics failed, saying so). ResultError when the params are
    not valid."""
    metrics = declaration.get("metrics")
    if metrics is not None and "safety" not in metrics:
        return []
    try:
        params = SafetyParams.model_validate((metrics or {}).get("safety", {}))
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(part) for part in first["loc"])
        raise ResultError(f"study.toml: metrics.safety.{where}: {first['msg']}") from None
    try:
        return safety_bounds(params, roles)
    except ValueError:
        return []


def study_units(traces: list[Trace]) -> dict[str, DisplayUnit]:
    """Display unit of every column of the traces (``acstudy.display.display_units``, with the
    roles' display units)."""
    units = {column: unit for trace in traces for column, unit in trace.units.items()}
    columns = ((column, values) for trace in traces for column, values in trace.columns.items())
    return display_units(columns, units, study_roles(traces))


def layout(manifest: dict, declaration: dict, scenario: str, traces: list[Trace]) -> ScenarioLayout:
    """Which signals of a scenario's traces are shown where."""
    tracked = manifest.get("scenarios", {}).get(scenario, {}).get("tracked", [])
    declared = list(declaration.get("scenarios", {}).get(scenario, {}).get("disturbances", {}))
    internals = {}
    for controller in dict.fromkeys(trace.run["controller"] for trace in traces):
        own = [trace for trace in traces if trace.run["controller"] == controller]
        units = {s: column_unit(own, f"internal/{s}") for s in ordered_signals(own, "internal")}
        present = {column for trace in own for column in trace.columns}
        groups = internal_groups(list(units), units, present)
        if groups:
            internals[controller] = groups
    roles = study_roles(traces)
    return scenario_layout(
        ordered_signals(traces, "output"), ordered_signals(traces, "input"), tracked, declared,
        ordered_signals(traces, "disturbance"), internals, energy_signals(roles),
        shown_bounds(declaration, roles),
    )


def shade(color: tuple[int, int, int], index: int, count: int) -> tuple[int, int, int]:
    """The ``index``-th of ``count`` shades of ``color``, from darker to lighter."""
    if count <= 1:
        return color
    mix = -0.45 + 1.0 * index / (count - 1)  # -0.45 (towards black) .. 0.55 (towards white)
    target = 255 if mix > 0 else 0
    return tuple(int(round(c + abs(mix) * (target - c))) for c in color)


def _run_series(
    manifest: dict, scenario: str, trace: Trace, units: dict[str, DisplayUnit],
    internal_colors: dict[str, tuple[int, int, int]], variant: tuple[int, int] | None = None,
    tracked: Sequence[str] = (),
) -> list[Series]:
    """A run's own signals: every group but the exogenous ones. ``variant``: (index, count)
    of a run of another variant than the main one (its paths, names and shades): its
    ``tracked`` outputs and its inputs only, what the variants tab shows."""
    controller, seed = trace.run["controller"], trace.run["seed"]
    color = controller_color(manifest, controller)
    suffix = "" if variant is None else f" {trace.variant}"
    if variant is not None:
        color = shade(color, *variant)
    failed = " (failed)" if trace.run["status"] == "failed" else ""
    series = []
    for column, values in trace.columns.items():
        group, signal = column.split("/", 1)
        if group in SCENARIO_GROUPS or variant is not None and not (
                group == "input" or group == "output" and signal in tracked):
            continue
        if variant is None:
            path = entity_path(scenario, group, signal, controller, f"seed{seed}")
        else:
            path = entity_path(scenario, VARIANTS, group, signal, controller, trace.variant,
                               f"seed{seed}")
        values = units[column](values)
        if group == "internal":
            name, line_color, width = signal, internal_colors[signal], 1.5
        elif group in ("measurement", "command"):
            name, line_color, width = f"{controller} {group}", color, 1.0
        elif group == "output" or group == "input":
            name, line_color, width = controller, color, 2.0 if variant is None else 1.0
        else:  # true values of estimated states, and any group a plugin adds
            name, line_color, width = f"{controller} {group}", color, 1.5
        series.append(Series(group, signal, path, trace.time, values, name + suffix + failed,
                             line_color, width))
    return series


def _exogenous_series(
    scenario: str, seed: int, trace: Trace, units: dict[str, DisplayUnit], main: bool = True,
) -> list[Series]:
    """A scenario's references and disturbances for one seed (of another variant than the
    main one: its disturbances only, under ``variants``)."""
    series = []
    for index, signal in enumerate(trace.signals("disturbance")):
        path = entity_path(scenario, "disturbance", signal, f"seed{seed}") if main else \
            entity_path(scenario, VARIANTS, "disturbance", signal, trace.variant, f"seed{seed}")
        column = f"disturbance/{signal}"
        color = PALETTE[index % len(PALETTE)]
        name = signal if main else f"{signal} {trace.variant}"
        series.append(Series("disturbance", signal, path, trace.time,
                             units[column](trace.columns[column]), name, color, 1.5))
    for signal in trace.signals("reference") if main else ():
        path = entity_path(scenario, "reference", signal, f"seed{seed}")
        column = f"reference/{signal}"
        series.append(Series("reference", signal, path, trace.time,
                             units[column](trace.columns[column]), "reference", REFERENCE_COLOR,
                             1.5))
    return series


def threshold_series(
    scenario: str, bound: SafetyBound, unit: DisplayUnit, duration: float, own_side: bool = False
) -> Series:
    """The safety threshold of ``bound`` as a line over the whole run (at
    ``threshold/SIGNAL/SIDE`` when ``own_side``: the signal has a bound on each side)."""
    time = np.array([0.0, duration])
    values = unit(np.full(2, bound.threshold))
    name = f"safety threshold {values[0]:g} {unit.unit}".rstrip()
    parts = (bound.signal, bound.side) if own_side else (bound.signal,)
    return Series("threshold", bound.signal, entity_path(scenario, "threshold", *parts), time,
                  values, name, THRESHOLD_COLOR, 1.5)


def scenario_series(
    manifest: dict, scenario: str, traces: list[Trace], units: dict[str, DisplayUnit],
    plan: ScenarioLayout,
) -> list[Series]:
    """Every series of one scenario, run by run (the main variant's, then the other variants'),
    then the exogenous ones and the thresholds."""
    colors = {}
    for controller, groups in plan.internals.items():
        base = controller_color(manifest, controller)
        colors[controller] = {
            signal: shade(base, index, len(group.signals))
            for group in groups for index, signal in enumerate(group.signals)
        }
    main = main_variant(manifest)
    others = [v for v in variant_names(manifest) if v != main]
    series = []
    for trace in traces:
        place = None if trace.variant == main else (others.index(trace.variant), len(others))
        series += _run_series(manifest, scenario, trace, units,
                              colors.get(trace.run["controller"], {}), place, plan.tracked)
    for variant in [main, *others]:
        own = [trace for trace in traces if trace.variant == variant]
        for seed, trace in exogenous_traces(own).items():
            series += _exogenous_series(scenario, seed, trace, units, variant == main)
    duration = manifest.get("scenarios", {}).get(scenario, {}).get("duration") or max(
        (float(trace.time[-1]) for trace in traces if len(trace.time)), default=0.0)
    sides = [bound.signal for bound in plan.bounds]
    for bound in plan.bounds:
        series.append(threshold_series(scenario, bound, units[f"output/{bound.signal}"],
                                       duration, sides.count(bound.signal) > 1))
    return series


def write_recording(result_dir: Path, path: Path | None = None) -> Path:
    """Build the Rerun recording of every run in ``result_dir``'s manifest (default file
    ``result_dir/recording.rrd``), with the comparison blueprint; returns its path."""
    result_dir = Path(result_dir)
    path = Path(path) if path is not None else result_dir / RECORDING_FILE
    manifest = load_manifest(result_dir)
    declaration = read_declaration(result_dir)
    traces = read_traces(result_dir, manifest)
    units = study_units(traces)
    study = manifest["study"]

    scenarios = []
    all_series: list[Series] = []
    for scenario in scenario_names(manifest):
        scenario_traces = [trace for trace in traces if trace.run["scenario"] == scenario]
        if scenario_traces:
            plan = layout(manifest, declaration, scenario, scenario_traces)
            series = scenario_series(manifest, scenario, scenario_traces, units, plan)
            all_series += series
            scenarios.append((scenario, plan, series))
    blueprint = study_blueprint(manifest, scenarios, units)

    # send_properties=False: the default properties include the wall-clock start time
    rec = rr.RecordingStream(
        APPLICATION_ID, recording_id=recording_id(study), send_properties=False
    )
    if not rr.is_enabled(rec):
        raise RuntimeError(
            "Rerun logging is disabled (environment variable RERUN=off): no recording written"
        )
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    # encoded in memory, then written by us: a full disk is an OSError here, not a stuck sink
    stream = rr.binary_stream(recording=rec)
    # active as well as default: a viewer streamed the recording (`rerun --serve-web`) receives
    # its data before or alongside the blueprint, builds its heuristic layout first and would
    # keep that one as the active layout if this blueprint were only the default
    rec.send_blueprint(blueprint, make_active=True, make_default=True)
    rec.send_recording_name(study)
    for item in all_series:
        style = rr.SeriesLines(colors=[item.color], widths=[item.width], names=[item.name])
        rec.log(item.path, style, static=True)
        rec.send_columns(
            item.path,
            indexes=[rr.TimeColumn(TIMELINE, duration=_seconds_to_durations(item.time))],
            columns=rr.Scalars.columns(scalars=item.values),
        )
    data = stream.read(flush=True)
    rec.disconnect()
    atomic_write_bytes(path, data or b"")
    return path
