"""Actuator slews and sensor lags declared by the plant and applied by the loop: closed forms on
LTI plants (a slewed step is a ramp of slew * Ts per sample; a lagged sensor reads
1 - exp(-t/T) after a step of the true output), the controller told the slewed input, and on
"vcc-mbm" every controller family of a short study within the declared slews (from the traces)."""

import copy
import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.signal
from acstudy_control.pid import LoopParams, Pid, PidParams
from acstudy_lti.plant import LtiParams, LtiPlant
from acstudy_vcc import VccParams, varying
from acstudy_vcc.plant import plant_signals
from acstudy_vcc.switched_parameters import SwitchedParams
from acstudy_vcc.switched_plant import switched_signals
from conftest import FIRST_ORDER

from acstudy import ControllerContext, Sensor, Signal
from acstudy.measurements import Measurements
from acstudy.signals import SignalContext, StepsParams, steps
from acstudy.simulate import RunSetup, initial_point, simulate
from acstudy.workspace import Workspace

TS = 0.1


class StepCommand:
    """Commands ``value`` from ``at`` s on (before: the operating point's inputs); records what
    ``applied`` was told."""

    internal_signals = ()

    def __init__(self, value: float, at: float = 0.0):
        self.value, self.at, self.told = value, at, []

    def reset(self, point):
        self.start = point.inputs.copy()

    def step(self, t, measurements, references):
        return np.array([self.value]) if t >= self.at - 1e-12 else self.start

    def applied(self, inputs):
        self.told.append(inputs.copy())

    def internals(self):
        return np.zeros(0)


def slewed_plant(slew: float) -> LtiPlant:
    """The first-order LTI plant (u limits -2..2) with a slew on u."""
    plant = LtiPlant(LtiParams(**copy.deepcopy(FIRST_ORDER["params"])))
    plant.signals = replace(plant.signals, inputs=(replace(plant.signals.inputs[0], slew=slew),))
    return plant


@pytest.mark.parametrize("target, reached", [(1.5, 1.5), (-1.2, -1.2), (5.0, 2.0)])
def test_step_command_is_a_ramp_of_slew_times_ts_per_sample(target, reached):
    slew = 0.5  # W/s: 0.05 W per sample
    plant = slewed_plant(slew)
    setup = RunSetup(duration=6.0, sample_time=TS, references={}, initial={"u": 0.0})
    controller = StepCommand(target)
    trace = simulate(plant, controller, setup, initial_point(plant, setup)).trace
    k = np.arange(len(trace.time))
    ramp = np.sign(reached) * np.minimum(abs(reached), (k + 1) * slew * TS)  # from u_-1 = 0
    u = trace.column("input", "u")
    assert np.allclose(u, ramp, rtol=0, atol=1e-12)
    assert u[-1] == pytest.approx(reached, abs=1e-12)  # reached within the run
    assert np.allclose(trace.column("command", "u"), target)
    # the controller's applied() got the slewed input, not its command nor the saturated one
    assert np.array_equal(np.concatenate(controller.told), u)


def test_slew_holds_for_forced_inputs_and_the_state_follows_the_ramp():
    slew = 0.4
    plant = slewed_plant(slew)
    forced = steps(StepsParams(initial=0.0, steps=[(1.0, 1.0)]), SignalContext(None))
    setup = RunSetup(duration=5.0, sample_time=TS, references={}, forced_inputs={"u": forced},
                     initial={"u": 0.0})
    trace = simulate(plant, StepCommand(0.0), setup, initial_point(plant, setup)).trace
    t, u = trace.time, trace.column("input", "u")
    ramp = np.clip((t - 1.0 + TS) * slew, 0.0, 1.0)  # the forced step at 1 s, ramped
    assert np.allclose(u, ramp, rtol=0, atol=1e-12)
    # dx/dt = -0.5 x + 0.5 u with u a ramp of slope 0.4 from t0 = 1 s (ZOH, piecewise constant)
    x = trace.column("output", "y")
    a = math.exp(-0.5 * TS)
    expected = [0.0]
    for value in u[:-1]:
        expected.append(a * expected[-1] + (1 - a) * value)
    assert np.allclose(x, expected, rtol=0, atol=1e-12)


def feedthrough_plant(time_constant: float) -> LtiPlant:
    """y = u (a static plant, the state unobserved), its sensor lagging by ``time_constant``."""
    plant = LtiPlant(LtiParams(
        A=[[-1.0]], B=[[0.0]], C=[[0.0]], D=[[1.0]],
        states=[{"name": "x"}], inputs=[{"name": "u", "unit": "K"}],
        outputs=[{"name": "y", "unit": "K"}]))
    plant.signals = replace(plant.signals, sensors=(Sensor("y", 0.0, time_constant),))
    return plant


@pytest.mark.parametrize("time_constant", [0.35, 2.0, 30.0])
def test_lagged_sensor_reads_one_minus_exp_after_a_step_of_the_true_output(time_constant):
    plant = feedthrough_plant(time_constant)
    at = 1.0  # the input steps at 1 s: y = u jumps there
    setup = RunSetup(duration=8.0, sample_time=TS, references={}, initial={"u": 0.0})
    trace = simulate(plant, StepCommand(1.0, at), setup, initial_point(plant, setup)).trace
    t = trace.time
    y, reading = trace.column("output", "y"), trace.column("measurement", "y")
    assert np.array_equal(y, (t > at + 1e-9).astype(float))  # the true output: a step at 1 s
    expected = np.where(t > at, 1 - np.exp(-(t - at) / time_constant), 0.0)
    assert np.allclose(reading, expected, rtol=0, atol=1e-12)


def test_no_lag_without_a_sample_time_or_a_time_constant_and_bias_after_the_lag():
    plant = feedthrough_plant(2.0)
    signals = plant.signals
    step = [[0.0], [1.0], [1.0]]
    lagged = Measurements(signals, bias={"y": 0.25}, sample_time=TS)
    readings = [lagged.values(y, [0.0])[0] for y in step]
    a = math.exp(-TS / 2.0)
    assert readings == pytest.approx([0.25, 1.25 - a, 1.25 - a * a], abs=1e-15)
    assert Measurements(signals).values([1.0], [0.0]) == [1.0]  # no sample time: no lag
    lagged.reset()  # the next reading starts in equilibrium again
    assert lagged.values([3.0], [0.0]) == [3.25]
    assert Measurements(signals, sample_time=TS).time_constants == (2.0,)


def test_declarations_are_checked_and_exposed():
    with pytest.raises(ValueError, match="signal Nc: slew must be positive"):
        Signal("Nc", "rpm", slew=0.0)
    with pytest.raises(ValueError, match="sensor T_eo: time_constant must be >= 0"):
        Sensor("T_eo", 0.05, -1.0)
    signals = replace(slewed_plant(0.5).signals, sensors=(Sensor("y", 0.0, 3.0),))
    assert signals.slew_limits() == {"u": 0.5}
    assert signals.sensor_time_constants() == {"y": 3.0}
    plain = LtiPlant(LtiParams(**copy.deepcopy(FIRST_ORDER["params"]))).signals
    assert plain.slew_limits() == {} and plain.sensor_time_constants() == {}


def test_declarations_that_never_bind_leave_a_noisy_pi_run_bit_for_bit():
    reference = steps(StepsParams(initial=0.0, steps=[(1.0, 1.0)]), SignalContext(None))
    traces = []
    for slew, time_constant in ((math.inf, 0.0), (1e12, 1e-300)):  # exp(-Ts/T) == 0.0
        plant = slewed_plant(slew)
        plant.signals = replace(plant.signals, sensors=(Sensor("y", 0.02, time_constant),))
        context = ControllerContext(plant=plant, signals=plant.signals, tracked=("y",),
                                    models={}, sample_time=TS, measured=("y",))
        pi = Pid(PidParams(loops=[LoopParams(output="y", input="u", kp=3.0, ti=1.0)]), context)
        setup = RunSetup(duration=10.0, sample_time=TS, references={"y": reference})
        traces.append(simulate(plant, pi, setup, initial_point(plant, setup)).trace)
    free, declared = traces
    assert np.max(free.column("input", "u")) == 2.0  # saturated: the limits act
    for key, values in free.columns.items():
        assert np.array_equal(values, declared.columns[key]), key


# -- vcc-mbm -----------------------------------------------------------------------------------

SLEWS = {"Nc": 150.0, "alpha": 0.5}  # rpm/s, %/s: below what the controllers ask here
T_EO_LAG = 4.0  # s


def vcc_study(actuators: bool = True) -> dict:
    """pe and SH steps in 60 s on vcc-mbm under pid and smc (smc on a 2 x 2 trim grid with its
    EKF; its own rate limits above the plant's slews), noise-free sensors."""
    params = {"system": "automotive-r134a"}
    if actuators:
        params |= {"actuators": {"compressor_slew": SLEWS["Nc"], "valve_slew": SLEWS["alpha"]},
                   "sensors": {"T_eo_time_constant": T_EO_LAG}}
    grid = {"scheduling": ["pe", "SH"], "trim": {"pe": [190e3, 215e3, 2], "SH": [5.0, 9.0, 2]},
            "dense": {"pe": 2, "SH": 2}}
    return {
        "schema": 2, "name": "actuators", "seed": 0,
        "plant": {"plugin": "vcc-mbm", "params": params},
        "models": {"grid": {"plugin": "jacobian-grid", "params": grid}},
        "estimators": {"ekf": {"plugin": "ekf", "params": {
            "model": "grid", "measurements": ["pe", "T_eo"], "outputs": ["pe", "SH"],
            "disturbance_model": "input", "state_noise_fraction": 3e-6,
            "measurement_noise": {"pe": 300.0, "T_eo": 0.05},
            "disturbance_noise": {"Nc": 1.0, "alpha": 0.01}}}},
        "controllers": {
            "pid": {"plugin": "pid", "baseline": True, "params": {"loops": [
                {"output": "pe", "input": "Nc", "tau_c": 5.0},
                {"output": "SH", "input": "alpha", "tau_c": 10.0}]}},
            "smc": {"plugin": "smc", "params": {
                "model": "grid", "estimator": "ekf", "rate_limits": {"Nc": 1000.0, "alpha": 20.0},
                "surfaces": {"pe": {"pole": 0.15, "layer_time": 1.5, "model_error": 500.0,
                                    "margin": 200.0},
                             "SH": {"pole": 0.1, "layer_time": 4.0, "model_error": 0.05,
                                    "margin": 0.05}}}}},
        "scenarios": {"steps": {
            "duration": 60.0, "sample_time": TS, "initial": {"pe": 200e3, "SH": 7.0},
            "references": {"pe": {"kind": "steps", "initial": 200e3, "steps": [[5.0, 210e3]]},
                           "SH": {"kind": "steps", "initial": 7.0, "steps": [[30.0, 8.0]]}},
            "noise": {"pe": {"std": 0.0}, "pc": {"std": 0.0}, "T_eo": {"std": 0.0}}}},
        "run": {"seeds": [0]},
    }


def test_vcc_declares_slews_and_lags_from_its_params_none_by_default():
    default = plant_signals(VccParams())
    assert default.slew_limits() == {} and default.sensor_time_constants() == {}
    params = VccParams(actuators={"compressor_slew": 300.0, "valve_slew": 5.0},
                       sensors={"T_eo_time_constant": 6.0})
    signals = plant_signals(params)
    assert signals.slew_limits() == {"Nc": 300.0, "alpha": 5.0}
    assert signals.sensor_time_constants() == {"T_eo": 6.0}
    assert [s.noise_std for s in signals.sensors] == [s.noise_std for s in default.sensors]
    assert varying.structure(params) == varying.structure(VccParams())  # one compiled model
    switched = switched_signals(SwitchedParams(actuators={"compressor_slew": 300.0}))
    assert switched.inputs[0].lower == 0.0 and switched.slew_limits() == {"Nc": 300.0}
    with pytest.raises(ValueError, match="compressor_slew"):
        VccParams(actuators={"compressor_slew": -1.0})


@pytest.fixture(scope="module")
def vcc_traces(tmp_path_factory):
    root = tmp_path_factory.mktemp("actuators")
    traces = {}
    for actuators in (True, False):
        study = vcc_study(actuators)
        ws = Workspace(study, root / "study.toml", root / ("slewed" if actuators else "free"))
        for spec in ws.study.runs:
            point = ws.initial_point(spec.scenario)
            estimators = ws.estimators(spec.controller, spec.scenario, point)
            controller = ws.controller(spec.controller, spec.scenario, point, estimators)
            outcome = simulate(ws.plant, controller, ws.setup(spec), point, estimators)
            assert outcome.status == "ok", outcome.reason
            traces[spec.controller, actuators] = (outcome.trace, point)
    return traces


@pytest.mark.parametrize("controller", ["pid", "smc"])
def test_every_controller_keeps_the_declared_slews_on_vcc(vcc_traces, controller):
    trace, point = vcc_traces[controller, True]
    for j, name in enumerate(trace.inputs):
        u = np.r_[point.inputs[j], trace.column("input", name)]
        assert np.max(np.abs(np.diff(u))) / TS <= SLEWS[name] + 1e-9, name
        # the limit was active: the commands (and the same run without slews) move faster
        command = np.r_[point.inputs[j], trace.column("command", name)]
        assert np.max(np.abs(np.diff(command))) / TS > 1.5 * SLEWS[name], name
        free, _ = vcc_traces[controller, False]
        assert np.max(np.abs(np.diff(free.column("input", name)))) / TS > 1.5 * SLEWS[name]


def test_vcc_T_eo_sensor_is_the_zoh_first_order_lag_of_the_true_T_eo(vcc_traces):
    trace, _ = vcc_traces["pid", True]
    true, reading = trace.column("output", "T_eo"), trace.column("measurement", "T_eo")
    # reference: scipy's ZOH discretization of 1 / (T s + 1), s_k = a s_(k-1) + b y_k with the
    # true output held over the interval ending at each sample, started in equilibrium
    num, den, _ = scipy.signal.cont2discrete(([1.0], [T_EO_LAG, 1.0]), TS, method="zoh")
    a, b = -den[1], num[0][1]
    expected = [true[0]]
    for y in true[1:]:
        expected.append(a * expected[-1] + b * y)
    assert np.allclose(reading, expected, rtol=0, atol=1e-9)
    assert np.max(np.abs(reading - true)) > 0.05  # the lag shows (K)
    assert np.array_equal(trace.column("measurement", "pe"), trace.column("output", "pe"))


def test_gym_episode_meets_the_same_actuators_and_sensors(tmp_path, vcc_traces):
    """A residual-policy episode with zero action is the study's pid run, slews and lag
    included; a bang-bang action is held to the slews as well."""
    import tomli_w
    from acstudy.gym import make
    study = vcc_study()
    study["controllers"] = {"pid": study["controllers"]["pid"]}
    del study["models"], study["estimators"]
    path = tmp_path / "actuators.toml"
    path.write_text(tomli_w.dumps(study))
    trace, _ = vcc_traces["pid", True]
    env = make(path, "steps", "pid", duration=20.0, out=tmp_path / "out")
    observation, info = env.reset(seed=0)
    names = env.observation_names
    readings, outputs = [observation], [info["outputs"]]
    for _ in range(200):
        observation, _, _, _, info = env.step(np.zeros(2))
        readings.append(observation)
        outputs.append(info["outputs"])
    n = len(outputs)
    for name in ("pe", "T_eo", "SH"):
        assert np.allclose([o[name] for o in outputs], trace.column("output", name)[:n],
                           rtol=1e-12, atol=0), name
        j = names.index(f"measurement/{name}")
        assert np.allclose(np.array(readings)[:, j], trace.column("measurement", name)[:n],
                           rtol=1e-12, atol=0), name
    env.reset(seed=0)
    previous = env.point.inputs.copy()
    for k in range(100):
        env.step(np.full(2, 1e6 if k % 20 < 10 else -1e6))  # clipped to +- half the range
        applied = env._u
        assert np.all(np.abs(applied - previous) <= np.array(list(SLEWS.values())) * TS + 1e-9)
        previous = applied.copy()
    env.close()
