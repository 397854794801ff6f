"""The pid options (measurement filter, setpoint weight, static decoupler, gain schedule) on LTI
plants, against closed forms and python-control."""

import copy
import math
import tomllib
from pathlib import Path

import control
import numpy as np
import pytest
from acstudy_control.pid import LoopParams, Pid, PidParams, make_pid
from acstudy_lpv.grid_model import JacobianGridModel
from acstudy_lpv.trim_record import TrimRecord
from acstudy_lti.plant import LtiParams, LtiPlant
from conftest import FIRST_ORDER
from pydantic import ValidationError

from acstudy import ControllerContext
from acstudy.lpv import GridLPV
from acstudy.signals import SignalContext, StepsParams, steps
from acstudy.simulate import RunSetup, initial_point, simulate
from acstudy.testing import check_controller

TS = 0.1
CTX = SignalContext(None)
TANK = tomllib.loads((Path(__file__).parents[1] / "studies" / "lti-demo.toml").read_text())


def first_order(**changes):
    """G(s) = 1 / (2 s + 1) from u to y (and z = y when ``scheduled``)."""
    params = copy.deepcopy(FIRST_ORDER["params"]) | changes
    return LtiPlant(LtiParams(**params))


def two_outputs():
    """The first-order plant with a second measured output z = x (a scheduling signal)."""
    return first_order(C=[[1.0], [1.0]], D=[[0.0], [0.0]], Dd=[[0.0], [0.0]],
                       outputs=[{"name": "y", "unit": "K"}, {"name": "z", "unit": "K"}])


def tank():
    return LtiPlant(LtiParams(**TANK["plant"]["params"]))


def context(plant, tracked=("y",), point=None, models=None, sample_time=TS):
    return ControllerContext(plant=plant, signals=plant.signals, tracked=tracked,
                             models=models or {}, sample_time=sample_time, point=point)


def step_run(plant, controller, references, duration=20.0, sample_time=TS):
    setup = RunSetup(duration=duration, sample_time=sample_time, references={
        name: steps(StepsParams(initial=0.0, steps=[(at, value)]), CTX)
        for name, (at, value) in references.items()})
    return simulate(plant, controller, setup, initial_point(plant, setup)).trace


# -- measurement filter ---------------------------------------------------------------------

def test_measurement_filter_pole_is_the_exact_discretization():
    tf = 0.7
    plant = first_order()
    controller = Pid(PidParams(loops=[LoopParams(output="y", input="u", kp=1.0, ti=1.0,
                                                 measurement_filter=tf)]), context(plant))
    controller.reset(plant.trim({"y": 0.0}))
    # the filter alone: a unit measurement step with the integral never updated (no applied)
    u = np.array([controller.step(k * TS, np.array([1.0]), np.array([0.0]))[0]
                  for k in range(30)])
    filtered = -u  # u = -kc y_f with kc = 1 and u0 = 0
    pole = math.exp(-TS / tf)
    assert np.allclose(filtered, 1.0 - pole ** np.arange(1, 31), rtol=0, atol=1e-14)
    assert (filtered[1:] - 1) / (filtered[:-1] - 1) == pytest.approx(np.full(29, pole))


def test_filtered_pi_loop_equals_python_control_feedback():
    kc, ti, tf = 1.2, 1.5, 0.4
    plant = first_order()
    controller = Pid(PidParams(loops=[LoopParams(output="y", input="u", kp=kc, ti=ti,
                                                 measurement_filter=tf)]), context(plant))
    trace = step_run(plant, controller, {"y": (0.5, 0.8)})
    a = math.exp(-TS / tf)
    plant_d = control.c2d(control.ss(-0.5, 0.5, 1.0, 0.0), TS, method="zoh")
    pi_d = control.tf([kc, kc * TS / ti - kc], [1, -1], TS)
    filter_d = control.tf([1 - a, 0], [1, -a], TS)  # y_f,k = a y_f,k-1 + (1 - a) y_k
    loop = control.feedback(pi_d * plant_d, filter_d)
    r = np.where(trace.time >= 0.5, 0.8, 0.0)
    expected = control.forced_response(loop, T=trace.time, U=r).outputs
    assert np.max(np.abs(trace.column("output", "y") - expected)) < 1e-9


def test_simc_counts_the_filter_lag_by_the_half_rule():
    # G = 1 / (2 s + 1): T = 2 s; a filter of 0.4 s adds 0.2 s to the delay and 0.2 s to tau
    plant, tf, tau_c = first_order(), 0.4, 1.0
    point = plant.trim({"y": 0.0})
    controller = Pid(PidParams(loops=[LoopParams(output="y", input="u", tau_c=tau_c,
                                                 measurement_filter=tf)]),
                     context(plant, point=point))
    theta, tau = TS / 2 + tf / 2, 2.0 + tf / 2 - TS / 2
    assert controller.kc[0] == pytest.approx(tau / (tau_c + theta))
    assert controller.ti[0] == pytest.approx(min(tau, 4 * (tau_c + theta)))


# -- setpoint weighting ---------------------------------------------------------------------

@pytest.mark.parametrize("b", [0.0, 0.4])
def test_setpoint_weight_moves_the_first_command_by_kc_b_minus_1_dr(b):
    kc, ti, dr, at = 1.2, 1.5, 0.8, 0.5
    plant = first_order()
    traces = [step_run(plant, Pid(PidParams(loops=[LoopParams(
        output="y", input="u", kp=kc, ti=ti, setpoint_weight=weight)]), context(plant)),
        {"y": (at, dr)}) for weight in (1.0, b)]
    k = int(np.argmax(traces[0].time >= at - 1e-9))
    u1, ub = (trace.column("command", "u") for trace in traces)
    assert np.array_equal(u1[:k], ub[:k])
    assert ub[k] - u1[k] == pytest.approx(kc * (b - 1) * dr, rel=1e-12)
    # two-degree-of-freedom PI: u = C_r r - C_y y, C_r = b kc + I(z), C_y = kc + I(z)
    plant_d = control.c2d(control.ss(-0.5, 0.5, 1.0, 0.0), TS, method="zoh")
    integral = control.tf([kc * TS / ti], [1, -1], TS)
    loop = control.feedback(plant_d, kc + integral) * (b * kc + integral)
    r = np.where(traces[1].time >= at, dr, 0.0)
    expected = control.forced_response(loop, T=traces[1].time, U=r).outputs
    assert np.max(np.abs(traces[1].column("output", "y") - expected)) < 1e-9


# -- static decoupler -----------------------------------------------------------------------

def tank_params(**options):
    return PidParams(loops=[LoopParams(output="y1", input="v1", tau_c=20.0),
                            LoopParams(output="y2", input="v2", tau_c=20.0)], **options)


def test_static_decoupler_diagonalizes_the_dc_gain_and_tunes_the_decoupled_channels():
    plant = tank()
    point = plant.trim({"y1": 0.0, "y2": 0.0})
    controller = Pid(tank_params(decoupler="static"),
                     context(plant, ("y1", "y2"), point, sample_time=0.5))
    G = plant.linearize(point).to_statespace()[["y1", "y2"], ["v1", "v2"]]
    G0 = control.dcgain(G)
    decoupled = G0 @ controller.decoupler
    assert np.allclose(decoupled, np.diag(np.diag(G0)), rtol=0, atol=1e-12 * np.abs(G0).max())
    # SIMC on the channels of G(s) D: the moments by python-control
    h, theta = 1e-6, 0.25
    for j in range(2):
        channel = (G * controller.decoupler)[j, j]
        g = control.dcgain(channel)
        slope = (control.evalfr(channel, h) - control.evalfr(channel, -h)).real / (2 * h)
        tau = -slope / g - theta
        assert controller.kc[j] == pytest.approx(tau / (g * (20.0 + theta)), rel=1e-6)
        assert controller.ti[j] == pytest.approx(min(tau, 4 * (20.0 + theta)), rel=1e-6)


def frozen_grid(axis, A, B, C, D, names):
    """A grid model with the given systems at the points of one axis (name, values)."""
    name, values = axis
    return GridLPV({name: values}, A, B, C, D, **names)


def test_static_decoupler_from_a_design_model_uses_its_dc_gain():
    plant = tank()
    point = plant.trim({"y1": 0.0, "y2": 0.0})
    G0 = np.array([[2.0, 0.5], [-0.4, 1.0]])   # y = G0 v at steady state for x' = -x + G0 v
    eye = np.eye(2)
    model = frozen_grid(("y1", [-1.0, 1.0]), [-eye] * 2, [G0] * 2, [eye] * 2,
                        [np.zeros((2, 2))] * 2,
                        {"input_names": ["v1", "v2"], "output_names": ["y1", "y2"]})
    controller = Pid(tank_params(decoupler="static", decoupler_model="m"),
                     context(plant, ("y1", "y2"), point, {"m": model}, 0.5))
    assert np.allclose(controller.decoupler, np.linalg.inv(G0) @ np.diag(np.diag(G0)))


def test_near_singular_dc_gain_is_refused_naming_the_key():
    params = copy.deepcopy(FIRST_ORDER["params"])
    params.update(A=[[-1.0, 0.0], [0.0, -1.0]], B=[[1.0, 1.0], [1.0, 1.0 + 1e-9]],
                  C=[[1.0, 0.0], [0.0, 1.0]], D=[[0.0, 0.0], [0.0, 0.0]],
                  Bd=[[0.0], [0.0]], Dd=[[0.0], [0.0]],
                  states=[{"name": "x1"}, {"name": "x2"}],
                  inputs=[{"name": "u1"}, {"name": "u2"}],
                  outputs=[{"name": "y1"}, {"name": "y2"}])
    plant = LtiPlant(LtiParams(**params))
    with pytest.raises(ValueError, match=r"params\.decoupler: .* near singular"):
        Pid(PidParams(loops=[LoopParams(output="y1", input="u1", kp=1.0, ti=1.0),
                             LoopParams(output="y2", input="u2", kp=1.0, ti=1.0)],
                      decoupler="static"),
            context(plant, ("y1", "y2"), plant.trim({"y1": 0.0, "y2": 0.0})))
    with pytest.raises(ValidationError, match="decoupler_model needs"):
        PidParams(loops=[LoopParams(output="y", input="u")], decoupler_model="m")


# -- gain schedule --------------------------------------------------------------------------

AXIS = [-1.0, 0.0, 1.0, 2.0]
GAINS = [0.5, 1.0, 2.0, 1.5]     # g_k of G_k(s) = g_k / (T_k s + 1)
LAGS = [4.0, 2.0, 1.0, 3.0]      # T_k, s


def schedule_model(signal="y"):
    """A jacobian-grid model with G_k(s) = g_k / (T_k s + 1) at the trim points of ``signal``."""
    A = [[[-1 / T]] for T in LAGS]
    B = [[[g / T]] for g, T in zip(GAINS, LAGS)]
    grid = GridLPV({signal: AXIS}, A, B, [[[1.0]]] * 4, [[[0.0]]] * 4, input_names=["u"],
                   output_names=["y"])
    values = {"states": np.zeros((4, 1)), "inputs": np.zeros((4, 1)),
              "outputs": np.array(AXIS)[:, None], "disturbances": np.zeros((4, 1))}
    names = {"states": ("x",), "inputs": ("u",), "outputs": (signal,), "disturbances": ("d",)}
    units = {kind: ("-",) for kind in names}
    return JacobianGridModel(grid, TrimRecord(grid, values, names, units))


def simc(g, T, tau_c):
    theta = TS / 2
    return (T - theta) / (g * (tau_c + theta)), min(T - theta, 4 * (tau_c + theta))


def scheduled(plant, signal="y", tau_c=1.0, **loop):
    params = PidParams(loops=[LoopParams(output="y", input="u", tau_c=tau_c, **loop)],
                       schedule={"model": "m", "signal": signal})
    return Pid(params, context(plant, point=plant.trim({"y": 0.0}),
                               models={"m": schedule_model(signal)}))


def test_scheduled_gains_are_simc_at_the_trim_points_and_linear_between():
    controller = scheduled(first_order())
    closed = np.array([simc(g, T, 1.0) for g, T in zip(GAINS, LAGS)])
    for value, (kc, ti) in zip(AXIS, closed):
        (k, ki, _), = controller.schedule.gains(value)
        assert k == pytest.approx(kc, rel=1e-12) and TS * k / ki == pytest.approx(ti, rel=1e-12)
    for value in (-3.0, -0.25, 0.5, 1.7, 5.0):   # between the points, and clamped beyond
        (k, ki, kt), = controller.schedule.gains(value)
        assert k == pytest.approx(np.interp(value, AXIS, closed[:, 0]), rel=1e-12)
        ti = np.interp(value, AXIS, closed[:, 1])
        assert TS * k / ki == pytest.approx(ti, rel=1e-12) and kt == pytest.approx(TS / ti)
    # in closed loop the logged gain follows the measured scheduling signal
    plant = first_order()
    trace = step_run(plant, scheduled(plant), {"y": (0.5, 1.5)})
    assert np.allclose(trace.column("internal", "kc_u"),
                       np.interp(trace.column("measurement", "y"), AXIS, closed[:, 0]),
                       rtol=1e-12)
    summary = scheduled(plant).design_summary()
    assert summary["y -> u: kc min [W/K]"] == pytest.approx(closed[:, 0].min())


def test_gain_changes_are_bumpless():
    # loop on y, gains scheduled on z: z jumps across the grid while the error is constant
    plant = two_outputs()
    controller = scheduled(plant, signal="z")
    controller.reset(plant.trim({"y": 0.0}))
    r, y = 1.0, 0.5
    commands, gains = [], []
    for k, z in enumerate([0.0, 0.0, 2.0, 2.0, -1.0, 0.7]):
        (gain,) = controller.schedule.gains(z)
        u = controller.step(k * TS, np.array([y, z]), np.array([r]))
        controller.applied(u)
        commands.append(u[0])
        gains.append(gain)
    e = r - y
    for k in range(1, len(commands)):
        # velocity form: no proportional kick from the gain change, only the integral's step
        kc_prev, ki_prev, _ = gains[k - 1]
        assert commands[k] - commands[k - 1] == pytest.approx(ki_prev * e, rel=1e-12)
    # the gain changes were large enough that a kick would show: (kc_new - kc_old) e
    kicks = [abs(gains[k][0] - gains[k - 1][0]) * e for k in range(1, len(gains))]
    assert max(kicks) > 10 * max(abs(np.diff(commands)))


def test_schedule_on_a_two_signal_grid_takes_the_other_signal_at_the_tuning_point():
    # trim grid over z (scheduling) x y; along y the lag doubles: at y the systems blend linearly
    plant = two_outputs()
    lags = np.array([LAGS, [2 * T for T in LAGS]]).T          # (z, y)
    A = (-1 / lags)[..., None, None]
    B = (np.array(GAINS)[:, None] / lags)[..., None, None]
    grid = GridLPV({"z": AXIS, "y": [0.0, 1.0]}, A, B, np.ones((4, 2, 1, 1)),
                   np.zeros((4, 2, 1, 1)), input_names=["u"], output_names=["y"])
    values = {"states": np.zeros((4, 2, 1)), "inputs": np.zeros((4, 2, 1)),
              "outputs": np.zeros((4, 2, 2)), "disturbances": np.zeros((4, 2, 1))}
    names = {"states": ("x",), "inputs": ("u",), "outputs": ("y", "z"), "disturbances": ("d",)}
    model = JacobianGridModel(grid, TrimRecord(grid, values, names,
                                               {kind: ("-",) * len(n) for kind, n in
                                                names.items()}))
    params = PidParams(loops=[LoopParams(output="y", input="u", tau_c=1.0)],
                       schedule={"model": "m", "signal": "z"})
    for y, w in ((0.25, 0.25), (3.0, 1.0)):        # inside the grid, and clipped to y = 1
        controller = Pid(params, context(plant, point=plant.trim({"y": y}), models={"m": model}))
        for value, g, (lo, hi) in zip(AXIS, GAINS, lags):
            a, b = -((1 - w) / lo + w / hi), g * ((1 - w) / lo + w / hi)
            (k, ki, _), = controller.schedule.gains(value)
            assert (k, TS * k / ki) == pytest.approx(simc(-b / a, -1 / a, 1.0), rel=1e-12)


def test_schedule_needs_a_trimmed_model_and_a_model_signal():
    plant = first_order()
    params = PidParams(loops=[LoopParams(output="y", input="u")],
                       schedule={"model": "m", "signal": "y"})
    grid = schedule_model().trim.model
    with pytest.raises(ValueError, match="carries no trim points"):
        Pid(params, context(plant, point=plant.trim({"y": 0.0}), models={"m": grid}))
    with pytest.raises(ValueError, match=r"params\.schedule\.signal: 'y' is not a scheduling"):
        Pid(params, context(plant, point=plant.trim({"y": 0.0}),
                            models={"m": schedule_model("w")}))


# -- the controller contract for each option ------------------------------------------------

@pytest.mark.parametrize("loop", [{"measurement_filter": 0.5}, {"setpoint_weight": 0.3},
                                  {"measurement_filter": 0.5, "setpoint_weight": 0.0,
                                   "td": 0.5}])
def test_contract_with_filter_and_setpoint_weight(loop):
    check_controller(make_pid, PidParams(loops=[LoopParams(output="y", input="u", tau_c=1.0,
                                                           **loop)]),
                     first_order(), {"y": 0.5})


@pytest.mark.parametrize("options", [{}, {"decoupler_model": "m"}])
def test_contract_with_the_decoupler(options):
    eye = np.eye(2)
    model = frozen_grid(("y1", [-1.0, 1.0]), [-eye] * 2, [[[0.1, 0.02], [0.03, 0.1]]] * 2,
                        [eye] * 2, [np.zeros((2, 2))] * 2,
                        {"input_names": ["v1", "v2"], "output_names": ["y1", "y2"]})
    check_controller(make_pid, tank_params(decoupler="static", **options), tank(),
                     {"y1": 0.2, "y2": -0.1}, models={"m": model}, sample_time=0.5)


def test_contract_with_the_schedule():
    params = PidParams(loops=[LoopParams(output="y", input="u", tau_c=1.0)],
                       schedule={"model": "m", "signal": "y"})
    check_controller(make_pid, params, first_order(), {"y": 0.5},
                     models={"m": schedule_model()})
