"""Metrics against closed forms on synthetic traces."""

import numpy as np
import pandas as pd
import pytest

from acstudy import SafetyBound, SignalRoles
from acstudy import metrics as m
from acstudy.simulate import RunTrace


def trace_of(time, output, reference, inputs=None, extra=None):
    columns = {"output/y": output, "reference/y": reference}
    columns.update({f"input/{k}": v for k, v in (inputs or {}).items()})
    columns.update(extra or {})
    outputs = ("y",) + tuple(k.split("/")[1] for k in (extra or {}) if k.startswith("output/"))
    return RunTrace(time, columns, {"output/y": "K"}, ("y",), tuple(inputs or {}), outputs,
                    float(time[1] - time[0]), controller_seconds=0.5, controller_steps=len(time))


TAU = 2.0
T = np.linspace(0.0, 40.0, 40001)
FIRST_ORDER = 1.0 - np.exp(-T / TAU)  # unit step response; error e = exp(-t/tau)


def values(metric, trace):
    return {(v.metric, v.signal): v.value for v in metric(trace)}


def test_iae_and_itae_of_first_order_step():
    # reference 1 from t = 0 (one plateau): IAE = tau, ITAE = tau^2
    trace = trace_of(T, FIRST_ORDER, np.ones_like(T))
    assert values(m.iae(m.NoParams()), trace)[("IAE", "y")] == pytest.approx(TAU, rel=1e-4)
    assert values(m.itae(m.NoParams()), trace)[("ITAE", "y")] == pytest.approx(TAU ** 2,
                                                                              rel=1e-4)


def test_excursion_is_the_longest_stretch_outside_the_band():
    # error e = exp(-t/tau) exceeds b for t < tau ln(1/b): one stretch from t = 0
    trace = trace_of(T, FIRST_ORDER, np.ones_like(T))
    band = 0.05
    got = values(m.excursion(m.ExcursionParams(band={"y": band})), trace)[("excursion", "y")]
    assert got == pytest.approx(TAU * np.log(1 / band), abs=2 * (T[1] - T[0]))
    # |A sin| above b for a fraction 1 - 2 asin(b/A)/pi of each half period
    t = np.arange(0.0, 100.0, 0.001)
    sine = trace_of(t, np.zeros_like(t), 2.0 * np.sin(2 * np.pi * t / 10.0))
    got = values(m.excursion(m.ExcursionParams(band={"y": 1.0})), sine)[("excursion", "y")]
    assert got == pytest.approx(10.0 / 2 * (1 - 2 * np.arcsin(0.5) / np.pi), abs=0.003)
    assert values(m.excursion(m.ExcursionParams()), trace) == {}
    within = m.excursion(m.ExcursionParams(band={"y": 2.0}))
    assert values(within, trace)[("excursion", "y")] == 0.0


def test_itae_restarts_on_each_plateau():
    # a step at t0 = 10: response delayed; ITAE counts time from the plateau start
    t0 = 10.0
    y = np.where(T < t0, 0.0, 1.0 - np.exp(-(T - t0) / TAU))
    r = np.where(T < t0, 0.0, 1.0)
    itae = values(m.itae(m.NoParams()), trace_of(T, y, r))[("ITAE", "y")]
    assert itae == pytest.approx(TAU ** 2, rel=1e-3)


def test_settling_time_of_first_order():
    t0 = 10.0
    y = np.where(T < t0, 0.0, 2.0 * (1.0 - np.exp(-(T - t0) / TAU)))
    r = np.where(T < t0, 0.0, 2.0)
    settle = values(m.settling_time(m.SettlingParams()), trace_of(T, y, r))
    assert settle[("settling_time", "y")] == pytest.approx(TAU * np.log(1 / 0.02), abs=2e-3)
    absolute = m.settling_time(m.SettlingParams(band={"y": 0.2}))
    assert values(absolute, trace_of(T, y, r))[("settling_time", "y")] == pytest.approx(
        TAU * np.log(2.0 / 0.2), abs=2e-3)


def test_settling_time_never_settled_is_inf_and_no_reference_change_is_nan():
    t0 = 10.0
    r = np.where(T < t0, 0.0, 2.0)
    # tau 20 s: at the end of the 30 s plateau the error is 2 exp(-1.5) = 0.45 > band 0.04
    slow = np.where(T < t0, 0.0, 2.0 * (1.0 - np.exp(-(T - t0) / 20.0)))
    settle = values(m.settling_time(m.SettlingParams()), trace_of(T, slow, r))
    assert settle[("settling_time", "y")] == np.inf
    # the worst over two changes is the unsettled one
    r2 = np.where(T < 5.0, 0.0, np.where(T < 20.0, 1.0, 3.0))
    y2 = np.where(T < 20.0, r2, 1.0)
    worst = values(m.settling_time(m.SettlingParams()), trace_of(T, y2, r2))
    assert worst[("settling_time", "y")] == np.inf
    flat = values(m.settling_time(m.SettlingParams()), trace_of(T, FIRST_ORDER, np.ones_like(T)))
    assert np.isnan(flat[("settling_time", "y")])
    exact = values(m.settling_time(m.SettlingParams()), trace_of(T, r, r))
    assert exact[("settling_time", "y")] == 0.0


def test_max_abs_error_iavu_time_ratio():
    t = np.arange(0.0, 10.0, 1.0)
    u = np.array([0, 1, 3, 2, 2, 2, 5, 5, 5, 4], dtype=float)
    trace = trace_of(t, np.zeros(10), np.r_[np.zeros(5), -3.0 * np.ones(5)], inputs={"u": u})
    assert values(m.max_abs_error(m.NoParams()), trace)[("max_abs_error", "y")] == 3.0
    assert values(m.iavu(m.NoParams()), trace)[("IAVU", "u")] == 1 + 2 + 1 + 3 + 1
    assert values(m.time_ratio(m.NoParams()), trace)[("time_ratio", "")] == \
        pytest.approx(0.5 / 10 / 1.0)


def test_safety_and_energy():
    t = np.arange(0.0, 100.0, 0.5)
    sh = np.where((t >= 20) & (t < 30), 0.5, 5.0)
    work = np.full_like(t, 1000.0)
    cooling = np.full_like(t, 2500.0)
    trace = trace_of(t, np.zeros_like(t), np.zeros_like(t),
                     extra={"output/SH": sh, "output/W_c": work, "output/Q_e": cooling})
    trace.roles = SignalRoles(useful_heat="Q_e", input_power="W_c",
                              safety=(SafetyBound("SH", "above", 3.0),))
    safety = values(m.safety(m.SafetyParams(threshold=1.0)), trace)
    assert safety[("time_SH_below", "SH")] == pytest.approx(10.0)
    assert safety[("min_SH", "SH")] == 0.5
    energy = values(m.energy(m.NoParams()), trace)
    assert energy[("compressor_work", "W_c")] == pytest.approx(1000.0 * t[-1])
    assert energy[("mean_COP", "")] == pytest.approx(2.5)


def test_plateaus():
    r = np.array([0, 0, 0, 1, 2, 2, 2, 2, 3], dtype=float)
    assert m.plateaus(r) == [(0, 3), (4, 8)]


def test_relative_indices_and_overall_index():
    rows = []
    for controller, scale in (("pid", 1.0), ("hinf", 0.5)):
        for metric, signal, value in (("IAE", "pe", 10.0), ("IAE", "SH", 4.0),
                                      ("ITAE", "pe", 100.0), ("IAVU", "Nc", 8.0)):
            factor = scale if metric != "IAVU" else 2.0 * scale * 2  # hinf moves more
            if controller == "pid":
                factor = 1.0
            rows.append({"run_id": f"{controller}-r", "controller": controller,
                         "scenario": "s", "seed": 0, "metric": metric, "signal": signal,
                         "unit": "", "value": value * factor})
    table = m.relative_table(pd.DataFrame(rows), "pid", {"IAE": 1.0, "ITAE": 1.0, "IAVU": 2.0})
    hinf = table[table.controller == "hinf"].set_index(["metric", "signal"])["relative"]
    assert hinf[("IAE", "pe")] == pytest.approx(0.5)
    assert hinf[("IAVU", "Nc")] == pytest.approx(2.0)
    assert hinf[("J", "")] == pytest.approx((0.5 + 0.5 + 2 * 2.0) / 4)
    pid = table[table.controller == "pid"].set_index(["metric", "signal"])["relative"]
    assert pid[("J", "")] == pytest.approx(1.0)
    assert list(table.columns) == list(m.COLUMNS)


def test_relative_index_of_an_unbounded_value_is_undefined():
    rows = [{"run_id": f"{c}-r", "controller": c, "scenario": "s", "seed": 0,
             "metric": "settling_time", "signal": "pe", "unit": "s", "value": v}
            for c, v in (("pid", np.inf), ("hinf", 5.0), ("slow", np.inf))]
    table = m.relative_table(pd.DataFrame(rows), "pid", {})
    assert table["relative"].isna().all()


def test_public_exports_are_the_modules_objects():
    import acstudy
    from acstudy.signals import SignalContext, SignalSource
    from acstudy.simulate import RunTrace
    assert (acstudy.MetricValue, acstudy.Metric, acstudy.plateaus) == (
        m.MetricValue, m.Metric, m.plateaus)
    assert (acstudy.RunTrace, acstudy.SignalContext, acstudy.SignalSource) == (
        RunTrace, SignalContext, SignalSource)
    assert set(acstudy.__all__) <= set(dir(acstudy))
    for name in acstudy.__all__:
        getattr(acstudy, name)
