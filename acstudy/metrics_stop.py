"""Shut-down and restart indices of a run on a plant that stops (a compressor whose speed goes to
0, or a clutch released by the scenario): one stop per stretch of stopped samples that follows
a running one, one restart per running sample that ends a stop.

``stop`` gives, over the stops (and per stop i = 1, 2, ... with ``per_stop``):

- ``equalize_time`` (``equalize_stop<i>``): from the stop's first sample until the difference
  ``high`` - ``low`` of two outputs (e.g. pc - pe) is at most ``tolerance``, s; inf when it is
  not before the stop ends (the worst over the stops);
- ``restart_difference`` (``difference_stop<i>``): ``high`` - ``low`` at the stop's last sample,
  the difference the restart starts against (the largest over the stops), output unit;
- ``restart_min`` (``min_restart<i>``): the smallest value of the output ``watch`` (e.g. SH)
  over the first ``window`` s after each restart (the smallest over the restarts);
- ``restart_below`` (``below_restart<i>``): the time ``watch`` is below ``low_level`` over that
  window, s (summed over the restarts);
- ``restart_peak`` (``peak_restart<i>``): the largest value of the output ``peak`` (e.g. the
  discharge temperature) over that window (the largest over the restarts);
- ``stops``: the number of stops.

Times count samples x sample time. Definitions and closed forms: docs/metrics.md, "Stop and
restart".
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy.clutch import ENGAGED
from acstudy.hookspecs import hookimpl
from acstudy.metrics import MetricValue
from acstudy.metrics_startup import runs
from acstudy.params import InputRef, OutputRef
from acstudy.simulate import RunTrace


class StopParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    input: InputRef | None = Field(
        None, description="Stopped while this input is at or below `stopped_at` (e.g. Nc); "
        "none: while the scenario's clutch is released.")
    stopped_at: float = Field(0.0, description="Input level at or below which the plant is "
                              "stopped, input unit.")
    high: OutputRef | None = Field(None, description="Output of the high side (e.g. pc); "
                                   "with `low`: equalize_time and restart_difference.")
    low: OutputRef | None = Field(None, description="Output of the low side (e.g. pe).")
    tolerance: float | None = Field(None, gt=0, description="Equalized once high - low is at "
                                    "most this, output unit (needed with high and low).")
    watch: OutputRef | None = Field(None, description="Output watched after each restart "
                                    "(e.g. SH): restart_min, restart_below.")
    low_level: float = Field(1.0, description="restart_below counts `watch` below this, "
                             "output unit.")
    peak: OutputRef | None = Field(None, description="Output whose peak after each restart "
                                   "is reported (e.g. T_dis).")
    window: float = Field(60.0, gt=0, description="The restart indices cover this long after "
                          "each restart, s.")
    per_stop: bool = Field(False, description="Also one value per stop and restart "
                           "(equalize_stop1, min_restart1, ...).")

    @model_validator(mode="after")
    def _pair(self):
        given = [self.high is not None, self.low is not None, self.tolerance is not None]
        if any(given) and not all(given):
            raise ValueError("equalization needs high, low and tolerance together")
        return self


def equalize_time(difference: np.ndarray, tolerance: float, sample_time: float) -> float:
    """Samples from the first until ``difference`` is at most ``tolerance``, x sample_time;
    inf when it never is."""
    inside = np.flatnonzero(difference <= tolerance)
    return float(inside[0]) * sample_time if len(inside) else float("inf")


def _stopped(params: StopParams, trace: RunTrace) -> np.ndarray | None:
    if params.input is not None:
        if params.input not in trace.inputs:
            return None
        return trace.column("input", params.input) <= params.stopped_at
    key = f"internal/{ENGAGED.name}"
    return trace.columns[key] < 0.5 if key in trace.columns else None


def stop(params: StopParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        stopped = _stopped(params, trace)
        if stopped is None:
            return []
        h, n = trace.sample_time, len(trace.time)
        stops = [(a, b) for a, b in runs(stopped) if a > 0]
        out: list[MetricValue] = [MetricValue("stops", "", "-", float(len(stops)))]

        def unit(name: str) -> str:
            return trace.units.get(f"output/{name}", "")

        def add(name: str, each: str, signal: str, units: str, values: list[float],
                whole: float) -> None:
            """Index ``name`` (``whole`` over the stops) and, with per_stop, ``each<i>``."""
            if params.per_stop:
                out.extend(MetricValue(f"{each}{i}", signal, units, v)
                           for i, v in enumerate(values, start=1))
            out.append(MetricValue(name, signal, units, whole))
        if params.high is not None:
            diff = trace.column("output", params.high) - trace.column("output", params.low)
            pair = f"{params.high}-{params.low}"
            times = [equalize_time(diff[a:b], params.tolerance, h) for a, b in stops]
            ends = [float(diff[b - 1]) for a, b in stops]
            add("equalize_time", "equalize_stop", pair, "s", times,
                max(times, default=np.nan))
            add("restart_difference", "difference_stop", pair, unit(params.high), ends,
                max(ends, default=np.nan))
        windows = [(b, min(n, b + int(round(params.window / h)))) for a, b in stops if b < n]
        if params.watch is not None:
            y = trace.column("output", params.watch)
            minima = [float(np.min(y[a:b])) for a, b in windows]
            below = [float(np.count_nonzero(y[a:b] < params.low_level)) * h for a, b in windows]
            add("restart_min", "min_restart", params.watch, unit(params.watch), minima,
                min(minima, default=np.nan))
            add("restart_below", "below_restart", params.watch, "s", below, float(sum(below)))
        if params.peak is not None:
            y = trace.column("output", params.peak)
            peaks = [float(np.max(y[a:b])) for a, b in windows]
            add("restart_peak", "peak_restart", params.peak, unit(params.peak), peaks,
                max(peaks, default=np.nan))
        return out
    return metric


@hookimpl
def acstudy_register_metrics(register):
    register("stop", stop, params=StopParams,
             summary="per stop of the plant: time to equalize two outputs, their difference "
                     "at the restart; after each restart the minimum, time below a level and "
                     "peak of watched outputs")
