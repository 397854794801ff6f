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

Restart and validity: ``reset(point)`` starts from the point's states with the stationary
covariance. With ``validity`` (scheduling output -> [low, high]) the filter runs only while its
measured scheduling outputs lie inside (the box where its model holds: a start from equalized
pressures, or a flooded evaporator, lies outside the superheated trim grid). Outside, it is
off: its estimates are the measured outputs as read, the other estimated outputs and kept
states those of the trim at the point clipped to the grid, its disturbances 0; when every
measured scheduling output is back inside, it restarts from the trim at that point (its states,
no disturbance, the stationary covariance), so its estimates never leave the grid by
extrapolating the local models far outside it.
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
_SAMPLE = ("filter", "inputs", "measurements")
_DESIGN = ("axes", "predict_rows", "used_rows", "posterior_rows", "x0", "u0", "scale", "R",
           "dist_used", "dist_est", "dist_sched")
_INPUTS = _SAMPLE + _DESIGN


@lru_cache(maxsize=64)
def _column_function(rows: int, inner: int) -> ca.Function:
    """A b for A (rows x inner) and a column b, as straight-line scalar (SX) code; the sums
    run over the inner index in order, as CasADi's matrix product does."""
    a, b = ca.SX.sym("a", rows, inner), ca.SX.sym("b", inner)
    return ca.Function(f"acstudy_ekf_product_{rows}_{inner}", [a, b], [a @ b])


def _product(A: ca.MX, B: ca.MX) -> ca.MX:
    """A B, one call of :func:`_column_function` per column of B (A is not copied)."""
    column = _column_function(A.size1(), A.size2())
    return ca.horzcat(*[column(A, B[:, j]) for j in range(B.size2())])


def _blend(columns: ca.MX, w: ca.MX) -> ca.MX:
    """columns @ w as a sum of weighted columns, in the order of the matrix product (vector
    loops instead of one dot product per row)."""
    total = columns[:, 0] * w[0]
    for c in range(1, columns.size2()):
        total = total + columns[:, c] * w[c]
    return total


@lru_cache(maxsize=16)
def _update_function(n: int, m: int, nd: int, n_measured: int, used: tuple[int, ...],
                     n_sched: int, n_est: int, counts: tuple[int, ...], input_dist: bool,
                     keep: tuple[int, ...]) -> ca.Function:
    """The filter's per-sample update as one CasADi function of the inputs ``_INPUTS`` (to
    the filter state after the update and the estimates). The filter state is
    [z; vec P; vec S; started] (S: the scheduling rows of the network at the last p; started:
    1 after the first update, which does not predict). n states, m inputs, nd disturbances;
    n_measured measurements, of which the filter uses ``used`` (indices); n_sched, n_est:
    scheduling and estimated outputs; counts: grid points per axis; keep: the states among the
    estimates.

    The design tables hold per trim point (columns) the network rows a network evaluation
    blends: ``predict_rows`` the state rows and then vec Q (both blended at the prior),
    ``used_rows`` the used measurements' (at the prediction), ``posterior_rows`` the estimated
    and then the scheduling outputs' (at the posterior). Matrix expressions (MX: compiled as
    loops, so the C source stays small); each network evaluation reads the columns of the 2^k
    corners of p's grid cell (one parametric gather) and blends them. The cell and the gain
    are small scalar (SX) functions it calls."""
    N, W, nu, G = n + nd, n + m + 1, len(used), int(np.prod(counts))
    sym = ca.MX.sym
    state = sym("filter", N + N * N + n_sched * W + 1)
    z, P = state[:N], ca.reshape(state[N:N + N * N], N, N)
    S = ca.reshape(state[N + N * N:N + N * N + n_sched * W], n_sched, W)
    started = state[-1]
    inputs, measurements = sym("inputs", m), sym("measurements", n_measured)
    axes = sym("axes", sum(counts))
    tables = dict(predict=sym("predict_rows", n * W + N * N, G),
                  used=sym("used_rows", nu * W, G),
                  posterior=sym("posterior_rows", (n_est + n_sched) * W, G))
    x0, u0, scale, R = sym("x0", n), sym("u0", m), sym("scale", n), sym("R", nu, nu)
    dist_used, dist_est, dist_sched = sym("dist_used", nu, nd), sym("dist_est", n_est, nd), \
        sym("dist_sched", n_sched, nd)
    cell, gain = cell_function(counts), _gain_function(N, nu)
    n_corners = 2 ** len(counts)

    def network(zeta, part: str, size: int, jacobian: bool):
        """The first ``size`` network rows of table ``part`` at the augmented state zeta,
        scheduled by S (fixed over the sample): their values, the blended rows, with
        ``jacobian`` the values' Jacobian in zeta (chain rule through p: the weights' slopes,
        and the blended local model), and the blend of the table's rows after them. V[:, c]
        are the rows of the cell's corner c at zeta."""
        table = tables[part]
        rows = table.size1()
        D = zeta[n:]
        u = u0 + (inputs - u0) + D if input_dist else u0 + (inputs - u0)  # as u0 + du
        xu1 = ca.vertcat(x0 + scale * zeta[:n], u, 1.0)
        p = S @ xu1 if input_dist else S @ xu1 + dist_sched @ D
        corners, w, dw = cell(p, axes)
        blocks = table.get_nz(False, ca.Slice(0, rows), rows * corners)
        blended = _blend(blocks, w)
        at = _column_function(size, W)
        V = ca.horzcat(*[at(ca.reshape(blocks[:size * W, c], size, W), xu1)
                         for c in range(n_corners)])
        M = ca.reshape(blended[:size * W], size, W)
        rest = blended[size * W:]
        value = _blend(V, w)
        if not jacobian:
            return value, M, None, rest
        dp = ca.horzcat(S[:, :n] * ca.repmat(scale.T, n_sched, 1),
                        S[:, n:n + m] if input_dist else dist_sched)
        J = _product(_product(V, dw), dp) + ca.horzcat(M[:, :n] * ca.repmat(scale.T, size, 1),
                                       M[:, n:n + m] if input_dist else ca.MX(size, nd))
        return value, M, J, rest

    value, _, J, q = network(z, "predict", n, True)
    f = ca.vertcat((value - x0) / scale, z[n:])
    # F = [Fx; 0 I]: F P F' = [Fx P Fx', (Fx P)[:, n:]; P[n:, :] Fx', P[n:, n:]]
    Fx = J / ca.repmat(scale, 1, N)
    FxP = _product(Fx, P)
    FPF = ca.vertcat(ca.horzcat(_product(FxP, Fx.T), FxP[:, n:]),
                     ca.horzcat(_product(P[n:, :], Fx.T), P[n:, n:]))
    predicted = started > 0.5
    z1 = ca.if_else(predicted, f, z)
    P1 = ca.if_else(predicted, FPF + ca.reshape(q, N, N), P)
    h, _, H, _ = network(z1, "used", nu, True)
    if not input_dist:
        h = h + dist_used @ z1[n:]
        H = H + ca.horzcat(ca.MX(nu, n), dist_used)
    PHT = _product(P1, H.T)
    K = gain(PHT, _product(H, PHT) + R)
    y = ca.vertcat(*[measurements[i] for i in used])
    x = z1 + K @ (y - h)
    IKH_P = P1 - _product(K, _product(H, P1))     # (I - K H) P, then times (I - K H)'
    P2 = (IKH_P - _product(_product(IKH_P, H.T), K.T)) + _product(_product(K, R), K.T)
    posterior, S2, _, _ = network(x, "posterior", n_est + n_sched, False)
    estimates = ca.vertcat(x0[list(keep)] + scale[list(keep)] * x[list(keep)], x[n:],
                           posterior[:n_est] + dist_est @ x[n:])
    symbols = dict(filter=state, inputs=inputs, measurements=measurements,
                   axes=axes, x0=x0, u0=u0, scale=scale, R=R, dist_used=dist_used,
                   dist_est=dist_est, dist_sched=dist_sched,
                   **{f"{part}_rows": table for part, table in tables.items()})
    return ca.Function("acstudy_ekf_update", [symbols[k] for k in _INPUTS],
                       [ca.vertcat(x, ca.vec(P2), ca.vec(S2[n_est:, :]), 1.0), estimates],
                       list(_INPUTS), ["filter_next", "estimates"])


def _gain_function(N: int, nu: int) -> ca.Function:
    """The Kalman gain K = P H' S^-1 from P H' and the innovation covariance S."""
    PHT, S = ca.SX.sym("PHT", N, nu), ca.SX.sym("S", nu, nu)
    return ca.Function("acstudy_ekf_gain", [PHT, S], [ca.solve(S.T, PHT.T).T])


class EkfEstimator(UkfEstimator):
    """Extended Kalman filter on the local-model network of a trimmed grid model (the model,
    layout and estimates of :class:`~acstudy_control.ukf.UkfEstimator`)."""

    def __init__(self, params: EkfParams, context: EstimatorContext):
        self._trim = getattr(context.models.get(params.model), "trim", None)
        super().__init__(params, context)

    def _declare(self, plant) -> None:
        """The estimates (as the UKF's), the network rows the filter blends and its compiled
        update with the design written into its inputs."""
        super()._declare(plant)
        net, n, m = self.network, self.network.n, self.network.m
        sched = [n + r for r in self._srows]
        flat = net.rows(list(range(n)) + self._rows + self._erows + sched)
        width = n + m + 1
        start = n + len(self._rows) + len(self._erows)
        self._sched_rows = (flat.reshape(len(flat), -1, width)[:, start:start + len(sched)]
                            .reshape(len(flat), -1))
        q_flat = np.array([self._noise_at(p).ravel(order="F")
                           for p in product(*net.axis_lists)])
        model = self.model
        fn = _update_function(n, m, len(model.disturbances), len(self.layout.measured),
                              tuple(self._used), len(sched),
                              len(self._erows), tuple(len(a) for a in net.axis_lists),
                              not self._output_dist, tuple(self._keep))
        self._update_fn = f = bind([fn], compile_library([fn], "acstudy_ekf"))[fn.name()]
        blocks = flat.reshape(len(flat), -1, width)
        bounds = np.cumsum([0, n, len(self._rows)])

        def table(lo: int, hi: int, extra=None) -> np.ndarray:
            """Per trim point rows lo:hi of the local models (column by column), then
            ``extra``'s row for that point: the columns of a design table, column-major."""
            columns = [b[lo:hi].ravel(order="F") for b in blocks]
            if extra is not None:
                columns = [np.concatenate([c, e]) for c, e in zip(columns, extra)]
            return np.concatenate(columns)

        design = dict(predict_rows=table(0, n, q_flat), used_rows=table(bounds[1], bounds[2]),
                      posterior_rows=table(bounds[2], len(flat[0]) // width))
        design.update(axes=np.concatenate(net.axis_lists),
                      x0=model.x0, u0=model.u0, scale=model.scale,
                      R=model.R.ravel(order="F"), dist_used=self._dist_used.ravel(order="F"),
                      dist_est=self._dist_est.ravel(order="F"),
                      dist_sched=self._dist_sched.ravel(order="F"))
        for name, value in design.items():
            f.inputs[_INPUTS.index(name)][:] = value
        self._filter, self._in_u, self._in_y = f.inputs[:len(_SAMPLE)]
        self._next, self._estimates = f.outputs
        N = n + len(model.disturbances)
        self._z, self._P = self._filter[:N], self._filter[N:N + N * N]
        self._S = self._filter[N + N * N:-1]
        self._validity_tables()

    def _validity_tables(self) -> None:
        """The trim states and outputs per grid point and where the measured scheduling
        outputs are among the measurements (for ``validity``)."""
        net, trim, lay = self.network, self._trim, self.layout
        names = trim.names
        self._trim_x = trim.values["states"].reshape(-1, len(names["states"]))[
            :, [names["states"].index(s) for s in net.state_names]]
        self._trim_y = trim.values["outputs"].reshape(-1, len(names["outputs"]))[
            :, [names["outputs"].index(o) for o in net.output_names]]
        validity = self.params.validity or {}
        unknown = sorted(set(validity) - set(net.names))
        if unknown:
            raise ValueError(f"validity: {unknown} are not scheduling outputs of model "
                             f"{self.params.model!r} ({', '.join(net.names)})")
        unmeasured = sorted(set(validity) - set(lay.measured))
        if unmeasured:
            raise ValueError(f"validity: {unmeasured} are not measured (measured: "
                             f"{', '.join(lay.measured)})")
        self._checks = [(j, lay.measured.index(name), *validity[name])
                        for j, name in enumerate(net.names) if name in validity]
        self._passed = [(k, lay.measured.index(name)) for k, name in enumerate(lay.estimated)
                        if name in lay.measured]
        self._scheduled = [(j, lay.measured.index(name)) for j, name in enumerate(net.names)
                           if name in lay.measured]
        self._off = False

    def _noise_at(self, p) -> np.ndarray:
        """The discrete process-noise covariance of the filter model at trim point p."""
        m, net = self.model, self.network
        A, B, C, D, Bd, Dd = net.linearization(np.asarray(p))
        return augmented_model(self.params, self.layout, net.state_names, net.input_names,
                               net.output_names, m.x0, m.u0, m.y0, A, B, C, D, self.ts,
                               self._noise_std, (net.disturbance_names, Bd, Dd)).Q

    def reset(self, point: OperatingPoint) -> None:
        """The prior of ``point`` with the stationary covariance, scheduled at its p; off
        when a measured scheduling output of ``point`` is outside ``validity``."""
        self._p = np.array([point[name] for name in self.network.names], dtype=float)
        self._off = not self._valid([point[self.layout.measured[i]]
                                     for _, i, _, _ in self._checks])
        self._begin(self._prior(point))

    def _valid(self, values) -> bool:
        return all(low <= v <= high for (_, _, low, high), v in zip(self._checks, values))

    def _begin(self, prior: np.ndarray) -> None:
        index, w, _ = cell_weights(self.network.axis_lists, self._p)
        S = (w @ self._sched_rows[index]).reshape(len(self._srows), -1)
        self._z[:] = prior
        self._P[:] = self.model.P0.ravel(order="F")
        self._S[:] = S.ravel(order="F")
        self._filter[-1] = 0.0

    def _trim_at(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """States and outputs of the trim at p clipped to the grid (multilinear)."""
        w = self.network.weights(p[None])[0]
        return w @ self._trim_x, w @ self._trim_y

    def _while_off(self, measurements: np.ndarray) -> np.ndarray | None:
        """None when the filter runs (restarted from the trim at the measured point if it
        was off); else the estimates while off."""
        if not self._checks:
            return None
        for j, i in self._scheduled:
            self._p[j] = measurements[i]
        valid = self._valid(measurements[i] for _, i, _, _ in self._checks)
        if valid and not self._off:
            return None
        x, y = self._trim_at(self._p)
        if valid:
            self._off = False
            m = self.model
            self._begin(np.concatenate([(x - m.x0) / m.scale, np.zeros(len(m.disturbances))]))
            return None
        self._off = True
        outputs = y[[e - self.network.n for e in self._erows]]
        for k, i in self._passed:
            outputs[k] = measurements[i]
        return np.concatenate([x[self._keep], np.zeros(len(self.model.disturbances)),
                               outputs])

    def update(self, t: float, measurements: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """Predict with ``inputs`` (applied over the last sample; not at the first call),
        update with ``measurements``; the estimates at ``t`` (``validity``: the module
        docstring)."""
        off = self._while_off(measurements)
        if off is not None:
            return off
        self._in_u[:] = inputs
        self._in_y[:] = measurements
        self._update_fn()
        self._filter[:] = self._next
        return self._estimates.copy()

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
