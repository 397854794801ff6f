"""Estimator "ekf": an extended Kalman filter on the local-model network of a trimmed grid
model, the process model of "ukf" (:mod:`acstudy_control.ukf`):
x+ = sum_i w_i(p) [x_i + Ad_i (x - x_i) + Bd_i (u - u_i)],
y = sum_i w_i(p) [y_i + C_i (x - x_i) + D_i (u - u_i)], w_i the multilinear weights of the
scheduling outputs p over the trim grid.

Where the UKF propagates 2 n + 1 sigma points, the EKF propagates the estimate through the same
network and its covariance through the network's Jacobian: the blended local model at p plus
the weights' dependence on the state through p (exact inside a grid cell, where the weights are
multilinear). p comes from the same fixed-point pass as the UKF's (the scheduling outputs of
the network at the filter's last p); after each update the network at the posterior's p gives
the next one and the estimated outputs. Per sample: predict x+ = f(x), P+ = F P F' + Q(p)
(not at the first sample), then the measurement update of filterpy's ``ExtendedKalmanFilter``:
K = P H' (H P H' + R)^-1, x += K (y - h(x)), P = (I - K H) P (I - K H)' + K R K' (Joseph form).
State, disturbances, noise, prior and timing as for "kalman" (:mod:`acstudy_control.estimators`),
except that the process noise is scheduled too: Q is discretized at every trim point (its
Jacobians, and its own ``disturbance_steps`` intensity, the DC gains differing across the grid)
and blended like the model. On a linear model it is the Kalman filter.

The per-sample update is one CasADi function (the Jacobians by the chain rule through p; each
network evaluation blends the local models of the corners of p's grid cell, found by
:func:`~acstudy_control.scheduling.cell_function`), compiled to C once per filter structure by
:mod:`acstudy.codegen` (the network and noise are its inputs, so a new design reuses the
library).
"""

from __future__ import annotations

from functools import lru_cache
from itertools import product

import casadi as ca
import numpy as np

from acstudy import EstimatorContext, OperatingPoint
from acstudy.codegen import bind, compile_library
from acstudy_control.estimators import EkfParams, augmented_model
from acstudy_control.scheduling import cell_function, cell_weights
from acstudy_control.ukf import UkfEstimator

# inputs of the compiled update, in order: filter state, sample, then the design
_STATE = ("z", "P", "S")
_SAMPLE = ("inputs", "measurements", "started")
_DESIGN = ("axes", "states_rows", "used_rows", "sched_rows", "est_rows", "q", "x0", "u0",
           "scale", "R", "dist_used", "dist_est", "dist_sched")
_INPUTS = _STATE + _SAMPLE + _DESIGN


@lru_cache(maxsize=16)
def _update_function(n: int, m: int, nd: int, used: tuple[int, ...], n_sched: int,
                     n_est: int, counts: tuple[int, ...], input_dist: bool,
                     keep: tuple[int, ...]) -> ca.Function:
    """The filter's per-sample update as one CasADi function of the inputs ``_INPUTS`` (to
    outputs z, P, S after the update and the estimates). n states, m inputs, nd disturbances;
    used: the used measurements' indices in the measurement vector; n_sched, n_est: scheduling
    and estimated outputs; counts: grid points per axis; keep: the states among the estimates.

    Matrix expressions (MX: compiled as loops, so the C source stays small); each network
    evaluation gathers the local models of the 2^k corners of p's grid cell (indices computed
    in the function) and blends them. The cell and the gain are small scalar (SX) functions
    it calls."""
    N, W, nu, G = n + nd, n + m + 1, len(used), int(np.prod(counts))
    sizes = dict(states=n, used=nu, sched=n_sched, est=n_est)
    sym = ca.MX.sym
    z, P, S = sym("z", N), sym("P", N, N), sym("S", n_sched, W)
    inputs, measurements, started = sym("inputs", m), sym("measurements", max(used) + 1), \
        sym("started")
    axes, q = sym("axes", sum(counts)), sym("q", N * N, G)
    tables = {part: sym(f"{part}_rows", size * W, G) for part, size in sizes.items()}
    x0, u0, scale, R = sym("x0", n), sym("u0", m), sym("scale", n), sym("R", nu, nu)
    dist_used, dist_est, dist_sched = sym("dist_used", nu, nd), sym("dist_est", n_est, nd), \
        sym("dist_sched", n_sched, nd)
    cell, gain = cell_function(counts), _gain_function(N, nu)
    n_corners = 2 ** len(counts)

    def gather(table, rows: int, corners):
        """The columns ``corners`` of ``table`` (rows x trim points), as (rows, corners)."""
        return ca.reshape(table.get_nz(False, _gather_function(rows, n_corners)(corners)),
                          rows, n_corners)

    def network(zeta, part: str, jacobian: bool):
        """The network rows ``part`` at the augmented state zeta, scheduled by S (fixed over
        the sample): their values, the blended rows and, with ``jacobian``, the values'
        Jacobian in zeta (chain rule through p: the weights' slopes, and the blended local
        model). V[:, c] are the rows of the cell's corner c at zeta."""
        size, table = sizes[part], tables[part]
        D = zeta[n:]
        u = u0 + (inputs - u0) + D if input_dist else u0 + (inputs - u0)  # as u0 + du
        xu1 = ca.vertcat(x0 + scale * zeta[:n], u, 1.0)
        p = S @ xu1 if input_dist else S @ xu1 + dist_sched @ D
        corners, w, dw = cell(p, axes)
        blocks = gather(table, size * W, corners)
        V = ca.reshape(blocks, size, W * n_corners) @ ca.diagcat(*[xu1] * n_corners)
        M = ca.reshape(blocks @ w, size, W)
        if not jacobian:
            return V @ w, M, None, corners, w
        dp = ca.horzcat(S[:, :n] * ca.repmat(scale.T, n_sched, 1),
                        S[:, n:n + m] if input_dist else dist_sched)
        J = (V @ dw) @ dp + ca.horzcat(M[:, :n] * ca.repmat(scale.T, size, 1),
                                       M[:, n:n + m] if input_dist else ca.MX(size, nd))
        return V @ w, M, J, corners, w

    value, _, J, corners, w = network(z, "states", True)
    f = ca.vertcat((value - x0) / scale, z[n:])
    F = ca.vertcat(J / ca.repmat(scale, 1, N), ca.horzcat(ca.MX(nd, n), ca.MX.eye(nd)))
    predicted = started > 0.5
    z1 = ca.if_else(predicted, f, z)
    P1 = ca.if_else(predicted, F @ P @ F.T + ca.reshape(gather(q, N * N, corners) @ w, N, N), P)
    h, _, H, _, _ = network(z1, "used", True)
    if not input_dist:
        h = h + dist_used @ z1[n:]
        H = H + ca.horzcat(ca.MX(nu, n), dist_used)
    PHT = P1 @ H.T
    K = gain(PHT, H @ PHT + R)
    y = ca.vertcat(*[measurements[i] for i in used])
    x = z1 + K @ (y - h)
    IKH_P = P1 - K @ (H @ P1)                        # (I - K H) P, then times (I - K H)'
    P2 = (IKH_P - (IKH_P @ H.T) @ K.T) + K @ R @ K.T
    estimated, _, _, _, _ = network(x, "est", False)
    _, S2, _, _, _ = network(x, "sched", False)
    estimates = ca.vertcat(x0[list(keep)] + scale[list(keep)] * x[list(keep)], x[n:],
                           estimated + dist_est @ x[n:])
    symbols = dict(z=z, P=P, S=S, inputs=inputs, measurements=measurements, started=started,
                   axes=axes, q=q, x0=x0, u0=u0, scale=scale, R=R, dist_used=dist_used,
                   dist_est=dist_est, dist_sched=dist_sched,
                   **{f"{part}_rows": table for part, table in tables.items()})
    return ca.Function("acstudy_ekf_update", [symbols[k] for k in _INPUTS],
                       [x, P2, S2, estimates], list(_INPUTS),
                       ["z_next", "P_next", "S_next", "estimates"])


@lru_cache(maxsize=16)
def _gather_function(rows: int, corners: int) -> ca.Function:
    """The nonzero indices of columns ``corners`` (numbers) of a matrix of ``rows`` rows."""
    c = ca.SX.sym("corners", corners)
    return ca.Function("acstudy_ekf_gather", [c],
                       [ca.vertcat(*[rows * c[j] + r for j in range(corners)
                                     for r in range(rows)])])


def _gain_function(N: int, nu: int) -> ca.Function:
    """The Kalman gain K = P H' S^-1 from P H' and the innovation covariance S."""
    PHT, S = ca.SX.sym("PHT", N, nu), ca.SX.sym("S", nu, nu)
    return ca.Function("acstudy_ekf_gain", [PHT, S], [ca.solve(S.T, PHT.T).T])


class EkfEstimator(UkfEstimator):
    """Extended Kalman filter on the local-model network of a trimmed grid model (the model,
    layout and estimates of :class:`~acstudy_control.ukf.UkfEstimator`)."""

    def _declare(self, plant) -> None:
        """The estimates (as the UKF's), the network rows the filter blends and its compiled
        update with the design written into its inputs."""
        super()._declare(plant)
        net, n, m = self.network, self.network.n, self.network.m
        sched = [n + r for r in self._srows]
        flat = net.rows(list(range(n)) + self._rows + sched + self._erows)
        width = n + m + 1
        start = n + len(self._rows)
        self._sched_rows = (flat.reshape(len(flat), -1, width)[:, start:start + len(sched)]
                            .reshape(len(flat), -1))
        q_flat = np.array([self._noise_at(p).ravel(order="F")
                           for p in product(*net.axis_lists)])
        model = self.model
        fn = _update_function(n, m, len(model.disturbances), tuple(self._used), len(sched),
                              len(self._erows), tuple(len(a) for a in net.axis_lists),
                              not self._output_dist, tuple(self._keep))
        self._update_fn = f = bind([fn], compile_library([fn], "acstudy_ekf"))[fn.name()]
        blocks = flat.reshape(len(flat), -1, width)
        bounds = np.cumsum([0, n, len(self._rows), len(sched), len(self._erows)])
        design = {f"{part}_rows": np.concatenate([b[lo:hi].ravel(order="F") for b in blocks])
                  for part, lo, hi in zip(("states", "used", "sched", "est"), bounds[:-1],
                                          bounds[1:])}
        design.update(axes=np.concatenate(net.axis_lists),
                      q=q_flat.ravel(), x0=model.x0, u0=model.u0, scale=model.scale,
                      R=model.R.ravel(order="F"), dist_used=self._dist_used.ravel(order="F"),
                      dist_est=self._dist_est.ravel(order="F"),
                      dist_sched=self._dist_sched.ravel(order="F"))
        for name, value in design.items():
            f.inputs[_INPUTS.index(name)][:] = value
        self._z, self._P, self._S = (f.inputs[_INPUTS.index(k)] for k in _STATE)
        self._in_u, self._in_y, self._in_started = (f.inputs[_INPUTS.index(k)]
                                                    for k in _SAMPLE)

    def _noise_at(self, p) -> np.ndarray:
        """The discrete process-noise covariance of the filter model at trim point p."""
        m, net = self.model, self.network
        A, B, C, D, Bd, Dd = net.linearization(np.asarray(p))
        return augmented_model(self.params, self.layout, net.state_names, net.input_names,
                               net.output_names, m.x0, m.u0, m.y0, A, B, C, D, self.ts,
                               self._noise_std, (net.disturbance_names, Bd, Dd)).Q

    def reset(self, point: OperatingPoint) -> None:
        """The prior of ``point`` with the stationary covariance, scheduled at its p."""
        index, w, _ = cell_weights(self.network.axis_lists,
                                   [point[name] for name in self.network.names])
        S = (w @ self._sched_rows[index]).reshape(len(self._srows), -1)
        self._z[:] = self._prior(point)
        self._P[:] = self.model.P0.ravel(order="F")
        self._S[:] = S.ravel(order="F")
        self._in_started[0] = 0.0

    def update(self, t: float, measurements: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Predict with ``inputs`` (applied over the last sample; not at the first call),
        update with ``measurements``; the estimates at ``t``."""
        f = self._update_fn
        self._in_u[:] = inputs
        self._in_y[:len(self._in_y)] = measurements[:len(self._in_y)]
        f()
        z, P, S, estimates = f.outputs
        self._z[:], self._P[:], self._S[:] = z, P, S
        self._in_started[0] = 1.0
        return estimates.copy()

    @property
    def covariance(self) -> np.ndarray:
        """Covariance of the augmented state z (scaled states, disturbances)."""
        return self._P.reshape(len(self._z), -1, order="F").copy()

    @property
    def state(self) -> np.ndarray:
        """The augmented state z."""
        return self._z.copy()


def make_ekf(params: EkfParams, context: EstimatorContext) -> EkfEstimator:
    return EkfEstimator(params, context)
