"""Estimators "kalman" and "ukf" on a linear plant (the quadruple tank of studies/lti-demo.toml):

- consistency: over Monte Carlo runs of the plant with the process and measurement noise the
  filter assumes (simulated here from python-control's ZOH model and a quadrature of the noise
  integral), the average NEES lies inside its two-sided 95 % chi-square interval;
- the UKF on the local-model network of a jacobian-grid model equals the linear KF (a linear
  plant makes every local model the same linear model, and the unscented transform is exact for
  linear maps);
- offset-free estimation of a constant unmeasured disturbance, against python-control's DC gains;
- (slow) studies/paper-kalman.toml: hinf-lpv scheduled through "kalman" on vcc-mbm meets the
  paper-global-tracking criteria.
"""

import json
import subprocess
import sys
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest
import tomllib
from acstudy_control.estimators import KalmanEstimator, KalmanParams, UkfParams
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


def test_ukf_equals_the_kalman_filter_on_a_linear_model(plant, grid):
    point = plant.trim({"y1": 0.5, "y2": 0.3})
    filters = [kalman(plant, point),
               KalmanEstimator(KalmanParams(model="grid", **NOISE),
                               context(plant, point, {"grid": grid})),
               UkfEstimator(UkfParams(model="grid", **NOISE), context(plant, point, {"grid": grid}))]
    sim = plant.simulator(TS)
    sim.reset(point)
    rng = np.random.default_rng(1)
    u, d = point.inputs.copy(), np.array([1.0, -0.5])
    for k in range(300):
        y = sim.outputs(u, d) + 0.01 * rng.standard_normal(2)
        kf, kf_grid, ukf = (est.update(k * TS, y, u) for est in filters)
        np.testing.assert_allclose(ukf, kf, rtol=0, atol=1e-11)
        np.testing.assert_allclose(kf_grid, kf, rtol=0, atol=1e-11)
        np.testing.assert_allclose(filters[2].covariance, filters[0].covariance, rtol=1e-11,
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
