"""Chattering/wear indices against closed forms on synthetic inputs, energy in J, and the
report's energy table."""

import numpy as np
import pandas as pd
import pytest
import scipy.stats
from conftest import small_study
from test_metrics import trace_of, values
from test_traces import BASELINE, CONTROLLERS, SCENARIOS, make_result_dir, metric_value

from acstudy import SignalRoles
from acstudy import metrics as m
from acstudy import metrics_wear as w
from acstudy.plugins import default_registry
from acstudy.report import build_report
from acstudy.study import StudyError, validate_study

A, F = 3.0, 0.5  # sine amplitude (input unit) and frequency (Hz)
PERIODS = 50
TS = 1e-3
T = np.arange(0.0, PERIODS / F + TS / 2, TS)
SINE = A * np.sin(2 * np.pi * F * T)


def wear(trace, corner=0.2, dead_band=None):
    return {**values(w.input_tv_hf(w.HighFrequencyParams(corner_frequency=corner)), trace),
            **values(w.rate_reversals(w.ReversalParams(dead_band=dead_band or {})), trace)}


def input_trace(u, time=T):
    trace = trace_of(time, np.zeros_like(time), np.zeros_like(time), inputs={"u": u})
    trace.units["input/u"] = "rpm"
    return trace


def tustin_gain(f, corner, ts=TS):
    """|H| at f of s / (s + 2 pi corner) discretized by Tustin prewarped at the corner."""
    return np.tan(np.pi * f * ts) / np.hypot(np.tan(np.pi * corner * ts), np.tan(np.pi * f * ts))


def test_sine_total_variation_above_a_low_corner_is_4_a_f():
    # a sine's total variation is 4 A per period: 4 A f per second
    got = wear(input_trace(SINE), corner=F / 100)[("input_tv_hf", "u")]
    assert got == pytest.approx(4 * A * F, rel=1e-3)
    assert got == pytest.approx(4 * A * F * tustin_gain(F, F / 100), rel=1e-5)


def test_sine_total_variation_below_a_high_corner_is_the_filter_gain():
    # steady state: a sine of amplitude A |H(f)|; the transient from rest is monotone (filter
    # pole (1 - a) / (1 + a) > 0) and at most A |H| high: at most 1 / (4 PERIODS) of the total
    corner = 100 * F
    gain = tustin_gain(F, corner)
    # the continuous gain, up to the frequency warping at the corner, tan(pi f_c Ts) / (pi f_c Ts)
    assert gain == pytest.approx((F / corner) / np.hypot(1, F / corner), rel=1e-2)
    got = wear(input_trace(SINE), corner=corner)[("input_tv_hf", "u")]
    assert got == pytest.approx(4 * A * F * gain, rel=1 / (4 * PERIODS))
    assert got < 0.011 * 4 * A * F


def test_sine_rate_reverses_twice_per_period():
    # extremes at t = (2k + 1) / (4 f): 2 f per second, 120 f per minute
    for band in (0.0, 0.5 * 2 * np.pi * F * A):  # a dead band below the rate amplitude
        got = wear(input_trace(SINE), dead_band={"u": band})[("rate_reversals", "u")]
        assert got == pytest.approx(120 * F, rel=1e-9)
    above = wear(input_trace(SINE), dead_band={"u": 1.01 * 2 * np.pi * F * A})
    assert above[("rate_reversals", "u")] == 0.0


def test_constant_ramp_and_holds():
    flat = wear(input_trace(np.full_like(T, 1500.0)))
    assert flat[("input_tv_hf", "u")] == 0.0 and flat[("rate_reversals", "u")] == 0.0
    # a ramp c t through s / (s + 1/tau) rises monotonically to c tau: TV c tau (1 - e^(-D/tau))
    slope, corner = 2.0, 0.2
    tau, duration = 1 / (2 * np.pi * corner), T[-1]
    ramp = wear(input_trace(slope * T), corner=corner)
    assert ramp[("rate_reversals", "u")] == 0.0
    assert ramp[("input_tv_hf", "u")] == pytest.approx(
        slope * tau * (1 - np.exp(-duration / tau)) / duration, rel=1e-4)
    # a step of D: the jump D / (1 + a) and the return to 0, a = tan(pi f_c Ts)
    t = np.arange(0.0, 60.0 + 0.05, 0.1)
    step = wear(input_trace(np.where(t >= 10.0, 5.0, 0.0), t), corner=corner)
    assert step[("input_tv_hf", "u")] * t[-1] == pytest.approx(
        2 * 5.0 / (1 + np.tan(np.pi * corner * 0.1)), rel=1e-6)
    assert step[("rate_reversals", "u")] == 0.0
    # up, hold, up: no reversal; up, hold, down, hold, up: 2 in 60 s; noise within the band
    up_hold_up = np.interp(t, [0, 20, 40, 60], [0, 10, 10, 20])
    assert wear(input_trace(up_hold_up, t))[("rate_reversals", "u")] == 0.0
    shape = np.interp(t, [0, 10, 20, 30, 40, 50, 60], [0, 10, 10, 0, 0, 10, 10])
    noisy = shape + 1e-4 * np.random.default_rng(0).standard_normal(len(t))
    assert wear(input_trace(shape, t))[("rate_reversals", "u")] == pytest.approx(2.0)
    assert wear(input_trace(noisy, t), dead_band={"u": 0.01})[("rate_reversals", "u")] == \
        pytest.approx(2.0)
    assert wear(input_trace(noisy, t))[("rate_reversals", "u")] > 100  # no band: the noise


def test_units_and_a_corner_at_nyquist_is_undefined():
    trace = input_trace(SINE)
    units = {(v.metric, v.signal): v.unit for v in
             w.input_tv_hf(w.HighFrequencyParams())(trace) +
             w.rate_reversals(w.ReversalParams())(trace)}
    assert units == {("input_tv_hf", "u"): "rpm/s", ("rate_reversals", "u"): "1/min"}
    assert np.isnan(wear(trace, corner=0.5 / TS)[("input_tv_hf", "u")])
    with pytest.raises(ValueError):
        w.HighFrequencyParams(corner_frequency=0.0)
    with pytest.raises(ValueError):
        w.ReversalParams(dead_band={"u": -1.0})


def test_indices_are_registered_by_default():
    registry = default_registry()
    assert {"input_tv_hf", "rate_reversals"} <= set(registry.components["metric"])
    assert registry.get("metric", "input_tv_hf").params is w.HighFrequencyParams


# -- energy in J ------------------------------------------------------------------------------

def energy_trace(error, power):
    """A run of 100 s with constant tracking error (K) and compressor power (W)."""
    t = np.arange(0.0, 100.0 + 0.25, 0.5)
    trace = trace_of(t, np.full_like(t, -error), np.zeros_like(t),
                     extra={"output/W_c": np.full_like(t, power),
                            "output/Q_e": np.full_like(t, 2.5 * power)})
    trace.roles = SignalRoles(useful_heat="Q_e", input_power="W_c")
    return trace


def run_rows(controller, trace):
    return [{"run_id": f"{controller}-r", "controller": controller, "scenario": "s", "seed": 0,
             "metric": v.metric, "signal": v.signal, "unit": v.unit, "value": v.value}
            for metric in (m.iae(m.NoParams()), m.energy(m.NoParams())) for v in metric(trace)]


def test_energy_in_j_is_the_weighted_relative_compressor_work():
    # baseline: error 1 K, 1000 W; other: error 0.5 K, 1500 W over the same 100 s
    rows = run_rows("pid", energy_trace(1.0, 1000.0)) + run_rows("hinf", energy_trace(0.5,
                                                                                    1500.0))
    weight = 0.5
    table = m.relative_table(pd.DataFrame(rows), "pid", {"IAE": 1.0, "compressor_work": weight})
    j = table[(table.metric == "J")].set_index("controller")["value"]
    # J = (RI_IAE + w W_c / W_c,baseline) / (1 + w), the works 150 kJ and 100 kJ
    assert j["hinf"] == pytest.approx((0.5 + weight * 150e3 / 100e3) / (1 + weight))
    assert j["pid"] == pytest.approx(1.0)
    off = m.relative_table(pd.DataFrame(rows), "pid", dict(m.DEFAULT_INDEX_WEIGHTS))
    assert off[(off.metric == "J") & (off.controller == "hinf")]["value"].item() == \
        pytest.approx(0.5)


@pytest.mark.parametrize("index, metrics, key, message", [
    ({"IAE": 1.0, "mean_COP": 1.0}, None, "index.mean_COP", "weight compressor_work"),
    ({"IAE": 1.0, "compressor_work": 0.5}, {"iae": {}}, "index.compressor_work",
     "add `energy = {}` to [metrics]"),
])
def test_energy_index_errors_name_the_key(tmp_path, index, metrics, key, message):
    data = small_study()
    data["index"] = index
    if metrics is not None:
        data["metrics"] = metrics
    with pytest.raises(StudyError) as caught:
        validate_study(data, tmp_path / "s.toml", default_registry(), check_plant=False)
    assert any(k == key and message in text for k, text in caught.value.errors)


def test_a_dead_band_on_an_unknown_input_names_the_key(tmp_path):
    data = small_study(metrics={"rate_reversals": {"dead_band": {"v": 1.0}}})
    with pytest.raises(StudyError) as caught:
        validate_study(data, tmp_path / "s.toml", default_registry())
    assert ("metrics.rate_reversals.dead_band.v", "the plant has no input 'v' (it has: u)") \
        in caught.value.errors
    data["metrics"]["rate_reversals"]["dead_band"] = {"u": 1.0}
    validate_study(data, tmp_path / "s.toml", default_registry())


def test_energy_weight_validates_with_the_energy_metric(tmp_path):
    data = small_study()
    data["index"] = {"IAE": 1.0, "compressor_work": 0.5}
    study = validate_study(data, tmp_path / "s.toml", default_registry(), check_plant=False)
    assert study.decl.index["compressor_work"] == 0.5


# -- the report -------------------------------------------------------------------------------

def test_report_shows_energy_beside_j(tmp_path):
    result_dir = make_result_dir(tmp_path)
    metrics = pd.read_parquet(result_dir / "metrics.parquet")
    work = metrics[metrics.metric == "compressor_work"]
    cop = work.assign(metric="mean_COP", signal="", unit="-",
                      value=2.0 + work["seed"] + (work["controller"] == BASELINE), relative=1.0)
    pd.concat([metrics, cop]).to_parquet(result_dir / "metrics.parquet", index=False)
    report = build_report(result_dir).read_text()
    part = report.split("## Energy beside J", 1)[1].split("\n## ", 1)[0]
    assert "energy is not in J" in part
    lines = [line.strip("| ").split(" | ") for line in part.splitlines() if line.startswith("|")]
    assert lines[0] == ["scenario", "controller", "J", "mean COP", "compressor work [kJ]",
                        f"compressor work / `{BASELINE}`'s"]
    rows = {(row[0].strip("`"), row[1].strip("`")): row[2:] for row in lines[2:]}
    # hinf's ramp run failed: no row; one seed on the ramp, so no interval
    assert set(rows) == {(s, c) for s in SCENARIOS for c in CONTROLLERS} - {("ramp", "hinf")}
    (seed,) = SCENARIOS["ramp"]["seeds"]
    work = metric_value(BASELINE, "ramp", seed, "compressor_work", "")
    assert rows[("ramp", BASELINE)] == ["1.000", f"{3.0 + seed:.3f}", f"{work / 1e3:.4g}",
                                        "1.000"]
    # two seeds on the step: mean ± the Student-t half-width of the compressor work
    works = [metric_value("hinf", "step", seed, "compressor_work", "") / 1e3
             for seed in SCENARIOS["step"]["seeds"]]
    half = scipy.stats.t.ppf(0.975, 1) * np.std(works, ddof=1) / np.sqrt(2)
    assert rows[("step", "hinf")][2] == f"{np.mean(works):.4g} ± {half:.4g}"
