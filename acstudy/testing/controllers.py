"""Contract checks of a controller: a closed loop at the operating point."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping

import numpy as np

from acstudy.measurements import Measurements
from acstudy.protocols import (Controller, ControllerContext, DesignModel, DesignSummary,
                               Estimator, EstimatorContext, OperatingPoint, Plant)
from acstudy.clutch import ENGAGED
from acstudy.testing.check import Check, check_signals, run_all, trim
from acstudy.testing.clutch import ClutchedPlant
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
    of the trimmed input), reset reproducibility and the design summary; then the clutch
    contract (``acstudy.clutch``) on the plant with a clutch on its first input that releases
    after ``steps`` samples for ``steps`` samples, the plant standing still
    (``ClutchedPlant``): no command and frozen internals while released, a bumpless restart
    (the first command after it within ``bumpless_tolerance`` of the inputs held). The
    controller is built once for both checks. ``estimators``: name -> a callable building the
    estimator from its EstimatorContext."""
    extra = {"slow"} if slow else set()
    s = plant.signals
    tracked = tuple(t for t in targets if t in s.names("outputs")) if tracked is None \
        else tracked

    made: dict = {}

    def make() -> tuple[OperatingPoint, np.ndarray, Controller, dict]:
        if not made:
            point = trim(plant, targets)
            measured = Measurements(s).names
            built = {name: build(EstimatorContext(plant, s, measured, {}, models or {}, point,
                                                  sample_time))
                     for name, build in (estimators or {}).items()}
            controller = factory(params, _context(plant, point, tracked, models, sample_time,
                                                  built))
            assert isinstance(controller, Controller), \
                "controller lacks internal_signals/reset/step/applied/internals"
            made.update(value=(point, input_span(plant, point), controller, built))
        return made["value"]

    def run() -> None:
        point, span, controller, built = make()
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

    def restart() -> None:
        point, span, controller, built = make()
        off, on = steps, 2 * steps
        clutched = ClutchedPlant(plant, s.inputs[0].name, off * sample_time, on * sample_time)
        references = {n: point[n] for n in tracked}
        for _ in range(2):  # again with the references at the restart's outputs
            outcome = closed_loop(clutched, controller, duration=(3 * steps - 1) * sample_time,
                                  sample_time=sample_time, references=references,
                                  estimators=built, point=point)
            assert outcome.status == "ok", f"closed loop with a clutch release failed: " \
                                           f"{outcome.reason}"
            references = {n: _switch_to(point[n], outcome.trace.column("output", n)[off],
                                        (off + 0.5) * sample_time) for n in tracked}
        trace = outcome.trace
        engaged = trace.column("internal", ENGAGED.name) >= 0.5
        assert not engaged[off:on].any() and engaged[:off].all() and engaged[on:].all(), \
            "the loop's engagement does not follow the plant's clutch"
        names = s.names("inputs")
        command = np.column_stack([trace.column("command", n) for n in names])
        applied = np.column_stack([trace.column("input", n) for n in names])
        assert np.isnan(command[off:on]).all(), "a command was logged while released"
        for signal in controller.internal_signals:
            values = trace.column("internal", signal.name)[off - 1:on]
            assert np.array_equal(values, values[:1].repeat(len(values)), equal_nan=True), \
                f"internal signal {signal.name} moved while the clutch was released"
        jump = np.abs(command[on] - applied[on - 1]) / span
        assert np.all(jump <= bumpless_tolerance), \
            f"not a bumpless restart: first command {command[on]} vs the inputs held " \
            f"{applied[on - 1]}, {np.max(jump):.3g} of the input range (tolerance " \
            f"{bumpless_tolerance:g})"
    yield Check("controller: clutch release and bumpless restart", restart,
                frozenset({"controller", "simulator", "clutch", *extra}))


def _switch_to(before: float, after: float, at: float):
    """A reference at ``before`` until ``at`` (s), ``after`` from then on."""
    return lambda t: np.where(np.asarray(t, dtype=float) < at, before, after)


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
