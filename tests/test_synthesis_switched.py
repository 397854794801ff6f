"""hinf_switched: the Lyapunov identity behind its switching condition, reduction to the single
LPV design, monotonicity in the hysteresis, a closed-form optimum, and the verification."""

from __future__ import annotations

import control
import numpy as np
import pytest

from acstudy.synthesis import (SolverError, SwitchingSurface, affine_basis, hinf_rate_bounded,
                               hinf_switched)
from acstudy.synthesis.plant import Partition, closed_loop

BASIS = affine_basis(1)
RATE = [0.5]


def plant(p: float) -> control.StateSpace:
    """A lightly damped oscillator whose frequency 1 + 0.9 p varies on p in [-1, 1]; w = [process
    noise (2), sensor noise], z = [x1, u (2)], y = x1 + noise, u = force on both states."""
    w = 1 + 0.9 * p
    A = np.array([[0.0, w], [-w, -0.3]])
    B1, B2 = np.hstack([np.eye(2), np.zeros((2, 1))]), np.eye(2)
    C1, C2 = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 0.0]]), np.array([[1.0, 0.0]])
    D = np.zeros((4, 5))
    D[1:3, 3:5] = np.eye(2)
    D[3, 2] = 1.0
    return control.ss(A, np.hstack([B1, B2]), np.vstack([C1, C2]), D)


def grid(lo: float, hi: float, count: int = 2):
    return [((p,), plant(p)) for p in np.linspace(lo, hi, count)]


def surfaces(up: float, down: float) -> list[SwitchingSurface]:
    """Two subsets along p: 0 -> 1 at p = up, 1 -> 0 at p = down."""
    return [SwitchingSurface(0, 1, np.array([up]), np.array([up])),
            SwitchingSurface(1, 0, np.array([down]), np.array([down]))]


def scalar_plant(a: float) -> control.StateSpace:
    """A = a, B1 = [1 0], B2 = 1, C1 = [1; 0], D12 = [0; 1], C2 = 1, D21 = [0 1]: the optimal
    H-inf level is a + sqrt(a^2 + 2)."""
    return control.ss([[a]], [[1.0, 0.0, 1.0]], [[1.0], [0.0], [1.0]],
                      [[0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])


def test_closed_loop_lyapunov_function_in_estimate_coordinates():
    # V = [x; xK]^T P [x; xK] with P the closed-loop matrix built from X, Y and M as the
    # reconstruction does (N M^T = I - X Y); the module's identity:
    # V = x^T Y^-1 x + (x - xh)^T (X - Y^-1) (x - xh), xh = Y M^-T xK
    rng = np.random.default_rng(0)
    n = 4
    G = rng.standard_normal((n, n))
    Y = G @ G.T + np.eye(n)
    H = rng.standard_normal((n, n))
    X = np.linalg.inv(Y) + H @ H.T + 0.1 * np.eye(n)       # X > Y^-1: coupling holds
    M = rng.standard_normal((n, n)) + 2 * np.eye(n)
    N = (np.eye(n) - X @ Y) @ np.linalg.inv(M.T)
    W = -N.T @ Y @ np.linalg.inv(M.T)
    P = np.block([[X, N], [N.T, W]])
    Pinv = np.linalg.inv(P)
    assert np.allclose(Pinv[:n, :n], Y) and np.allclose(Pinv[:n, n:], M)
    for _ in range(5):
        x, xk = rng.standard_normal(n), rng.standard_normal(n)
        xh = Y @ np.linalg.solve(M.T, xk)
        V = np.concatenate([x, xk]) @ P @ np.concatenate([x, xk])
        Yi = np.linalg.inv(Y)
        assert V == pytest.approx(x @ Yi @ x + (x - xh) @ (X - Yi) @ (x - xh), rel=1e-9)


@pytest.fixture(scope="module")
def switched():
    return hinf_switched([grid(-1, 0.2), grid(-0.2, 1)], 1, 2, BASIS, RATE, surfaces(0.2, -0.2))


def test_identical_subsets_give_the_single_lpv_gamma():
    single = hinf_rate_bounded(grid(-1, 1), 1, 2, BASIS, RATE)
    same = hinf_switched([grid(-1, 1), grid(-1, 1)], 1, 2, BASIS, RATE, surfaces(0.5, -0.5))
    assert same.gamma_opt == pytest.approx(single.gamma_opt, rel=1e-4)


def test_controllers_achieve_gamma_at_every_subset_point(switched):
    assert switched.surface_margin >= -1e-6
    for points, controllers, norms in zip(switched.points, switched.controllers,
                                          switched.frozen_norms):
        for (p,), K, reported in zip(points, controllers, norms):
            P = plant(p)
            cl = closed_loop(Partition.from_statespace(P, 1, 2), K)
            # python-control's SLICOT norm is the independent reference
            assert float(control.norm(cl, "inf", tol=1e-9)) == pytest.approx(reported, rel=1e-5)
            assert reported <= switched.gamma * (1 + 1e-3)
            assert np.all(np.real(cl.poles()) < 0)


def test_margin_centring_gives_controllers_that_achieve_gamma(switched):
    # centring "margin" changes only how X, Y are picked at the back-off: the same optimum, and
    # controllers that achieve the certified level (SLICOT norm) and keep the switching condition
    result = hinf_switched([grid(-1, 0.2), grid(-0.2, 1)], 1, 2, BASIS, RATE,
                           surfaces(0.2, -0.2), centring="margin")
    assert result.gamma_opt == pytest.approx(switched.gamma_opt, rel=1e-5)
    assert result.surface_margin >= -1e-6
    for points, controllers in zip(result.points, result.controllers):
        for (p,), K in zip(points, controllers):
            cl = closed_loop(Partition.from_statespace(plant(p), 1, 2), K)
            assert np.all(np.real(cl.poles()) < 0)
            assert float(control.norm(cl, "inf", tol=1e-9)) <= result.gamma * (1 + 1e-6)


def test_a_solver_time_limit_stops_the_attempt():
    # the solver reports its own time limit (status user_limit), and the synthesis fails
    with pytest.raises(SolverError, match="user_limit"):
        hinf_switched([grid(-1, 0.2), grid(-0.2, 1)], 1, 2, BASIS, RATE, surfaces(0.2, -0.2),
                      solvers=("CLARABEL",), time_limit=1e-4)


def test_switching_condition_holds_at_the_surfaces(switched):
    result = switched
    for source, target, at in ((0, 1, 0.2), (1, 0, -0.2)):
        D_ = result.lyapunov_x(source, [at]) - result.lyapunov_x(target, [at])
        assert np.linalg.eigvalsh((D_ + D_.T) / 2)[0] >= -1e-6 * np.linalg.norm(D_, 2) - 1e-9
    # the recovered basis coefficients reproduce X at the grid points
    for i, (points, Xs) in enumerate(zip(result.points, result.X)):
        for p, X in zip(points, Xs):
            assert np.allclose(result.lyapunov_x(i, p), X, rtol=1e-8, atol=1e-10)


@pytest.mark.slow
def test_wider_hysteresis_never_raises_gamma(switched):
    # X_0 - X_1 is affine in p: >= 0 at up and <= 0 at down < up makes its slope >= 0, so the
    # conditions hold at every wider pair of surfaces (h = 0, one surface both ways, is not
    # nested in this way: it only asks X_0 = X_1 there)
    subsets = [grid(-1, 0.2), grid(-0.2, 1)]
    gammas = [hinf_switched(subsets, 1, 2, BASIS, RATE, surfaces(h * 0.2, -h * 0.2)).gamma_opt
              for h in (0.1, 0.5)] + [switched.gamma_opt]
    assert all(b <= a * (1 + 1e-5) for a, b in zip(gammas, gammas[1:])), gammas


def test_scalar_subsets_have_the_closed_form_optimum():
    # constant plants a = -1 and a = 1 on the two subsets, constant X_i: switching both ways
    # forces X_0 = X_1, and with the common Y the level is max_i a_i + sqrt(a_i^2 + 2)
    subsets = [[((p,), scalar_plant(-1.0)) for p in (0.0, 0.6)],
               [((p,), scalar_plant(1.0)) for p in (0.4, 1.0)]]
    result = hinf_switched(subsets, 1, 1, [], [0.0], surfaces(0.6, 0.4))
    assert result.gamma_opt == pytest.approx(1 + np.sqrt(3), rel=1e-5)


def test_bad_surfaces_and_rates_are_refused():
    with pytest.raises(ValueError, match="two different subsets"):
        hinf_switched([grid(-1, 1)], 1, 2, BASIS, RATE, [SwitchingSurface(0, 1, [0.0], [0.0])])
    with pytest.raises(ValueError, match="centring"):
        hinf_switched([grid(-1, 1)], 1, 2, BASIS, RATE, [], centring="volume")
    with pytest.raises(ValueError, match="rate_bounds"):
        hinf_switched([grid(-1, 1), grid(-1, 1)], 1, 2, BASIS, [1.0, 2.0], surfaces(0.5, -0.5))
