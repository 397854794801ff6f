"""Chattering and actuator-wear indices of the applied inputs (``trace`` group ``input``).

``input_tv_hf``: total variation per unit time of each input's part above a corner frequency
f_c: the input through a first-order high-pass s / (s + 2 pi f_c) (Tustin, prewarped so that
its gain at f_c is exactly 1/sqrt(2); at rest at the first sample), then
``sum_k |y_(k+1) - y_k| / (t_N - t_0)``. ``rate_reversals``: the sign changes of each input's
rate ``(u_(k+1) - u_k) / (t_(k+1) - t_k)`` per minute, a rate within the input's dead band
leaving the last sign as it was. Definitions and closed forms: docs/metrics.md.
"""

from __future__ import annotations

from typing import Annotated

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from acstudy.hookspecs import hookimpl
from acstudy.metrics import MetricValue
from acstudy.params import InputRef
from acstudy.simulate import RunTrace


class HighFrequencyParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    corner_frequency: float = Field(
        0.2, gt=0, json_schema_extra={"unit": "Hz"}, description="Corner of the high-pass; "
        "below the Nyquist frequency 1 / (2 sample time), else the index is undefined (NaN).")


class ReversalParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    dead_band: dict[InputRef, Annotated[float, Field(ge=0)]] = Field(
        default_factory=dict, json_schema_extra={"unit": "its unit / s"},
        description="Input -> |rate| at or below which the input counts as held (no sign); 0 "
        "for inputs not named.")


def high_pass(time: np.ndarray, values: np.ndarray, corner_frequency: float) -> np.ndarray:
    """``values`` (sampled at the uniform ``time``, s) through s / (s + 2 pi f_c), Tustin
    prewarped at ``corner_frequency`` f_c (Hz), at rest at the first sample; NaN everywhere
    when f_c is not below the Nyquist frequency."""
    from scipy.signal import lfilter

    sample_time = float(time[1] - time[0])
    if corner_frequency * sample_time >= 0.5:
        return np.full(len(values), np.nan)
    a = np.tan(np.pi * corner_frequency * sample_time)
    return lfilter([1.0 / (1.0 + a), -1.0 / (1.0 + a)], [1.0, (a - 1.0) / (1.0 + a)],
                   values - values[0])


def input_tv_hf(params: HighFrequencyParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        duration = float(trace.time[-1] - trace.time[0]) if len(trace.time) > 1 else 0.0
        values = []
        for name in trace.inputs:
            unit = trace.units.get(f"input/{name}", "")
            if duration <= 0:
                tv = np.nan
            else:
                filtered = high_pass(trace.time, trace.column("input", name),
                                     params.corner_frequency)
                tv = float(np.sum(np.abs(np.diff(filtered)))) / duration
            values.append(MetricValue("input_tv_hf", name, f"{unit}/s" if unit else "1/s", tv))
        return values
    return metric


def reversals(time: np.ndarray, values: np.ndarray, dead_band: float) -> int:
    """Sign changes of the rate of ``values`` (unit / s), ignoring rates with |rate| <=
    ``dead_band``: a hold between two rates of one sign is no change."""
    rate = np.diff(values) / np.diff(time)
    signs = np.sign(rate)[np.abs(rate) > dead_band]
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def rate_reversals(params: ReversalParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        duration = float(trace.time[-1] - trace.time[0]) if len(trace.time) > 1 else 0.0
        return [MetricValue("rate_reversals", name, "1/min",
                            60.0 * reversals(trace.time, trace.column("input", name),
                                             params.dead_band.get(name, 0.0)) / duration
                            if duration > 0 else np.nan)
                for name in trace.inputs]
    return metric


@hookimpl
def acstudy_register_metrics(register):
    register("input_tv_hf", input_tv_hf, params=HighFrequencyParams,
             summary="total variation per second of each input above a corner frequency")
    register("rate_reversals", rate_reversals, params=ReversalParams,
             summary="sign changes per minute of each input's rate, outside a dead band")
