"""The component contract: signals, operating points, and the Plant / ModelBuilder / Controller
protocols that plugins implement.

Conventions (as in python-control): continuous time, state-space form
``dx/dt = A dx + B du + Bd dd``, ``dy = C dx + D du + Dd dd`` about an operating point; arrays are
numpy float64; vectors follow the order of the plant's declared signals. Units are SI (Pa, K,
kg/s, W, s) except the actuators' conventional units (compressor speed in rpm, valve opening in %).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from acstudy.partition import SwitchingPartition
from acstudy.plantsignals import (  # noqa: F401  (the plant's declarations, re-exported here)
    Clutch, DerivedMeasurement, Parameter, PlantSignals, SafetyBound, Sensor, Signal,
    SignalRoles)


@dataclass(frozen=True, eq=False)
class OperatingPoint:
    """A plant state with the inputs and disturbances that hold it, and the outputs there.

    mode: the plant's discrete mode at the point (one of ``signals.modes``), None for a
    single-mode plant.

    Modes and the state vector: a plant with several modes keeps ONE state vector
    (``signals.states``) across all of them; a mode only selects the dynamics (and may leave
    some states frozen, e.g. the length of a zone that does not exist in that mode). A switch
    maps the state with the plant's own reset rule inside ``advance``. Its ``linearize`` gives
    the Jacobians of the point's mode (``Linearization.mode``). The "jacobian-grid" builder
    trims each grid point without a mode (the plant picks the mode its equilibrium falls in)
    and linearizes there, so each local model belongs to the mode that holds at its point; a
    grid whose box crosses a mode boundary interpolates across it, so build one grid per mode
    over a box inside that mode's region.
    """

    signals: PlantSignals
    state: np.ndarray
    inputs: np.ndarray
    disturbances: np.ndarray
    outputs: np.ndarray
    mode: str | None = None

    def __getitem__(self, name: str) -> float:
        for kind, values in (("outputs", self.outputs), ("inputs", self.inputs),
                             ("disturbances", self.disturbances), ("states", self.state)):
            if name in self.signals.names(kind):
                return float(values[self.signals.index(kind, name)])
        raise KeyError(f"operating point has no signal {name!r}")


@dataclass(frozen=True, eq=False)
class Linearization:
    """Jacobian linearization about ``point`` in the coordinates ``states``.

    ``states`` may differ from the plant's full state (e.g. a charge-preserving reduced
    coordinate); it is the same at every operating point of one plant. ``E`` is the descriptor
    matrix (``E dx/dt = A dx + ...``) when the plant is a descriptor system, else None.

    ``horizon``: None for the Jacobians themselves (exact to first order, so the responses
    agree from the first sample on); for an approximate linearization (a dead time by a Pade
    approximant, a truncated fast mode) the window (t_start, t_end), s, over which its
    zero-order-hold step responses are meant to match the plant's (``acstudy.testing``'s
    linearize check compares there).
    """

    point: OperatingPoint
    states: tuple[Signal, ...]
    A: np.ndarray
    B: np.ndarray
    Bd: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Dd: np.ndarray
    E: np.ndarray | None = None
    mode: str | None = None
    horizon: tuple[float, float] | None = None

    def to_statespace(self):
        """The linearization as a continuous-time python-control ``StateSpace`` in deviations
        from ``point``: inputs the plant's inputs then its disturbances ([B Bd], [D Dd]),
        outputs the plant's outputs, states ``states``, each named as the signal (units as
        declared). A descriptor form is solved for dx/dt (E^-1 A, E^-1 [B Bd]); ValueError
        when E is singular (an algebraic part python-control cannot hold)."""
        import control  # python-control: imported when converting only
        signals = self.point.signals
        A = np.asarray(self.A, dtype=float)
        B = np.hstack([np.asarray(self.B, dtype=float).reshape(len(A), -1),
                       np.asarray(self.Bd, dtype=float).reshape(len(A), -1)])
        if self.E is not None:
            E = np.asarray(self.E, dtype=float)
            if np.linalg.matrix_rank(E) < len(E):
                raise ValueError("Linearization.to_statespace: the descriptor matrix E is "
                                 "singular; python-control has no descriptor systems")
            A, B = np.linalg.solve(E, A), np.linalg.solve(E, B)
        C = np.asarray(self.C, dtype=float).reshape(-1, len(A))
        D = np.hstack([np.asarray(self.D, dtype=float).reshape(len(C), -1),
                       np.asarray(self.Dd, dtype=float).reshape(len(C), -1)])
        return control.StateSpace(
            A, B, C, D, inputs=list(signals.names("inputs") + signals.names("disturbances")),
            outputs=list(signals.names("outputs")), states=[s.name for s in self.states])


class PlantError(RuntimeError):
    """A plant cannot do what was asked (unreachable trim target, integrator failure).

    ``time`` (s, simulation time) and ``state`` are given when the failure happened in a run.
    """

    def __init__(self, message: str, *, time: float | None = None,
                 state: np.ndarray | None = None):
        super().__init__(message)
        self.time = time
        self.state = state


@runtime_checkable
class PlantSimulator(Protocol):
    """Advances one plant instance over fixed sample intervals (zero-order-hold inputs)."""

    sample_time: float

    def reset(self, point: OperatingPoint) -> None:
        """Start from ``point.state``."""

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        """Integrate over one sample interval holding ``inputs`` and ``disturbances``.

        Raises PlantError on integrator failure.
        """

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        """Outputs at the current state with the given inputs and disturbances."""

    @property
    def state(self) -> np.ndarray:
        """The current state vector."""

    # A plant with ``signals.internal`` signals also offers ``internals() -> np.ndarray``: their
    # values over the last sample (active mode index, 1.0 when an event happened inside it),
    # read after each ``advance``; the trace logs them as ``internal/plant.NAME``.


@runtime_checkable
class Plant(Protocol):
    """A controlled process. ``signals.inputs`` carry the actuator limits and slews,
    ``signals.sensors`` the sensors' noise and lags."""

    signals: PlantSignals

    def trim(self, targets: Mapping[str, float],
             disturbances: Mapping[str, float] | None = None) -> OperatingPoint:
        """Equilibrium with the named inputs/outputs held at ``targets``.

        ``targets`` has as many entries as the plant has inputs (e.g. ``{"Nc": 1500, "SH": 5}``
        or ``{"pe": 2e5, "SH": 5}``); unnamed disturbances take their nominal values.
        Raises PlantError naming the target when it is unreachable. A plant with modes takes a
        keyword ``mode`` (None: the mode its equilibrium falls in) and raises PlantError when
        the equilibrium is not in the requested mode.
        """

    def linearize(self, point: OperatingPoint) -> Linearization:
        """Jacobian linearization at ``point``."""

    def simulator(self, sample_time: float) -> PlantSimulator:
        """A fresh simulator advancing by ``sample_time`` seconds per call."""


@runtime_checkable
class ParametricPlant(Protocol):
    """Capability of a plant whose ``signals.parameters`` may vary from run to run."""

    def with_parameters(self, values: Mapping[str, float]) -> Plant:
        """The same plant with the named parameters at ``values`` (the others nominal), sharing
        this plant's compiled code: N variants cost N trims, not N builds. PlantError for a
        name the plant does not declare or a value outside the parameter's bounds."""


@runtime_checkable
class DesignModel(Protocol):
    """A built design model (grid LPV, TP polytope, ...). Saved without pickle."""

    def save(self, directory: Path) -> None:
        """Write the model into ``directory`` (npz + json)."""


@runtime_checkable
class LpvGridModel(Protocol):
    """Capability of a design model that is an LPV system over a box of scheduling signals
    (e.g. "jacobian-grid"): dx/dt = A(p) x + B(p) u + Bd(p) d, y = C(p) x + D(p) u + Dd(p) d.

    names: the scheduling signals (plant output names); bounds: name -> (lower, upper);
    *_names: the model's signal names in vector order; E: None, or the descriptor matrices
    (a model in descriptor form); ``evaluate(p)`` gives the frozen system at p (one value per
    name) with fields A, B, Bd, C, D, Dd (Bd/Dd None without disturbances).
    """

    names: tuple[str, ...]
    bounds: Mapping[str, tuple[float, float]]
    state_names: tuple[str, ...]
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    disturbance_names: tuple[str, ...]
    E: np.ndarray | None

    def evaluate(self, p) -> object: ...


@runtime_checkable
class PolytopicModel(Protocol):
    """Capability of a design model that is a convex polytope of LTI vertex systems (e.g.
    "tp-polytope"): S(p) = sum_r w_r(p) S_r.

    vertices: the vertex systems (fields as ``LpvGridModel.evaluate``); n_vertices;
    ``weights(p)``: the convex weights at p (nonnegative, sum 1); ``vertex_index(r)``: the
    vertex's multi-index; source: the LpvGridModel the polytope was built from.
    """

    vertices: list
    n_vertices: int
    source: LpvGridModel

    def weights(self, p) -> np.ndarray: ...

    def vertex_index(self, r: int) -> tuple[int, ...]: ...


@runtime_checkable
class TrimScaledModel(Protocol):
    """Capability of a design model built from trim points: ``typical_variation()`` gives
    signal name -> its typical variation over the trim points (a scaling, signal unit)."""

    def typical_variation(self) -> dict[str, float]: ...


@runtime_checkable
class ReportingModel(Protocol):
    """Optional capability of a design model: a part of the study report."""

    def report(self, directory: Path) -> str:
        """Markdown; may write png files into ``directory`` and link them relatively."""


@runtime_checkable
class DesignSummary(Protocol):
    """Optional capability of a controller: figures of its design (e.g. gamma), recorded with
    each run (after it, so a design made at the operating point exists) and tabulated in the
    report."""

    def design_summary(self) -> dict[str, float]: ...


@runtime_checkable
class SwitchingController(Protocol):
    """Optional capability of a controller that switches between modes (logging the active one,
    1-based, as internal signal ``mode``): the partition of its scheduling box (per mode a box,
    and the switching thresholds), recorded with each run; the report draws the mode sequence
    on it."""

    def switching_partition(self) -> SwitchingPartition: ...


@dataclass(frozen=True)
class BuildContext:
    """What a model builder gets: the plant and the design models it referenced (by ModelRef)."""

    plant: Plant
    models: Mapping[str, DesignModel]


@runtime_checkable
class ModelBuilder(Protocol):
    """Builds a design model; ``load`` reads back what ``DesignModel.save`` wrote.

    A built model may also offer ``report(directory: Path) -> str``: markdown for the study
    report (it may write png files into ``directory`` and link them relatively).
    """

    def build(self, context: BuildContext) -> DesignModel: ...

    def load(self, directory: Path) -> DesignModel: ...


DesignCache = Callable[[Callable[[], dict[str, np.ndarray]]], dict[str, np.ndarray]]
"""``design_cache(build)`` returns ``build()``'s dict of numpy arrays, stored on disk by the
runner and reused while the component's declaration, its models, the operating point and the
code are unchanged."""


def _no_cache(build: Callable[[], dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    return build()


@runtime_checkable
class Estimator(Protocol):
    """A sampled-data state estimator (observer, Kalman filter) with its own state.

    Designed by its factory at ``EstimatorContext.point``; at run time the runner calls, at each
    sample t_k and before the controller's ``step``::

        estimates_k = update(t_k, measurements_k, inputs_{k-1})

    measurements: the measured outputs (noisy), in ``EstimatorContext.measured`` order;
    inputs: the plant inputs applied over the last sample [t_{k-1}, t_k) (at k = 0, the inputs
    of the operating point given to ``reset``), in ``signals.inputs`` order. It returns
    x_hat(t_k | y_0..y_k): one value per entry of ``estimates``, in their units. An estimate that
    carries the name of a plant state, output or disturbance estimates that signal (the trace
    logs it next to the true value); others (e.g. an input-disturbance state) are named freely.
    """

    estimates: tuple[Signal, ...]

    def reset(self, point: OperatingPoint) -> None:
        """Start at ``point`` (its state, inputs and disturbances are the prior mean)."""

    def update(self, t: float, measurements: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Fold in one sample; the estimates at ``t`` (s)."""


@dataclass(frozen=True)
class EstimatorContext:
    """What an estimator factory gets; the factory designs at ``point``.

    plant, signals: as for controllers; measured: the names of the measurement vector
    ``update`` receives (the measured outputs of the run); noise_std: measured name ->
    standard deviation of its measurement noise (output unit, 0 where the scenario adds none);
    models: the design models named by ModelRef fields of the estimator's params;
    point: the run's initial operating point (the design point); sample_time: s.
    """

    plant: Plant
    signals: PlantSignals
    measured: tuple[str, ...]
    noise_std: Mapping[str, float]
    models: Mapping[str, DesignModel]
    point: OperatingPoint
    sample_time: float
    design_cache: DesignCache = field(default=_no_cache)


@dataclass(frozen=True)
class ControllerContext:
    """What a controller factory gets.

    plant: the plant (for trim/linearize during design); signals: its signal names and limits
    (with the inputs' slews and the sensors' lags: ``slew_limits()``,
    ``sensor_time_constants()``, which the runner applies whatever the controller does);
    tracked: the output names that have references, in the order of ``references`` in ``step``;
    models: the design models referenced by ModelRef fields of the controller's params;
    sample_time: s; design_cache: see ``DesignCache``;
    measured: the names of the ``measurements`` vector ``step`` receives (default: every plant
    output); point: the run's initial operating point, where a controller that designs at the
    operating point designs (None when unknown); estimators: the estimators named by
    EstimatorRef fields of the controller's params, designed at ``point`` (the runner updates
    them; the controller only reads their ``estimates`` declaration).
    """

    plant: Plant
    signals: PlantSignals
    tracked: tuple[str, ...]
    models: Mapping[str, DesignModel]
    sample_time: float
    design_cache: DesignCache = field(default=_no_cache)
    measured: tuple[str, ...] | None = None
    point: OperatingPoint | None = None
    estimators: Mapping[str, Estimator] = field(default_factory=dict)

    def __post_init__(self):
        if self.measured is None:
            object.__setattr__(self, "measured", self.signals.names("outputs"))


@runtime_checkable
class Controller(Protocol):
    """A sampled-data controller with its own state.

    ``internal_signals`` names what ``internals()`` returns (scheduling weights, active mode).
    A controller may also offer ``design_summary() -> dict[str, float]``: figures of its design
    (e.g. gamma), recorded with each run and tabulated in the study report.
    """

    internal_signals: tuple[Signal, ...]

    def reset(self, point: OperatingPoint) -> None:
        """Start bumplessly at ``point`` (its inputs are the inputs applied before t = 0)."""

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray) -> np.ndarray:
        """Inputs to apply from ``t`` for one sample.

        measurements: the measured outputs (noisy), in ``ControllerContext.measured`` order;
        references: one per ``tracked`` output. A controller whose context has estimators is
        called with a keyword ``estimates``: estimator name -> its values at ``t`` (in the order
        of that estimator's ``estimates``). A controller with an attribute ``preview = P > 0``
        is called with a keyword ``preview``: the references at the next P samples, shape
        (P, len(tracked)) (the last reference repeats past the end of the run).
        """

    def applied(self, inputs: np.ndarray) -> None:
        """Told the inputs actually applied after the runner's saturation, forcing and slew
        limit (anti-windup)."""

    def internals(self) -> np.ndarray:
        """Current values of ``internal_signals``."""

