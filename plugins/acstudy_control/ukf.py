"""Estimator "ukf": an unscented Kalman filter (``filterpy.kalman.UnscentedKalmanFilter`` with
``MerweScaledSigmaPoints``) on the local-model network of a trimmed grid model (jacobian-grid).

Process model: every trim point i is an equilibrium (x_i, u_i, y_i) with its Jacobians, ZOH at
the sample time (Ad_i, Bd_i, C_i, D_i); the network blends the affine local models

    x+ = sum_i w_i(p) [x_i + Ad_i (x - x_i) + Bd_i (u - u_i)]
    y  = sum_i w_i(p) [y_i + C_i (x - x_i) + D_i (u - u_i)]

with w_i the multilinear weights of the scheduling outputs p (e.g. pe, SH) over the trim grid,
clipped to its box: a quasi-LPV model x+ = A(p) x + B(p) u + c(p), exact at every trim
equilibrium and linear in between. Each sigma point's p comes from one fixed-point pass: the
scheduling outputs of the network at the filter's current p. All sigma points are propagated in
one batch of matrix products, a small fraction of one plant-simulator sample per sigma point.
State, disturbances, noise and timing as for "kalman" (:mod:`acstudy_control.estimators`); Q is
discretized with the network's Jacobians at the operating point.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from scipy.signal import cont2discrete

from acstudy import EstimatorContext, OperatingPoint
from acstudy_control.estimators import UkfParams, _Filter, _grid_model, augmented_model, layout


class LocalModelNetwork:
    """The affine discrete local models of a trim record, blended by multilinear weights.

    trim: a jacobian-grid model's trim record (``model``: the grid LPV model of the trim-point
    Jacobians; ``values`` / ``names``: the operating points by kind); ts: s.
    """

    def __init__(self, trim, ts: float):
        grid = trim.model
        self.names = grid.names
        self.state_names, self.input_names = grid.state_names, grid.input_names
        self.output_names = grid.output_names
        self._axes = [np.asarray(axis, dtype=float) for axis in grid.axes.values()]
        self.axis_lists = [axis.tolist() for axis in self._axes]
        states = [trim.names["states"].index(name) for name in grid.state_names]
        x = trim.values["states"].reshape(-1, len(trim.names["states"]))[:, states]
        u = trim.values["inputs"].reshape(-1, len(trim.names["inputs"]))
        y = trim.values["outputs"].reshape(-1, len(trim.names["outputs"]))
        y = y[:, [trim.names["outputs"].index(name) for name in grid.output_names]]
        blocks, continuous = [], []
        for i, p in enumerate(grid.grid_points()):
            s = grid.evaluate(p)
            Ad, Bd, *_ = cont2discrete((s.A, s.B, s.C, s.D), ts, "zoh")
            c = x[i] - Ad @ x[i] - Bd @ u[i]
            e = y[i] - s.C @ x[i] - s.D @ u[i]
            blocks.append(np.block([[Ad, Bd, c[:, None]], [s.C, s.D, e[:, None]]]))
            Bd = s.Bd if s.Bd is not None else np.zeros((len(s.A), 0))
            Dd = s.Dd if s.Dd is not None else np.zeros((len(s.C), Bd.shape[1]))
            continuous.append(np.block([[s.A, s.B, Bd], [s.C, s.D, Dd]]))
        self.shape = blocks[0].shape
        self._flat = np.stack(blocks).reshape(len(blocks), -1)
        self._continuous = np.stack(continuous).reshape(len(continuous), -1)
        self.n, self.m = len(grid.state_names), len(grid.input_names)
        self.disturbance_names = tuple(grid.disturbance_names) if s.Bd is not None else ()

    def weights(self, P: np.ndarray) -> np.ndarray:
        """Multilinear weights (k, trim points) of the trim points at the rows of ``P``
        (k, scheduling signals), each clipped to the box; C order, last axis fastest."""
        k = np.arange(len(P))
        W = np.ones((len(P), 1))
        for j, axis in enumerate(self._axes):
            v = np.minimum(np.maximum(P[:, j], axis[0]), axis[-1])
            i = np.minimum(np.searchsorted(axis, v, side="right") - 1, len(axis) - 2)
            f = (v - axis[i]) / (axis[i + 1] - axis[i])
            row = np.zeros((len(P), len(axis)))
            row[k, i], row[k, i + 1] = 1.0 - f, f
            W = (W[:, :, None] * row[:, None, :]).reshape(len(P), -1)
        return W

    def blend(self, W: np.ndarray) -> np.ndarray:
        """[[Ad Bd c]; [C D e]] of the blended local model for each row of weights ``W``."""
        return (W @ self._flat).reshape((len(W),) + self.shape)

    def rows(self, rows: Sequence[int]) -> np.ndarray:
        """The local models' rows ``rows`` of [[Ad Bd c]; [C D e]], flattened per trim point
        (trim points, len(rows) * (n + m + 1))."""
        blocks = self._flat.reshape((len(self._flat),) + self.shape)
        return blocks[:, list(rows)].reshape(len(blocks), -1)

    def linearization(self, p: np.ndarray) -> tuple[np.ndarray, ...]:
        """Blended continuous (A, B, C, D, Bd, Dd) at one point ``p``."""
        n, m = self.n, self.m
        M = (self.weights(np.atleast_2d(p)) @ self._continuous).reshape(
            n + len(self.output_names), -1)
        return M[:n, :n], M[:n, n:n + m], M[n:, :n], M[n:, n:n + m], M[:n, n + m:], M[n:, n + m:]


class _BatchUKF(UnscentedKalmanFilter):
    """filterpy's UKF with fx(sigmas, dt) and hx(sigmas) evaluated on all sigma points (rows)
    in one call each; the filter equations are filterpy's."""

    def compute_process_sigmas(self, dt, fx=None, **fx_args):
        sigmas = self.points_fn.sigma_points(self.x, self.P)
        self.sigmas_f = (fx or self.fx)(sigmas, dt, **fx_args)

    def update(self, z, R=None, UT=None, hx=None, **hx_args):
        rows = iter((hx or self.hx)(self.sigmas_f, **hx_args))
        super().update(z, R, UT, hx=lambda sigma, **_: next(rows))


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
        A, B, C, D, Bd, Dd = net.linearization(y0[self._srows])
        self._noise_std = dict(context.noise_std)
        self.model = augmented_model(params, lay, net.state_names, net.input_names,
                                     net.output_names,
                                     np.array([point[name] for name in net.state_names]),
                                     np.array(point.inputs, dtype=float), y0, A, B, C, D,
                                     self.ts, self._noise_std, (net.disturbance_names, Bd, Dd))
        n = net.n
        self._rows = [n + net.output_names.index(name) for name in lay.used]
        self._erows = [n + net.output_names.index(name) for name in lay.estimated]
        self._output_dist = params.disturbance_model == "output"
        self._dist_used, self._dist_est, self._dist_sched = (
            self._disturbance_rows(names) for names in (lay.used, lay.estimated, net.names))
        self._declare(context.plant)
        self.reset(point)

    def reset(self, point: OperatingPoint) -> None:
        m = self.model
        dim = m.F.shape[0]
        points = MerweScaledSigmaPoints(dim, alpha=self.params.alpha, beta=self.params.beta,
                                        kappa=self.params.kappa)
        ukf = _BatchUKF(dim_x=dim, dim_z=len(self._rows), dt=self.ts, hx=self._hx, fx=self._fx,
                        points=points)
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

    def _physical(self, Z: np.ndarray, du: np.ndarray):
        """States, effective inputs and disturbances of the augmented states (rows of Z)."""
        m, n = self.model, self.network.n
        D = Z[:, n:]
        U = np.tile(m.u0 + du, (len(Z), 1)) if self._output_dist else m.u0 + du + D
        return m.x0 + m.scale * Z[:, :n], U, D

    def _schedule_at(self, p: np.ndarray) -> None:
        """The filter's scheduling point: the scheduling-output rows of the model there."""
        n, m = self.network.n, self.network.m
        M = self.network.blend(self.network.weights(p[None]))[0][[n + r for r in self._srows]]
        self._sched_model = (M[:, :n].T, M[:, n:n + m].T, M[:, -1])

    def _models(self, Z: np.ndarray, du: np.ndarray):
        """(X, U, D, blended local models) at each sigma point: one fixed-point pass."""
        X, U, D = self._physical(Z, du)
        Cs, Ds, es = self._sched_model
        P = X @ Cs + U @ Ds + es + D @ self._dist_sched.T
        return X, U, D, self.network.blend(self.network.weights(P))

    def _fx(self, Z: np.ndarray, dt: float, du: np.ndarray) -> np.ndarray:
        X, U, D, M = self._models(Z, du)
        n, m = self.network.n, self.network.m
        Xn = (np.einsum("kij,kj->ki", M[:, :n, :n], X)
              + np.einsum("kij,kj->ki", M[:, :n, n:n + m], U) + M[:, :n, -1])
        return np.hstack([(Xn - self.model.x0) / self.model.scale, D])

    def _outputs_at(self, Z: np.ndarray, du: np.ndarray, rows: list[int],
                    dist: np.ndarray) -> np.ndarray:
        X, U, D, M = self._models(Z, du)
        n, m = self.network.n, self.network.m
        M = M[:, rows]
        return (np.einsum("kij,kj->ki", M[:, :, :n], X)
                + np.einsum("kij,kj->ki", M[:, :, n:n + m], U) + M[:, :, -1] + D @ dist.T)

    def _hx(self, Z: np.ndarray, du: np.ndarray) -> np.ndarray:
        return self._outputs_at(Z, du, self._rows, self._dist_used)

    def _predict(self, du: np.ndarray) -> None:
        self._filter.predict(du=du)

    def _update(self, y: np.ndarray, du: np.ndarray) -> None:
        self._filter.update(y, du=du)
        sched = [self.network.n + r for r in self._srows]
        self._schedule_at(self._outputs_at(self.state[None], du, sched, self._dist_sched)[0])

    def _outputs(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        return self._outputs_at(z[None], du, self._erows, self._dist_est)[0]


def make_ukf(params: UkfParams, context: EstimatorContext) -> UkfEstimator:
    return UkfEstimator(params, context)
