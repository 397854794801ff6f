"""Time-varying input bounds declared by a scenario (``limits``, ``acstudy.limits``): respected
at every sample, seen by the controller's anti-windup, validated; the SC03 closed-loop study."""

import copy
import math
import re
from pathlib import Path

import numpy as np
import pytest
from acstudy_control.pid import LoopParams, Pid, PidParams
from acstudy_lti.plant import LtiParams, LtiPlant
from conftest import FIRST_ORDER, small_study

import acstudy
from acstudy import ControllerContext
from acstudy.errors import StudyError
from acstudy.plugins import default_registry
from acstudy.signals import SignalContext, StepsParams, steps
from acstudy.simulate import RunSetup, initial_point, simulate
from acstudy.study import validate_study
from acstudy.workspace import Workspace

TS = 0.1
CTX = SignalContext(None)
ROOT = Path(__file__).parents[1]


def limited_study(limits, **scenario):
    study = small_study(run={"seeds": [0]})
    del study["controllers"]["slow"]
    step = study["scenarios"]["step"]
    step["references"]["y"]["steps"] = [[1.0, 1.0], [10.0, -1.0]]
    step.update(limits=limits, **scenario)
    return study


def test_bound_is_respected_at_every_sample(tmp_path):
    """u stays between two sines (evaluated here, not by the signal code) at every sample,
    the bounds bind, and the trace logs them."""
    limits = {"u": {"max": {"kind": "sine", "offset": 0.6, "amplitude": 0.5, "period": 8.0},
                    "min": {"kind": "sine", "offset": -1.0, "amplitude": 0.5, "period": 5.0,
                            "phase": 1.0}}}
    ws = Workspace(limited_study(limits), tmp_path / "s.toml", tmp_path / "out")
    spec, = ws.study.runs
    point = ws.initial_point(spec.scenario)
    outcome = simulate(ws.plant, ws.controller(spec.controller, spec.scenario, point),
                       ws.setup(spec), point)
    assert outcome.status == "ok"
    trace = outcome.trace
    t = trace.time
    upper = 0.6 + 0.5 * np.sin(2 * math.pi * t / 8.0)
    lower = -1.0 + 0.5 * np.sin(2 * math.pi * t / 5.0 + 1.0)
    u, command = trace.column("input", "u"), trace.column("command", "u")
    assert len(t) == 201
    np.testing.assert_allclose(trace.column("input_max", "u"), upper, rtol=0, atol=1e-12)
    np.testing.assert_allclose(trace.column("input_min", "u"), lower, rtol=0, atol=1e-12)
    assert trace.units["input_max/u"] == "W"
    assert np.all(u <= upper + 1e-12) and np.all(u >= lower - 1e-12)
    at_max, at_min = command > upper, command < lower
    assert at_max.sum() > 20 and at_min.sum() > 5  # both bounds bind
    np.testing.assert_allclose(u[at_max], upper[at_max], atol=1e-12)
    np.testing.assert_allclose(u[at_min], lower[at_min], atol=1e-12)
    free = ~(at_max | at_min)
    np.testing.assert_array_equal(u[free], command[free])


def test_inputs_figure_draws_the_bounds_within_the_inputs_range(tmp_path):
    """The report's inputs figure of a run with both bounds: the max bound dashed and the min
    bound dash-dotted, their data the sines evaluated here, the y range the input's own."""
    from acstudy.display import DisplayUnit
    from acstudy.figures import inputs_figure
    from acstudy.stored import load_manifest, read_traces

    limits = {"u": {"max": {"kind": "sine", "offset": 0.6, "amplitude": 0.5, "period": 8.0},
                    "min": {"kind": "sine", "offset": -1.0, "amplitude": 0.5, "period": 5.0,
                            "phase": 1.0}}}
    acstudy.run(limited_study(limits), out=tmp_path)
    result_dir = tmp_path / "small"
    manifest = load_manifest(result_dir)
    traces = read_traces(result_dir, manifest)
    (ax,) = inputs_figure(manifest, "step", traces, ["u"], {"input/u": DisplayUnit("W")}).axes
    lines = {line.get_label(): line for line in ax.get_lines()}
    t = lines["max bound"].get_xdata()
    assert len(t) == 201 and lines["max bound"].get_linestyle() == "--"
    np.testing.assert_allclose(lines["max bound"].get_ydata(),
                               0.6 + 0.5 * np.sin(2 * math.pi * t / 8.0), atol=1e-12)
    np.testing.assert_allclose(lines["min bound"].get_ydata(),
                               -1.0 + 0.5 * np.sin(2 * math.pi * t / 5.0 + 1.0), atol=1e-12)
    u = traces[0].columns["input/u"]
    low, high = ax.get_ylim()
    assert low <= u.min() and u.max() <= high and high - low < 1.2 * (u.max() - u.min())


def first_order():
    return LtiPlant(LtiParams(**copy.deepcopy(FIRST_ORDER["params"])))


def test_pi_does_not_wind_up_against_a_bound_and_recovers():
    """G = 1 / (2 s + 1), PI kp 2, ti 2 s, tracking time tt 0.5 s, r = 1 from 1 s: u must be 1,
    but its bound is 0.5 from 5 s to 25 s. Told the bounded input, back-calculation settles at
    I_k+1 - I_k = kp Ts / ti e + Ts / tt (u - v) = 0 with y = 0.5, e = 0.5: v - u = kp tt e /
    ti = 0.25, I = v - kp e = -0.25 (an integrator told the statically clipped v = 2 would
    settle at I = 1.25); once the bound lifts, y returns to 1 without overshoot."""
    plant = first_order()
    reference = steps(StepsParams(initial=0.0, steps=[(1.0, 1.0)]), CTX)
    bound = steps(StepsParams(initial=2.0, steps=[(5.0, 0.5), (25.0, 2.0)]), CTX)
    setup = RunSetup(duration=45.0, sample_time=TS, references={"y": reference},
                     limits={"u": {"max": bound}})
    params = PidParams(loops=[LoopParams(output="y", input="u", kp=2.0, ti=2.0, tt=0.5)])
    point = initial_point(plant, setup)
    pid = Pid(params, ControllerContext(plant=plant, signals=plant.signals, tracked=("y",),
                                        models={}, sample_time=TS, point=point))
    outcome = simulate(plant, pid, setup, point)
    assert outcome.status == "ok"
    trace = outcome.trace
    t, y = trace.time, trace.column("output", "y")
    u, v = trace.column("input", "u"), trace.column("command", "u")
    integral = trace.column("internal", "I_u")
    np.testing.assert_array_equal(trace.column("input_max", "u"), bound(t))
    assert np.all(u <= bound(t))
    held = (t > 20.0) & (t < 25.0)
    np.testing.assert_allclose(y[held], 0.5, atol=1e-3)
    np.testing.assert_allclose(v[held] - u[held], 0.25, atol=1e-3)
    np.testing.assert_allclose(integral[held], -0.25, atol=1e-3)
    assert np.all(np.abs(integral) <= 2.0)  # never beyond the input's static range
    after = t >= 25.0
    assert y[after].max() < 1.0 + 1e-3
    assert abs(y[t >= 35.0] - 1.0).max() < 1e-2


def test_initial_point_outside_the_bound_fails_the_run():
    plant = first_order()
    setup = RunSetup(duration=5.0, sample_time=TS,
                     references={"y": lambda t: np.full(np.shape(t), 1.0)},
                     limits={"u": {"max": lambda t: np.full(np.shape(t), 0.5)}})
    point = initial_point(plant, setup)  # u = 1 holds y = 1
    pid = Pid(PidParams(loops=[LoopParams(output="y", input="u", kp=1.0, ti=1.0)]),
              ControllerContext(plant=plant, signals=plant.signals, tracked=("y",), models={},
                                sample_time=TS, point=point))
    outcome = simulate(plant, pid, setup, point)
    assert outcome.status == "failed" and outcome.failed_at == 0.0
    assert "initial point's u = 1 lies outside the bounds -2-0.5" in outcome.reason


def errors_of(limits, **scenario):
    with pytest.raises(StudyError) as info:
        validate_study(limited_study(limits, **scenario), Path("s.toml"), default_registry())
    return str(info.value).splitlines()


def constant(value):
    return {"kind": "constant", "value": value}


def test_validation_names_the_key_and_what_is_wrong():
    assert errors_of({"v": {"max": constant(1.0)}}) == [
        "s.toml: scenarios.step.limits.v: the plant has no input 'v' (it has: u)"]
    assert errors_of({"u": {"max": constant(3.0)}}) == [
        "s.toml: scenarios.step.limits.u.max: the bound is 3 W at t = 0 s, outside u's range "
        "-2-2 W"]
    ramp = {"kind": "ramps", "points": [[0.0, 0.0], [10.0, -2.5]]}
    assert errors_of({"u": {"min": ramp}}) == [
        "s.toml: scenarios.step.limits.u.min: the bound is -2.025 W at t = 8.1 s, outside u's "
        "range -2-2 W"]
    assert errors_of({"u": {"min": {"kind": "ramps", "points": [[0.0, -1.0], [10.0, 1.0]]},
                            "max": constant(0.5)}}) == [
        "s.toml: scenarios.step.limits.u: min (0.52 W) exceeds max (0.5 W) at t = 7.6 s"]
    assert errors_of({"u": {"max": constant(1.0)}}, inputs={"u": constant(0.0)}) == [
        "s.toml: scenarios.step.limits.u: u is forced by scenarios.step.inputs.u: a forced "
        "input takes no limits"]
    assert errors_of({"u": {}}) == ["s.toml: scenarios.step.limits.u: give max, min or both"]
    assert errors_of({"u": {"max": {"kind": "sine", "amplitude": 1.0}}}) == [
        "s.toml: scenarios.step.limits.u.max.period: required key is missing"]


SC03_CONTROLLERS = ("pid", "pid-all", "hinf-lpv", "hinf-lpv-rate", "hinf-tp", "smc")


@pytest.fixture(scope="module")
def sc03_study(tmp_path_factory):
    """studies/sc03-closed-loop.toml run whole (about 5 min on 2 cores with its designs cached,
    hinf-lpv-rate's synthesis another 2-3 min without)."""
    return acstudy.run(ROOT / "studies" / "sc03-closed-loop.toml",
                       out=tmp_path_factory.mktemp("sc03"), jobs=2)


@pytest.mark.slow
def test_sc03_study_runs_every_controller_and_reports_j_and_cop(sc03_study):
    """Every run of the study ok, and the report's energy table gives J and the mean COP of
    every controller on both scenarios."""
    assert not sc03_study.failed
    assert set(sc03_study.runs["controller"]) == set(SC03_CONTROLLERS)
    report = (sc03_study.directory / "report.md").read_text()
    energy = report[report.index("## Energy beside J"):].split("\n## ")[0]
    assert "| scenario | controller | J | mean COP |" in energy
    for scenario in ("sc03", "sc03-engine-bound"):
        for controller in SC03_CONTROLLERS:
            assert f"| `{scenario}` | `{controller}` | " in energy


@pytest.mark.slow
@pytest.mark.parametrize("controller", SC03_CONTROLLERS)
def test_sc03_study_keeps_superheat_and_the_engine_bound(sc03_study, controller):
    """Every controller of studies/sc03-closed-loop.toml through the whole cycle, from the
    stored traces: SH above 1 K, Nc never above pulley x engine speed (the cycle's speed map
    evaluated here); on sc03-engine-bound the bound binds (the command asks for more)."""
    from acstudy_vcc.sc03 import CompressorSpeedParams, engine_speed, sc03_cycle
    p = CompressorSpeedParams()
    cycle_t, cycle_v = sc03_cycle()
    for scenario, binding in (("sc03", False), ("sc03-engine-bound", True)):
        trace = sc03_study.trace(f"{controller}--{scenario}--seed0")
        t = trace.index.to_numpy()
        belt = np.clip(p.pulley_ratio * engine_speed(np.interp(t, cycle_t, cycle_v), p),
                       800.0, 4000.0)
        np.testing.assert_allclose(trace["input_max/Nc"], belt, rtol=1e-12)
        nc, command = trace["input/Nc"].to_numpy(), trace["command/Nc"].to_numpy()
        assert np.all(nc <= belt * (1 + 1e-12))
        assert (command > belt).any() == binding
        assert trace["output/SH"].min() > 1.0
