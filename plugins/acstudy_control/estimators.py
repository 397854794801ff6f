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
The filter starts in its steady state at the operating point: P0 is the stationary prior
covariance (discrete algebraic Riccati equation).

Per sample k the estimator gets y_k (the measurements) and the inputs applied over the previous
interval: it predicts with those inputs (not at k = 0), then updates with y_k; where an output has
direct feedthrough, the update uses the previous inputs (the new ones are not yet known).

- "kalman": a linear Kalman filter (``filterpy.kalman.KalmanFilter``) on a design model at the
  operating point: a grid LPV model evaluated there, or the plant's own linearization; ZOH.
- "ukf": an unscented Kalman filter (``filterpy.kalman.UnscentedKalmanFilter`` with
  ``MerweScaledSigmaPoints``) on the local-model network of a trimmed grid model (e.g.
  jacobian-grid): every trim point i is an equilibrium (x_i, u_i, y_i) with its ZOH Jacobians,
  ``x+ = sum_i w_i(p) [x_i + Ad_i (x - x_i) + Bd_i (u - u_i)]``,
  ``y = sum_i w_i(p) [y_i + C_i (x - x_i) + D_i (u - u_i)]``, w_i multilinear weights of the
  scheduling outputs p over the trim grid (clipped to its box), p evaluated from each sigma
  point by one fixed-point pass from the filter's current p. An affine quasi-LPV model, exact at
  every trim equilibrium, a few matrix products per sigma point instead of a plant simulation.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from filterpy.common import van_loan_discretization
from filterpy.kalman import KalmanFilter, MerweScaledSigmaPoints, UnscentedKalmanFilter
from pydantic import BaseModel, ConfigDict, Field, PositiveFloat
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

from acstudy import EstimatorContext, ModelRef, OperatingPoint, Plant, Signal
from acstudy.lpv import GridLPV, product_weights


class KalmanParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    model: ModelRef | None = Field(None, description="A grid LPV design model (e.g. jacobian-grid) "
                                                "evaluated at the operating point; none: the "
                                                "plant's linearization there.")
    measurements: list[str] | None = Field(
        None, description="Measured outputs the filter uses (default: every measured output).")
    outputs: list[str] | None = Field(
        None, description="Outputs to estimate, e.g. the scheduling signals (default: the "
                          "used measurements).")
    disturbance_model: Literal["output", "input"] = Field(
        "output", description='Integrating disturbances on each used measurement ("output") '
                              'or on each plant input ("input").')
    measurement_noise: dict[str, PositiveFloat] = Field(
        default_factory=dict, description="Standard deviation per used measurement, output "
                                          "unit (default: the plant's sensor noise).")
    state_noise: dict[str, PositiveFloat] = Field(
        default_factory=dict, description="Process-noise intensity per state, state unit / "
                                          "sqrt(s).")
    state_noise_fraction: PositiveFloat = Field(
        1e-3, description="Intensity of the states not in state_noise: this fraction of the "
                          "state's operating value (1 where that is 0) per sqrt(s).")
    disturbance_noise: dict[str, PositiveFloat] = Field(
        default_factory=dict, description="Random-walk intensity per disturbance (named by its "
                                          "output or input), unit / sqrt(s).")
    disturbance_bandwidth: PositiveFloat = Field(
        0.5, description="Default disturbance intensities: an output disturbance follows an "
                         "offset at about this bandwidth, rad/s (noise std x sqrt(Ts) x "
                         "bandwidth); an input disturbance gets 1 % of |u0| (1 where 0) x "
                         "bandwidth.")


class UkfParams(KalmanParams):
    model: ModelRef = Field(description="A trimmed grid model (jacobian-grid): its trim points and "
                                   "Jacobians form the process model.")
    alpha: PositiveFloat = Field(0.5, description="Sigma-point spread (Merwe).")
    beta: float = Field(2.0, description="Prior-distribution parameter (2: Gaussian).")
    kappa: float = Field(0.0, description="Secondary scaling parameter.")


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
                    A, B, C, D, ts: float, noise: dict[str, float]) -> AugmentedModel:
    """The filter model of the continuous linearization (A, B, C, D) at (x0, u0, y0)."""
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
    _, Q = van_loan_discretization(Ac, np.diag(np.concatenate([q_state, q_dist])), ts)
    Q = (Q + Q.T) / 2
    H = np.hstack([C[rows] * scale, Hdist])
    He = np.hstack([C[erows] * scale, Hedist])
    R = np.diag(sigma ** 2)
    P0 = solve_discrete_are(F.T, H.T, Q, R)
    return AugmentedModel(tuple(state_names), names, x0, u0, y0, scale, F, G, H, D[rows], He,
                          D[erows], Q, R, (P0 + P0.T) / 2)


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
        self._started, self._du = True, du
        self._update(np.asarray(measurements, dtype=float)[self._used], du)
        m, z = self.model, self.state
        n = len(m.states)
        return np.concatenate([(m.x0 + m.scale * z[:n])[self._keep], z[n:],
                               self._outputs(z, du)])

    def _start(self) -> None:
        self._du = np.zeros(len(self.model.u0))
        self._started = False

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of the augmented state z (scaled states, disturbances)."""
        return np.array(self._filter.P)

    @property
    def state(self) -> np.ndarray:
        """The augmented state z."""
        return np.ravel(self._filter.x).copy()


def _grid_model(models, name: str, estimator: str) -> GridLPV:
    model = models[name]
    if not isinstance(model, GridLPV):
        raise ValueError(f"{estimator}: model {name!r} is not a grid LPV model (e.g. "
                         "jacobian-grid)")
    if model.dims.descriptor:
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
        else:
            grid = _grid_model(context.models, params.model, "kalman")
            p = [min(max(point[name], lo), hi) for name, (lo, hi) in grid.bounds.items()]
            system = grid.evaluate(p)
            matrices, names, outputs = (system.A, system.B, system.C, system.D), \
                grid.state_names, grid.output_names
        self.layout = layout(params, context.measured, outputs)
        y0 = np.array([point[name] for name in outputs])
        self.model = augmented_model(params, self.layout, names, plant.signals.names("inputs"),
                                     outputs, np.array([point[name] for name in names]),
                                     np.array(point.inputs, float), y0, *matrices, self.ts,
                                     dict(context.noise_std))
        self._y0_used = y0[[list(outputs).index(n) for n in self.layout.used]]
        self._y0_est = y0[[list(outputs).index(n) for n in self.layout.estimated]]
        self._declare(plant)
        self.reset(point)

    def reset(self, point: OperatingPoint) -> None:
        m = self.model
        kf = KalmanFilter(dim_x=m.F.shape[0], dim_z=m.H.shape[0], dim_u=m.G.shape[1])
        kf.F, kf.B, kf.H, kf.Q, kf.R = m.F, m.G, m.H, m.Q, m.R
        kf.x, kf.P = self._prior(point)[:, None], m.P0.copy()
        self._filter = kf
        self._start()

    def _predict(self, du: np.ndarray) -> None:
        self._filter.predict(u=du[:, None])

    def _update(self, y: np.ndarray, du: np.ndarray) -> None:
        self._filter.update((y - self._y0_used - self.model.J @ du)[:, None])

    def _outputs(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        return self._y0_est + self.model.He @ z + self.model.Je @ du


class LocalModelNetwork:
    """The affine discrete local models of a trimmed grid model (see module docstring).

    trim: the model's trim record (``model``: the GridLPV of the trim-point Jacobians, ``values``
    and ``names``: the operating points); outputs: model outputs to evaluate; ts: s.
    """

    def __init__(self, trim, ts: float):
        grid = trim.model
        self.names = grid.names
        self.state_names, self.input_names = grid.state_names, grid.input_names
        self.output_names = grid.output_names
        self._tables = [(axis.tolist(), np.eye(len(axis))) for axis in grid.axes.values()]
        self._lo = np.array([axis[0] for axis in grid.axes.values()])
        self._hi = np.array([axis[-1] for axis in grid.axes.values()])
        states = [trim.names["states"].index(name) for name in grid.state_names]
        x = trim.values["states"].reshape(-1, len(trim.names["states"]))[:, states]
        u = trim.values["inputs"].reshape(-1, len(trim.names["inputs"]))
        y = trim.values["outputs"].reshape(-1, len(trim.names["outputs"]))
        y = y[:, [trim.names["outputs"].index(name) for name in grid.output_names]]
        self.points = grid.grid_points()
        blocks, continuous = [], []
        for i, p in enumerate(self.points):
            s = grid.evaluate(p)
            Ad, Bd, *_ = cont2discrete((s.A, s.B, s.C, s.D), ts, "zoh")
            c = x[i] - Ad @ x[i] - Bd @ u[i]
            e = y[i] - s.C @ x[i] - s.D @ u[i]
            blocks.append(np.block([[Ad, Bd, c[:, None]], [s.C, s.D, e[:, None]]]))
            continuous.append(np.block([[s.A, s.B], [s.C, s.D]]))
        self._shape = blocks[0].shape
        self._flat = np.stack(blocks).reshape(len(blocks), -1)
        self._continuous = np.stack(continuous).reshape(len(continuous), -1)
        self._n, self._m = len(grid.state_names), len(grid.input_names)

    def weights(self, p: np.ndarray) -> np.ndarray:
        return product_weights(self._tables, np.minimum(np.maximum(p, self._lo), self._hi))

    def blend(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """[Ad Bd c; C D e] of sum_i w_i model_i, split as (state rows, output rows, n)."""
        M = (w @ self._flat).reshape(self._shape)
        return M[:self._n], M[self._n:], self._n

    def linearization(self, p: np.ndarray) -> tuple[np.ndarray, ...]:
        """Blended continuous (A, B, C, D) at ``p`` (the filter's design point)."""
        n, m = self._n, self._m
        M = (self.weights(p) @ self._continuous).reshape(-1, n + m)
        return M[:n, :n], M[:n, n:], M[n:, :n], M[n:, n:]


class UkfEstimator(_Filter):
    """Unscented Kalman filter on the local-model network of a trimmed grid model."""

    def __init__(self, params: UkfParams, context: EstimatorContext):
        model = _grid_model(context.models, params.model, "ukf")
        trim = getattr(model, "trim", None)
        if trim is None:
            raise ValueError(f"ukf: model {params.model!r} carries no trim points (use a "
                             "jacobian-grid model)")
        self.params, self.ts = params, context.sample_time
        self.network = net = LocalModelNetwork(trim, self.ts)
        self.layout = lay = layout(params, context.measured, net.output_names)
        point = context.point
        y0 = np.array([point[name] for name in net.output_names])
        self._srows = [net.output_names.index(name) for name in net.names]
        self.model = augmented_model(params, lay, net.state_names, net.input_names,
                                     net.output_names,
                                     np.array([point[name] for name in net.state_names]),
                                     np.array(point.inputs, dtype=float), y0,
                                     *net.linearization(y0[self._srows]), self.ts,
                                     dict(context.noise_std))
        self._rows = [net.output_names.index(name) for name in lay.used]
        self._erows = [net.output_names.index(name) for name in lay.estimated]
        self._output_dist = params.disturbance_model == "output"
        self._dist_used, self._dist_est, self._sched_dist = (
            self._disturbance_rows(names) for names in (lay.used, lay.estimated, net.names))
        self._declare(context.plant)
        self.reset(point)

    def reset(self, point: OperatingPoint) -> None:
        m = self.model
        dim = m.F.shape[0]
        points = MerweScaledSigmaPoints(dim, alpha=self.params.alpha, beta=self.params.beta,
                                        kappa=self.params.kappa)
        ukf = UnscentedKalmanFilter(dim_x=dim, dim_z=len(self._rows), dt=self.ts, hx=self._hx,
                                    fx=self._fx, points=points)
        ukf.x, ukf.P, ukf.Q, ukf.R = self._prior(point), m.P0.copy(), m.Q, m.R
        ukf.sigmas_f = points.sigma_points(ukf.x, ukf.P)  # the first update has no predict
        self._filter = ukf
        self._start()
        self._schedule_at(np.array([point[name] for name in self.network.names]))

    def _disturbance_rows(self, outputs: Sequence[str]) -> np.ndarray:
        """Which output disturbances add to ``outputs`` (zero for input disturbances)."""
        used, n_dist = self.layout.used, len(self.model.disturbances)
        rows = np.zeros((len(outputs), n_dist))
        if self._output_dist:
            for k, name in enumerate(outputs):
                if name in used:
                    rows[k, used.index(name)] = 1.0
        return rows

    def _physical(self, z: np.ndarray, du: np.ndarray):
        m, n = self.model, len(self.model.states)
        x = m.x0 + m.scale * z[:n]
        u = m.u0 + du + (0.0 if self._output_dist else z[n:])
        return x, u, z[n:]

    def _schedule_at(self, p: np.ndarray) -> None:
        """Set the filter's scheduling point and the scheduling-output rows of its model."""
        out = self.network.blend(self.network.weights(p))[1][self._srows]
        n = len(self.model.states)
        self._sched_model = (out[:, :n], out[:, n:-1], out[:, -1])

    def _local(self, x: np.ndarray, u: np.ndarray, delta: np.ndarray):
        """Blended local model at the scheduling outputs of (x, u): one fixed-point pass from
        the model at the filter's scheduling point."""
        Cs, Ds, es = self._sched_model
        p = Cs @ x + Ds @ u + es + self._sched_dist @ delta
        return self.network.blend(self.network.weights(p))

    def _fx(self, z: np.ndarray, dt: float, du: np.ndarray) -> np.ndarray:
        x, u, delta = self._physical(z, du)
        state, _, n = self._local(x, u, delta)
        x_next = state[:, :n] @ x + state[:, n:-1] @ u + state[:, -1]
        return np.concatenate([(x_next - self.model.x0) / self.model.scale, delta])

    def _hx(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        return self._output(z, du, self._rows, self._dist_used)

    def _output(self, z: np.ndarray, du: np.ndarray, rows: list[int],
                dist: np.ndarray) -> np.ndarray:
        x, u, delta = self._physical(z, du)
        _, out, n = self._local(x, u, delta)
        return out[rows, :n] @ x + out[rows, n:-1] @ u + out[rows, -1] + dist @ delta

    def _predict(self, du: np.ndarray) -> None:
        self._filter.predict(du=du)

    def _update(self, y: np.ndarray, du: np.ndarray) -> None:
        self._filter.update(y, du=du)
        self._schedule_at(self._output(self.state, du, self._srows, self._sched_dist))

    def _outputs(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        return self._output(z, du, self._erows, self._dist_est)


def make_kalman(params: KalmanParams, context: EstimatorContext) -> KalmanEstimator:
    return KalmanEstimator(params, context)


def make_ukf(params: UkfParams, context: EstimatorContext) -> UkfEstimator:
    return UkfEstimator(params, context)
