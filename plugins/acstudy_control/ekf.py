"""Estimator "ekf": an extended Kalman filter (``filterpy.kalman.ExtendedKalmanFilter``) on the
local-model network of a trimmed grid model, the process model of "ukf"
(:mod:`acstudy_control.ukf`): x+ = sum_i w_i(p) [x_i + Ad_i (x - x_i) + Bd_i (u - u_i)],
y = sum_i w_i(p) [y_i + C_i (x - x_i) + D_i (u - u_i)], w_i the multilinear weights of the
scheduling outputs p over the trim grid.

Where the UKF propagates 2 n + 1 sigma points, the EKF propagates the estimate through the same
network and its covariance through the network's Jacobian: the blended local model at p plus
the weights' dependence on the state through p (exact inside a grid cell, where the weights are
multilinear). p comes from the same fixed-point pass as the UKF's (the scheduling outputs of
the network at the filter's last p); after each update the network at the posterior's p gives
the next one and the estimated outputs. Only the network rows the filter uses are blended (the
states, the used, scheduling and estimated outputs), once per evaluation point. State,
disturbances, noise, prior and timing as for "kalman" (:mod:`acstudy_control.estimators`), except that the process noise is scheduled
too: Q is discretized at every trim point (its Jacobians, and its own ``disturbance_steps``
intensity, the DC gains differing across the grid) and blended like the model. On a linear
model it is the Kalman filter.
"""

from __future__ import annotations

from itertools import product

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from acstudy import EstimatorContext, OperatingPoint
from acstudy_control.estimators import EkfParams, augmented_model
from acstudy_control.scheduling import cell_weight_rows, cell_weights
from acstudy_control.ukf import UkfEstimator


class _NetworkEkf(ExtendedKalmanFilter):
    """filterpy's EKF whose ``predict_x`` propagates through the network and sets F there."""

    def __init__(self, propagate, **kwargs):
        super().__init__(**kwargs)
        self._propagate = propagate

    def predict_x(self, u=0):
        self.x, self.F, self.Q = self._propagate(self.x[:, 0], u)


class EkfEstimator(UkfEstimator):
    """Extended Kalman filter on the local-model network of a trimmed grid model (the model,
    layout and estimates of :class:`~acstudy_control.ukf.UkfEstimator`)."""

    def _declare(self, plant) -> None:
        """The estimates (as the UKF's) and the network rows the filter blends."""
        super()._declare(plant)
        net, n = self.network, self.network.n
        used, sched, est = (list(r) for r in (self._rows, [n + r for r in self._srows],
                                              self._erows))
        self._flat = net.rows(list(range(n)) + used + sched + est)
        self._q_flat = np.array([self._noise_at(p).ravel() for p in product(*net.axis_lists)])
        a, b, c = n + len(used), n + len(used) + len(sched), n + len(used) + len(sched) + len(est)
        self._slices = slice(0, n), slice(n, a), slice(a, b), slice(b, c)
        self._width = n + net.m + 1

    def _noise_at(self, p) -> np.ndarray:
        """The discrete process-noise covariance of the filter model at trim point p."""
        m, net = self.model, self.network
        A, B, C, D, Bd, Dd = net.linearization(np.asarray(p))
        return augmented_model(self.params, self.layout, net.state_names, net.input_names,
                               net.output_names, m.x0, m.u0, m.y0, A, B, C, D, self.ts,
                               self._noise_std, (net.disturbance_names, Bd, Dd)).Q

    def reset(self, point: OperatingPoint) -> None:
        m = self.model
        kf = _NetworkEkf(self._propagate, dim_x=m.F.shape[0], dim_z=len(self._rows),
                         dim_u=len(m.u0))
        kf.x, kf.P, kf.Q, kf.R = self._prior(point)[:, None], m.P0.copy(), m.Q, m.R
        self._filter = kf
        self._start()
        p = np.array([point[name] for name in self.network.names])
        index, w, _ = cell_weights(self.network.axis_lists, p)
        M = (w @ self._flat[index]).reshape(-1, self._width)
        self._set_schedule(M[self._slices[2]])

    def _set_schedule(self, S: np.ndarray) -> None:
        """The scheduling rows [C D e] that give p from [x; u_eff; 1], and dp/dz."""
        n, m = self.network.n, self.network.m
        self._schedule = S
        self._dp = np.hstack([S[:, :n] * self.model.scale,
                              self._dist_sched if self._output_dist else S[:, n:n + m]])

    def _local(self, z: np.ndarray, du: np.ndarray, slopes: bool = True):
        """At one augmented state: xu1 = [x; u_eff; 1], D, the blended rows M at its
        scheduling point and, with ``slopes``, their slopes dM in p (k, rows, cols) and
        dp/dz."""
        model, n = self.model, self.network.n
        D = z[n:]
        u = model.u0 + du if self._output_dist else model.u0 + du + D
        xu1 = np.concatenate([model.x0 + model.scale * z[:n], u, [1.0]])
        p = self._schedule @ xu1
        if self._output_dist:
            p = p + self._dist_sched @ D
        index, W = cell_weight_rows(self.network.axis_lists, p)
        rows = self._flat[index]
        if not slopes:
            return xu1, D, (W[0] @ rows).reshape(-1, self._width), None, None
        M = (W @ rows).reshape(len(W), -1, self._width)
        self._cell = index, W[0]
        return xu1, D, M[0], M[1:], self._dp

    def _jacobian(self, rows: slice, xu1, M, dM, dp, scale_rows) -> tuple[np.ndarray, ...]:
        """Values of the network rows ``rows`` and their Jacobian in z."""
        n, m = self.network.n, self.network.m
        value = M[rows] @ xu1
        J = (dM[:, rows] @ xu1).T @ dp
        J[:, :n] += M[rows, :n] * self.model.scale
        if not self._output_dist:
            J[:, n:] += M[rows, n:n + m]
        return value, J / scale_rows[:, None]

    def _propagate(self, z: np.ndarray, du: np.ndarray):
        xu1, D, M, dM, dp = self._local(z, du)
        n, model = self.network.n, self.model
        Xn, J = self._jacobian(self._slices[0], xu1, M, dM, dp, model.scale)
        F = np.eye(len(z))
        F[:n] = J
        index, w = self._cell
        Q = (w @ self._q_flat[index]).reshape(F.shape)
        return np.concatenate([(Xn - model.x0) / model.scale, D])[:, None], F, Q

    def _predict(self, du: np.ndarray) -> None:
        self._filter.predict(u=du)

    def _update(self, y: np.ndarray, du: np.ndarray) -> None:
        kf = self._filter
        xu1, D, M, dM, dp = self._local(kf.x[:, 0], du)
        Y, H = self._jacobian(self._slices[1], xu1, M, dM, dp, np.ones(len(y)))
        if self._output_dist:
            Y = Y + self._dist_used @ D
            H[:, self.network.n:] += self._dist_used
        kf.update(y[:, None], lambda x: H, lambda x: Y[:, None])
        xu1, D, M, _, _ = self._local(kf.x[:, 0], du, slopes=False)
        self._set_schedule(M[self._slices[2]])
        self._estimated = M[self._slices[3]] @ xu1 + self._dist_est @ D

    def _outputs(self, z: np.ndarray, du: np.ndarray) -> np.ndarray:
        return self._estimated


def make_ekf(params: EkfParams, context: EstimatorContext) -> EkfEstimator:
    return EkfEstimator(params, context)
