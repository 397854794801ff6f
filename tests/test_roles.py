"""Signal roles: the core's energy and safety metrics and its displays read a plant by role.

A heat pump (tests/heating_plant.py: useful heat at the condenser, an upper bound on the
discharge temperature) runs through a study with no core edit; its metrics are checked against
the closed form of its first-order response. The A/C plugin's roles give the metrics and names
the core had before roles.
"""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import heating_plant as hp
import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import tomli_w

from acstudy import SafetyBound, SignalRoles
from acstudy import metrics as m
from acstudy.results import ResultError, read_run_trace
from acstudy.plantsignals import roles_from_record, roles_record
from acstudy.simulate import RunTrace

N0, N1 = 1000.0, 3000.0   # rpm: the initial equilibrium, the forced speed from t = 0
DURATION, SAMPLE = 300.0, 0.1  # s
TAU = hp.C / hp.UA


def condenser_temperature(n: float) -> float:
    """Equilibrium T_c (K) at speed n with the nominal air."""
    return hp.T_AIR + hp.K_Q * n / hp.UA


def closed_form() -> dict[str, float]:
    """Work, mean COP, time with T_d above its bound and max T_d of the response to N0 -> N1
    held from t = 0: T_c(t) = T1 + (T0 - T1) exp(-t / tau)."""
    t0, t1 = condenser_temperature(N0), condenser_temperature(N1)
    lift = (t1 - hp.T_AIR) * DURATION + (t0 - t1) * TAU * (1 - math.exp(-DURATION / TAU))
    work = hp.K_W * N1 * DURATION + hp.C_W * lift
    crossing = TAU * math.log((t0 - t1) / (hp.T_D_MAX - hp.DELTA * N1 - t1))
    final = t1 + (t0 - t1) * math.exp(-DURATION / TAU) + hp.DELTA * N1
    return {"work": work, "cop": hp.K_Q * N1 * DURATION / work,
            "time_above": DURATION - crossing, "max": final}


@pytest.fixture(scope="module")
def heat_pump_study(tmp_path_factory):
    from acstudy import runner
    from acstudy.plugins import load_registry
    registry = load_registry(extra=(("heat-pump", hp),))
    root = tmp_path_factory.mktemp("heat-pump")
    study = {
        "schema": 2, "name": "heat-pump", "plant": {"plugin": "heat-pump"},
        "controllers": {"pi": {"plugin": "pid", "baseline": True, "params": {"loops": [
            {"output": "T_d", "input": "N", "kp": 50.0, "ti": 100.0}]}}},
        "scenarios": {"warm-up": {
            "duration": DURATION, "sample_time": SAMPLE,
            "references": {"T_d": {"kind": "constant", "value": 318.0}},
            "inputs": {"N": {"kind": "constant", "value": N1}},
            "initial": {"N": N0}}},
    }
    path = root / "heat-pump.toml"
    path.write_text(tomli_w.dumps(study))
    original = runner.default_registry
    runner.default_registry = lambda: registry
    try:
        assert runner.run_study(path, root / "out") == 0
    finally:
        runner.default_registry = original
    return root / "out" / "heat-pump"


def test_heat_pump_conforms():
    from acstudy.testing import check_plant
    check_plant(hp.HeatPump(), {"N": 2000.0})


def test_heat_pump_metrics_follow_its_roles(heat_pump_study):
    table = pd.read_parquet(heat_pump_study / "metrics.parquet")
    got = {(r.metric, r.signal): r.value for r in table.itertuples()}
    want = closed_form()
    # the first sample logs the outputs at the initial speed N0 (the inputs held before t = 0):
    # the trapezoid's first interval differs from the continuous integral by that jump * Ts / 2
    jump_work = hp.K_W * (N1 - N0) * SAMPLE / 2
    assert abs(got[("compressor_work", "W")] - want["work"]) <= 1.01 * jump_work
    heat = hp.K_Q * N1 * DURATION
    cop_bound = (hp.K_Q * (N1 - N0) * SAMPLE / 2 + want["cop"] * jump_work) / want["work"]
    assert abs(got[("mean_COP", "")] - want["cop"]) <= 1.01 * cop_bound + 1e-12 * heat
    # time above: each sample counts the interval after it, so within one sample
    assert abs(got[("time_T_d_above", "T_d")] - want["time_above"]) <= SAMPLE
    assert got[("max_T_d", "T_d")] == pytest.approx(want["max"], abs=1e-9)
    assert not [key for key in got if "SH" in key[0] or key[1] in ("W_c", "Q_e")]


def test_heat_pump_trace_carries_its_roles(heat_pump_study):
    (trace_path,) = (heat_pump_study / "traces").glob("*.parquet")
    assert read_run_trace(trace_path).roles == hp.ROLES


def test_heat_pump_report_and_recording_use_its_roles(heat_pump_study):
    from matplotlib.figure import Figure
    from test_traces import blueprint_tree, data_chunks, scalar_series

    from acstudy import figures
    from acstudy.blueprint import entity_path
    from acstudy.display import DisplayUnit
    from acstudy.stored import load_manifest, read_declaration, read_traces
    from acstudy.traces import layout, study_units

    report = (heat_pump_study / "report.md").read_text()
    assert "compressor_work W [J]" in report and "time_T_d_above T_d [s]" in report
    manifest = load_manifest(heat_pump_study)
    traces = read_traces(heat_pump_study, manifest)
    plan = layout(manifest, read_declaration(heat_pump_study), "warm-up", traces)
    assert plan.energy == ["Q_c", "W", "COP"]
    assert plan.bounds == [SafetyBound("T_d", "below", hp.T_D_MAX)]
    units = study_units(traces)
    assert units["output/W"] == DisplayUnit("W")        # the roles' display unit
    assert units["output/Q_c"] == DisplayUnit("kW", 1e-3)  # the display's own choice
    drawn: dict[str, Figure] = {}
    figures.scenario_figures(manifest, "warm-up", traces, plan, units, pd.DataFrame(
        columns=["controller", "metric", "signal", "relative"]),
        lambda fig, name, caption: drawn.update({name: fig}))
    (line,) = [line for line in drawn["output-T_d"].axes[0].lines
               if line.get_label() == "safety threshold"]
    assert list(line.get_ydata()) == pytest.approx([hp.T_D_MAX - 273.15] * 2)

    recording = heat_pump_study / "recording.rrd"
    chunks = data_chunks(recording)
    _, threshold = scalar_series(chunks[entity_path("warm-up", "threshold", "T_d")])
    assert threshold.tolist() == pytest.approx([hp.T_D_MAX - 273.15] * 2)
    _, power = scalar_series(chunks[entity_path("warm-up", "output", "W", "pi", "seed0")])
    stored = pq.read_table(next((heat_pump_study / "traces").glob("*.parquet")))
    np.testing.assert_allclose(power, stored.column("output/W").to_numpy(), rtol=1e-12)
    tabs = {name: views for _, name, views in blueprint_tree(recording)[2][0][2]}
    assert [view[1] for view in tabs["energy"]] == ["Q_c [kW]", "W [W]", "COP"]
    assert tabs["tracking"][0][2] == ["/warm-up/output/T_d/**", "/warm-up/reference/T_d/**",
                                      "/warm-up/threshold/T_d/**"]


def test_vcc_roles_keep_the_metrics_and_names_of_the_ac_cycle():
    from acstudy_vcc.parameters import VccParams
    from acstudy_vcc.plant import plant_signals
    from acstudy_vcc.roles import ROLES
    from acstudy_vcc.switched_parameters import SwitchedParams
    from acstudy_vcc.switched_plant import switched_signals
    assert plant_signals(VccParams()).roles == ROLES
    from dataclasses import replace

    from acstudy import Clutch
    assert switched_signals(SwitchedParams()).roles == replace(ROLES, clutch=Clutch("Nc", "clutch"))
    t = np.arange(0.0, 50.0, 0.5)
    sh = 3.0 + 2.5 * np.cos(0.2 * t)  # below 1 K where cos < -0.8
    columns = {"output/SH": sh, "output/W_c": 1500.0 + 10.0 * t, "output/Q_e": 3000.0 + 0 * t}
    trace = RunTrace(t, columns, {"output/SH": "K"}, (), (), ("SH", "W_c", "Q_e"), 0.5,
                     roles=ROLES)
    got = {(v.metric, v.signal): v.value
           for metric in (m.safety(m.SafetyParams()), m.energy(m.NoParams()))
           for v in metric(trace)}
    work = 1500.0 * t[-1] + 5.0 * t[-1] ** 2  # the integrand is linear: trapezoid exact
    assert got[("compressor_work", "W_c")] == pytest.approx(work, rel=1e-12)
    assert got[("mean_COP", "")] == pytest.approx(3000.0 * t[-1] / work, rel=1e-12)
    assert got[("time_SH_below", "SH")] == 0.5 * np.count_nonzero(sh[:-1] < 1.0)
    assert got[("min_SH", "SH")] == sh.min()
    assert set(got) == {("compressor_work", "W_c"), ("mean_COP", ""), ("time_SH_below", "SH"),
                        ("min_SH", "SH")}


def run_trace(roles: SignalRoles) -> RunTrace:
    t = np.arange(11.0)
    return RunTrace(t, {"output/T_d": 300.0 + t, "output/x": -t}, {"output/T_d": "K"}, (), (),
                    ("T_d", "x"), 1.0, roles=roles)


def test_study_params_override_the_plant_bound():
    trace = run_trace(hp.ROLES)  # T_d 300..310 K, the plant's bound 320 K never crossed

    def safety(**params):
        return {(v.metric, v.signal): v.value for v in m.safety(m.SafetyParams(**params))(trace)}
    assert safety() == {("time_T_d_above", "T_d"): 0.0, ("max_T_d", "T_d"): 310.0}
    # a lower threshold on the plant's bound: 306..309 counted (the last sample has no interval)
    assert safety(threshold=305.0)[("time_T_d_above", "T_d")] == 4.0
    assert safety(signal="T_d", side="above", threshold=303.0) == {
        ("time_T_d_below", "T_d"): 3.0, ("min_T_d", "T_d"): 300.0}
    assert safety(signal="x", threshold=-2.5) == {("time_x_below", "x"): 7.0,
                                                  ("min_x", "x"): -10.0}
    with pytest.raises(ValueError, match="no safety bound on 'x'.*metrics.safety.threshold"):
        m.safety(m.SafetyParams(signal="x"))(trace)
    assert m.safety(m.SafetyParams())(run_trace(SignalRoles())) == []
    assert m.energy(m.NoParams())(run_trace(SignalRoles())) == []


def test_roles_round_trip_and_bad_records_are_named():
    assert roles_from_record(json.loads(json.dumps(roles_record(hp.ROLES)))) == hp.ROLES
    assert roles_from_record(None) == SignalRoles()
    for record, key in [({"useful_heat": 3}, "roles.useful_heat"),
                        ({"safety": [{"signal": "T", "side": "up", "threshold": 1}]},
                         r"roles.safety\[0\]"),
                        ({"display": {"W": ["W"]}}, "roles.display.W"), ([], "roles")]:
        with pytest.raises(ValueError, match=key):
            roles_from_record(record)


def test_damaged_roles_in_a_trace_name_the_file(tmp_path):
    from test_traces import make_result_dir

    from acstudy.stored import load_manifest, read_traces
    result_dir = make_result_dir(tmp_path)
    path = result_dir / "traces" / "pid__step__0.parquet"
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[b"acstudy"])
    meta["roles"] = {"safety": "SH"}
    pq.write_table(table.replace_schema_metadata({b"acstudy": json.dumps(meta)}), path)
    with pytest.raises(ResultError, match=r"pid__step__0.parquet: .*roles.safety\[0\]"):
        read_traces(result_dir, load_manifest(result_dir))


def test_a_trace_written_before_roles_reads_as_no_roles(tmp_path):
    from acstudy.results import write_trace
    path = tmp_path / "run.parquet"
    write_trace(path, run_trace(hp.ROLES), {"run_id": "r"})
    table = pq.read_table(path)
    meta = json.loads(table.schema.metadata[b"acstudy"])
    assert meta["roles"]["safety"] == [{"signal": "T_d", "side": "below", "threshold": 320.0}]
    del meta["roles"]
    pq.write_table(table.replace_schema_metadata({b"acstudy": json.dumps(meta)}), path)
    assert read_run_trace(path).roles == SignalRoles()


def module_imports() -> dict[str, set[str]]:
    """acstudy module -> the acstudy modules it imports anywhere (function level included)."""
    root = Path(__file__).resolve().parents[1] / "acstudy"
    found = {}
    for path in root.glob("*.py"):
        name = "acstudy" if path.stem == "__init__" else f"acstudy.{path.stem}"
        imports = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                imports.add(node.module)
            elif isinstance(node, ast.Import):
                imports.update(alias.name for alias in node.names)
        found[name] = {i for i in imports if i.startswith("acstudy.")}
    return found


def test_no_import_cycle_between_the_display_modules():
    imports = module_imports()
    modules = ("acstudy.blueprint", "acstudy.traces", "acstudy.display", "acstudy.figures",
               "acstudy.report", "acstudy.metrics")

    def reaches(start: str, goal: str) -> bool:
        seen, todo = set(), [start]
        while todo:
            for target in imports.get(todo.pop(), ()):
                if target == goal:
                    return True
                if target not in seen:
                    seen.add(target)
                    todo.append(target)
        return False
    assert "acstudy.blueprint" in imports["acstudy.traces"]  # the direction kept
    cycles = [module for module in modules if reaches(module, module)]
    assert not cycles, f"import cycles through {cycles}"


def test_a_signal_bounded_on_both_sides_gets_one_threshold_per_side():
    from acstudy.display import DisplayUnit, scenario_layout
    from acstudy.stored import Trace
    from acstudy.traces import scenario_series
    bounds = [SafetyBound("T_d", "below", 320.0), SafetyBound("T_d", "above", 290.0),
              SafetyBound("absent", "above", 0.0)]
    plan = scenario_layout(["T_d"], [], ["T_d"], [], [], {}, (), bounds)
    assert plan.bounds == bounds[:2]  # a bound on a signal the runs lack is not drawn
    run = {"run_id": "r", "controller": "pi", "scenario": "s", "seed": 0, "status": "ok"}
    trace = Trace(run, np.arange(3.0), {"output/T_d": np.full(3, 300.0)}, {})
    manifest = {"controllers": ["pi"], "runs": [run], "scenarios": {"s": {"duration": 2.0}}}
    units = {"output/T_d": DisplayUnit("degC", 1.0, -273.15)}
    lines = {s.path: s.values.tolist() for s in scenario_series(manifest, "s", [trace], units,
                                                                 plan) if s.group == "threshold"}
    assert lines == {"/s/threshold/T_d/below": pytest.approx([46.85, 46.85]),
                     "/s/threshold/T_d/above": pytest.approx([16.85, 16.85])}


def test_shown_bounds_follow_the_study_metric_set():
    from acstudy.traces import shown_bounds
    bound = SafetyBound("T_d", "below", hp.T_D_MAX)
    assert shown_bounds({}, hp.ROLES) == [bound]  # no declaration: every metric
    assert shown_bounds({"metrics": {"iae": {}}}, hp.ROLES) == []
    assert shown_bounds({"metrics": {"safety": {"threshold": 300.0}}}, hp.ROLES) == [
        SafetyBound("T_d", "below", 300.0)]
    assert shown_bounds({"metrics": {"safety": {"signal": "x"}}}, hp.ROLES) == []
    with pytest.raises(ResultError,
                       match=r"^study.toml: metrics.safety.side: Input should be .above. or"):
        shown_bounds({"metrics": {"safety": {"side": "up"}}}, hp.ROLES)
