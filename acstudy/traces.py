"""Rerun recording of a study's runs, with a blueprint, built from the stored trace files.

Entity paths (every part escaped with ``rr.escape_entity_path_part``)::

    /{scenario}/{group}/{signal}/{controller}/seed{seed}   per run: output, measurement,
                                                           input, command, internal
    /{scenario}/{group}/{signal}/seed{seed}                per scenario: reference, disturbance

References and disturbances are exogenous, identical for every controller of a scenario and
seed, so they are logged once, from the longest trace of that scenario and seed. Every entity
carries a static ``SeriesLines`` with its legend name (the controller name, ``reference``, or
the signal name) and a colour fixed per controller. The single timeline ``time`` is a duration
in seconds of simulated time; the SDK's wall-clock ``log_time`` and ``log_tick`` timelines and
the recording start time are disabled, so two builds from the same data compare equal with
``rerun rrd compare``.
"""

from __future__ import annotations

import json
import subprocess
import sys
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import rerun as rr
import rerun.blueprint as rrb

from acstudy.atomic import atomic_path

APPLICATION_ID = "acstudy"
RECORDING_FILE = "recording.rrd"
TIMELINE = "time"

SCENARIO_GROUPS = ("reference", "disturbance")

# matplotlib's "tab10" palette, so the recording and the report's figures agree.
PALETTE = (
    (31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
    (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207),
)
REFERENCE_COLOR = (20, 20, 20)


@dataclass(frozen=True)
class Trace:
    """One run's trace file: time (s), signal columns ``group/signal``, units by column."""

    run: dict
    time: np.ndarray
    columns: dict[str, np.ndarray]
    units: dict[str, str]

    def signals(self, group: str) -> list[str]:
        """Signal names of a group, in column order."""
        return [name.split("/", 1)[1] for name in self.columns if name.split("/", 1)[0] == group]


def load_manifest(result_dir: Path) -> dict:
    """The study's manifest.json."""
    path = Path(result_dir) / "manifest.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no manifest, not a study result directory")
    return json.loads(path.read_text(encoding="utf-8"))


def read_trace(result_dir: Path, run: dict) -> Trace | None:
    """The trace of a manifest run; None for a failed run that left no trace file."""
    if run.get("trace") is None and run["status"] == "failed":  # failed before simulating
        return None
    path = Path(result_dir) / (run.get("trace") or f"traces/{run['run_id']}.parquet")
    if not path.is_file():
        if run["status"] == "failed":
            return None
        raise FileNotFoundError(f"{path}: trace of run {run['run_id']!r} is missing")
    try:
        table = pq.read_table(path)
    except (pa.ArrowException, OSError) as exc:
        raise ValueError(f"{path}: unreadable trace of run {run['run_id']!r}: {exc}") from exc
    metadata = json.loads((table.schema.metadata or {}).get(b"acstudy", b"{}"))
    if "time" not in table.column_names:
        raise ValueError(f"{path}: no 'time' column")
    columns = {}
    for name in table.column_names:
        if name == "time":
            continue
        if "/" not in name:
            raise ValueError(f"{path}: column {name!r} is not named <group>/<signal>")
        columns[name] = table.column(name).to_numpy().astype(np.float64)
    time = table.column("time").to_numpy().astype(np.float64)
    return Trace(run=run, time=time, columns=columns, units=metadata.get("units", {}))


def read_traces(result_dir: Path, manifest: dict) -> list[Trace]:
    """The traces of every manifest run that has one, in manifest order."""
    traces = (read_trace(result_dir, run) for run in manifest["runs"])
    return [trace for trace in traces if trace is not None]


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


def entity_path(*parts: str) -> str:
    """An absolute entity path from unescaped parts."""
    return "/" + "/".join(rr.escape_entity_path_part(str(part)) for part in parts)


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


@dataclass(frozen=True)
class _Series:
    path: str
    time: np.ndarray
    values: np.ndarray
    name: str
    color: tuple[int, int, int]
    width: float
    visible: bool = True


def _run_series(
    manifest: dict, scenario: str, trace: Trace, internals: list[str], label_seed: bool
) -> list[_Series]:
    """A run's own signals: output, measurement, input, command, internal."""
    controller, seed = trace.run["controller"], trace.run["seed"]
    color = controller_color(manifest, controller)
    suffix = f" seed{seed}" if label_seed else ""
    if trace.run["status"] == "failed":
        suffix += " (failed)"
    series = []
    for column, values in trace.columns.items():
        group, signal = column.split("/", 1)
        if group in SCENARIO_GROUPS:
            continue
        path = entity_path(scenario, group, signal, controller, f"seed{seed}")
        if group == "internal":
            internal_color = PALETTE[internals.index(signal) % len(PALETTE)]
            series.append(_Series(path, trace.time, values, signal + suffix, internal_color, 1.5))
        elif group in ("measurement", "command"):  # hidden until toggled in the legend
            name = f"{controller} {group}{suffix}"
            series.append(_Series(path, trace.time, values, name, color, 1.0, visible=False))
        else:
            series.append(_Series(path, trace.time, values, controller + suffix, color, 2.0))
    return series


def _exogenous_series(scenario: str, seed: int, trace: Trace, label_seed: bool) -> list[_Series]:
    """A scenario's references and disturbances for one seed."""
    suffix = f" seed{seed}" if label_seed else ""
    series = []
    for index, signal in enumerate(trace.signals("disturbance")):
        path = entity_path(scenario, "disturbance", signal, f"seed{seed}")
        values = trace.columns[f"disturbance/{signal}"]
        color = PALETTE[index % len(PALETTE)]
        series.append(_Series(path, trace.time, values, signal + suffix, color, 1.5))
    for signal in trace.signals("reference"):
        path = entity_path(scenario, "reference", signal, f"seed{seed}")
        values = trace.columns[f"reference/{signal}"]
        series.append(_Series(path, trace.time, values, "reference" + suffix, REFERENCE_COLOR, 1.5))
    return series


def _scenario_series(manifest: dict, scenario: str, traces: list[Trace]) -> list[_Series]:
    label_seed = len({trace.run["seed"] for trace in traces}) > 1
    series = []
    for trace in traces:
        same_controller = [t for t in traces if t.run["controller"] == trace.run["controller"]]
        internals = ordered_signals(same_controller, "internal")
        series += _run_series(manifest, scenario, trace, internals, label_seed)
    for seed, trace in exogenous_traces(traces).items():
        series += _exogenous_series(scenario, seed, trace, label_seed)
    return series


def _scenario_tab(manifest: dict, scenario: str, traces: list[Trace]) -> rrb.Container:
    """One scenario's tab: a view per output (with reference, measurements hidden), per input
    (with commands hidden), per disturbance, and of each controller's internal signals."""
    present = {column for trace in traces for column in trace.columns}
    origin = entity_path(scenario)

    def view(name: str, column: str, *groups: str) -> rrb.TimeSeriesView:
        signal = column.split("/", 1)[1]
        contents = [
            entity_path(scenario, group, signal) + "/**"
            for group in groups
            if f"{group}/{signal}" in present
        ]
        unit = column_unit(traces, column)
        title = f"{name} [{unit}]" if unit else name
        return rrb.TimeSeriesView(origin=origin, contents=contents, name=title)

    tracked = manifest.get("scenarios", {}).get(scenario, {}).get("tracked", [])
    outputs = [view(s, f"output/{s}", "output", "reference", "measurement")
               for s in ordered_signals(traces, "output", tracked)]
    inputs = [view(s, f"input/{s}", "input", "command") for s in ordered_signals(traces, "input")]
    others = [view(f"disturbance {s}", f"disturbance/{s}", "disturbance")
              for s in ordered_signals(traces, "disturbance")]
    for controller in dict.fromkeys(trace.run["controller"] for trace in traces):
        own = [trace for trace in traces if trace.run["controller"] == controller]
        contents = [
            entity_path(scenario, "internal", signal, controller) + "/**"
            for signal in ordered_signals(own, "internal")
        ]
        if contents:
            name = f"{controller} internal"
            others.append(rrb.TimeSeriesView(origin=origin, contents=contents, name=name))
    groups = (("Outputs", outputs), ("Inputs", inputs), ("Disturbances, internal", others))
    rows = [rrb.Grid(*views, name=name) for name, views in groups if views]
    return rrb.Vertical(*rows, name=scenario)


def write_recording(result_dir: Path, path: Path | None = None) -> Path:
    """Build the Rerun recording of every run in ``result_dir``'s manifest (default file
    ``result_dir/recording.rrd``), with one blueprint tab per scenario; returns its path."""
    result_dir = Path(result_dir)
    path = Path(path) if path is not None else result_dir / RECORDING_FILE
    manifest = load_manifest(result_dir)
    traces = read_traces(result_dir, manifest)
    study = manifest["study"]

    tabs = []
    all_series: list[_Series] = []
    for scenario in scenario_names(manifest):
        scenario_traces = [trace for trace in traces if trace.run["scenario"] == scenario]
        if scenario_traces:
            all_series += _scenario_series(manifest, scenario, scenario_traces)
            tabs.append(_scenario_tab(manifest, scenario, scenario_traces))
    blueprint = rrb.Blueprint(rrb.Tabs(*tabs) if tabs else rrb.Grid())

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
    with atomic_path(path) as tmp:
        rec.save(tmp, default_blueprint=blueprint)
        rec.send_recording_name(study)
        for item in all_series:
            style = rr.SeriesLines(
                colors=[item.color], widths=[item.width], names=[item.name],
                visible_series=[item.visible],
            )
            rec.log(item.path, style, static=True)
            rec.send_columns(
                item.path,
                indexes=[rr.TimeColumn(TIMELINE, duration=_seconds_to_durations(item.time))],
                columns=rr.Scalars.columns(scalars=item.values),
            )
        rec.flush()
        rec.disconnect()
    return path


def rerun_command() -> list[str]:
    """The command line of the Rerun CLI/viewer shipped with the installed rerun-sdk.

    ``python -m rerun``, not ``python -m rerun_cli``: in rerun-sdk 0.41 the latter drops the
    CLI's exit code."""
    return [sys.executable, "-m", "rerun"]


def recording_path(path_or_dir: Path) -> Path:
    """The recording file given itself or its study result directory."""
    path = Path(path_or_dir)
    if path.is_dir():
        path = path / RECORDING_FILE
    if not path.is_file():
        raise FileNotFoundError(
            f"{path}: no Rerun recording (run the study, or build it with write_recording)"
        )
    return path


def viewer_command(path_or_dir: Path) -> list[str]:
    """The command line that opens the Rerun viewer on a recording or result directory."""
    return [*rerun_command(), str(recording_path(path_or_dir))]


def view(path_or_dir: Path) -> int:
    """Open the Rerun viewer on a recording (or a result directory's); waits for it to close
    and returns its exit code."""
    return subprocess.run(viewer_command(path_or_dir), check=False).returncode
