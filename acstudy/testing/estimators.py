"""Contract checks of an estimator: at the equilibrium its estimates stay at the true values."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping

import numpy as np

from acstudy.measurements import Measurements
from acstudy.protocols import DesignModel, Estimator, EstimatorContext, Plant
from acstudy.testing.check import Check, check_signals, run_all, trim


def estimator_checks(factory: Callable[..., Estimator], params, plant: Plant,
                     targets: Mapping[str, float], *,
                     models: Mapping[str, DesignModel] | None = None,
                     noise_std: Mapping[str, float] | None = None, sample_time: float = 0.1,
                     steps: int = 30, tolerance: float = 1e-3,
                     slow: bool = False) -> Iterator[Check]:
    """Checks of an estimator designed at the trim at ``targets``: protocol, estimate names,
    shapes, that at the equilibrium (noise-free measurements, the point's inputs) its estimates
    of plant signals stay at their true values (within ``tolerance`` relative to the value, or
    absolute below 1), and that reset reproduces the same sequence."""
    extra = {"slow"} if slow else set()
    s = plant.signals

    def run() -> None:
        point = trim(plant, targets)
        measure = Measurements(s, noise_std=None)
        noise = measure.noise_at(point.outputs) if noise_std is None else dict(noise_std)
        context = EstimatorContext(plant, s, measure.names, noise, models or {}, point,
                                   sample_time)
        estimator = factory(params, context)
        assert isinstance(estimator, Estimator), "estimator lacks estimates/reset/update"
        check_signals("estimate", tuple(estimator.estimates))
        names = [e.name for e in estimator.estimates]
        y = measure(point.outputs, np.zeros(len(measure.sensed)))
        runs = []
        for _ in range(2):
            estimator.reset(point)
            values = []
            for k in range(steps):
                v = np.asarray(estimator.update(k * sample_time, y.copy(), point.inputs.copy()),
                               dtype=float)
                assert v.shape == (len(names),), \
                    f"update returned shape {v.shape}, expected ({len(names)},)"
                assert np.all(np.isfinite(v)), f"update returned non-finite estimates {v}"
                values.append(v)
            runs.append(np.array(values))
        assert np.array_equal(runs[0], runs[1]), "reset does not restore the estimator"
        for j, name in enumerate(names):
            try:
                truth = point[name]
            except KeyError:
                continue
            worst = np.max(np.abs(runs[0][:, j] - truth))
            assert worst <= tolerance * max(abs(truth), 1.0), \
                f"estimate {name} leaves the equilibrium value {truth} by {worst:.3g}"
    yield Check("estimator: at the operating point", run,
                frozenset({"estimator", *extra}))


def check_estimator(factory: Callable[..., Estimator], params, plant: Plant,
                    targets: Mapping[str, float], **kwargs) -> None:
    """Run every estimator check."""
    run_all(estimator_checks(factory, params, plant, targets, **kwargs))
