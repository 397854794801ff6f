"""The stop metric (acstudy.metrics_stop) against closed forms: a pressure difference decaying
exponentially after the stop, a superheat ramp after the restart, a peak of known height."""

import math

import numpy as np
import pytest

from acstudy.clutch import ENGAGED
from acstudy.metrics_stop import StopParams, equalize_time, stop
from acstudy.simulate import RunTrace

H = 0.1
T = np.round(np.arange(0.0, 60.0, H), 10)
ON, OFF, AGAIN = 0.0, 10.0, 30.0
D0, TAU = 5e5, 2.0  # Pa, s: pc - pe = D0 exp(-(t - OFF) / TAU) while stopped


def _trace(stopped=None):
    stopped = (T >= OFF) & (T < AGAIN) if stopped is None else stopped
    nc = np.where(stopped, 0.0, 1500.0)
    pe = np.full_like(T, 2e5)
    diff = np.where(stopped, D0 * np.exp(-(T - OFF) / TAU), D0)
    since = T - AGAIN
    sh = np.where(since >= 0, np.clip(since - 2.0, 0.0, 8.0), 8.0)  # 0 K for 2 s, then 1 K/s
    tdis = 350.0 + np.where((since >= 5.0) & (since < 5.05), 40.0, 0.0)
    columns = {"time": T, "input/Nc": nc, "output/pe": pe, "output/pc": pe + diff,
               "output/SH": sh, "output/T_dis": tdis,
               f"internal/{ENGAGED.name}": np.where(stopped, 0.0, 1.0)}
    units = {"output/pe": "Pa", "output/pc": "Pa", "output/SH": "K", "output/T_dis": "K"}
    return RunTrace(T, columns, units, (), ("Nc",), ("pe", "pc", "SH", "T_dis"), H)


PARAMS = dict(input="Nc", high="pc", low="pe", tolerance=1e4, watch="SH", peak="T_dis",
              window=20.0)


def _values(params, trace):
    return {m.metric: m.value for m in stop(StopParams(**params))(trace)}


def test_equalization_and_restart_against_closed_forms():
    values = _values({**PARAMS, "per_stop": True}, _trace())
    # first sample with D0 exp(-t / TAU) <= 1e4: t >= TAU ln(D0 / 1e4), rounded up to the sample
    expected = math.ceil(TAU * math.log(D0 / 1e4) / H - 1e-9) * H
    assert values["stops"] == 1
    assert values["equalize_time"] == pytest.approx(expected)
    assert values["equalize_stop1"] == values["equalize_time"]
    last = AGAIN - H - OFF  # the stop's last sample, s after the stop
    assert values["restart_difference"] == pytest.approx(D0 * math.exp(-last / TAU))
    # SH 0 K for 2 s after the restart, then rising at 1 K/s: below 1 K for 3 s (t < 3 s)
    assert values["restart_min"] == 0.0
    assert values["restart_below"] == pytest.approx(3.0)
    assert values["restart_peak"] == pytest.approx(390.0)


def test_a_stop_that_never_equalizes_reads_inf():
    values = _values({**PARAMS, "tolerance": 1.0}, _trace())  # 1 Pa is below D0 e^-10
    assert values["equalize_time"] == math.inf


def test_the_clutch_marks_the_stops_without_an_input():
    values = _values({k: v for k, v in PARAMS.items() if k != "input"}, _trace())
    assert values["stops"] == 1 and values["restart_peak"] == pytest.approx(390.0)


def test_a_run_that_starts_stopped_has_no_stop_and_a_stop_at_the_end_no_restart():
    starts_stopped = T < AGAIN
    values = _values(PARAMS, _trace(starts_stopped))
    assert values["stops"] == 0 and math.isnan(values["equalize_time"])
    assert math.isnan(values["restart_min"])
    ends_stopped = T >= OFF
    values = _values(PARAMS, _trace(ends_stopped))
    assert values["stops"] == 1 and np.isfinite(values["equalize_time"])
    assert math.isnan(values["restart_min"]) and values["restart_below"] == 0.0


def test_equalize_time_counts_samples():
    assert equalize_time(np.array([3.0, 2.0, 1.0, 0.5]), 1.0, 0.5) == 1.0
    assert equalize_time(np.array([3.0]), 1.0, 0.5) == math.inf


def test_equalization_needs_its_three_params():
    with pytest.raises(ValueError, match="high, low and tolerance together"):
        StopParams(high="pc", low="pe")
