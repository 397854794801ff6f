"""Contract checks of a controller: a closed loop at the operating point."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping

import numpy as np

from acstudy.measurements import Measurements
from acstudy.protocols import (Controller, ControllerContext, DesignModel, DesignSummary,
                               Estimator, EstimatorContext, OperatingPoint, Plant)
from acstudy.testing.check import Check, check_signals, run_all, trim
from acstudy.testing.runs import closed_loop

#: the bumpless start: first command within this fraction of each input's range of the trim
BUMPLESS_TOLERANCE = 1e-4


def controller_checks(factory: Callable[..., Controller], params, plant: Plant,
                      targets: Mapping[str, float], *, tracked: tuple[str, ...] | None = None,
                      models: Mapping[str, DesignModel] | None = None,
                      estimators: Mapping[str, Callable[[EstimatorContext], Estimator]]
                      | None = None, sample_time: float = 0.1, steps: int = 50,
                      bumpless_tolerance: float = BUMPLESS_TOLERANCE,
                      slow: bool = False) -> Iterator[Check]:
    """Checks of a controller built for ``plant`` at the trim at ``targets`` (references at the
    trimmed outputs): protocol, internal signals, closed-loop shapes and finiteness, bumpless
    start (each input's first command within ``bumpless_tolerance`` of its range, ``input_span``,
    of the trimmed input), reset reproducibility and the design summary. ``estimators``:
    name -> a callable building the estimator from its EstimatorContext."""
    extra = {"slow"} if slow else set()
    s = plant.signals
    tracked = tuple(t for t in targets if t in s.names("outputs")) if tracked is None \
        else tracked

    def run() -> None:
        point = trim(plant, targets)
        span = input_span(plant, point)
        measured = Measurements(s).names
        built = {name: make(EstimatorContext(plant, s, measured, {}, models or {}, point,
                                             sample_time))
                 for name, make in (estimators or {}).items()}
        controller = factory(params, _context(plant, point, tracked, models, sample_time,
                                              built))
        assert isinstance(controller, Controller), \
            "controller lacks internal_signals/reset/step/applied/internals"
        check_signals("internal signal", tuple(controller.internal_signals))
        sequences = []
        for _ in range(2):
            outcome = closed_loop(plant, controller, duration=(steps - 1) * sample_time,
                                  sample_time=sample_time,
                                  references={n: point[n] for n in tracked},
                                  estimators=built, point=point)
            assert outcome.status == "ok", f"closed loop failed: {outcome.reason}"
            trace = outcome.trace
            u = np.column_stack([trace.column("command", n) for n in s.names("inputs")])
            off = np.abs(u[0] - point.inputs) / span
            assert np.all(off <= bumpless_tolerance), \
                f"not bumpless: first command {u[0]} vs operating inputs {point.inputs}, " \
                f"{np.max(off):.3g} of the input range (tolerance {bumpless_tolerance:g})"
            sequences.append(u)
        assert np.array_equal(sequences[0], sequences[1]), \
            "reset does not restore the controller"
        if isinstance(controller, DesignSummary):
            summary = controller.design_summary()
            assert all(isinstance(k, str) for k in summary), "design_summary keys not str"
            assert all(np.isfinite(float(v)) or np.isinf(float(v)) for v in summary.values()), \
                "design_summary values are not numbers"
    yield Check("controller: closed loop at the operating point", run,
                frozenset({"controller", "simulator", *extra}))


def input_span(plant: Plant, point: OperatingPoint) -> np.ndarray:
    """Each input's range, upper - lower (input unit); max(|trimmed value|, 1) where a limit is
    infinite."""
    span = np.array([sig.upper - sig.lower for sig in plant.signals.inputs], dtype=float)
    return np.where(np.isfinite(span) & (span > 0), span,
                    np.maximum(np.abs(point.inputs), 1.0))


def check_controller(factory: Callable[..., Controller], params, plant: Plant,
                     targets: Mapping[str, float], *, tracked: tuple[str, ...] | None = None,
                     models: Mapping[str, DesignModel] | None = None,
                     sample_time: float = 0.1, steps: int = 50,
                     bumpless_tolerance: float = BUMPLESS_TOLERANCE) -> None:
    """Run every controller check."""
    run_all(controller_checks(factory, params, plant, targets, tracked=tracked, models=models,
                              sample_time=sample_time, steps=steps,
                              bumpless_tolerance=bumpless_tolerance))


def _context(plant: Plant, point: OperatingPoint, tracked: tuple[str, ...],
             models: Mapping[str, DesignModel] | None, sample_time: float,
             estimators: Mapping[str, Estimator] | None = None) -> ControllerContext:
    """The context the runner gives a controller designed at ``point``."""
    return ControllerContext(plant=plant, signals=plant.signals, tracked=tracked,
                             models=models or {}, sample_time=sample_time, point=point,
                             measured=Measurements(plant.signals).names,
                             estimators=estimators or {})
