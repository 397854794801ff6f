"""The quadruple tank against Johansson (2000): operating point P-, time constants, and the
small-signal response of the nonlinear simulator against the matrix exponential."""

import numpy as np
import pytest
from acstudy_template.tanks import QuadrupleTank, TankParams
from scipy.linalg import expm

from acstudy.testing import check_plant

# Johansson (2000), Table 2 (P-): levels in cm, voltages in V, time constants in s
P_MINUS_LEVELS = np.array([12.4, 12.7, 1.8, 1.4]) / 100
P_MINUS_TIME_CONSTANTS = np.array([62.0, 90.0, 23.0, 30.0])


def test_contract():
    check_plant(QuadrupleTank(TankParams()), {"h1": 0.124, "h2": 0.127}, sample_time=1.0)


def test_operating_point_p_minus():
    plant = QuadrupleTank(TankParams())
    point = plant.trim({"v1": 3.0, "v2": 3.0})
    # the paper rounds levels to 1 mm and its parameters to 2-3 digits
    assert np.allclose(point.state, P_MINUS_LEVELS, rtol=0, atol=2e-3)
    back = plant.trim({"h1": point["h1"], "h2": point["h2"]})
    assert np.allclose(back.inputs, [3.0, 3.0], rtol=1e-12)
    mixed = plant.trim({"h1": point["h1"], "v2": 3.0})
    assert np.allclose(mixed.state, point.state, rtol=1e-12)


def test_linearization_matches_the_papers_time_constants():
    plant = QuadrupleTank(TankParams())
    point = plant.trim({"v1": 3.0, "v2": 3.0})
    lin = plant.linearize(point)
    area = np.array(TankParams().area)
    T = area / np.array(TankParams().outlet) * np.sqrt(2 * point.state / 9.81)
    assert np.allclose(np.diag(lin.A), -1 / T, rtol=1e-12)
    assert lin.A[0, 2] == pytest.approx(area[2] / (area[0] * T[2]))
    assert lin.A[1, 3] == pytest.approx(area[3] / (area[1] * T[3]))
    assert np.allclose(T, P_MINUS_TIME_CONSTANTS, rtol=0.05)


def test_small_step_follows_the_linearization():
    plant = QuadrupleTank(TankParams())
    point = plant.trim({"v1": 3.0, "v2": 3.0})
    lin = plant.linearize(point)
    sim = plant.simulator(5.0)
    sim.reset(point)
    dv = np.array([0.01, -0.01])
    n = len(point.state)
    augmented = np.zeros((n + 2, n + 2))
    augmented[:n, :n], augmented[:n, n:] = lin.A, lin.B
    dx = np.zeros(n)
    for _ in range(40):
        sim.advance(point.inputs + dv, point.disturbances)
        dx = (expm(augmented * 5.0) @ np.r_[dx, dv])[:n]
        # second-order small: 0.3 % of a 0.01 V step's deviation
        assert np.allclose(sim.state - point.state, dx, rtol=0, atol=3e-3 * np.abs(dx).max())
