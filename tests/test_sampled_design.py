"""The sampled-data design of hinf-lpv against independent references: the w-plane plant is the
inverse Tustin map of the ZOH discretization (python-control ``sample_system``), it keeps the
H-inf norm (python-control's discrete norm), the Tustin discretization is python-control's, and
the design-grid weights interpolate multilinear functions exactly."""

import control
import numpy as np
import pytest
from acstudy_control.scheduling import GridSchedule
from acstudy_control.weights import (DesignWeights, generalized_plant,
                                     sampled_generalized_plant, tustin, w_plane)
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import cont2discrete

H = 0.1


def random_plant(seed, n=4, m=2, q=2, md=2):
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n)) - 3.0 * np.eye(n)
    return (A, rng.standard_normal((n, m)), rng.standard_normal((n, md)),
            rng.standard_normal((q, n)), np.zeros((q, m)), 0.1 * rng.standard_normal((q, md)))


def weights(integral_action):
    return DesignWeights(np.array([0.3, 0.1]), np.array([0.5, 0.2]), np.array([2.0, 1.0]),
                         np.array([0.5, 0.2]), integral_action=integral_action)


def response(sys, omega):
    """Frequency response (outputs x inputs) of a continuous or discrete system at omega."""
    point = np.exp(1j * omega * sys.dt) if sys.dt else 1j * omega
    return sys(point)


@pytest.mark.parametrize("seed", range(3))
def test_w_plane_inverts_tustin(seed):
    A, B, _, C, _, _ = random_plant(seed)
    D = np.random.default_rng(seed).standard_normal((C.shape[0], B.shape[1]))
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, D), H, method="bilinear")
    for got, want in zip(w_plane(Ad, Bd, Cd, Dd, H), (A, B, C, D)):
        assert np.allclose(got, want, atol=1e-10)


@pytest.mark.parametrize("seed", range(3))
def test_w_plane_plant_is_the_zoh_plant_on_the_warped_axis(seed):
    plant = random_plant(seed)
    P = generalized_plant(*plant, weights(False))
    Pd = control.sample_system(P, H, method="zoh")
    Pw = sampled_generalized_plant(*plant, weights(False), H)
    for omega in (0.01, 0.3, 3.0, 20.0, 30.0):
        warped = 2.0 / H * np.tan(omega * H / 2)
        assert np.allclose(response(Pw, warped), response(Pd, omega), atol=1e-9)


def test_integral_action_is_a_discrete_accumulator_of_the_rate():
    plant = random_plant(7)
    A, B, _, C, D, _ = plant
    Pw = sampled_generalized_plant(*plant, weights(True), H)
    back = control.sample_system(Pw, H, method="tustin")
    G = control.sample_system(control.ss(A, B, C, D), H, method="zoh")
    accumulator = control.tf([H], [1.0, -1.0], H)
    nw, q, m = 2 + 2 + 2, 2, 2
    for omega in (0.05, 1.0, 10.0):
        z = np.exp(1j * omega * H)
        full = back(z)
        # measured error e_m = r - y: from the rate v through the accumulator and the ZOH plant
        assert np.allclose(full[-q:, nw:], -G(z) * accumulator(z), atol=1e-9)
        # z_u = W_u v, a constant weight on the rate
        assert np.allclose(full[q:q + m, nw:], np.diag([2.0, 1.0]), atol=1e-9)


def test_w_plane_keeps_the_hinf_norm():
    plant = random_plant(3)
    Pw = sampled_generalized_plant(*plant, weights(False), H)
    Pd = control.sample_system(generalized_plant(*plant, weights(False)), H, method="zoh")
    w_to_ze = (slice(0, 2), slice(0, 6))  # w -> z_e, open loop (stable)
    stable = control.ss(Pw.A, Pw.B[:, w_to_ze[1]], Pw.C[w_to_ze[0]], Pw.D[w_to_ze])
    discrete = control.ss(Pd.A, Pd.B[:, w_to_ze[1]], Pd.C[w_to_ze[0]], Pd.D[w_to_ze], H)
    assert control.norm(stable, "inf") == pytest.approx(control.norm(discrete, "inf"), rel=1e-6)


def test_tustin_matches_python_control():
    A, B, _, C, _, _ = random_plant(5)
    D = np.eye(2)
    Kd = control.sample_system(control.ss(A, B, C, D), H, method="tustin")
    e = np.random.default_rng(0).standard_normal((2, 60))
    want = control.forced_response(Kd, U=e).outputs
    Ad, Bd, Cd, Dd = tustin(A, B, C, D, H)
    x, got = np.zeros(A.shape[0]), []
    for k in range(e.shape[1]):
        got.append(Cd @ x + Dd @ e[:, k])
        x = Ad @ x + Bd @ e[:, k]
    assert np.allclose(np.array(got).T, want, atol=1e-10)
    assert all(np.allclose(a, b) for a, b in zip(w_plane(Ad, Bd, Cd, Dd, H), (A, B, C, D)))


coefficients = st.lists(st.floats(-10, 10), min_size=4, max_size=4)
unit = st.floats(0.0, 1.0)


@settings(max_examples=50, deadline=None)
@given(coefficients, unit, unit)
def test_grid_weights_interpolate_multilinear_functions(c, s, t):
    schedule = GridSchedule({"pe": (180e3, 220e3), "SH": (4.0, 12.0)}, {"pe": 3, "SH": 4})
    p = np.array([180e3 + 40e3 * s, 4.0 + 8.0 * t])

    def f(q):  # bilinear within every cell only if it is bilinear globally
        return c[0] + c[1] * q[0] / 1e4 + c[2] * q[1] + c[3] * q[0] / 1e4 * q[1]
    w = schedule.weights(p)
    assert np.all(w >= 0) and w.sum() == pytest.approx(1.0)
    assert np.count_nonzero(w) <= 4
    assert w @ np.array([f(q) for q in schedule.points]) == pytest.approx(f(p), abs=1e-8)


def test_grid_weights_select_design_points_and_clip():
    schedule = GridSchedule({"a": (0.0, 1.0), "b": (-1.0, 1.0)}, {"a": 2, "b": 3})
    for r, point in enumerate(schedule.points):
        assert np.array_equal(schedule.weights(point), np.eye(6)[r])
    assert np.array_equal(schedule.weights([5.0, -7.0]), schedule.weights([1.0, -1.0]))
