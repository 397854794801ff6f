"""Closed-loop simulation of one run, against python-control's discrete-time closed loop."""

import copy
import gc
import time

import control
import numpy as np
import pytest
from acstudy_control.hold import Hold
from acstudy_control.pid import LoopParams, Pid, PidParams, channel_moments, simc_gains
from acstudy_lti.plant import LtiParams, LtiPlant
from conftest import FIRST_ORDER

from acstudy import ControllerContext
from acstudy.signals import ConstantParams, StepsParams, SignalContext, constant, steps
from acstudy.simulate import RunSetup, initial_point, simulate

CTX = SignalContext(None)
TS = 0.1


def plant():
    return LtiPlant(LtiParams(**copy.deepcopy(FIRST_ORDER["params"])))


def step_reference(at=1.0, value=1.0):
    return steps(StepsParams(initial=0.0, steps=[(at, value)]), CTX)


def context(p, tracked=("y",), point=None):
    return ControllerContext(plant=p, signals=p.signals, tracked=tracked, models={},
                             sample_time=TS, point=point)


def test_lti_trim_and_exact_zoh_against_python_control():
    p = plant()
    point = p.trim({"y": 1.5}, {"d": 0.2})
    # 0 = -0.5 x + 0.5 u + d, y = x
    assert point["x"] == pytest.approx(1.5) and point["u"] == pytest.approx(1.5 - 0.4)
    sim = p.simulator(TS)
    sim.reset(point)
    rng = np.random.default_rng(0)
    u = rng.uniform(-1, 1, 50)
    d = rng.uniform(-1, 1, 50)
    ys = []
    for k in range(50):
        sim.advance(np.array([u[k]]), np.array([d[k]]))
        ys.append(sim.state[0])
    discrete = control.c2d(control.ss(-0.5, [[0.5, 1.0]], 1.0, 0.0), TS, method="zoh")
    response = control.forced_response(discrete, T=np.arange(51) * TS, U=np.vstack([
        np.r_[u, 0.0], np.r_[d, 0.0]]), X0=point.state)
    assert np.allclose(ys, response.states[0, 1:], rtol=1e-12, atol=1e-12)


def test_pi_closed_loop_equals_python_control_feedback():
    p = plant()
    kc, ti = 1.2, 1.5
    controller = Pid(PidParams(loops=[LoopParams(output="y", input="u", kp=kc, ti=ti)]),
                     context(p))
    setup = RunSetup(duration=20.0, sample_time=TS, references={"y": step_reference(0.5, 0.8)})
    outcome = simulate(p, controller, setup, initial_point(p, setup))
    assert outcome.status == "ok"
    # reference: sampled plant in feedback with C(z) = kc + kc Ts / ti / (z - 1)
    plant_d = control.c2d(control.ss(-0.5, 0.5, 1.0, 0.0), TS, method="zoh")
    pi_d = control.tf([kc, kc * TS / ti - kc], [1, -1], TS)
    loop = control.feedback(pi_d * plant_d, 1)
    t = outcome.trace.time
    r = np.where(t >= 0.5, 0.8, 0.0)
    expected = control.forced_response(loop, T=t, U=r).outputs
    assert np.max(np.abs(outcome.trace.column("output", "y") - expected)) < 1e-9
    assert np.all(outcome.trace.column("input", "u") <= 2.0)


def test_saturation_and_back_calculation_fixed_point():
    # a reference the actuator cannot reach: u saturates at 2 -> y settles at 2
    p = plant()
    kc, ti, tt = 1.0, 2.0, 0.5
    controller = Pid(PidParams(loops=[LoopParams(output="y", input="u", kp=kc, ti=ti, tt=tt)]),
                     context(p))
    setup = RunSetup(duration=60.0, sample_time=TS, references={"y": step_reference(1.0, 5.0)})
    outcome = simulate(p, controller, setup, initial_point(p, setup))
    trace = outcome.trace
    assert trace.column("input", "u").max() == pytest.approx(2.0)
    assert trace.column("output", "y")[-1] == pytest.approx(2.0, abs=1e-6)
    # integrator at rest: kc/ti e + (u_sat - u_cmd)/tt = 0  ->  u_cmd - u_sat = tt kc e / ti
    e = 5.0 - 2.0
    assert trace.column("command", "u")[-1] - 2.0 == pytest.approx(tt * kc * e / ti, rel=1e-6)


def test_simc_gains_match_closed_form():
    # G(s) = 1 / (2 s + 1): G(0) = 1, dG/ds(0) = -2
    lin = plant().linearize(plant().trim({"y": 0.0}))
    g0, dg0 = channel_moments(lin.A, lin.B, lin.C, lin.D, 0, 0)
    sys = control.ss(lin.A, lin.B, lin.C, lin.D)
    h = 1e-6
    numeric = (control.evalfr(sys, h) - control.evalfr(sys, -h)).real / (2 * h)
    assert g0 == pytest.approx(control.dcgain(sys)) and dg0 == pytest.approx(numeric, rel=1e-6)
    kc, ti = simc_gains(g0, dg0, TS, tau_c=0.5)
    theta = TS / 2
    assert kc == pytest.approx((2 - theta) / (0.5 + theta)) and ti == pytest.approx(2 - theta)


def test_pid_is_bumpless_and_tunes_at_the_initial_point():
    p = plant()
    setup = RunSetup(duration=5.0, sample_time=TS,
                     references={"y": constant(ConstantParams(value=1.0), CTX)},
                     disturbances={"d": constant(ConstantParams(value=0.3), CTX)})
    point = initial_point(p, setup)
    with pytest.raises(ValueError, match="needs ControllerContext.point"):
        Pid(PidParams(loops=[LoopParams(output="y", input="u")]), context(p))
    calls = []

    def cache(build):
        calls.append(1)
        return build()
    ctx = ControllerContext(plant=p, signals=p.signals, tracked=("y",), models={},
                            sample_time=TS, point=point, design_cache=cache)
    controller = Pid(PidParams(loops=[LoopParams(output="y", input="u")]), ctx)
    assert calls == [1]  # designed through the cache, once
    outcome = simulate(p, controller, setup, point)
    u = outcome.trace.column("input", "u")
    assert np.allclose(u, u[0]) and u[0] == pytest.approx(1.0 - 2 * 0.3)


def test_forced_inputs_override_the_controller_and_noise_is_applied():
    p = plant()
    setup = RunSetup(duration=5.0, sample_time=TS, references={},
                     forced_inputs={"u": step_reference(2.0, 1.0)}, noise_std={"y": 0.1},
                     initial={"u": 0.0})
    outcome = simulate(p, Hold(None, context(p, ())), setup, initial_point(p, setup))
    trace = outcome.trace
    assert np.array_equal(trace.column("input", "u"), np.where(trace.time >= 2.0, 1.0, 0.0))
    noise = trace.column("measurement", "y") - trace.column("output", "y")
    assert 0.05 < noise.std() < 0.15


class Failing(Hold):
    def __init__(self, fail_at, kind):
        self.fail_at, self.kind = fail_at, kind
        self._u = np.zeros(1)

    def step(self, t, measurements, references):
        if t >= self.fail_at:
            if self.kind == "raise":
                raise ZeroDivisionError("gain scheduling table empty")
            if self.kind == "nan":
                return np.array([np.nan])
            time.sleep(0.2)
        return self._u.copy()


@pytest.mark.parametrize("kind, reason", [
    ("raise", "controller raised ZeroDivisionError: gain scheduling table empty"),
    ("nan", "non-finite controller command u at t = 1 s"),
    ("slow", "wall-time limit of 0.3 s exceeded")])
def test_failures_keep_the_trace_up_to_the_failure(kind, reason):
    p = plant()
    setup = RunSetup(duration=10.0, sample_time=TS, references={"y": step_reference()},
                     wall_time_limit=0.3)
    outcome = simulate(p, Failing(1.0, kind), setup, initial_point(p, setup))
    assert outcome.status == "failed"
    assert reason in outcome.reason
    assert outcome.failed_at >= 1.0 - 1e-9
    assert len(outcome.trace.time) >= 10 and outcome.trace.time[-1] < 10.0
    assert np.all(np.isfinite(outcome.trace.column("input", "u")))


def test_outputs_with_disturbance_feedthrough_match_the_disturbance_logged_beside_them():
    # y = x + 2 d: each logged output row must use the disturbance logged in the same row
    params = copy.deepcopy(FIRST_ORDER["params"])
    params["Dd"] = [[2.0]]
    p = LtiPlant(LtiParams(**params))
    setup = RunSetup(duration=10.0, sample_time=TS, references={},
                     forced_inputs={"u": step_reference(3.0, 1.0)}, initial={"u": 0.0},
                     disturbances={"d": step_reference(1.05, 0.5)})
    trace = simulate(p, Hold(None, context(p, ())), setup, initial_point(p, setup)).trace
    u, d = trace.column("input", "u"), trace.column("disturbance", "d")
    discrete = control.c2d(control.ss(-0.5, [[0.5, 1.0]], 1.0, [[0.0, 0.0]]), TS, method="zoh")
    x = control.forced_response(discrete, T=trace.time, U=np.vstack([u, d]), X0=0.0).outputs
    assert np.max(np.abs(trace.column("output", "y") - (x + 2.0 * d))) < 1e-12


class ShortCommand(Hold):
    def step(self, t, measurements, references):
        return np.zeros(1)


def test_a_command_of_the_wrong_length_fails_the_run_instead_of_broadcasting():
    params = copy.deepcopy(FIRST_ORDER["params"])
    params.update(B=[[0.5, 0.2]], D=[[0.0, 0.0]],
                  inputs=[{"name": "u"}, {"name": "v"}])
    p = LtiPlant(LtiParams(**params))
    setup = RunSetup(duration=1.0, sample_time=TS, references={}, initial={"u": 0.0, "v": 0.0})
    outcome = simulate(p, ShortCommand(None, context(p, ())), setup, initial_point(p, setup))
    assert outcome.status == "failed" and outcome.failed_at == 0.0
    assert "controller command has shape (1,), expected (2,)" in outcome.reason


class SlowSimulator:
    """The plant's simulator with ``delay`` s of sleep in each advance."""

    def __init__(self, simulator, delay):
        self.simulator, self.delay = simulator, delay

    def advance(self, inputs, disturbances):
        time.sleep(self.delay)
        self.simulator.advance(inputs, disturbances)

    def __getattr__(self, name):
        return getattr(self.simulator, name)


def test_the_run_times_the_plant_and_the_controller_apart():
    setup = RunSetup(duration=1.0, sample_time=TS, references={"y": step_reference(0.5)})
    p = plant()
    start = time.perf_counter()
    trace = simulate(p, Hold(None, context(p)), setup, initial_point(p, setup)).trace
    wall = time.perf_counter() - start
    assert 0.0 < trace.plant_seconds and 0.0 < trace.controller_seconds
    assert trace.plant_seconds + trace.controller_seconds < wall
    slow = plant()
    fast_simulator = slow.simulator
    slow.simulator = lambda sample_time: SlowSimulator(fast_simulator(sample_time), 0.02)
    start = time.perf_counter()
    trace = simulate(slow, Hold(None, context(slow)), setup, initial_point(slow, setup)).trace
    wall = time.perf_counter() - start
    assert len(trace.time) == 11  # 10 advances: at least 0.2 s in the plant
    assert 0.2 <= trace.plant_seconds < wall and trace.controller_seconds < 0.1 * 0.2


class FreezeProbe(Hold):
    """Hold, noting at each step whether an object made before the run is frozen."""

    def __init__(self, params, context, older):
        super().__init__(params, context)
        self.older, self.seen = older, []

    def step(self, t, measurements, references, **kwargs):
        self.seen.append(any(o is self.older for o in gc.get_objects()))
        return super().step(t, measurements, references, **kwargs)


def test_the_objects_alive_before_a_run_are_frozen_during_it_and_thawed_after():
    """Frozen: out of gc.get_objects() and of every collection (a full one over a study's
    process costs about 100 ms); the objects the run makes are still collected; a caller's own
    freeze is kept."""
    setup = RunSetup(duration=1.0, sample_time=TS, references={"y": step_reference(0.5)})
    p = plant()
    older = [object()]  # a tracked container made before the run
    probe = FreezeProbe(None, context(p), older)
    assert gc.get_freeze_count() == 0
    assert simulate(p, probe, setup, initial_point(p, setup)).status == "ok"
    assert probe.seen and not any(probe.seen)  # frozen throughout the run
    assert gc.get_freeze_count() == 0 and any(o is older for o in gc.get_objects())
    gc.freeze()  # the caller's own freeze
    try:
        assert simulate(p, probe, setup, initial_point(p, setup)).status == "ok"
        assert gc.get_freeze_count() > 0 and not any(o is older for o in gc.get_objects())
    finally:
        gc.unfreeze()
