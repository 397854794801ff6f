"""Closed-loop sampled-data simulation of one run.

At each sample t_k = k Ts (k = 0..N): the estimators (if any) get the measurements (noisy sensed
outputs and what is derived from them, ``acstudy.measurements``) and the inputs applied over the
last sample and return their estimates; the controller gets the measurements, the references
(and the estimates, and a preview of the references if it asks for one), returns the commanded
inputs; the runner
saturates them to the plant's input limits (narrowed by the scenario's time-varying bounds,
``acstudy.limits``), replaces any inputs the scenario forces, limits each
input's change from the last sample to its declared slew (``Signal.slew``: |u_k - u_{k-1}| <=
slew Ts, u_{-1} the operating point's inputs; the actuator's rate holds whatever drives it, so
every controller and forced input alike), tells the controller what was applied, and the plant
advances one sample with those inputs and the disturbances held (zero-order hold). Sensors with
a time constant lag the true outputs (``acstudy.measurements``). A plant with a clutch
(``SignalRoles.clutch``) is not controlled while the clutch is released: the estimators and the
controller are frozen, then reset at the restart point (``acstudy.clutch``).

Estimator E's estimate X is logged as ``internal/E.X``; when X is a plant state, its true value
is logged as ``state/X`` (plant outputs and disturbances are logged anyway). The plant's own
internal signals (``PlantSignals.internal``: active mode, events) are logged as
``internal/plant.NAME``.

The outputs logged (and measured) at t_k are the plant's outputs at the state x(t_k) with the
disturbances d(t_k) logged in the same row and the inputs held over the interval that ends at t_k
(at t_0, the operating point's inputs): an output with disturbance feedthrough is consistent with
the disturbance logged next to it.
"""

from __future__ import annotations

import gc
import math
import time as wallclock
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
from threadpoolctl import threadpool_limits

from acstudy.clutch import ENGAGED, Engagement, StartupDecl
from acstudy.limits import initial_outside, input_bounds
from acstudy.measurements import Measurements
from acstudy.protocols import (Controller, Estimator, OperatingPoint, Plant, PlantError,
                               SignalRoles)
from acstudy.signals import SignalSource, gaussian_noise


@dataclass(frozen=True)
class RunSetup:
    """Everything a run needs besides the plant and controller.

    duration, sample_time: s; references: tracked output -> source; disturbances: name -> source
    (undeclared ones stay at their nominal value); forced_inputs: input -> source, overriding the
    controller; noise_std: sensed output -> standard deviation (output unit), overriding the
    plant's sensor default; initial: trim targets for the starting point (default: the
    references and forced inputs at t = 0); wall_time_limit: s of wall time for the whole run,
    or None; measured: the outputs sensed (default: the plant's sensors; see
    ``acstudy.measurements``); bias: sensed output -> additive sensor bias (output unit);
    clutch: the clutch's schedule (engaged where >= 0.5; ``acstudy.clutch``), or None;
    startup: the start-up strategy (``acstudy.clutch.StartupDecl``), or None.
    limits: input -> {"min" and/or "max": source}, time-varying bounds in the input's unit
    inside its static range (``acstudy.limits``).
    """

    duration: float
    sample_time: float
    references: Mapping[str, SignalSource]
    disturbances: Mapping[str, SignalSource] = field(default_factory=dict)
    forced_inputs: Mapping[str, SignalSource] = field(default_factory=dict)
    noise_std: Mapping[str, float] = field(default_factory=dict)
    noise_seed: np.random.SeedSequence = field(default_factory=lambda: np.random.SeedSequence(0))
    initial: Mapping[str, float] | None = None
    wall_time_limit: float | None = None
    measured: tuple[str, ...] | None = None
    bias: Mapping[str, float] = field(default_factory=dict)
    clutch: SignalSource | None = None
    startup: StartupDecl | None = None
    limits: Mapping[str, Mapping[str, SignalSource]] = field(default_factory=dict)

    @property
    def times(self) -> np.ndarray:
        return np.arange(round(self.duration / self.sample_time) + 1) * self.sample_time


@dataclass
class RunTrace:
    """Every logged signal of one run: what a metric reads, and what traces/RUN.parquet stores.

    time: sample times t_k = k * sample_time (s), one row per logged sample (a failed run stops
    early). columns: "GROUP/NAME" -> array like ``time``, GROUP one of
    ``output`` (true plant output, every output), ``measurement`` (output through its sensor's
    lag, plus bias and noise: what the controller saw; the scenario's measured outputs only),
    ``reference`` (tracked outputs only), ``input`` (applied, after saturation, forcing and slew
    limit), ``command`` (what the controller asked; NaN while a clutch is released),
    ``input_max`` and ``input_min`` (the scenario's time-varying bounds, the sides it
    declares), ``disturbance``, ``internal`` (the controller's ``internal_signals``, estimator
    E's estimate X as ``internal/E.X``, with a clutch the loop's ``internal/clutch.engaged``),
    ``state`` (true plant states that an estimator estimates); NAME is the plant's (or
    controller's) signal name.
    units: the same keys -> unit string (``units["output/pe"] == "Pa"``). tracked: outputs with
    a reference, in the order the controller got them; inputs, outputs: the plant's names.
    sample_time: s; controller_seconds: wall time (s) in the estimators' updates and the
    controller's step, applied and internals, with the checks and saturation of what they
    return; controller_steps: number of controller calls; plant_seconds: wall time (s) in the
    plant simulator's advance, outputs and internals from one sample to the next (the rest of
    a run's wall time is the loop's own). roles: the plant's ``SignalRoles`` (what the energy
    and safety metrics and the displays read). ``column(group, name)`` reads one column.
    """

    time: np.ndarray
    columns: dict[str, np.ndarray]
    units: dict[str, str]
    tracked: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    sample_time: float
    controller_seconds: float = 0.0
    controller_steps: int = 0
    plant_seconds: float = 0.0
    roles: SignalRoles = field(default_factory=SignalRoles)

    def column(self, group: str, name: str) -> np.ndarray:
        return self.columns[f"{group}/{name}"]


@dataclass
class RunOutcome:
    trace: RunTrace
    status: str  # "ok" or "failed"
    reason: str | None = None
    failed_at: float | None = None


class RunFailure(RuntimeError):
    """A run cannot go on; ``time`` is the simulation time (s) it stopped at."""

    def __init__(self, message: str, time: float | None):
        super().__init__(message)
        self.time = time


def initial_point(plant: Plant, setup: RunSetup) -> OperatingPoint:
    """Trim at the declared initial targets, or at the references and forced inputs at t = 0."""
    disturbances = {name: float(source(0.0)) for name, source in setup.disturbances.items()}
    if setup.initial is not None:
        targets = dict(setup.initial)
    else:
        targets = {name: float(s(0.0)) for name, s in setup.references.items()}
        targets.update({name: float(s(0.0)) for name, s in setup.forced_inputs.items()})
    try:
        return plant.trim(targets, disturbances)
    except PlantError as exc:
        raise RunFailure(f"cannot trim the initial point {targets}: {exc}", 0.0) from exc


def simulate(plant: Plant, controller: Controller, setup: RunSetup, point: OperatingPoint,
             estimators: Mapping[str, Estimator] | None = None) -> RunOutcome:
    """Run the closed loop from ``point``; a failure keeps the trace up to the failing sample.

    estimators: name -> estimator, updated each sample; the controller's ``step`` then gets
    ``estimates=`` (name -> values). Shapes are checked as the run goes (RunFailure names the
    component and what it returned). The controller and the estimators get their own copies of
    the measurements and the applied inputs; the references (and their preview) are read-only
    views. BLAS runs on one thread during the run: a sample's matrices are small, and waking
    OpenBLAS's threads for them costs more than they save (paper-global-tracking's smc run:
    384x real time with the default threads, 665x with one; measured in benchmarks/bench_smc.py).
    The objects alive before the run are left out of the garbage collector's scans during it
    (:func:`_older_objects_frozen`).
    """
    with threadpool_limits(limits=1, user_api="blas"), _older_objects_frozen():
        return _simulate(plant, controller, setup, point, estimators)


@contextmanager
def _older_objects_frozen() -> Iterator[None]:
    """The block with the objects alive at its start in the collector's permanent generation
    (``gc.freeze``), not scanned by its collections; those of the objects made inside run as
    usual. A full collection over the objects a study's process holds (about 165 000) took
    100 ms and fell in one closed-loop run of three: 11 us per sample of a 900 s run at 0.1 s,
    2200x real time instead of 2950x (smc on paper-global-tracking, measured). Nothing is
    frozen when the caller froze objects itself (its freeze is left as it is)."""
    if gc.get_freeze_count():
        yield
        return
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


def _simulate(plant: Plant, controller: Controller, setup: RunSetup, point: OperatingPoint,
              estimators: Mapping[str, Estimator] | None) -> RunOutcome:
    signals = plant.signals
    times = setup.times
    n = len(times)
    outputs, inputs = signals.names("outputs"), signals.names("inputs")
    measure = Measurements(signals, setup.measured, setup.noise_std,  # MeasurementError
                           setup.bias, setup.sample_time)
    measured_names = measure.names
    preview = int(getattr(controller, "preview", 0) or 0)
    estimators = dict(estimators or {})
    estimate_signals = [(f"{e}.{s.name}", s) for e, est in estimators.items()
                        for s in est.estimates]
    state_names = signals.names("states")
    true_states = [name for name in dict.fromkeys(s.name for _, s in estimate_signals)
                   if name in state_names]
    true_state_index = np.array([state_names.index(name) for name in true_states], dtype=np.intp)
    tracked = tuple(setup.references)
    references = np.column_stack([setup.references[r](times) for r in tracked]) \
        if tracked else np.zeros((n, 0))
    # the preview of sample k is rows k+1..k+preview, the last reference repeated past the end
    padded = np.concatenate([references, np.repeat(references[-1:], preview, axis=0)])
    padded.flags.writeable = False
    disturbances = np.tile(signals.nominal_disturbances(), (n, 1))
    for name, source in setup.disturbances.items():
        disturbances[:, signals.index("disturbances", name)] = source(times)
    disturbance_rows = list(disturbances)  # row views, indexed at every sample
    reference_rows = list(padded[:n])      # read-only row views
    forced = [(signals.index("inputs", name), source(times).tolist())
              for name, source in setup.forced_inputs.items()]
    noise_rows = gaussian_noise(measure.noise_std, n, setup.noise_seed).tolist()
    lower_rows, upper_rows, bound_columns = input_bounds(signals, setup.limits, times)
    lower_lists, upper_lists = lower_rows.tolist(), upper_rows.tolist()  # one list per sample
    lower_rows, upper_rows = list(lower_rows), list(upper_rows)  # row views, one per sample
    slew = np.array([s.slew for s in signals.inputs], dtype=float) * setup.sample_time
    slewed = bool(np.isfinite(slew).any())  # else the step is skipped: no cost, same traces
    plant_internal = tuple(signals.internal)
    clutch = None if signals.roles.clutch is None and setup.clutch is None and \
        setup.startup is None else Engagement(signals, setup.clutch, times, setup.startup,
                                              tracked, measured_names)  # ClutchError
    engaged = True
    internal_signals = tuple(controller.internal_signals) + tuple(
        s for _, s in estimate_signals) + plant_internal + (() if clutch is None else (ENGAGED,))
    internal_names = tuple(s.name for s in controller.internal_signals) + \
        tuple(name for name, _ in estimate_signals) + \
        tuple(f"plant.{s.name}" for s in plant_internal) + \
        (() if clutch is None else (ENGAGED.name,))
    n_internal = len(controller.internal_signals)
    # where each estimator's estimates and the plant's internals go in the internal row
    slots, start = [], n_internal
    for name, estimator in estimators.items():
        size = len(estimator.estimates)
        slots.append((name, estimator, size, tuple(s.name for s in estimator.estimates),
                      slice(start, start + size)))
        start += size
    plant_slot = slice(start, start + len(plant_internal))

    log = {group: np.full((n, size), np.nan) for group, size in (
        ("output", len(outputs)), ("measurement", len(measured_names)), ("input", len(inputs)),
        ("command", len(inputs)), ("internal", len(internal_names)),
        ("state", len(true_states)))}
    log_output, log_measurement, log_input, log_command, log_internal, log_state = (
        log[group] for group in ("output", "measurement", "input", "command", "internal",
                                 "state"))
    status, reason, failed_at, logged = "ok", None, None, 0
    controller_seconds = plant_seconds = 0.0
    clock = wallclock.perf_counter
    limit = setup.wall_time_limit
    started = clock()
    output_shape, command_shape, internal_shape = (len(outputs),), (len(inputs),), (n_internal,)
    try:
        outside = initial_outside(point, signals, setup.limits, lower_rows[0], upper_rows[0])
        if outside:
            raise RunFailure(outside, 0.0)
        simulator = plant.simulator(setup.sample_time)
        simulator.reset(point)
        controller.reset(point)
        for estimator in estimators.values():
            estimator.reset(point)
        y = np.asarray(simulator.outputs(point.inputs, disturbance_rows[0]), dtype=float)
        plant_values = _plant_internals(simulator, len(plant_internal), 0.0)
        u = np.array(point.inputs, dtype=float)
        step = controller.step
        for k, t in enumerate(times.tolist()):
            if y.shape != output_shape:
                _check_shape(y, len(outputs), "plant outputs", t)
            output_values = y.tolist()
            if not math.isfinite(sum(output_values)):
                _check_finite(y, outputs, "output", t)
            measured_values = measure.values(output_values, noise_rows[k])
            measured = np.array(measured_values, dtype=float)
            log_output[k] = y
            log_measurement[k] = measured
            tick = clock()
            if clutch is not None:
                if clutch.update(k, plant_values, measured_values):
                    _restart(clutch.restart_point(simulator.state, u, disturbance_rows[k], y,
                                                  measured_names, measured),
                             controller, estimators, t)
                clutch.ramp(padded, k, y, measured_names, measured)
                engaged = clutch.engaged
                log_internal[k, -1] = clutch.level
            estimates = {}
            for name, estimator, size, names, slot in slots if engaged else ():
                try:
                    values = np.asarray(estimator.update(t, measured.copy(), u.copy()),
                                        dtype=float)
                except Exception as exc:
                    raise RunFailure(f"estimator {name!r} raised {type(exc).__name__}: {exc}",
                                     t) from exc
                if values.shape != (size,):
                    _check_shape(values, size, f"estimator {name!r} estimates", t)
                if not math.isfinite(sum(values.tolist())):
                    _check_finite(values, names, f"estimator {name!r} estimate", t)
                estimates[name] = values
                log_internal[k, slot] = values
            try:
                extra = {}
                if estimators:
                    extra["estimates"] = estimates
                if preview:
                    extra["preview"] = padded[k + 1:k + 1 + preview]
                command = np.asarray(step(t, measured, reference_rows[k], **extra),
                                     dtype=float) if engaged else clutch.held(u)
                if command.shape != command_shape:
                    _check_shape(command, len(inputs), "controller command", t, inputs)
                command_values = command.tolist()
                if not math.isfinite(sum(command_values)):
                    _check_finite(command, inputs, "controller command", t)
                previous = u  # saturated (a command inside its bounds as it is: cheaper)
                u = command.copy() if all(lo <= c <= hi for c, lo, hi in zip(
                    command_values, lower_lists[k], upper_lists[k])) else \
                    command.clip(lower_rows[k], upper_rows[k])
                for index, series in forced:
                    u[index] = series[k]
                if slewed:  # between the previous input and this one
                    u = u.clip(previous - slew, previous + slew)
                if engaged:
                    controller.applied(u.copy())
                else:
                    command = np.full(len(inputs), np.nan)
                    if clutch.stopped:
                        u[clutch.input] = 0.0
                internal = np.asarray(controller.internals(), dtype=float)
                if internal.shape != internal_shape:
                    _check_shape(internal, n_internal, "controller internals()", t)
            except RunFailure:
                raise
            except Exception as exc:
                raise RunFailure(f"controller raised {type(exc).__name__}: {exc}", t) from exc
            controller_seconds += clock() - tick
            log_command[k] = command
            log_input[k] = u
            if n_internal:
                log_internal[k, :n_internal] = internal
            if plant_internal:
                log_internal[k, plant_slot] = plant_values
            if true_states:
                log_state[k] = np.asarray(simulator.state, dtype=float)[true_state_index]
            logged = k + 1
            if k + 1 < n:
                tick = clock()
                try:
                    simulator.advance(u, disturbance_rows[k])
                    y = np.asarray(simulator.outputs(u, disturbance_rows[k + 1]), dtype=float)
                    if plant_internal:
                        plant_values = _plant_internals(simulator, len(plant_internal), t)
                except PlantError as exc:
                    raise RunFailure(f"plant failed: {exc}",
                                     exc.time if exc.time is not None else t) from exc
                plant_seconds += clock() - tick
            if limit is not None and clock() - started > limit:
                raise RunFailure(f"wall-time limit of {limit} s exceeded", t)
    except RunFailure as exc:
        status, reason, failed_at = "failed", str(exc), exc.time
    columns = {}
    units = {}
    for group, names, values, sigs in (
            ("output", outputs, log_output, signals.outputs),
            ("measurement", measured_names, log_measurement,
             [signals.outputs[signals.index("outputs", name)] for name in measured_names]),
            ("input", inputs, log_input, signals.inputs),
            ("command", inputs, log_command, signals.inputs),
            ("disturbance", signals.names("disturbances"), disturbances, signals.disturbances),
            ("internal", internal_names, log_internal, internal_signals),
            ("state", true_states, log_state,
             [signals.states[i] for i in true_state_index])):
        for j, (name, sig) in enumerate(zip(names, sigs)):
            columns[f"{group}/{name}"] = values[:logged, j]
            units[f"{group}/{name}"] = sig.unit
    for j, name in enumerate(tracked):
        columns[f"reference/{name}"] = padded[:logged, j]  # as the controller got them
        units[f"reference/{name}"] = units[f"output/{name}"]
    for column, values in bound_columns.items():
        columns[column] = values[:logged]
        units[column] = units[f"input/{column.split('/', 1)[1]}"]
    trace = RunTrace(times[:logged], columns, units, tracked, inputs, outputs,
                     setup.sample_time, controller_seconds, logged, plant_seconds, signals.roles)
    return RunOutcome(trace, status, reason, failed_at)


def _restart(point: OperatingPoint, controller: Controller,
             estimators: Mapping[str, Estimator], t: float) -> None:
    """The estimators and the controller reset at the restart point (``acstudy.clutch``)."""
    for name, estimator in estimators.items():
        try:
            estimator.reset(point)
        except Exception as exc:
            raise RunFailure(f"estimator {name!r} raised {type(exc).__name__} at the restart: "
                             f"{exc}", t) from exc
    try:
        controller.reset(point)
    except Exception as exc:
        raise RunFailure(f"controller raised {type(exc).__name__} at the restart: {exc}",
                         t) from exc
def _plant_internals(simulator, size: int, t: float) -> np.ndarray:
    """The simulator's internal signals (mode, events) over the last sample."""
    if not size:
        return np.zeros(0)
    values = np.asarray(simulator.internals(), dtype=float)
    _check_shape(values, size, "plant simulator internals()", t)
    return values


def _check_shape(values: np.ndarray, size: int, what: str, t: float,
                 names: tuple[str, ...] = ()) -> None:
    if values.shape != (size,):
        per = f": one value per {', '.join(names)}" if names else ""
        raise RunFailure(f"{what} has shape {values.shape}, expected ({size},) at t = {t:g} s"
                         f"{per}", t)


def _check_finite(values: np.ndarray, names: tuple[str, ...], what: str, t: float) -> None:
    """RunFailure naming the non-finite entries of ``values``, if any (the loop calls it when
    their sum is not finite)."""
    bad = [name for name, v in zip(names, values.tolist()) if not math.isfinite(v)]
    if bad:
        raise RunFailure(f"non-finite {what} {', '.join(bad)} at t = {t:g} s", t)
