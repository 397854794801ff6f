"""Built-in metrics (KPIs of one run) and the baseline-relative indices of a study.

A metric plugin's factory takes its params and returns a ``Metric``:
``metric(trace: RunTrace) -> list[MetricValue]``. Errors are ``reference - true output``
(noise-free). Reference segments are the plateaus of a reference (maximal intervals on which it
is constant, see ``plateaus``); ITAE and settling time restart at each. Relative indices
(value / baseline value) and the weighted overall index J follow Bejarano et al. (IFAC PID
2018): J < 1 is better than the baseline. Definitions and literature: docs/metrics.md.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from acstudy.hookspecs import hookimpl
from acstudy.plantsignals import SafetyBound, SignalRoles
from acstudy.simulate import RunTrace

if TYPE_CHECKING:  # pandas is imported by relative_table only: registering metrics stays light
    import pandas as pd


@dataclass(frozen=True)
class MetricValue:
    """One figure of one run.

    metric: its name in the tables (``"IAE"``; one metric plugin may return several names);
    signal: the signal it is about (``"pe"``), or "" for a whole-run figure; unit: of ``value``
    (e.g. ``"Pa*s"``); value: float; NaN when undefined for this run, inf when unbounded.
    """

    metric: str
    signal: str
    unit: str
    value: float


Metric = Callable[[RunTrace], list[MetricValue]]
"""What a metric factory returns: ``metric(trace)`` -> the run's values."""


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid")


class NoParams(_Params):
    pass


class SettlingParams(_Params):
    band_fraction: float = Field(0.02, gt=0, description="Settled when |error| stays within "
                                 "this fraction of the segment's step size.")
    band: dict[str, float] = Field(default_factory=dict, description="Absolute band per output "
                                   "(output unit); overrides band_fraction for that output.")


class ExcursionParams(_Params):
    band: dict[str, float] = Field(default_factory=dict, description="Tracked output -> "
                                   "allowed |error| (output unit); outputs not named are not "
                                   "measured.")


class SafetyParams(_Params):
    signal: str | None = Field(None, description="Output watched (default: every safety bound "
                               "of the plant's signal roles).")
    threshold: float | None = Field(None, description="Unsafe beyond this value (signal unit; "
                                    "default: the plant's bound on the signal).")
    side: Literal["above", "below"] | None = Field(
        None, description="The side of the threshold the output must stay on (default: the "
        "plant's bound on the signal, else above).")


def safety_bounds(params: SafetyParams, roles: SignalRoles) -> list[SafetyBound]:
    """The bounds the safety metric watches: the plant's (``roles.safety``), or the one on
    ``params.signal``; ``params.threshold`` and ``params.side`` override the plant's values.
    ValueError when a watched signal has no threshold from either."""
    if params.signal is None:
        bounds = list(roles.safety)
    else:
        own = [b for b in roles.safety if b.signal == params.signal]
        if not own and params.threshold is None:
            raise ValueError(f"metrics.safety: the plant declares no safety bound on "
                             f"{params.signal!r}: give metrics.safety.threshold")
        bounds = own[:1] or [SafetyBound(params.signal, "above", params.threshold)]
    overrides = {key: value for key, value in (("threshold", params.threshold),
                                               ("side", params.side)) if value is not None}
    return [replace(bound, **overrides) for bound in bounds]


def _integral(time: np.ndarray, values: np.ndarray) -> float:
    return float(np.trapezoid(values, time)) if len(time) > 1 else 0.0


def plateaus(reference: np.ndarray, rtol: float = 1e-9) -> list[tuple[int, int]]:
    """Index ranges [start, stop) on which ``reference`` is constant, at least 2 samples long.

    Constant means consecutive samples differ by at most ``rtol`` times max |reference|; ramps
    between plateaus belong to no range. ``reference`` is a trace column, e.g.
    ``trace.column("reference", "pe")``.
    """
    scale = max(float(np.max(np.abs(reference))), 1e-300)
    changed = np.abs(np.diff(reference)) > rtol * scale
    segments, start = [], 0
    for k, moving in enumerate(changed, start=1):
        if moving:
            if k - start >= 2:
                segments.append((start, k))
            start = k
    if len(reference) - start >= 2:
        segments.append((start, len(reference)))
    return segments


def _errors(trace: RunTrace):
    for name in trace.tracked:
        error = trace.column("reference", name) - trace.column("output", name)
        yield name, trace.units.get(f"output/{name}", ""), error


def iae(params: NoParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        return [MetricValue("IAE", name, f"{unit}*s", _integral(trace.time, np.abs(e)))
                for name, unit, e in _errors(trace)]
    return metric


def itae(params: NoParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        values = []
        for name, unit, e in _errors(trace):
            total = 0.0
            for start, stop in plateaus(trace.column("reference", name)):
                t = trace.time[start:stop]
                total += _integral(t, (t - t[0]) * np.abs(e[start:stop]))
            values.append(MetricValue("ITAE", name, f"{unit}*s^2", total))
        return values
    return metric


def max_abs_error(params: NoParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        return [MetricValue("max_abs_error", name, unit, float(np.max(np.abs(e))))
                for name, unit, e in _errors(trace)]
    return metric


def settling_time(params: SettlingParams):
    """Worst time, over the plateaus that follow a reference change, from the plateau start
    until |error| stays within the band; inf if the error is still outside the band at the
    plateau's last sample (never settled), NaN if the reference never changes."""
    def metric(trace: RunTrace) -> list[MetricValue]:
        values = []
        for name, _, e in _errors(trace):
            reference = trace.column("reference", name)
            worst = np.nan
            previous = None
            for start, stop in plateaus(reference):
                level = reference[start]
                if previous is not None and level != previous:
                    band = params.band.get(name, params.band_fraction * abs(level - previous))
                    outside = np.nonzero(np.abs(e[start:stop]) > band)[0]
                    if not len(outside):
                        settle = 0.0
                    elif start + outside[-1] + 1 >= stop:
                        settle = np.inf
                    else:
                        settle = trace.time[start + outside[-1] + 1] - trace.time[start]
                    worst = settle if np.isnan(worst) else max(worst, settle)
                previous = level
            values.append(MetricValue("settling_time", name, "s", float(worst)))
        return values
    return metric


def excursion(params: ExcursionParams):
    """Per tracked output given a band: the longest stretch of consecutive samples whose
    |error| exceeds it, as time (samples x sample time, s); 0 when it never does."""
    def metric(trace: RunTrace) -> list[MetricValue]:
        values = []
        for name, _, e in _errors(trace):
            if name not in params.band:
                continue
            outside = np.r_[False, np.abs(e) > params.band[name], False]
            edges = np.flatnonzero(np.diff(outside.astype(np.int8)))
            longest = int(np.max(edges[1::2] - edges[::2])) if len(edges) else 0
            values.append(MetricValue("excursion", name, "s", longest * trace.sample_time))
        return values
    return metric


def iavu(params: NoParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        return [MetricValue("IAVU", name, trace.units.get(f"input/{name}", ""),
                            float(np.sum(np.abs(np.diff(trace.column("input", name))))))
                for name in trace.inputs]
    return metric


def safety(params: SafetyParams):
    """Per watched bound (``safety_bounds``) on an output of the run: the time on the unsafe
    side and the extreme towards it. A bound "above" t on S gives ``time_S_below`` (s) and
    ``min_S``; a bound "below" gives ``time_S_above`` and ``max_S``."""
    def metric(trace: RunTrace) -> list[MetricValue]:
        out = []
        for bound in safety_bounds(params, trace.roles):
            if bound.signal not in trace.outputs:
                continue
            values = trace.column("output", bound.signal)
            unit = trace.units.get(f"output/{bound.signal}", "")
            above = bound.side == "above"
            unsafe = values < bound.threshold if above else values > bound.threshold
            dt = np.diff(trace.time, append=trace.time[-1])
            extreme = np.min(values) if above else np.max(values)
            out += [MetricValue(f"time_{bound.signal}_{'below' if above else 'above'}",
                                bound.signal, "s", float(np.sum(dt[unsafe]))),
                    MetricValue(f"{'min' if above else 'max'}_{bound.signal}", bound.signal,
                                unit, float(extreme))]
        return out
    return metric


def energy(params: NoParams):
    """``compressor_work`` = integral of the input power (``roles.input_power``, J) and
    ``mean_COP`` = integral of the useful heat (``roles.useful_heat``) / that work."""
    def metric(trace: RunTrace) -> list[MetricValue]:
        power, heat = trace.roles.input_power, trace.roles.useful_heat
        if power not in trace.outputs:
            return []
        work = _integral(trace.time, trace.column("output", power))
        values = [MetricValue("compressor_work", power, "J", work)]
        if heat in trace.outputs and work > 0:
            useful = _integral(trace.time, trace.column("output", heat))
            values.append(MetricValue("mean_COP", "", "-", useful / work))
        return values
    return metric


def time_ratio(params: NoParams):
    def metric(trace: RunTrace) -> list[MetricValue]:
        steps = max(trace.controller_steps, 1)
        return [MetricValue("time_ratio", "", "-",
                            trace.controller_seconds / steps / trace.sample_time)]
    return metric


@hookimpl
def acstudy_register_metrics(register):
    register("iae", iae, params=NoParams, summary="integrated absolute tracking error")
    register("itae", itae, params=NoParams,
             summary="time-weighted IAE, time restarting on each reference plateau")
    register("max_abs_error", max_abs_error, params=NoParams, summary="max |tracking error|")
    register("settling_time", settling_time, params=SettlingParams,
             summary="worst settling time after a reference change")
    register("excursion", excursion, params=ExcursionParams,
             summary="longest time the |tracking error| stays above a declared band")
    register("iavu", iavu, params=NoParams,
             summary="integrated absolute variation of each applied input")
    register("safety", safety, params=SafetyParams,
             summary="time beyond the plant's safety bounds and the extreme towards them")
    register("energy", energy, params=NoParams,
             summary="compressor work and mean COP, from the plant's power and useful heat")
    register("time_ratio", time_ratio, params=NoParams,
             summary="controller time per step / sample time")


#: default weights of the overall index J (relative indices averaged per metric)
DEFAULT_INDEX_WEIGHTS = MappingProxyType({"IAE": 1.0, "ITAE": 1.0, "IAVU": 1.0})
#: the energy term J may include: the relative compressor work of the ``energy`` metric,
#: weighted by ``index.compressor_work`` (absent: 0, energy stays out of J)
ENERGY_INDEX = "compressor_work"
#: metrics whose ratio to the baseline grows as a run gets better: refused in J
HIGHER_IS_BETTER = ("mean_COP",)


def index_errors(index: Mapping[str, float], metrics: Iterable[str]) -> list[tuple[str, str]]:
    """(key, message) of what is wrong with a study's J weights ``index`` given the names of
    the metric plugins it runs: a higher-is-better metric, or a positive energy weight without
    the ``energy`` metric."""
    errors = []
    for name, weight in index.items():
        if name in HIGHER_IS_BETTER:
            errors.append((f"index.{name}", f"{name} grows as a run gets better, but J "
                           f"averages ratios where lower is better: weight {ENERGY_INDEX} to "
                           "put energy in J"))
        elif name == ENERGY_INDEX and weight > 0 and "energy" not in metrics:
            errors.append((f"index.{name}", "energy in J needs the energy metric: add "
                           "`energy = {}` to [metrics]"))
    return errors

COLUMNS = ("run_id", "controller", "scenario", "variant", "seed", "metric", "signal", "unit",
           "value", "relative")


def relative_table(rows: pd.DataFrame, baseline: str | None,
                   weights: dict[str, float]) -> pd.DataFrame:
    """Add ``relative`` = value / baseline value (same scenario, variant, seed, metric, signal;
    NaN where either is not finite or the baseline value is 0) and, when a baseline is declared,
    one row per run with metric "J": the weighted mean over ``weights``' metrics of their relative values
    (each metric averaged over its signals)."""
    import pandas as pd
    table = rows.copy()
    if "variant" not in table:  # rows of a study without the variant axis
        table.insert(table.columns.get_loc("scenario") + 1, "variant", "nominal")
    table["relative"] = np.nan
    if baseline is None or table.empty:
        return table[list(COLUMNS)]
    keys = ["scenario", "variant", "seed", "metric", "signal"]
    base = table[table["controller"] == baseline][keys + ["value"]].rename(
        columns={"value": "baseline_value"})
    merged = table.merge(base, on=keys, how="left")
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = merged["value"] / merged["baseline_value"]
    defined = (merged["baseline_value"].abs() > 0) & np.isfinite(merged["baseline_value"]) & \
        np.isfinite(merged["value"])
    table["relative"] = ratio.where(defined).to_numpy()
    index_rows = []
    for run_id, run in table.groupby("run_id", sort=False):
        per_metric = run[run["metric"].isin(weights)].groupby("metric")["relative"].mean()
        per_metric = per_metric.dropna()
        if per_metric.empty:
            continue
        w = np.array([weights[m] for m in per_metric.index])
        j = float(np.sum(w * per_metric.to_numpy()) / np.sum(w))
        first = run.iloc[0]
        index_rows.append({"run_id": run_id, "controller": first["controller"],
                           "scenario": first["scenario"], "variant": first["variant"],
                           "seed": first["seed"], "metric": "J",
                           "signal": "", "unit": "-", "value": j, "relative": j})
    if index_rows:
        table = pd.concat([table, pd.DataFrame(index_rows)], ignore_index=True)
    return table[list(COLUMNS)]
