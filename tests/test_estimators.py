"""Estimators "kalman", "ukf" and "ekf" on a linear plant (the quadruple tank of
studies/lti-demo.toml):

- consistency: over Monte Carlo runs of the plant with the process and measurement noise the
  filter assumes (simulated here from python-control's ZOH model and a quadrature of the noise
  integral), the average NEES lies inside its two-sided 95 % chi-square interval;
- the UKF on the local-model network of a jacobian-grid model equals the linear KF (a linear
  plant makes every local model the same linear model, and the unscented transform is exact for
  linear maps);
- so does the EKF on the same network (its Jacobian is then the linear model's);
- offset-free estimation of a constant unmeasured disturbance, against python-control's DC gains;
- the intensity of stated disturbance steps on the input disturbances: (g size)^2 / interval,
  g from python-control's DC gains, in the closed-form discrete covariance of a random walk;
- the multilinear cell weights and their derivatives against the full interpolation weights
  and finite differences;
- (slow) studies/paper-kalman.toml: hinf-lpv scheduled through "kalman" on vcc-mbm meets the
  paper-global-tracking criteria.
"""

import json
from itertools import product
import subprocess
import sys
from pathlib import Path

import casadi as ca
import control
import numpy as np
import pandas as pd
import pytest
import tomllib
from acstudy_control.ekf import EkfEstimator
from acstudy_control.estimators import EkfParams, KalmanEstimator, KalmanParams, UkfParams
from acstudy_control.scheduling import cell_function, cell_weights, grid_weights
from acstudy_control.ukf import LocalModelNetwork, UkfEstimator
from acstudy_lpv.jacobian_grid import JacobianGridParams, make_jacobian_grid
from acstudy_lti.plant import LtiParams, LtiPlant
from scipy.integrate import quad_vec
from scipy.linalg import expm
from scipy.stats import chi2

from acstudy import BuildContext, EstimatorContext
from acstudy.lpv import product_weights

ROOT = Path(__file__).resolve().parents[1]
TS = 0.5
OUTPUTS = ("y1", "y2")
NOISE = {"measurement_noise": {"y1": 0.01, "y2": 0.01},
         "state_noise": {"h1": 0.05, "h2": 0.05, "h3": 0.03, "h4": 0.03},
         "disturbance_noise": {"y1": 0.002, "y2": 0.003}}


@pytest.fixture(scope="module")
def plant():
    data = tomllib.loads((ROOT / "studies" / "lti-demo.toml").read_text())
    return LtiPlant(LtiParams.model_validate(data["plant"]["params"]))


@pytest.fixture(scope="module")
def grid(plant):
    params = JacobianGridParams(scheduling=["y1", "y2"],
                                trim={"y1": (-1.0, 1.0, 3), "y2": (-1.0, 1.0, 3)},
                                dense={"y1": 3, "y2": 3})
    return make_jacobian_grid(params).build(BuildContext(plant, {}))


def context(plant, point, models=None, ts=TS):
    return EstimatorContext(plant=plant, signals=plant.signals, measured=OUTPUTS, noise_std={},
                            models=models or {}, point=point, sample_time=ts)


def kalman(plant, point, **params):
    return KalmanEstimator(KalmanParams(**{**NOISE, **params}), context(plant, point))


def truth_model(plant):
    """ZOH model (python-control) and the discrete process-noise covariance by quadrature of
    int_0^T e^{F s} G G' e^{F' s} ds, for the state + output-disturbance random walks."""
    sys = control.c2d(control.ss(plant.A, plant.B, plant.C, plant.D), TS, method="zoh")
    n = plant.A.shape[0]
    F = np.zeros((n + 2, n + 2))
    F[:n, :n] = plant.A
    g = np.array([NOISE["state_noise"][f"h{i + 1}"] for i in range(n)]
                 + [NOISE["disturbance_noise"][y] for y in OUTPUTS])
    Q, _ = quad_vec(lambda s: expm(F * s) @ np.diag(g ** 2) @ expm(F * s).T, 0.0, TS)
    return np.asarray(sys.A), np.asarray(sys.B), Q


def average_nees(plant, runs, steps, measurement_std, seed=0):
    """Average NEES over ``runs`` at each step: truth simulated with the given sensor noise."""
    Phi, Gamma, Q = truth_model(plant)
    point = plant.trim({"y1": 0.5, "y2": 0.3})
    n = plant.A.shape[0]
    rng = np.random.default_rng(seed)
    Lq = np.linalg.cholesky(Q)
    nees = np.zeros((runs, steps))
    est = kalman(plant, point)
    model = est.model
    scale = np.concatenate([model.scale, np.ones(2)])
    for r in range(runs):
        est.reset(point)
        z = rng.multivariate_normal(np.zeros(n + 2), model.P0) * scale  # physical deviation
        u = point.inputs.copy()
        for k in range(steps):
            y = point.outputs + plant.C @ z[:n] + z[n:] + measurement_std * rng.standard_normal(2)
            estimate = est.update(k * TS, y, u)
            error = (np.concatenate([point.state + z[:n], z[n:]]) - estimate[:n + 2]) / scale
            nees[r, k] = error @ np.linalg.solve(est.covariance, error)
            u = point.inputs + np.array([0.4 * np.sin(0.05 * k), 0.3 * np.cos(0.03 * k)])
            z = np.concatenate([Phi @ z[:n] + Gamma @ (u - point.inputs), z[n:]]) \
                + Lq @ rng.standard_normal(n + 2)
    return nees.mean(axis=0), n + 2


def test_nees_lies_within_its_chi_square_bounds(plant):
    runs = 50
    mean, dim = average_nees(plant, runs, 80, measurement_std=0.01)
    low, high = chi2.ppf([0.025, 0.975], runs * dim) / runs
    inside = np.mean((mean > low) & (mean < high))
    assert inside >= 0.9, f"average NEES inside [{low:.2f}, {high:.2f}] at {inside:.0%} of steps"
    assert abs(mean.mean() / dim - 1) < 0.1


def test_nees_detects_an_inconsistent_filter(plant):
    runs = 50
    mean, dim = average_nees(plant, runs, 80, measurement_std=0.03)  # 3x the declared noise
    high = chi2.ppf(0.975, runs * dim) / runs
    assert np.mean(mean > high) > 0.9


def test_ukf_and_ekf_equal_the_kalman_filter_on_a_linear_model(plant, grid):
    point = plant.trim({"y1": 0.5, "y2": 0.3})
    filters = [kalman(plant, point),
               KalmanEstimator(KalmanParams(model="grid", **NOISE),
                               context(plant, point, {"grid": grid})),
               UkfEstimator(UkfParams(model="grid", **NOISE), context(plant, point, {"grid": grid})),
               EkfEstimator(EkfParams(model="grid", **NOISE), context(plant, point, {"grid": grid}))]
    sim = plant.simulator(TS)
    sim.reset(point)
    rng = np.random.default_rng(1)
    u, d = point.inputs.copy(), np.array([1.0, -0.5])
    for k in range(300):
        y = sim.outputs(u, d) + 0.01 * rng.standard_normal(2)
        kf, kf_grid, ukf, ekf = (est.update(k * TS, y, u) for est in filters)
        np.testing.assert_allclose(ukf, kf, rtol=0, atol=1e-11)
        np.testing.assert_allclose(ekf, kf, rtol=0, atol=1e-11)
        np.testing.assert_allclose(kf_grid, kf, rtol=0, atol=1e-11)
        for est in filters[2:]:
            np.testing.assert_allclose(est.covariance, filters[0].covariance, rtol=1e-11,
                                       atol=1e-13)
        u = point.inputs + np.array([0.5 * np.sin(0.02 * k), 0.2])
        sim.advance(u, d)


# Offset test tuning: little state noise, so the filter explains an offset by its disturbance
# states; the slowest estimator mode is then the plant's (about 90 s), 1500 s settle it.
OFFSET = {"output": {"y1": 0.01, "y2": 0.01}, "input": {"v1": 0.05, "v2": 0.05}}


@pytest.mark.parametrize("disturbance_model", ["output", "input"])
def test_offset_free_estimate_of_a_constant_disturbance(plant, grid, disturbance_model):
    ts = 2.0
    params = {"measurement_noise": NOISE["measurement_noise"],
              "state_noise": {f"h{i}": 0.001 for i in range(1, 5)},
              "disturbance_noise": OFFSET[disturbance_model],
              "disturbance_model": disturbance_model}
    point = plant.trim({"y1": 0.5, "y2": 0.3})
    q = np.array([1.0, 0.5])  # cm^3/s into the lower tanks, unknown to the filters
    filters = [KalmanEstimator(KalmanParams(**params), context(plant, point, ts=ts)),
               UkfEstimator(UkfParams(model="grid", **params),
                            context(plant, point, {"grid": grid}, ts)),
               EkfEstimator(EkfParams(model="grid", **params),
                            context(plant, point, {"grid": grid}, ts))]
    sim = plant.simulator(ts)
    sim.reset(point)
    for k in range(round(1500 / ts)):
        y = sim.outputs(point.inputs, q)
        estimates = [est.update(k * ts, y, point.inputs) for est in filters]
        sim.advance(point.inputs, q)
    n = plant.A.shape[0]
    disturbance_gain = control.dcgain(control.ss(plant.A, plant.Bd, plant.C, plant.Dd))
    if disturbance_model == "output":
        expected = disturbance_gain @ q
    else:  # the input offset with the same steady-state output effect
        expected = np.linalg.solve(control.dcgain(control.ss(plant.A, plant.B, plant.C,
                                                             plant.D)), disturbance_gain @ q)
    for estimate in estimates:
        np.testing.assert_allclose(estimate[-2:], y, atol=1e-6)      # estimated outputs
        np.testing.assert_allclose(estimate[n:n + 2], expected, rtol=1e-5)


@pytest.mark.parametrize("estimator", ["kalman", "ekf"])
def test_disturbance_steps_set_the_input_disturbance_intensity(plant, grid, estimator):
    point = plant.trim({"y1": 0.5, "y2": 0.3})
    size, interval, floor = np.array([2.0, 1.0]), np.array([50.0, 200.0]), np.array([0.01, 0.02])
    params = {"measurement_noise": NOISE["measurement_noise"], "disturbance_model": "input",
              "disturbance_noise": {"v1": floor[0], "v2": floor[1]},
              "disturbance_steps": {"q1": {"size": size[0], "interval": interval[0]},
                                    "q2": {"size": size[1], "interval": interval[1]}}}
    if estimator == "kalman":
        est = KalmanEstimator(KalmanParams(**params), context(plant, point))
    else:
        est = EkfEstimator(EkfParams(model="grid", **params), context(plant, point, {"grid": grid}))
    # g: the input offsets with the steady-state effect of unit steps of q1, q2
    Gu = control.dcgain(control.ss(plant.A, plant.B, plant.C, plant.D))
    Gd = control.dcgain(control.ss(plant.A, plant.Bd, plant.C, plant.Dd))
    g = np.linalg.solve(Gu, Gd)
    intensity = floor ** 2 + (g ** 2) @ (size ** 2 / interval)
    # the disturbances are random walks no state drives: their block of Q is intensity x ts
    n = plant.A.shape[0]
    np.testing.assert_allclose(est.model.Q[n:, n:], np.diag(intensity) * TS, rtol=1e-9)
    with pytest.raises(ValueError, match="disturbance_steps names \\['q9'\\] are not "
                                         "disturbances of the design model"):
        KalmanEstimator(KalmanParams(**{**params, "disturbance_steps": {
            "q9": {"size": 1.0, "interval": 1.0}}}), context(plant, point))
    with pytest.raises(ValueError, match='disturbance_steps needs disturbance_model = "input"'):
        KalmanEstimator(KalmanParams(**{**params, "disturbance_model": "output",
                                        "disturbance_noise": {}}), context(plant, point))


def test_cell_weights_and_their_slopes():
    axes = [[180e3, 188e3, 196e3, 220e3], [2.0, 8.5, 15.0]]
    tables = [(axis, np.eye(len(axis))) for axis in axes]
    rng = np.random.default_rng(3)
    for p in rng.uniform([175e3, 0.0], [225e3, 17.0], size=(40, 2)):
        index, w, dw = cell_weights(axes, p)
        full = np.zeros(12)
        full[index] = w
        clipped = [min(max(v, a[0]), a[-1]) for v, a in zip(p, axes)]
        np.testing.assert_allclose(full, product_weights(tables, clipped), atol=1e-15)
        for k in range(2):
            step = 1e-4 * (axes[k][1] - axes[k][0])
            slope = np.zeros(12)
            slope[index] = dw[k]
            if not axes[k][0] <= p[k] <= axes[k][-1]:
                assert np.all(dw[k] == 0)              # clipped: the weights do not move
                continue
            plus, minus = p.copy(), p.copy()
            plus[k] += step
            minus[k] -= step
            if not axes[k][0] < minus[k] < plus[k] < axes[k][-1]:
                continue
            hi, lo = np.zeros(12), np.zeros(12)
            i, v, _ = cell_weights(axes, plus)
            hi[i] = v
            i, v, _ = cell_weights(axes, minus)
            lo[i] = v
            np.testing.assert_allclose(slope, (hi - lo) / (2 * step), atol=1e-9 / step)


def test_grid_weights_are_the_cell_weights_over_the_whole_grid():
    """The CasADi weights of the compiled filters: the full interpolation weights (clipped to
    the box), on and between grid lines; their slopes those of the cell inside the box."""
    axes = [[180e3, 188e3, 196e3, 220e3], [2.0, 8.5, 15.0]]
    tables = [(axis, np.eye(len(axis))) for axis in axes]
    p = ca.SX.sym("p", 2)
    w = grid_weights([ca.SX(ca.DM(axis)) for axis in axes], p)
    weights = ca.Function("w", [p], [w, ca.jacobian(w, p)])
    rng = np.random.default_rng(5)
    points = list(rng.uniform([175e3, 0.0], [225e3, 17.0], size=(40, 2)))
    points += [np.array(v) for v in product(*axes)]            # on the grid lines
    for q in points:
        value, slope = (np.array(v) for v in weights(q))
        clipped = [min(max(v, a[0]), a[-1]) for v, a in zip(q, axes)]
        np.testing.assert_allclose(value.ravel(), product_weights(tables, clipped), atol=1e-15)
        if all(a[0] < v < a[-1] for v, a in zip(q, axes)):
            index, _, dw = cell_weights(axes, q)
            expected = np.zeros((12, 2))
            expected[index] = dw.T
            np.testing.assert_allclose(slope, expected, atol=1e-15)


def test_cell_function_is_cell_weights():
    """The compiled filters' cell look-up: the corners, weights and slopes of cell_weights,
    inside, outside and on the grid lines."""
    axes = [[180e3, 188e3, 196e3, 220e3], [2.0, 8.5, 15.0]]
    cell = cell_function((4, 3))
    rng = np.random.default_rng(6)
    points = list(rng.uniform([175e3, 0.0], [225e3, 17.0], size=(40, 2)))
    points += [np.array(v) for v in product(*axes)]
    for q in points:
        index, w, dw = cell_weights(axes, q)
        corners, weights, slopes = (np.array(v) for v in cell(q, np.concatenate(axes)))
        assert corners.ravel().tolist() == index
        np.testing.assert_allclose(weights.ravel(), w, rtol=0, atol=1e-15)
        np.testing.assert_allclose(slopes, dw.T, rtol=0, atol=1e-15)


def test_network_weights_are_the_multilinear_interpolation_weights(grid):
    network = LocalModelNetwork(grid.trim, TS)
    rng = np.random.default_rng(2)
    P = rng.uniform(-1.5, 1.5, size=(50, 2))  # inside and outside the box (clipped)
    tables = [(list(axis), np.eye(len(axis))) for axis in grid.trim.model.axes.values()]
    expected = [product_weights(tables, np.clip(p, -1.0, 1.0)) for p in P]
    np.testing.assert_allclose(network.weights(P), expected, atol=1e-15)


def test_bad_names_are_clear_errors(plant, grid):
    point = plant.trim({"y1": 0.0, "y2": 0.0})
    with pytest.raises(ValueError, match="measurements \\['y3'\\] are not measured outputs"):
        kalman(plant, point, measurements=["y3"])
    with pytest.raises(ValueError, match="measurement_noise needs a standard deviation for 'y2'"):
        KalmanEstimator(KalmanParams(measurement_noise={"y1": 0.01}), context(plant, point))
    with pytest.raises(ValueError, match="state_noise names \\['h9'\\]"):
        kalman(plant, point, state_noise={"h9": 1.0})
    with pytest.raises(ValueError, match="disturbance_noise names \\['y1'\\] are not among "
                                         "v1, v2"):
        kalman(plant, point, disturbance_model="input", disturbance_noise={"y1": 1.0})


PLATEAUS = [(0.0, 300.0), (360.0, 600.0), (660.0, 900.0)]  # pe reference plateaus, s
SETTLE = 30.0  # s after a plateau starts


@pytest.mark.slow
def test_paper_kalman_study(tmp_path):
    """hinf-lpv scheduled through "kalman" on vcc-mbm meets the paper-global-tracking criteria
    (pe within 2 kPa on each plateau after settling, SH within 3 K after 20 s and never below
    1 K), as the low-pass version does; the filter's pe and SH are better than the raw
    measurements against the true outputs."""
    done = subprocess.run([sys.executable, "-m", "acstudy.cli", "run",
                           str(ROOT / "studies" / "paper-kalman.toml"), "-o", str(tmp_path)],
                          capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stdout + done.stderr
    out = tmp_path / "paper-kalman"
    manifest = json.loads((out / "manifest.json").read_text())
    traces = {r["controller"]: pd.read_parquet(out / r["trace"]) for r in manifest["runs"]}
    for name in ("hinf-lpv-kalman", "hinf-lpv-lowpass"):
        trace = traces[name]
        t = trace["time"].to_numpy()
        pe_error = np.abs(trace["output/pe"] - trace["reference/pe"]).to_numpy()
        for start, end in PLATEAUS:
            settled = (t >= start + SETTLE) & (t <= end)
            assert pe_error[settled].max() < 2e3, (name, start, pe_error[settled].max())
        sh = trace["output/SH"].to_numpy()
        assert np.abs(sh - trace["reference/SH"].to_numpy())[t >= 20.0].max() < 3.0, name
        assert sh.min() > 1.0, name
    trace = traces["hinf-lpv-kalman"]
    for signal in ("pe", "SH"):
        true = trace[f"output/{signal}"]
        estimate_rms = np.sqrt(np.mean((trace[f"internal/kf.{signal}"] - true) ** 2))
        measured_rms = np.sqrt(np.mean((trace[f"measurement/{signal}"] - true) ** 2))
        assert estimate_rms < 0.6 * measured_rms, (signal, estimate_rms, measured_rms)
