"""The conformance suite (acstudy.testing) on every registered component, the A/C plants
included, and on a switched two-mode test-fixture plant. Expensive checks are marked slow."""

import copy
import tomllib
from pathlib import Path

import numpy as np
import pytest
import switched_plant
from conftest import FIRST_ORDER

from acstudy import ControllerContext
from acstudy.plugins import default_registry
from acstudy.signals import SignalContext, StepsParams, steps
from acstudy.testing import (Check, closed_loop, controller_checks, estimator_checks,
                             metric_checks, model_builder_checks, plant_checks, signal_checks)

ROOT = Path(__file__).resolve().parents[1]
REGISTRY = default_registry()
TANK_STUDY = tomllib.loads((ROOT / "studies" / "lti-demo.toml").read_text())["plant"]
TANK_TARGETS = {"y1": 0.2, "y2": -0.1}
GRID = {"scheduling": ["y1", "y2"], "trim": {"y1": [-1.0, 1.0, 2], "y2": [-1.0, 1.0, 2]},
        "dense": {"y1": 3, "y2": 3}}
HINF = {"model": "grid", "synthesis": "grid", "design_points": {"y1": 2, "y2": 2},
        "disturbances": ["q1", "q2"], "error_gain": [1.0], "error_pole": [0.01],
        "control_weight": [0.5], "noise": [0.02], "pole_limit": 0.0,
        "scales": {"y1": 1.0, "y2": 1.0, "v1": 1.0, "v2": 1.0, "q1": 1.0, "q2": 1.0}}
SMC_SURFACES = {name: {"pole": 0.05, "model_error": 0.01, "margin": 0.01, "layer_time": 5.0,
                       "model_error_rate": 0.001} for name in ("y1", "y2")}
AC_TARGETS = {"pe": 2.0e5, "SH": 8.0}
AC_GRID = {"scheduling": ["pe", "SH"], "trim": {"pe": [180e3, 220e3, 2], "SH": [4.0, 12.0, 2]},
           "dense": {"pe": 2, "SH": 2}}


def component(kind, name):
    return REGISTRY.get(kind, name)


def params(kind, name, values=None, study_dir=None):
    c = component(kind, name)
    if c.params is None:
        return None
    return c.params.model_validate(values or {}, context={"study_dir": study_dir})


def plant(name, values=None):
    return component("plant", name).factory(params("plant", name, values))


def quadruple_tank():
    return plant("lti", copy.deepcopy(TANK_STUDY["params"]))


_MODELS = {}


def grid_model():
    if "grid" not in _MODELS:
        builder = component("model_builder", "jacobian-grid").factory(
            params("model_builder", "jacobian-grid", GRID))
        from acstudy import BuildContext
        _MODELS["grid"] = builder.build(BuildContext(quadruple_tank(), {}))
    return _MODELS["grid"]


def slow(checks):
    return [pytest.param(c, marks=pytest.mark.slow, id=c.name) for c in checks]


def fast(checks):
    return [pytest.param(c, marks=[pytest.mark.slow] if "slow" in c.tags else [], id=c.name)
            for c in checks]


# -- one case per registered component ------------------------------------------------------
AC_PLANTS = ("vcc-mbm", "vcc-descriptor", "vcc-switched")


def plant_cases():
    yield "lti", fast(plant_checks(plant("lti", copy.deepcopy(FIRST_ORDER["params"])),
                                   {"y": 1.0}))
    for name in AC_PLANTS:
        lazy = _Lazy(name)
        # by default every check on a short horizon but the one-sample finite difference of
        # vcc-descriptor and vcc-switched (about a minute each; vcc-mbm's takes 5 s): about
        # 20 s in all, most of it building the plants. Everything at full length under -m slow
        quick = [pytest.param(c, id=f"{name} fast: {c.name}")
                 for c in plant_checks(lazy, AC_TARGETS, steps=5)
                 if name == "vcc-mbm" or not {"linearize", "simulator"} <= c.tags]
        full = [pytest.param(c, marks=pytest.mark.slow, id=f"{name}: {c.name}")
                for c in plant_checks(lazy, AC_TARGETS, slow=True)]
        yield name, quick + full


class _Lazy:
    """A registered plant built on first use and shared by every case (keeps collection fast;
    an A/C plant takes up to 10 s to build)."""

    def __init__(self, name):
        self._name = name

    def __getattr__(self, attribute):
        if self._name not in _BUILT:
            _BUILT[self._name] = plant(self._name)
        return getattr(_BUILT[self._name], attribute)


_BUILT = {}


def model_builder_cases():
    def equal(a, b):
        return np.array_equal(a.system_tensor, b.system_tensor)
    builders = {
        "jacobian-grid": (GRID, {}),
        "tp-polytope": ({"source": "grid", "ranks": [1, 1], "hull": "snnn"}, "grid"),
        "reduced-grid": ({"source": "grid"}, "grid"),
    }
    for name, (values, source) in builders.items():
        def run(name=name, values=values, source=source):
            models = {"grid": grid_model()} if source else {}
            builder = component("model_builder", name).factory(
                params("model_builder", name, values))
            for check in model_builder_checks(builder, quadruple_tank(), models,
                                              equal if name == "jacobian-grid" else None):
                check()
        yield name, [pytest.param(Check(f"model builder {name}", run), id=name)]

    def descriptor():  # builds vcc-mbm and vcc-descriptor: about a minute
        builder = component("model_builder", "descriptor-grid").factory(
            params("model_builder", "descriptor-grid", {**AC_GRID, "plant": "vcc-descriptor"}))
        for check in model_builder_checks(builder, _Lazy("vcc-mbm"), {}):
            check()
    yield "descriptor-grid", [pytest.param(Check("model builder descriptor-grid", descriptor),
                                           marks=pytest.mark.slow, id="descriptor-grid")]


def controller_cases():
    tank = quadruple_tank()
    yield "pid", fast(controller_checks(
        component("controller", "pid").factory, params("controller", "pid", {"loops": [
            {"output": "y1", "input": "v1"}, {"output": "y2", "input": "v2"}]}), tank,
        TANK_TARGETS, sample_time=0.5))
    yield "hold", fast(controller_checks(component("controller", "hold").factory, None, tank,
                                         TANK_TARGETS, tracked=(), sample_time=0.5))

    def hinf(steps):
        def run():
            for check in controller_checks(component("controller", "hinf-lpv").factory,
                                           params("controller", "hinf-lpv", HINF), tank,
                                           TANK_TARGETS, models={"grid": grid_model()},
                                           sample_time=0.5, steps=steps):
                check()
        return run
    # by default on a short horizon (the design is most of its 3 s); 50 samples under -m slow
    yield "hinf-lpv", [pytest.param(Check("controller hinf-lpv (10 samples)", hinf(10)),
                                    id="hinf-lpv-fast"),
                       pytest.param(Check("controller hinf-lpv", hinf(50)),
                                    marks=pytest.mark.slow, id="hinf-lpv")]

    def switched(lyapunov, steps):
        values = {**HINF, "design_points": {"y1": 2, "y2": 2}, "rate_bounds": {"y1": 0.1,
                                                                             "y2": 0.1},
                  "subsets": [{"y1": [-1.0, 0.2]}, {"y1": [-0.2, 1.0]}], "lyapunov": lyapunov}
        for name in ("synthesis", "pole_limit"):  # hinf-lpv's own params
            values.pop(name)

        def run():
            for check in controller_checks(component("controller", "switched-lpv").factory,
                                           params("controller", "switched-lpv", values), tank,
                                           TANK_TARGETS, models={"grid": grid_model()},
                                           sample_time=0.5, steps=steps):
                check()
        return run
    # by default with one constant Lyapunov matrix per subset (a 9 s synthesis, against 19 s
    # for the affine one) on a short horizon; the affine design over 50 samples under -m slow
    yield "switched-lpv", [
        pytest.param(Check("controller switched-lpv (constant X, 10 samples)",
                           switched("constant", 10)), id="switched-lpv-fast"),
        pytest.param(Check("controller switched-lpv", switched("affine", 50)),
                     marks=pytest.mark.slow, id="switched-lpv")]

    # on 3 x 3 points: on 2 x 2 the blended controller at the cell centre (200 kPa, 8 K) does
    # not stabilize the sampled-data model; minutes
    def descriptor():
        from acstudy import BuildContext
        grid = {"scheduling": ["pe", "SH"], "trim": {"pe": [180e3, 220e3, 3],
                                                     "SH": [4.0, 12.0, 3]},
                "dense": {"pe": 3, "SH": 3}, "plant": "vcc-descriptor"}
        builder = component("model_builder", "descriptor-grid").factory(
            params("model_builder", "descriptor-grid", grid))
        ac = _Lazy("vcc-mbm")
        model = builder.build(BuildContext(ac, {}))
        values = {"model": "desc", "control_weight": [10.0], "noise": [5000.0, 0.5],
                  "design_points": {"pe": 3, "SH": 3}}
        for check in controller_checks(component("controller", "hinf-descriptor").factory,
                                       params("controller", "hinf-descriptor", values), ac,
                                       AC_TARGETS, models={"desc": model}, steps=10):
            check()
    yield "hinf-descriptor", [pytest.param(
        Check("controller hinf-descriptor", descriptor), id="hinf-descriptor",
        marks=pytest.mark.slow)]

    def smc(switching, estimator):
        def run():
            kalman = component("estimator", "kalman")
            built = {"kf": lambda context: kalman.factory(params("estimator", "kalman", {
                "disturbance_model": "input",
                "measurement_noise": {"y1": 0.01, "y2": 0.01}}), context)} \
                if estimator else None
            for check in controller_checks(
                    component("controller", "smc").factory, params("controller", "smc", {
                        "model": "grid", "surfaces": SMC_SURFACES, "switching": switching,
                        "disturbance_range": {"q1": 0.1}, "rate_limits": {"v1": 1.0},
                        **({"estimator": "kf"} if estimator else {})}),
                    tank, TANK_TARGETS, models={"grid": grid_model()}, estimators=built,
                    sample_time=0.5):
                check()
        return Check(f"controller smc ({switching}{', kalman' if estimator else ''})", run)
    yield "smc", [pytest.param(smc("boundary-layer", False), id="smc-boundary-layer"),
                  pytest.param(smc("super-twisting", True), id="smc-super-twisting-kalman")]

    def nmpc():  # the model library's first build takes minutes; RTI on a 10 s horizon
        for check in controller_checks(component("controller", "nmpc").factory,
                                       params("controller", "nmpc", {"horizon": 10.0}),
                                       _Lazy("vcc-mbm"), AC_TARGETS, steps=20):
            check()
    yield "nmpc", [pytest.param(Check("controller nmpc", nmpc), id="nmpc",
                                marks=pytest.mark.slow)]


def estimator_cases():
    tank = quadruple_tank()
    for name, values, needs_grid in (("kalman", {}, False), ("ukf", {"model": "grid"}, True),
                                     ("ekf", {"model": "grid"}, True)):
        def run(name=name, values=values, needs_grid=needs_grid):
            models = {"grid": grid_model()} if needs_grid else {}
            for check in estimator_checks(component("estimator", name).factory,
                                          params("estimator", name, values), tank,
                                          TANK_TARGETS, models=models, sample_time=0.5,
                                          noise_std={"y1": 0.01, "y2": 0.01}):
                check()
        yield name, [pytest.param(Check(f"estimator {name}", run), id=name)]


def signal_cases(tmp_dir=Path(__file__).parent):
    values = {
        "constant": {"value": 2.5},
        "steps": {"initial": 0.0, "steps": [[10.0, 1.0], [50.0, -1.0]]},
        "ramps": {"points": [[0.0, 0.0], [30.0, 1.0], [60.0, 1.0]]},
        "pulse": {"base": 0.12, "amplitude": 0.03, "period": 20.0, "width": 5.0},
        "sine": {"offset": 1.0, "amplitude": 0.5, "period": 30.0},
        "sc03-compressor-speed": {},
        "sc03-condenser-air": {},
    }
    for name, v in values.items():
        yield name, fast(signal_checks(component("signal", name).factory,
                                       params("signal", name, v)))


def test_table_signal(tmp_path):
    (tmp_path / "t.csv").write_text("time_s,v\n0,1\n10,3\n20,2\n")
    for check in signal_checks(component("signal", "table").factory,
                               params("signal", "table", {"file": "t.csv", "value_column": "v"},
                                      tmp_path), study_dir=tmp_path, duration=30.0):
        check()


_TRACE = {}


def trace():
    """A closed-loop PID run on the quadruple tank with a reference step."""
    if "trace" not in _TRACE:
        tank = quadruple_tank()
        point = tank.trim(dict(TANK_TARGETS))
        pid = component("controller", "pid").factory(
            params("controller", "pid", {"loops": [{"output": "y1", "input": "v1"},
                                                   {"output": "y2", "input": "v2"}]}),
            ControllerContext(plant=tank, signals=tank.signals, tracked=("y1", "y2"), models={},
                              sample_time=0.5, point=point))
        ref = steps(StepsParams(initial=0.2, steps=[(20.0, 0.5)]), SignalContext(None))
        outcome = closed_loop(tank, pid, duration=60.0, sample_time=0.5,
                              references={"y1": ref, "y2": -0.1}, point=point,
                              noise_std={"y1": 0.01})
        assert outcome.status == "ok", outcome.reason
        _TRACE["trace"] = outcome.trace
    return _TRACE["trace"]


def metric_cases():
    for name in REGISTRY.components["metric"]:
        def run(name=name):
            for check in metric_checks(component("metric", name).factory,
                                       params("metric", name), trace()):
                check()
        yield name, [pytest.param(Check(f"metric {name}", run), id=name)]


CASES = {"plant": dict(plant_cases()), "model_builder": dict(model_builder_cases()),
         "controller": dict(controller_cases()), "estimator": dict(estimator_cases()),
         "signal": {**dict(signal_cases()), "table": []}, "metric": dict(metric_cases())}


def _all(kind):
    return [check for checks in CASES[kind].values() for check in checks]


def test_every_registered_component_has_a_case():
    for kind, components in REGISTRY.components.items():
        missing = sorted(name for name, c in components.items()
                         if c.distribution == "acstudy" and name not in CASES.get(kind, {}))
        assert not missing, f"{kind} components without a conformance case: {missing}"


@pytest.mark.parametrize("check", _all("plant"))
def test_plants(check):
    check()


@pytest.mark.parametrize("check", _all("model_builder"))
def test_model_builders(check):
    check()


@pytest.mark.parametrize("check", _all("controller"))
def test_controllers(check):
    check()


@pytest.mark.parametrize("check", _all("estimator"))
def test_estimators(check):
    check()


@pytest.mark.parametrize("check", _all("signal"))
def test_signals(check):
    check()


@pytest.mark.parametrize("check", _all("metric"))
def test_metrics(check):
    check()


# -- the switched two-mode fixture plant ------------------------------------------------------
TANK = switched_plant.SwitchedTank()


@pytest.mark.parametrize("check", [pytest.param(c, id=f"{c.name} at {x}")
                                   for x in (0.5, 1.0, 1.5)
                                   for c in plant_checks(TANK, {"x": x})])
def test_switched_plant_conforms(check):
    check()


def test_switched_plant_modes_and_hysteresis():
    assert TANK.trim({"x": 1.0}).mode == "low"  # inside the band: the low mode holds it
    assert TANK.trim({"x": 1.0}, mode="high").mode == "high"
    with pytest.raises(Exception, match="no equilibrium with x = 1.5 in mode low"):
        TANK.trim({"x": 1.5}, mode="low")
    lows, highs = TANK.linearize(TANK.trim({"x": 0.5})), TANK.linearize(TANK.trim({"x": 1.5}))
    assert lows.mode == "low" and highs.mode == "high" and lows.A[0, 0] != highs.A[0, 0]


def test_switched_plant_switches_exactly_inside_a_sample():
    """Against scipy's event-located integration of the same hybrid system."""
    from scipy.integrate import solve_ivp
    h = 0.5
    sim = TANK.simulator(h)
    start = TANK.trim({"x": 0.5})
    sim.reset(start)
    u = np.r_[np.full(20, 1.6), np.full(20, 0.3)]  # up through 1.2, then down through 0.8
    levels, modes, switches = [], [], []
    for uk in u:
        sim.advance(np.array([uk]), np.zeros(1))
        levels.append(sim.state[0])
        modes.append(sim.internals()[0])
        switches.append(sim.internals()[1])
    assert modes[0] == 0 and 1 in modes and modes[-1] == 0 and sum(switches) == 2

    x, mode, reference = 0.5, "low", []
    for uk in u:
        t0, t1 = 0.0, h
        while True:
            a, b = switched_plant.RATES[mode]
            threshold = switched_plant.UP if mode == "low" else switched_plant.DOWN

            def event(t, y, th=threshold):
                return y[0] - th
            event.terminal = True
            solution = solve_ivp(lambda t, y: [-a * y[0] + b * uk], (t0, t1), [x],
                                 events=event, rtol=1e-11, atol=1e-12)
            x = solution.y[0, -1]
            if solution.status == 1 and solution.t_events[0][0] > t0 + 1e-12:
                t0, mode = solution.t_events[0][0], "high" if mode == "low" else "low"
                continue
            break
        reference.append(x)
    assert np.allclose(levels, reference, atol=1e-8)


def test_switched_plant_runs_in_a_study(tmp_path, monkeypatch):
    import tomli_w

    from acstudy import runner
    from acstudy.plugins import load_registry
    registry = load_registry(extra=(("switched-tank", switched_plant),))
    monkeypatch.setattr(runner, "default_registry", lambda: registry)
    study = {
        "schema": 2, "name": "switched", "plant": {"plugin": "switched-tank"},
        "controllers": {"pi": {"plugin": "pid", "baseline": True, "params": {"loops": [
            {"output": "x", "input": "u", "kp": 2.0, "ti": 1.0}]}}},
        "scenarios": {"up-down": {"duration": 40.0, "sample_time": 0.1, "references": {
            "x": {"kind": "steps", "initial": 0.5, "steps": [[5.0, 1.5], [20.0, 0.6]]}}}},
    }
    path = tmp_path / "switched.toml"
    path.write_text(tomli_w.dumps(study))
    assert runner.run_study(path, tmp_path / "out") == 0
    out = tmp_path / "out" / "switched"
    import pandas as pd
    trace = pd.read_parquet(next((out / "traces").glob("*.parquet")))
    mode = trace["internal/plant.mode"].to_numpy()
    assert mode[0] == 0 and mode.max() == 1 and mode[-1] == 0
    assert trace["internal/plant.switches"].sum() == 2
    assert "measurement/x" in trace.columns and "measurement/q" not in trace.columns
    assert "output/q" in trace.columns  # metrics and traces see every output
    level = trace["output/x"].to_numpy()
    first_high = int(np.argmax(mode == 1))
    assert level[first_high - 1] <= switched_plant.UP < level[first_high]
    first_low = first_high + int(np.argmax(mode[first_high:] == 0))
    assert level[first_low - 1] >= switched_plant.DOWN > level[first_low]  # hysteresis
    assert (out / "recording.rrd").is_file()
