"""Contract checks of signal kinds and metrics."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np

from acstudy.metrics import MetricValue
from acstudy.signals import SignalContext, SignalSource
from acstudy.simulate import RunTrace
from acstudy.testing.check import Check, run_all


def signal_checks(factory: Callable[..., SignalSource], params, *,
                  study_dir: Path | None = None, duration: float = 100.0) -> Iterator[Check]:
    """A signal source maps a float time to a float and an array of times to an array of the
    same shape, the same values both ways, finite, and deterministically."""
    def run() -> None:
        source = factory(params, SignalContext(study_dir))
        assert callable(source), "the signal factory must return a callable"
        t = np.linspace(0.0, duration, 257)
        values = np.asarray(source(t), dtype=float)
        assert values.shape == t.shape, f"source(array of {t.shape}) has shape {values.shape}"
        assert np.all(np.isfinite(values)), "the signal is not finite"
        scalar = np.array([float(source(float(x))) for x in t])
        assert np.allclose(scalar, values, rtol=1e-12, atol=0), \
            "source(t) for a float differs from the array evaluation"
        assert np.array_equal(np.asarray(source(t), dtype=float), values), \
            "the signal is not deterministic"
        matrix = np.asarray(source(t.reshape(-1, 1)), dtype=float)
        assert matrix.shape == (len(t), 1), "source does not keep the shape of its argument"
    yield Check("signal: scalar and array evaluation", run, frozenset({"signal"}))


def check_signal(factory: Callable[..., SignalSource], params, **kwargs) -> None:
    """Run every signal check."""
    run_all(signal_checks(factory, params, **kwargs))


def metric_checks(factory: Callable, params, trace: RunTrace) -> Iterator[Check]:
    """A metric returns a list of MetricValue (str metric, signal and unit, float value, NaN or
    inf allowed), the same on a second call, and does not modify the trace."""
    def run() -> None:
        metric = factory(params)
        before = {k: v.copy() for k, v in trace.columns.items()}
        values = metric(trace)
        assert isinstance(values, list), f"the metric returned a {type(values).__name__}"
        for value in values:
            assert isinstance(value, MetricValue), f"{value!r} is not a MetricValue"
            assert all(isinstance(getattr(value, f), str) for f in ("metric", "signal", "unit")), \
                f"{value!r}: metric, signal and unit must be str"
            float(value.value)
        again = metric(trace)
        assert [(v.metric, v.signal) for v in again] == [(v.metric, v.signal) for v in values] \
            and np.allclose([v.value for v in again], [v.value for v in values], equal_nan=True), \
            "the metric is not deterministic"
        assert all(np.array_equal(before[k], trace.columns[k], equal_nan=True) for k in before), \
            "the metric modified the trace"
    yield Check("metric: values on a closed-loop trace", run, frozenset({"metric"}))


def check_metric(factory: Callable, params, trace: RunTrace) -> None:
    """Run every metric check."""
    run_all(metric_checks(factory, params, trace))
