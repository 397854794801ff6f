"""The compiled update of estimator "ekf" against filterpy's ``ExtendedKalmanFilter``.

A nonlinear local-model network: the linear quadruple tank's jacobian-grid trim points
(studies/lti-demo.toml, 3 x 3 over y1, y2 in [-1, 1]) with matrices that differ from point to
point, so that the weights' slopes enter the Jacobians. The reference is filterpy's EKF driven
per step with the network prediction (numpy: ``LocalModelNetwork.weights`` / ``blend``), its
Jacobians F and H by a five-point central difference (exact for the cubic a network is in the
state inside a grid cell, to round-off), the process noise blended from the trim points at the
predicted point, and R; the schedule is the fixed-point pass of the module docstring. Over a
sequence of steps that crosses the grid-cell boundary y1 = 0 (and y2 = 0), the compiled filter's
state and covariance equal filterpy's to 1e-10, for both disturbance models.
"""

import dataclasses
from itertools import product

import numpy as np
import pytest
from acstudy_control.ekf import EkfEstimator
from acstudy_control.estimators import EkfParams
from acstudy_control.ukf import LocalModelNetwork
from acstudy_lpv.grid_model import JacobianGridModel
from filterpy.kalman import ExtendedKalmanFilter
from test_estimators import TS, grid, plant  # noqa: F401 (the tank and its trim grid)

from acstudy import EstimatorContext
from acstudy.lpv import GridLPV

NOISE = {"measurement_noise": {"y1": 0.01, "y2": 0.01},
         "state_noise": {"h1": 0.05, "h2": 0.05, "h3": 0.03, "h4": 0.03}}


@pytest.fixture(scope="module")
def network_model(grid):
    """The tank's trim grid with point-dependent A, B, C (a nonlinear network)."""
    trim_grid = grid.trim.model
    m = trim_grid.matrices
    y1, y2 = np.meshgrid(*trim_grid.axes.values(), indexing="ij")
    a = (1.0 + 0.3 * y1 - 0.2 * y2)[..., None, None]
    b = (1.0 + 0.25 * y2 + 0.1 * y1 * y2)[..., None, None]
    c = (1.0 + 0.15 * y1)[..., None, None]
    varied = GridLPV(trim_grid.axes, m.A * a, m.B * b, m.C * c, m.D, Bd=m.Bd, Dd=m.Dd,
                     **trim_grid.signal_names())
    return JacobianGridModel(grid, dataclasses.replace(grid.trim, model=varied))


class _Reference(ExtendedKalmanFilter):
    """filterpy's EKF whose prediction is the network's (``fx`` sets x, F and Q)."""

    def __init__(self, fx, **kwargs):
        super().__init__(**kwargs)
        self._fx = fx

    def predict_x(self, u=0):
        self.x, self.F, self.Q = self._fx(self.x[:, 0])


def jacobian(fn, z, cell):
    """Five-point central difference (exact for polynomials of degree <= 4) with steps that
    keep the stencil inside the grid cell of z (``cell``: z -> its cell)."""
    columns = []
    for j in range(len(z)):
        e = np.zeros(len(z))
        e[j] = 1e-2
        while len({cell(z + s * e) for s in (-2, 0, 2)}) > 1:
            e[j] /= 4
        columns.append((8 * (fn(z + e) - fn(z - e)) - (fn(z + 2 * e) - fn(z - 2 * e)))
                       / (12 * e[j]))
    return np.column_stack(columns)


class NetworkModel:
    """The filter model of the module docstring, in numpy, from the network and the
    estimator's design (x0, u0, scale, the rows it uses, Q at each trim point)."""

    def __init__(self, est: EkfEstimator, network: LocalModelNetwork, input_dist: bool):
        self.est, self.net, self.input_dist = est, network, input_dist
        m = est.model
        self.n, self.nd = network.n, len(m.disturbances)
        self.used = [network.n + network.output_names.index(y) for y in est.layout.used]
        self.sched = [network.n + network.output_names.index(y) for y in network.names]
        self.Q = np.array([est._noise_at(p) for p in product(*network.axis_lists)])
        self.S = None

    def xu1(self, z, u):
        m, n = self.est.model, self.n
        u_eff = u + z[n:] if self.input_dist else u
        return np.concatenate([m.x0 + m.scale * z[:n], u_eff, [1.0]])

    def p(self, z, u):
        p = self.S @ self.xu1(z, u)
        return p if self.input_dist else p + self.est._dist_sched @ z[self.n:]

    def rows(self, z, u):
        return self.net.blend(self.net.weights(self.p(z, u)[None]))[0]

    def fx(self, z, u):
        m, n = self.est.model, self.n
        x = self.rows(z, u)[:n] @ self.xu1(z, u)
        return np.concatenate([(x - m.x0) / m.scale, z[n:]])

    def hx(self, z, u):
        y = self.rows(z, u)[self.used] @ self.xu1(z, u)
        return y if self.input_dist else y + self.est._dist_used @ z[self.n:]

    def schedule(self, p):
        self.S = self.net.blend(self.net.weights(np.atleast_2d(p)))[0][self.sched]

    def cell(self, z, u):
        return tuple(np.searchsorted(axis, v) for axis, v in
                     zip(self.net.axis_lists, self.p(z, u)))


@pytest.mark.parametrize("disturbance_model", ["input", "output"])
def test_compiled_ekf_equals_filterpy_across_a_cell_boundary(plant, network_model,
                                                             disturbance_model):
    point = plant.trim({"y1": 0.6, "y2": 0.4})
    est = EkfEstimator(EkfParams(model="grid", disturbance_model=disturbance_model, **NOISE),
                       EstimatorContext(plant=plant, signals=plant.signals,
                                        measured=("y1", "y2"), noise_std={},
                                        models={"grid": network_model}, point=point,
                                        sample_time=TS))
    ref = NetworkModel(est, est.network, disturbance_model == "input")
    ref.schedule([point[name] for name in est.network.names])

    def predict(z):
        w = est.network.weights(ref.p(z, u)[None])[0]
        Q = np.tensordot(w, ref.Q, axes=1)
        F = jacobian(lambda v: ref.fx(v, u), z, lambda v: ref.cell(v, u))
        return ref.fx(z, u)[:, None], F, Q

    kf = _Reference(predict, dim_x=ref.n + ref.nd, dim_z=2)
    kf.x, kf.P, kf.R = est.state[:, None], est.covariance, est.model.R
    rng = np.random.default_rng(4)
    u = point.inputs.copy()
    cells = set()
    for k in range(60):
        y = np.array([0.6 - 0.02 * k, 0.4 - 0.015 * k]) + 0.01 * rng.standard_normal(2)
        est.update(k * TS, y, u)
        if k:
            kf.predict()
        z = kf.x[:, 0]
        H = jacobian(lambda v: ref.hx(v, u), z, lambda v: ref.cell(v, u))
        kf.update(y[:, None], lambda x: H, lambda x: ref.hx(x[:, 0], u)[:, None])
        cells.add(ref.cell(kf.x[:, 0], u))
        ref.schedule(ref.p(kf.x[:, 0], u))
        np.testing.assert_allclose(est.state, kf.x[:, 0], rtol=0,
                                   atol=1e-10 * np.abs(kf.x).max())
        np.testing.assert_allclose(est.covariance, kf.P, rtol=0,
                                   atol=1e-10 * np.abs(kf.P).max())
        u = point.inputs + np.array([0.3 * np.sin(0.2 * k), -0.2 * np.cos(0.1 * k)])
    assert len(cells) >= 3, f"the estimate visited the grid cells {cells} only"


@pytest.mark.parametrize("shape", [(11, 13, 13), (13, 2, 13), (2, 13, 1)])
def test_column_products_and_blends_sum_in_the_matrix_product_order(shape):
    """The update's scalar column products and weighted-column blends give CasADi's own
    matrix product (which sums over the inner index in order) to the last bit, in CasADi's
    virtual machine, and numpy's product to round-off."""
    import casadi as ca
    from acstudy_control.ekf import _blend, _product

    rows, inner, columns = shape
    rng = np.random.default_rng(7)
    a, b = rng.standard_normal((rows, inner)), rng.standard_normal((inner, columns))
    A, B = ca.MX.sym("A", rows, inner), ca.MX.sym("B", inner, columns)
    fn = ca.Function("f", [A, B], [_product(A, B), A @ B, _blend(A, B[:, 0])])
    ours, casadi_product, blend = (np.array(v) for v in fn(a, b))
    assert np.array_equal(ours, casadi_product)
    assert np.array_equal(blend[:, 0], casadi_product[:, 0])
    np.testing.assert_allclose(ours, a @ b, rtol=1e-13, atol=1e-13)
