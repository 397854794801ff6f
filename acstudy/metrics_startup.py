"""Start-up indices of a run on a plant with a clutch (``acstudy.clutch``): one start-up per
engagement of the clutch, from its first engaged sample (``clutch.engaged`` >= 0.5: a
hand-over's open-loop start included) to the last before the next release (or the end).

``startup`` gives, over the start-ups (and per start-up i = 1, 2, ... with ``per_startup``):

- ``startup_settle`` (``settle_start<i>``): the time from the engagement until the watched
  output is within ``band`` of its reference and stays there to the start-up's end, s (0 when
  it starts inside; inf when it is outside at the start-up's last sample); the worst over the
  judged start-ups;
- with ``hold``: ``startup_reach`` (``reach_start<i>``), the time from the engagement until the
  output enters the band and stays inside for ``hold`` s (inf when it never does), and
  ``startup_excursion`` (``excursion_start<i>``), the largest distance from the reference
  after that to the start-up's end, output unit (NaN when it never reaches); the worst over
  the judged start-ups;
- ``startup_wet`` (``wet_start<i>``): the time the internal signal ``quality`` (the evaporator
  outlet quality) is below 1, liquid reaching the compressor, s; summed over the start-ups;
- ``startup_peak`` (``peak_start<i>``): the largest value of the output ``peak`` (the discharge
  temperature); the largest over the start-ups;
- ``startups``: the number of start-ups; ``startups_cut``: those the run's end cuts off
  before ``shortest_judged`` s, too short to be judged: left out of the settle, reach and
  excursion values (NaN per start-up), still in the wet time and the peak;
- ``longest_low``: the longest stretch of engaged samples, after the run's first ``grace`` s,
  with the watched output below ``low``, s (a release ends a stretch: control is off then).

Times count samples x sample time. Definitions and closed forms: docs/metrics.md, "Start-up".
"""

from __future__ import annotations

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from acstudy.clutch import ENGAGED
from acstudy.hookspecs import hookimpl
from acstudy.metrics import MetricValue
from acstudy.params import OutputRef
from acstudy.simulate import RunTrace


class StartupParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    output: OutputRef | None = Field(
        None, description="The tracked output watched (default: the first tracked output with "
        "a lower safety bound in the plant's roles, e.g. SH).")
    band: float = Field(1.0, gt=0, description="Settled within this distance of the "
                        "reference, output unit.")
    low: float = Field(1.0, description="longest_low counts the output below this, output "
                       "unit.")
    grace: float = Field(30.0, ge=0, description="The run's first seconds, not counted in "
                         "longest_low, s.")
    quality: str | None = Field(
        None, description="Internal trace signal (e.g. plant.x_eo) that is wet below 1; none: "
        "no startup_wet.")
    peak: OutputRef | None = Field(None, description="Output whose peak per start-up is "
                                   "reported (e.g. T_dis); none: no startup_peak.")
    hold: float | None = Field(
        None, gt=0, description="Also startup_reach: the time until the output enters the band "
        "and stays inside this long, s; and startup_excursion, the largest error after it.")
    shortest_judged: float = Field(
        60.0, ge=0, description="A start-up the run's end cuts off before this many seconds "
        "is not judged (startups_cut), s.")
    per_startup: bool = Field(False, description="Also one value per start-up (settle_start1, "
                              "wet_start1, peak_start1, ...).")


def runs(flags: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of the maximal runs of True in ``flags``."""
    edges = np.flatnonzero(np.diff(np.r_[0, flags.astype(np.int8), 0]))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist()))


def settle_time(error: np.ndarray, band: float, sample_time: float) -> float:
    """Samples from the first until |error| stays within ``band`` to the end, x sample_time;
    inf when the last sample is outside."""
    outside = np.flatnonzero(np.abs(error) > band)
    if not len(outside):
        return 0.0
    if outside[-1] == len(error) - 1:
        return float("inf")
    return float(outside[-1] + 1) * sample_time


def reach_time(error: np.ndarray, band: float, hold: float,
               sample_time: float) -> tuple[float, float]:
    """(reach, excursion): h x the index of the first sample that starts a run of samples
    with |error| <= ``band`` lasting ``hold`` s (or reaching the end), and the largest |error|
    from there on; (inf, NaN) when there is none."""
    needed = int(round(hold / sample_time))
    for start, stop in runs(np.abs(error) <= band):
        if stop - start >= needed or stop == len(error):
            return float(start) * sample_time, float(np.max(np.abs(error[start:])))
    return float("inf"), float("nan")


def _watched(params: StartupParams, trace: RunTrace) -> str | None:
    if params.output is not None:
        return params.output if params.output in trace.tracked else None
    return next((b.signal for b in trace.roles.safety
                 if b.side == "above" and b.signal in trace.tracked), None)


def startup(params: StartupParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        key = f"internal/{ENGAGED.name}"
        name = _watched(params, trace)
        if key not in trace.columns or name is None:
            return []
        h = trace.sample_time
        engaged = trace.columns[key] >= 0.5
        y = trace.column("output", name)
        unit = trace.units.get(f"output/{name}", "")
        error = trace.column("reference", name) - y
        quality = trace.columns.get(f"internal/{params.quality}") \
            if params.quality is not None else None
        peak = trace.column("output", params.peak) \
            if params.peak is not None and params.peak in trace.outputs else None
        peak_unit = trace.units.get(f"output/{params.peak}", "")
        starts = runs(engaged)
        out, judged, wets, peaks, cut = [], [], [], [], 0
        for i, (start, stop) in enumerate(starts, start=1):
            values = {}  # per start-up name -> (signal, unit, value)
            if stop == len(y) and (stop - start) * h < params.shortest_judged:
                cut += 1
                judge = (np.nan, np.nan, np.nan)
            else:
                reach = reach_time(error[start:stop], params.band, params.hold, h) \
                    if params.hold is not None else (np.nan, np.nan)
                judge = (settle_time(error[start:stop], params.band, h), *reach)
                judged.append(judge)
            values["settle"] = (name, "s", judge[0])
            if params.hold is not None:
                values["reach"], values["excursion"] = (name, "s", judge[1]), \
                    (name, unit, judge[2])
            if quality is not None:
                wets.append(float(np.count_nonzero(quality[start:stop] < 1.0)) * h)
                values["wet"] = (params.quality, "s", wets[-1])
            if peak is not None:
                peaks.append(float(np.max(peak[start:stop])))
                values["peak"] = (params.peak, peak_unit, peaks[-1])
            if params.per_startup:
                out += [MetricValue(f"{k}_start{i}", *v) for k, v in values.items()]
        low = engaged & (y < params.low) & (trace.time >= trace.time[0] + params.grace)
        longest = max((stop - start for start, stop in runs(low)), default=0) * h
        judged = np.array(judged).reshape(-1, 3)
        worst = [float(np.max(c)) if len(c) else np.nan
                 for c in (judged[:, 0], judged[:, 1], judged[~np.isnan(judged[:, 2]), 2])]
        out += [MetricValue("startups", "", "-", float(len(starts))),
                MetricValue("startups_cut", "", "-", float(cut)),
                MetricValue("startup_settle", name, "s", worst[0]),
                MetricValue("longest_low", name, "s", float(longest))]
        if params.hold is not None:
            out += [MetricValue("startup_reach", name, "s", worst[1]),
                    MetricValue("startup_excursion", name, unit, worst[2])]
        if quality is not None:
            out.append(MetricValue("startup_wet", params.quality, "s", float(sum(wets))))
        if peak is not None:
            out.append(MetricValue("startup_peak", params.peak, peak_unit,
                                   max(peaks, default=np.nan)))
        return out
    return metric


@hookimpl
def acstudy_register_metrics(register):
    register("startup", startup, params=StartupParams,
             summary="per start-up of a clutch plant: time to the reference band, wet suction, "
                     "peak; longest time below a low level")
