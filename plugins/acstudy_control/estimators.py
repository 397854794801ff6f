"""Estimators "kalman" and "ukf": filterpy Kalman filters that estimate a plant's states,
integrating disturbances (offset-free) and outputs such as the scheduling signals (pe, SH).

Both filter the same augmented state about the run's initial operating point (x0, u0, y0):
``z = [xi; delta]`` with ``x = x0 + S xi`` (S = diag |x0|, 1 where x0 is 0: every state is
estimated relative to its operating value) and ``delta`` the disturbance states:

- ``disturbance_model = "output"``: one per used measurement, added to it (y = ... + delta);
- ``disturbance_model = "input"``: one per plant input, added to it (u_eff = u + delta).

Disturbances are random walks. Process noise is white with intensity ``state_noise`` (state
unit/sqrt(s)) on the state derivatives and ``disturbance_noise`` (unit/sqrt(s)) on the
disturbances, discretized exactly at the sample time (Van Loan); R = diag(measurement_noise^2).
With input disturbances, ``disturbance_steps`` adds the intensity of stated plant-disturbance
steps: for steps of plant disturbance j of at most ``size`` at least ``interval`` apart on
average, input disturbance i gets sum_j g_ij^2 size_j^2 / interval_j (added to its
disturbance_noise^2), g_j the input offset with the same steady-state effect on the used
measurements as a unit step of j (the design model's DC gains, least squares where there are
more measurements than inputs). Such steps are a compound-Poisson process whose variance grows
at size^2 / interval per second, as the random walk's does. The input disturbances stay
independent: a rank-one covariance in the direction g would commit the filter to the design
model's direction of the disturbance.
The filter starts in its steady state at the operating point: P0 is the stationary prior
covariance (discrete algebraic Riccati equation).

Per sample k the estimator gets y_k (the measurements) and the inputs applied over the previous
interval: it predicts with those inputs (not at k = 0), then updates with y_k; where an output has
direct feedthrough, the update uses the previous inputs (the new ones are not yet known).

- "kalman": a linear Kalman filter (``filterpy.kalman.KalmanFilter``) on a design model at the
  operating point: a grid LPV model evaluated there, or the plant's own linearization; ZOH.
- "ukf" (:mod:`acstudy_control.ukf`): an unscented Kalman filter on the local-model network
  of a trimmed grid model.
- "ekf" (:mod:`acstudy_control.ekf`): an extended Kalman filter on the same network.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from filterpy.common import van_loan_discretization
from filterpy.kalman import KalmanFilter
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

from acstudy import (DisturbanceRef, EstimatorContext, InputRef, LpvGridModel, ModelRef,
                     OperatingPoint, OutputRef, Plant, Signal, TrimScaledModel)


class DisturbanceSteps(BaseModel):
    model_config = ConfigDict(extra="forbid")
    size: PositiveFloat = Field(description="Largest step of the plant disturbance, its unit.")
    interval: PositiveFloat = Field(description="Shortest mean time between its steps, s.")


class KalmanParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    model: ModelRef[LpvGridModel] | None = Field(
        None, description="A grid LPV design model (e.g. jacobian-grid) evaluated at the "
                          "operating point; none: the plant's linearization there.")
    measurements: list[OutputRef] | None = Field(
        None, description="Measured outputs the filter uses (default: every measured output).")
    outputs: list[OutputRef] | None = Field(
        None, description="Outputs to estimate, e.g. the scheduling signals (default: the "
                          "used measurements).")
    disturbance_model: Literal["output", "input"] = Field(
        "output", description='Integrating disturbances on each used measurement ("output") '
                              'or on each plant input ("input").')
    measurement_noise: dict[OutputRef, PositiveFloat] = Field(
        default_factory=dict, description="Standard deviation per used measurement, output "
                                          "unit (default: the plant's sensor noise).")
    state_noise: dict[str, PositiveFloat] = Field(
        default_factory=dict, description="Process-noise intensity per state, state unit / "
                                          "sqrt(s).")
    state_noise_fraction: PositiveFloat = Field(
        1e-4, description="Intensity of the states not in state_noise: this fraction of the "
                          "state's operating value (1 where that is 0) per sqrt(s).")
    disturbance_noise: dict[OutputRef | InputRef, PositiveFloat] = Field(
        default_factory=dict, description="Random-walk intensity per disturbance (named by its "
                                          "output or input), unit / sqrt(s).")
    disturbance_bandwidth: PositiveFloat = Field(
        1.0, description="Default disturbance intensities: an output disturbance follows an "
                         "offset at about this bandwidth, rad/s (noise std x sqrt(Ts) x "
                         "bandwidth); an input disturbance gets 1 % of |u0| (1 where 0) x "
                         "bandwidth.")
    disturbance_steps: dict[DisturbanceRef, DisturbanceSteps] = Field(
        default_factory=dict, description='disturbance_model = "input": plant disturbances '
                                          'whose stated steps the input disturbances follow, '
                                          'e.g. m_ea = { size = 0.03, interval = 50 }: input '
                                          'disturbance i gets the intensity |g_i| size / '
                                          'sqrt(interval), g the input offset with the '
                                          'steady-state effect of a unit step.')


class UkfParams(KalmanParams):
    model: ModelRef[LpvGridModel, TrimScaledModel] = Field(
        description="A trimmed grid model (jacobian-grid): its trim points and Jacobians form "
                    "the process model.")
    alpha: PositiveFloat = Field(0.5, description="Sigma-point spread (Merwe).")
    beta: float = Field(2.0, description="Prior-distribution parameter (2: Gaussian).")
    kappa: float = Field(0.0, description="Secondary scaling parameter.")


class EkfParams(KalmanParams):
    model: ModelRef[LpvGridModel, TrimScaledModel] = Field(
        description="A trimmed grid model (jacobian-grid): its trim points and Jacobians form "
                    "the process model.")
    validity: dict[OutputRef, tuple[float, float]] | None = Field(
        None, description="Scheduling output -> [low, high], output unit: where the model "
        "holds. While a measured one is outside, the filter is off (estimates: measured "
        "outputs as read, the rest at the trim clipped to the grid) and it restarts from the "
        "trim at the measured point when they are all back (acstudy_control.ekf). None: it "
        "runs everywhere.")


@dataclass(frozen=True)
class AugmentedModel:
    """The discrete filter model about one operating point (see module docstring).

    x0 (linearization states), u0, y0 (every model output): operating values; scale: S;
    F, G: z+ = F z + G (u - u0); H, J: used measurements y_m - y0_m = H z + J (u - u0);
    He, Je: estimated outputs likewise; Q, R: noise covariances; P0: stationary prior.
    """

    states: tuple[str, ...]
    disturbances: tuple[str, ...]
    x0: np.ndarray
    u0: np.ndarray
    y0: np.ndarray
    scale: np.ndarray
    F: np.ndarray
    G: np.ndarray
    H: np.ndarray
    J: np.ndarray
    He: np.ndarray
    Je: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P0: np.ndarray


@dataclass(frozen=True)
class Layout:
    """Which outputs a filter uses and estimates (indices into the model's outputs)."""

    measured: tuple[str, ...]      # the measurement vector the estimator receives, in order
    used: tuple[str, ...]          # the measurements the filter uses
    estimated: tuple[str, ...]     # the outputs it estimates


def layout(params: KalmanParams, measured: Sequence[str], model_outputs: Sequence[str]) -> Layout:
    measured = tuple(measured)
    used = tuple(params.measurements) if params.measurements is not None else measured
    unknown = [name for name in used if name not in measured]
    if unknown:
        raise ValueError(f"measurements {unknown} are not measured outputs (measured: "
                         f"{', '.join(measured)})")
    estimated = tuple(params.outputs) if params.outputs is not None else used
    missing = [name for name in set(used) | set(estimated) if name not in model_outputs]
    if missing:
        raise ValueError(f"outputs {sorted(missing)} are not outputs of the design model "
                         f"({', '.join(model_outputs)})")
    return Layout(measured, used, estimated)


def augmented_model(params: KalmanParams, lay: Layout, state_names: Sequence[str],
                    input_names: Sequence[str], output_names: Sequence[str],
                    x0: np.ndarray, u0: np.ndarray, y0: np.ndarray,
                    A, B, C, D, ts: float, noise: dict[str, float],
                    disturbances: tuple | None = None) -> AugmentedModel:
    """The filter model of the continuous linearization (A, B, C, D) at (x0, u0, y0);
    disturbances: (names, Bd, Dd) of the plant disturbances, for ``disturbance_steps``."""
    n, m = A.shape[0], B.shape[1]
    scale = np.where(np.abs(x0) > 0, np.abs(x0), 1.0)
    rows = [list(output_names).index(name) for name in lay.used]
    erows = [list(output_names).index(name) for name in lay.estimated]
    sigma = np.array([_noise(params, noise, name) for name in lay.used])
    if params.disturbance_model == "output":
        names = tuple(f"d_{name}" for name in lay.used)
        Bdist = np.zeros((n, len(rows)))
        Hdist = np.eye(len(rows))
        Hedist = np.array([[1.0 if e == u else 0.0 for u in lay.used] for e in lay.estimated])
        default = sigma * np.sqrt(ts) * params.disturbance_bandwidth
    else:
        names = tuple(f"d_{name}" for name in input_names)
        Bdist, Hdist, Hedist = B, D[rows], D[erows]
        default = np.where(np.abs(u0) > 0, 0.01 * np.abs(u0), 1.0) * params.disturbance_bandwidth
    nd = len(names)
    Ac = np.block([[A * (1 / scale)[:, None] * scale, Bdist / scale[:, None]],
                   [np.zeros((nd, n + nd))]])
    Bc = np.vstack([B / scale[:, None], np.zeros((nd, m))])
    F, G, *_ = cont2discrete((Ac, Bc, np.zeros((1, n + nd)), np.zeros((1, m))), ts, "zoh")
    _check_names(params.state_noise, state_names, "state_noise")
    _check_names(params.disturbance_noise, [name[2:] for name in names], "disturbance_noise")
    q_state = np.array([params.state_noise[name] / s if name in params.state_noise
                        else params.state_noise_fraction
                        for name, s in zip(state_names, scale)])
    q_dist = np.array([params.disturbance_noise.get(name[2:], value)
                       for name, value in zip(names, default)])
    q_dist = np.hypot(q_dist, step_intensity(params, rows, A, B, C, D, disturbances))
    _, Q = van_loan_discretization(Ac, np.diag(np.concatenate([q_state, q_dist])), ts)
    Q = (Q + Q.T) / 2
    H = np.hstack([C[rows] * scale, Hdist])
    He = np.hstack([C[erows] * scale, Hedist])
    R = np.diag(sigma ** 2)
    P0 = solve_discrete_are(F.T, H.T, Q, R)
    return AugmentedModel(tuple(state_names), names, x0, u0, y0, scale, F, G, H, D[rows], He,
                          D[erows], Q, R, (P0 + P0.T) / 2)


def step_intensity(params: KalmanParams, rows: list[int], A, B, C, D,
                   disturbances: tuple | None) -> np.ndarray | float:
    """Per input disturbance the intensity of the ``disturbance_steps``, input unit / sqrt(s)
    (0 without them; see the module docstring)."""
    steps = params.disturbance_steps
    if not steps:
        return 0.0
    if params.disturbance_model != "input":
        raise ValueError('disturbance_steps needs disturbance_model = "input"')
    names, Bd, Dd = disturbances if disturbances is not None else ((), None, None)
    unknown = sorted(set(steps) - set(names))
    if unknown:
        raise ValueError(f"disturbance_steps names {unknown} are not disturbances of the "
                         f"design model ({', '.join(names) or 'none'})")
    cols = [list(names).index(name) for name in steps]
    Gu = D[rows] - C[rows] @ np.linalg.solve(A, B)
    Gd = Dd[np.ix_(rows, cols)] - C[rows] @ np.linalg.solve(A, Bd[:, cols])
    g = np.linalg.lstsq(Gu, Gd, rcond=None)[0]
    rates = np.array([s.size ** 2 / s.interval for s in steps.values()])
    return np.sqrt(g ** 2 @ rates)


def _noise(params: KalmanParams, defaults: dict[str, float], name: str) -> float:
    value = params.measurement_noise.get(name, defaults.get(name))
    if value is None or not value > 0:
        raise ValueError(f"measurement_noise needs a standard deviation for {name!r} (the "
                         f"scenario adds no noise to it)")
    return float(value)


def _check_names(given: dict, names: Sequence[str], key: str) -> None:
    unknown = sorted(set(given) - set(names))
    if unknown:
        raise ValueError(f"{key} names {unknown} are not among {', '.join(names)}")


class _Filter:
    """Shared bookkeeping of both filters: the design, the estimates and their signals.

    Estimates, in order: the states (physical units) except those that are also estimated
    outputs, the disturbances, the estimated outputs (an output's estimate includes its
    disturbance, so for a state that is also an output, e.g. pe, the output's is given).
    """

    model: AugmentedModel
    layout: Layout

    def _declare(self, plant: Plant) -> None:
        units = {s.name: s.unit for kind in ("states", "inputs", "outputs")
                 for s in getattr(plant.signals, kind)}
        m, lay = self.model, self.layout
        self._keep = [i for i, name in enumerate(m.states) if name not in lay.estimated]
        self._used = [lay.measured.index(name) for name in lay.used]
        self.estimates = tuple(
            [Signal(m.states[i], units.get(m.states[i], ""), "estimated state")
             for i in self._keep]
            + [Signal(name, units.get(name[2:], ""), f"estimated {self.params.disturbance_model} "
                      f"disturbance on {name[2:]}") for name in m.disturbances]
            + [Signal(name, units.get(name, ""), "estimated output") for name in lay.estimated])

    def _prior(self, point: OperatingPoint) -> np.ndarray:
        """The augmented state of ``point`` (its states, no disturbance)."""
        m = self.model
        x = np.array([point[name] for name in m.states])
        return np.concatenate([(x - m.x0) / m.scale, np.zeros(len(m.disturbances))])

    def update(self, t: float, measurements: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Predict with ``inputs`` (applied over the last sample; not at the first call),
        update with ``measurements`` (in ``context.measured`` order); the estimates at ``t``."""
        du = np.asarray(inputs, dtype=float) - self.model.u0
        if self._started:
            self._predict(du)
        self._started = True
        self._update(np.asarray(measurements, dtype=float)[self._used], du)
        m, z = self.model, self.state
        n = len(m.states)
        return np.concatenate([(m.x0 + m.scale * z[:n])[self._keep], z[n:],
                               self._outputs(z, du)])

    def _start(self) -> None:
        self._started = False

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of the augmented state z (scaled states, disturbances)."""
        return np.array(self._filter.P)

    @property
    def state(self) -> np.ndarray:
        """The augmented state z."""
        return np.ravel(self._filter.x).copy()


def _grid_model(models, name: str, estimator: str) -> LpvGridModel:
    model = models[name]
    if not isinstance(model, LpvGridModel):
        raise ValueError(f"{estimator}: model {name!r} is not a grid LPV model (e.g. "
                         "jacobian-grid)")
    if model.E is not None:
        raise ValueError(f"{estimator}: model {name!r} is a descriptor model (E(p)); build it "
                         "from vcc-mbm")
    return model


class KalmanEstimator(_Filter):
    """Linear Kalman filter on the design model at ``context.point`` (see module docstring)."""

    def __init__(self, params: KalmanParams, context: EstimatorContext):
        self.params, self.ts = params, context.sample_time
        point, plant = context.point, context.plant
        if params.model is None:
            lin = plant.linearize(point)
            if lin.E is not None:
                raise ValueError("kalman: the plant's linearization is a descriptor system; "
                                 "name an explicit grid design model instead")
            matrices, names = (lin.A, lin.B, lin.C, lin.D), tuple(s.name for s in lin.states)
            outputs = plant.signals.names("outputs")
            disturbances = (plant.signals.names("disturbances"), lin.Bd, lin.Dd)
        else:
            grid = _grid_model(context.models, params.model, "kalman")
            p = [min(max(point[name], lo), hi) for name, (lo, hi) in grid.bounds.items()]
            system = grid.evaluate(p)
            matrices, names, outputs = (system.A, system.B, system.C, system.D), \
                grid.state_names, grid.output_names
            disturbances = (grid.disturbance_names, system.Bd, system.Dd)
        self.layout = layout(params, context.measured, outputs)
        y0 = np.array([point[name] for name in outputs])
        self.model = augmented_model(params, self.layout, names, plant.signals.names("inputs"),
                                     outputs, np.array([point[name] for name in names]),
                                     np.array(point.inputs, float), y0, *matrices, self.ts,
                                     dict(context.noise_std), disturbances)
        self._y0_used = y0[[list(outputs).index(n) for n in self.layout.used]]
        self._y0_est = y0[[list(outputs).index(n) for n in self.layout.estimated]]
        self._declare(plant)
        self.reset(point)

    def reset(self, point: OperatingPoint) -> None:
        m = self.model
        kf = KalmanFilter(dim_x=m.F.shape[0], dim_z=m.H.shape[0], dim_u=m.G.shape[1])
        kf.F, kf.B, kf.H, kf.Q, kf.R = m.F, m.G, m.H, m.Q, m.R
        kf.x, kf.P = self._prior(point)[:, None], m.P0.copy()
        # P0 is the stationary prior, so the covariance and the gain stay constant: filterpy's
        # steady-state predict/update with K = P0 H' (H P0 H' + R)^-1
        S = m.H @ m.P0 @ m.H.T + m.R
        kf.K = np.linalg.solve(S, m.H @ m.P0).T
        self._posterior = m.P0 - kf.K @ S @ kf.K.T
        self._filter = kf
        self._start()

    def _predict(self, du: np.ndarray) -> None:
        self._filter.predict_steadystate(u=du[:, None], B=self.model.G)

    def _update(self, y: np.ndarray, du: np.ndarray) -> None:
        self._filter.update_steadystate((y - self._y0_used - self.model.J @ du)[:, None])

    @property
    def covariance(self) -> np.ndarray:
        """Posterior covariance of the augmented state z (constant: the filter is stationary)."""
        return self._posterior.copy()

    def _outputs(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        return self._y0_est + self.model.He @ z + self.model.Je @ du


def make_kalman(params: KalmanParams, context: EstimatorContext) -> KalmanEstimator:
    return KalmanEstimator(params, context)
