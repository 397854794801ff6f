"""Rerun recording of a fabricated study result: validity, determinism, contents, blueprint."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import tomli_w
from rerun.blueprint.components import ContainerKind
from rerun.chunk import RrdReader

from acstudy import traces, viewer
from acstudy.results import ResultError
from acstudy.traces import entity_path, write_recording
from acstudy.viewer import rerun_command, viewer_command

STUDY = "demo-study"
CONTROLLERS = ["hinf", "pid"]
BASELINE = "pid"
SCENARIOS = {
    "step": {"tracked": ["pe", "SH"], "duration": 10.0, "sample_time": 0.1, "seeds": [0, 1],
             "disturbances": ["m_ea"]},
    "ramp": {"tracked": ["SH"], "duration": 10.0, "sample_time": 0.1, "seeds": [0],
             "disturbances": []},
}
SAFETY_THRESHOLD = 1.0  # K
PALETTE_OF_CONTROLLERS = [(31, 119, 180), (255, 127, 14)]  # tab10 blue, orange: hinf, pid
FAILED = {
    "run_id": "hinf__ramp__0", "failed_at": 5.0, "reason": "superheat went negative at t=5.0 s",
}
UNITS = {
    "output/pe": "Pa", "output/SH": "K", "measurement/pe": "Pa", "measurement/SH": "K",
    "reference/pe": "Pa", "reference/SH": "K", "input/N_comp": "rpm", "input/valve": "%",
    "command/N_comp": "rpm", "command/valve": "%", "disturbance/m_ea": "kg/s",
    "internal/w0": "", "internal/w1": "", "output/Q_e": "W", "output/T_eo": "K",
}
# (metric, signal, unit) computed per run, then made relative to the baseline
METRICS = [("IAE", "pe", "Pa*s"), ("IAE", "SH", "K*s"), ("compressor_work", "", "J")]


def run_id(controller: str, scenario: str, seed: int) -> str:
    return f"{controller}__{scenario}__{seed}"


def trace_table(controller: str, scenario: str, seed: int) -> pa.Table:
    """A run's trace: analytic signals that differ by controller, scenario and seed."""
    rid = run_id(controller, scenario, seed)
    spec = SCENARIOS[scenario]
    end = FAILED["failed_at"] if rid == FAILED["run_id"] else spec["duration"]
    time = np.round(np.arange(0.0, end + 1e-9, spec["sample_time"]), 10)
    k = {"hinf": 1.0, "pid": 2.0}[controller]
    offset = {"step": 0.0, "ramp": 1.0}[scenario] + 0.1 * seed
    reference = {"pe": 2e5 + 1e4 * (time > 2.0) + offset, "SH": 8.0 + 0 * time}
    columns = {
        "time": time,
        "output/pe": reference["pe"] + 500.0 * k * np.exp(-time),
        "output/SH": reference["SH"] + 0.2 * k * np.sin(time),
        "measurement/pe": reference["pe"] + 500.0 * k * np.exp(-time) + 30.0,
        "measurement/SH": reference["SH"] + 0.2 * k * np.sin(time) + 0.01,
        "reference/pe": reference["pe"],
        "reference/SH": reference["SH"],
        "input/N_comp": 1500.0 + 100.0 * k * np.cos(time),
        "input/valve": 40.0 + k * time,
        "command/N_comp": 1500.0 + 120.0 * k * np.cos(time),
        "command/valve": 40.0 + 1.1 * k * time,
        "disturbance/m_ea": 0.12 + 0.03 * (np.mod(time, 4.0) < 2.0) + offset * 1e-3,
        "output/Q_e": 3000.0 + 100.0 * k * np.sin(time),
        "output/T_eo": 281.0 + 0.5 * k * np.cos(time),
    }
    if controller == "hinf":
        columns["internal/w0"] = 0.5 + 0.5 * np.sin(0.3 * time)
        columns["internal/w1"] = 0.5 - 0.5 * np.sin(0.3 * time)
    status = "failed" if rid == FAILED["run_id"] else "ok"
    metadata = {
        "run_id": rid, "controller": controller, "scenario": scenario, "seed": seed,
        "status": status,
        "units": {name: UNITS[name] for name in columns if name != "time"},
        "roles": {"useful_heat": "Q_e", "input_power": "W_c", "efficiency": "COP"},
    }
    table = pa.table({name: pa.array(values, pa.float64()) for name, values in columns.items()})
    return table.replace_schema_metadata({b"acstudy": json.dumps(metadata).encode()})


def metric_value(controller: str, scenario: str, seed: int, metric: str, signal: str) -> float:
    """Arbitrary distinct positive metric values; hinf's ratio to pid varies by metric and seed."""
    ratio = 1.0
    if controller == "hinf":
        ratio = {"IAE": 0.6 + 0.2 * seed, "compressor_work": 1.3}[metric]
    signal_factor = {"pe": 700.0, "SH": 3.0, "": 50.0}[signal]
    scale = (1.0 + 0.5 * seed) * (1.0 + len(scenario)) * 1.2345
    return round(ratio * signal_factor * scale, 6)


def make_result_dir(root: Path) -> Path:
    """A study result directory: 2 controllers x 2 scenarios (one with 2 seeds), one failed run."""
    result_dir = root / STUDY
    (result_dir / "traces").mkdir(parents=True)
    runs, rows = [], []
    for scenario, spec in SCENARIOS.items():
        for controller in CONTROLLERS:
            for seed in spec["seeds"]:
                rid = run_id(controller, scenario, seed)
                failed = rid == FAILED["run_id"]
                table = trace_table(controller, scenario, seed)
                pq.write_table(table, result_dir / f"traces/{rid}.parquet")
                runs.append({
                    "run_id": rid, "controller": controller, "scenario": scenario, "seed": seed,
                    "status": "failed" if failed else "ok",
                    "reason": FAILED["reason"] if failed else None,
                    "failed_at": FAILED["failed_at"] if failed else None,
                    "trace": f"traces/{rid}.parquet",
                })
                if failed:
                    continue
                for metric, signal, unit in METRICS:
                    if signal and signal not in spec["tracked"]:
                        continue
                    value = metric_value(controller, scenario, seed, metric, signal)
                    baseline = metric_value(BASELINE, scenario, seed, metric, signal)
                    key = (rid, controller, scenario, seed, metric, signal, unit)
                    rows.append((*key, value, value / baseline))
                j = float(np.mean([r[8] for r in rows if r[0] == rid]))
                rows.append((rid, controller, scenario, seed, "J", "", "", j, j))
    manifest = {
        "study": STUDY,
        "baseline": BASELINE,
        "scenarios": {
            name: {key: spec[key] for key in ("tracked", "duration", "sample_time")}
            for name, spec in SCENARIOS.items()
        },
        "controllers": CONTROLLERS,
        "runs": runs,
        "versions": {"python": "3.11"},
        "hashes": {},
    }
    (result_dir / "manifest.json").write_text(json.dumps(manifest, indent=2))
    declaration = {
        "schema": 2, "name": STUDY,
        "scenarios": {name: {"disturbances": {d: {"kind": "constant", "value": 0.12}
                                              for d in spec["disturbances"]}}
                      for name, spec in SCENARIOS.items()},
        "metrics": {"safety": {"signal": "SH", "threshold": SAFETY_THRESHOLD}},
    }
    (result_dir / "study.toml").write_text(tomli_w.dumps(declaration))
    metrics = pd.DataFrame(rows, columns=[
        "run_id", "controller", "scenario", "seed", "metric", "signal", "unit", "value", "relative",
    ])
    metrics.to_parquet(result_dir / "metrics.parquet", index=False)
    metrics.to_csv(result_dir / "metrics.csv", index=False)
    return result_dir


def rerun_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*rerun_command(), *args], capture_output=True, text=True, timeout=60)


def data_chunks(path: Path) -> dict[str, list]:
    """Chunks of the (single) data recording by entity path."""
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1
    chunks: dict[str, list] = {}
    for chunk in reader.stream().to_chunks():
        chunks.setdefault(chunk.entity_path, []).append(chunk)
    return chunks


def scalar_series(chunks: list) -> tuple[np.ndarray, np.ndarray]:
    """(time in s, value) of an entity's Scalars, sorted by time."""
    times, values = [], []
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        assert chunk.timeline_names == ["time"]
        times.append(batch.column("time").cast(pa.int64()).to_numpy() / 1e9)
        values.append(np.array([v[0] for v in batch.column("Scalars:scalars").to_pylist()]))
    time, value = np.concatenate(times), np.concatenate(values)
    order = np.argsort(time, kind="stable")
    return time[order], value[order]


def static_value(chunks: list, component: str) -> list:
    """An entity's static component value (e.g. its SeriesLines names)."""
    for chunk in chunks:
        batch = chunk.to_record_batch()
        if chunk.is_static and component in batch.schema.names:
            return batch.column(component).to_pylist()[0]
    raise AssertionError(f"no static {component}")


def names(chunks: dict[str, list], *parts: str) -> list[str]:
    return static_value(chunks[entity_path(*parts)], "SeriesLines:names")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> tuple[Path, Path]:
    result_dir = make_result_dir(tmp_path_factory.mktemp("study"))
    return result_dir, write_recording(result_dir)


def test_recording_exists_and_verifies(built):
    result_dir, path = built
    assert path == result_dir / "recording.rrd" and path.stat().st_size > 0
    assert not [p for p in result_dir.iterdir() if p.name.endswith(".tmp")]
    result = rerun_cli("rrd", "verify", str(path))
    assert result.returncode == 0, result.stderr


def test_rebuild_compares_equal_and_changed_data_unequal(built, tmp_path):
    result_dir, path = built
    again = write_recording(result_dir, tmp_path / "again.rrd")
    result = rerun_cli("rrd", "compare", "--unordered", str(path), str(again))
    assert result.returncode == 0, result.stderr[-2000:]

    other_dir = make_result_dir(tmp_path / "other")
    trace_path = other_dir / f"traces/{run_id('pid', 'step', 1)}.parquet"
    table = pq.read_table(trace_path)
    values = table.column("output/SH").to_numpy().copy()
    values[10] += 1e-3
    index = table.schema.get_field_index("output/SH")
    pq.write_table(table.set_column(index, "output/SH", pa.array(values)), trace_path)
    other = write_recording(other_dir)
    result = rerun_cli("rrd", "compare", "--unordered", str(path), str(other))
    assert result.returncode != 0 and "/step/output/SH/pid/seed1" in result.stderr


def test_no_wall_clock_timelines_or_start_time(built):
    _, path = built
    for entity, chunks in data_chunks(path).items():
        for chunk in chunks:
            assert set(chunk.timeline_names) <= {"time"}, entity
            assert "RecordingInfo:start_time" not in chunk.to_record_batch().schema.names
    entry = RrdReader(path).recordings()[0]
    assert entry.application_id == "acstudy"
    assert entry.recording_id == traces.recording_id(STUDY)


def test_entities_and_values_match_traces(built):
    result_dir, path = built
    chunks = data_chunks(path)
    for scenario, spec in SCENARIOS.items():
        for controller in CONTROLLERS:
            for seed in spec["seeds"]:
                rid = run_id(controller, scenario, seed)
                table = pq.read_table(result_dir / f"traces/{rid}.parquet")
                time = table.column("time").to_numpy()
                for column in table.column_names:
                    group, signal = column.split("/", 1) if "/" in column else (None, None)
                    if group is None or group in ("reference", "disturbance"):
                        continue
                    entity = entity_path(scenario, group, signal, controller, f"seed{seed}")
                    assert entity in chunks, entity
                    got_time, got = scalar_series(chunks[entity])
                    np.testing.assert_allclose(got_time, time, rtol=0, atol=1e-9)
                    stored = table.column(column).to_numpy()
                    # display units: kPa, kW, degC; superheat and the rest as stored
                    want = {"pe": stored / 1000.0, "Q_e": stored / 1000.0,
                            "T_eo": stored - 273.15}.get(signal, stored)
                    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert entity_path("ramp", "internal", "w0", "pid", "seed0") not in chunks


def test_exogenous_signals_logged_once_from_longest_trace(built):
    result_dir, path = built
    chunks = data_chunks(path)
    # hinf's ramp run failed at 5 s: the reference comes from pid's complete trace
    table = pq.read_table(result_dir / f"traces/{run_id('pid', 'ramp', 0)}.parquet")
    time, values = scalar_series(chunks[entity_path("ramp", "reference", "pe", "seed0")])
    np.testing.assert_allclose(time, table.column("time").to_numpy(), atol=1e-9)
    np.testing.assert_allclose(values, table.column("reference/pe").to_numpy() / 1000.0,
                               rtol=1e-12)
    assert names(chunks, "ramp", "reference", "pe", "seed0") == ["reference"]
    assert names(chunks, "step", "reference", "pe", "seed1") == ["reference"]
    assert names(chunks, "ramp", "disturbance", "m_ea", "seed0") == ["m_ea"]
    assert not [e for e in chunks if "/reference/" in e and e.count("/") > 4]


def test_series_names(built):
    _, path = built
    chunks = data_chunks(path)
    assert names(chunks, "ramp", "output", "pe", "pid", "seed0") == ["pid"]
    assert names(chunks, "ramp", "output", "pe", "hinf", "seed0") == ["hinf (failed)"]
    # every seed of a controller has its name: one legend entry per controller
    assert names(chunks, "step", "output", "SH", "hinf", "seed1") == ["hinf"]
    assert names(chunks, "ramp", "internal", "w1", "hinf", "seed0") == ["w1 (failed)"]
    assert names(chunks, "ramp", "command", "valve", "pid", "seed0") == ["pid command"]
    assert names(chunks, "step", "threshold", "SH") == ["safety threshold 1 K"]


def test_colours_one_per_controller_internals_in_its_shades(built):
    _, path = built
    chunks = data_chunks(path)

    def color(*parts):
        packed = static_value(chunks[entity_path(*parts)], "SeriesLines:colors")[0]
        return packed >> 24, (packed >> 16) & 255, (packed >> 8) & 255

    for scenario, group, signal in [("step", "output", "pe"), ("ramp", "input", "valve"),
                                    ("step", "measurement", "SH")]:
        assert color(scenario, group, signal, "hinf", "seed0") == traces.PALETTE[0]
        assert color(scenario, group, signal, "pid", "seed0") == traces.PALETTE[1]
    blue = np.array(traces.PALETTE[0], dtype=float)
    w0, w1 = (np.array(color("step", "internal", w, "hinf", "seed0"), dtype=float)
              for w in ("w0", "w1"))
    assert np.all(w0 < blue) and np.all(w1 >= blue)  # darker, lighter
    for shade in (w0, w1):  # same hue: a mix of blue with black or white
        mix = (shade - blue) / ((0.0 if shade is w0 else 255.0) - blue)
        np.testing.assert_allclose(mix, mix[0], atol=0.02)


def test_threshold_spans_the_run_at_the_safety_threshold(built):
    _, path = built
    time, values = scalar_series(data_chunks(path)[entity_path("step", "threshold", "SH")])
    assert time.tolist() == [0.0, SCENARIOS["step"]["duration"]]
    assert values.tolist() == [SAFETY_THRESHOLD, SAFETY_THRESHOLD]


def blueprint_tree(path: Path) -> tuple:
    """The stored blueprint as nested (kind, name, children) tuples; views as
    ("view", name, query)."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    rows: dict[str, dict] = {}
    for chunk in reader.stream(store=store).to_chunks():
        for row in chunk.to_record_batch().to_pylist():
            rows.setdefault(chunk.entity_path.lstrip("/"), {}).update(row)

    def node(key: str) -> tuple:
        row = rows[key]
        if key.startswith("view/"):
            query = rows[f"{key}/ViewContents"]["ViewContents:query"]
            return ("view", row["ViewBlueprint:display_name"][0], query)
        kind = ContainerKind(row["ContainerBlueprint:container_kind"][0]).name
        name = (row.get("ContainerBlueprint:display_name") or [None])[0]
        return (kind, name, [node(child) for child in row["ContainerBlueprint:contents"]])

    children = {c for row in rows.values() for c in row.get("ContainerBlueprint:contents") or []}
    (root,) = [key for key in rows if key.startswith("container/") and key not in children]
    return node(root)


def test_blueprint_is_active_and_default(built):
    """The blueprint is the viewer's active layout as well as its default: a web viewer
    streamed the recording by `rerun --serve-web` keeps its own heuristic layout otherwise
    (seen in test_viewer_browser)."""
    _, path = built
    printed = rerun_cli("rrd", "print", str(path))
    assert printed.returncode == 0, printed.stderr
    (command,) = [line for line in printed.stdout.splitlines()
                  if line.startswith("BlueprintActivationCommand")]
    assert "make_active: true" in command and "make_default: true" in command


def test_blueprint_layout(built):
    _, path = built
    kind, _, scenarios = blueprint_tree(path)
    assert kind == "Tabs"
    assert [(tab[0], tab[1]) for tab in scenarios] == [("Tabs", "step"), ("Tabs", "ramp")]
    step = {name: (kind, views) for kind, name, views in scenarios[0][2]}
    assert list(step) == ["tracking", "inputs, disturbances", "energy", "internals", "outputs"]
    assert step["tracking"] == ("Vertical", [
        ("view", "pe [kPa]", ["/step/output/pe/**", "/step/reference/pe/**"]),
        ("view", "SH [K]",
         ["/step/output/SH/**", "/step/reference/SH/**", "/step/threshold/SH/**"]),
    ])
    assert step["inputs, disturbances"] == ("Vertical", [
        ("view", "N_comp [rpm]", ["/step/input/N_comp/**", "/step/command/N_comp/**"]),
        ("view", "valve [%]", ["/step/input/valve/**", "/step/command/valve/**"]),
        ("view", "disturbance m_ea [kg/s]", ["/step/disturbance/m_ea/**"]),
    ])
    assert step["energy"] == ("Vertical", [("view", "Q_e [kW]", ["/step/output/Q_e/**"])])
    assert step["internals"] == ("Grid", [
        ("view", "hinf: w", ["/step/internal/w0/hinf/**", "/step/internal/w1/hinf/**"]),
    ])
    assert step["outputs"] == ("Grid", [
        ("view", "T_eo [degC]", ["/step/output/T_eo/**"]),
        ("view", "pe measured [kPa]", ["/step/measurement/pe/**"]),
        ("view", "SH measured [K]", ["/step/measurement/SH/**"]),
    ])
    ramp = {name: (kind, views) for kind, name, views in scenarios[1][2]}
    # no disturbance declared: none shown; untracked pe joins the other outputs
    assert list(ramp) == ["tracking", "inputs", "energy", "internals", "outputs"]
    assert [view[1] for view in ramp["tracking"][1]] == ["SH [K]"]
    assert [view[1] for view in ramp["outputs"][1]] == ["pe [kPa]", "T_eo [degC]",
                                                        "SH measured [K]"]
    assert ramp["outputs"][1][0][2] == ["/ramp/output/pe/**", "/ramp/measurement/pe/**"]


def view_properties(path: Path) -> dict[str, dict]:
    """Per view name, its property rows (TimeAxis, ScalarAxis, PlotLegend) merged."""
    reader = RrdReader(path)
    (store,) = reader.blueprints()
    rows: dict[str, dict] = {}
    for chunk in reader.stream(store=store).to_chunks():
        for row in chunk.to_record_batch().to_pylist():
            rows.setdefault(chunk.entity_path.lstrip("/"), {}).update(row)
    out: dict[str, dict] = {}
    for key, row in rows.items():
        if key.startswith("view/") and key.count("/") == 1:
            scenario = rows[f"{key}/ViewContents"]["ViewContents:query"][0].split("/")[1]
            merged = {}
            for sub, values in rows.items():
                if sub.startswith(key + "/"):
                    merged.update(values)
            out[f"{scenario}: {row['ViewBlueprint:display_name'][0]}"] = merged
    return out


def test_every_view_shows_the_whole_run_and_legends_sit_off_the_curves(built):
    result_dir, path = built
    properties = view_properties(path)
    assert "step: pe [kPa]" in properties and "ramp: SH [K]" in properties
    for name, props in properties.items():
        start, end = props["TimeAxis:view_range"][0].values()
        assert sorted([start, end]) == [0, int(10.0 * 1e9)], name
    chunks = data_chunks(path)
    for name in ("step: pe [kPa]", "step: SH [K]"):
        props = properties[name]
        assert props["PlotLegend:visible"] == [True]
        lo, hi = props["ScalarAxis:range"][0]
        signal = name.split(": ")[1].split(" ")[0]
        curves = [e for e in chunks if e.startswith(f"/step/output/{signal}/")
                  or e.startswith(f"/step/reference/{signal}/")]
        values = np.concatenate([scalar_series(chunks[e])[1] for e in curves])
        assert lo <= values.min() and values.max() <= hi  # every curve in the opening view
    assert properties["step: T_eo [degC]"]["PlotLegend:visible"] == [False]


def test_legend_placement_keeps_the_box_clear():
    from acstudy.blueprint import legend_placement
    from acstudy.traces import Series

    time = np.linspace(0.0, 100.0, 1001)

    def series(values, name):
        return Series("output", "y", f"/s/output/y/{name}", time, values, name, (0, 0, 0), 1.0)

    rising = series(time / 100.0, "a")  # fills the left bottom and the right top
    placement = legend_placement([rising], 100.0, (1000.0, 300.0))
    assert placement.corner in ("LeftTop", "RightBottom")
    assert placement.y_range[0] <= 0.0 and placement.y_range[1] >= 1.0

    # curves everywhere across the plot: the range grows so the box is clear of them
    names = [series(0.5 + 0.5 * np.sin(time + k), f"controller-{k}") for k in range(4)]
    placement = legend_placement(names, 100.0, (1000.0, 300.0))
    lo, hi = placement.y_range
    box_h = (4 * 18 + 14) / 300.0  # legend rows of 18 px + padding, of a 300 px plot
    box_w = (len("controller-0") * 7.5 + 40) / 1000.0
    left, top = placement.corner.startswith("Left"), placement.corner.endswith("Top")
    span = (time / 100.0 <= box_w) if left else (time / 100.0 >= 1 - box_w)
    for s in names:
        height = (s.values[span] - lo) / (hi - lo)  # 0 bottom, 1 top of the plot
        assert np.all(height <= 1 - box_h + 1e-9) if top else np.all(height >= box_h - 1e-9)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(ResultError, match="manifest.json"):
        write_recording(tmp_path)
    result_dir = make_result_dir(tmp_path)
    (result_dir / "traces" / f"{run_id('pid', 'step', 1)}.parquet").unlink()
    with pytest.raises(ResultError, match="pid__step__1.parquet"):
        write_recording(result_dir)
    assert not (result_dir / "recording.rrd").exists()
    (result_dir / "traces" / f"{run_id('pid', 'step', 1)}.parquet").write_bytes(b"not parquet")
    with pytest.raises(ResultError, match="pid__step__1.parquet: unreadable trace"):
        write_recording(result_dir)


@pytest.mark.parametrize("manifest_trace", ["unchanged", None])
def test_failed_run_without_trace_is_skipped(tmp_path, manifest_trace):
    result_dir = make_result_dir(tmp_path)
    (result_dir / "traces" / f"{FAILED['run_id']}.parquet").unlink()
    if manifest_trace is None:  # failed before simulating: the runner writes "trace": null
        manifest = json.loads((result_dir / "manifest.json").read_text())
        for run in manifest["runs"]:
            if run["run_id"] == FAILED["run_id"]:
                run["trace"] = None
        (result_dir / "manifest.json").write_text(json.dumps(manifest))
    chunks = data_chunks(write_recording(result_dir))
    assert entity_path("ramp", "output", "pe", "pid", "seed0") in chunks
    assert entity_path("ramp", "output", "pe", "hinf", "seed0") not in chunks


def test_viewer_command(built, monkeypatch):
    result_dir, path = built
    (binary,) = rerun_command()
    assert Path(binary).is_file() and Path(binary).name.startswith("rerun")
    assert viewer_command(result_dir) == [binary, str(path)]
    assert viewer_command(path) == [binary, str(path)]
    calls = []

    def fake_run(cmd, check):
        calls.append(cmd)
        return subprocess.CompletedProcess(cmd, 0)

    monkeypatch.setattr(viewer.subprocess, "run", fake_run)
    monkeypatch.setenv("DISPLAY", ":0")
    assert viewer.view(result_dir) == 0
    assert calls == [[binary, str(path)]]
    with pytest.raises(FileNotFoundError, match="recording.rrd"):
        viewer_command(result_dir / "traces")
    monkeypatch.delenv("DISPLAY")
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if sys.platform.startswith("linux"):
        with pytest.raises(viewer.NoDisplayError, match="--web"):
            viewer.view(result_dir)
        assert len(calls) == 1
