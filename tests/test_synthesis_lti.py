"""hinf_lti against known optima, SLICOT (python-control hinfsyn) and python-control norms."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import control
import numpy as np
import pytest

from acstudy.synthesis import InfeasibleError, hinf_lti, hinf_norm, pole_region
from acstudy.synthesis.plant import Partition, closed_loop

ACHIEVE = 1e-3  # relative tolerance of "the controller achieves gamma"


def plant(A, B1, B2, C1, C2, D11, D12, D21, D22=None) -> control.StateSpace:
    A, B1, B2, C1, C2, D11, D12, D21 = (np.atleast_2d(np.asarray(M, dtype=float))
                                        for M in (A, B1, B2, C1, C2, D11, D12, D21))
    D22 = np.zeros((C2.shape[0], B2.shape[1])) if D22 is None else np.asarray(D22, dtype=float)
    return control.ss(A, np.hstack([B1, B2]), np.vstack([C1, C2]),
                      np.block([[D11, D12], [D21, D22]]))


def scalar_plant(a: float) -> control.StateSpace:
    return plant([[a]], [[1, 0]], [[1]], [[1], [0]], [[1]], np.zeros((2, 2)), [[0], [1]], [[0, 1]])


def example7() -> control.StateSpace:
    """Scherer, Gahinet & Chilali 1997, Example 7."""
    return plant([[0, 10, 2], [-1, 1, 0], [0, 2, -5]], [[1], [0], [1]], [[0], [1], [0]],
                 [[1, 0, 0], [0, 0, 0]], [[0, 1, 0]], np.zeros((2, 1)), [[0], [1]], [[2]])


def random_regular_plant(seed: int, n=4, nw=3, nz=3, nu=2, ny=2) -> control.StateSpace:
    rng = np.random.default_rng(seed)
    D12 = np.vstack([np.zeros((nz - nu, nu)), np.eye(nu) + 0.3 * rng.standard_normal((nu, nu))])
    D21 = np.hstack([np.zeros((ny, nw - ny)), np.eye(ny) + 0.3 * rng.standard_normal((ny, ny))])
    return plant(rng.standard_normal((n, n)), rng.standard_normal((n, nw)),
                 rng.standard_normal((n, nu)), rng.standard_normal((nz, n)),
                 rng.standard_normal((ny, n)), np.zeros((nz, nw)), D12, D21)


def slicot_hinfsyn(P: control.StateSpace, nmeas: int,
                   ncon: int) -> tuple[control.StateSpace, float]:
    """SLICOT SB10AD as control.hinfsyn calls it, but with the bisection started at gamma = 1e6
    instead of 1e100 (the same answer, seconds faster). Returns (controller, reported gamma)."""
    import slycot

    n, m, p = P.nstates, P.ninputs, P.noutputs
    out = slycot.sb10ad(n, m, p, ncon, nmeas, 1e6, P.A, P.B, P.C, P.D)
    return control.ss(out[1], out[2], out[3], out[4]), float(out[0])


def achieved(P, K, nmeas, ncon) -> float:
    return hinf_norm(closed_loop(Partition.from_statespace(P, nmeas, ncon), K))


def assert_achieves(result, P, nmeas, ncon):
    norm = achieved(P, result.controller, nmeas, ncon)   # recomputed independently of result
    assert np.isfinite(norm), "closed loop unstable"
    assert norm <= result.gamma * (1 + ACHIEVE)
    assert result.gamma_opt <= norm * (1 + 1e-6)           # nothing beats the optimum


@pytest.mark.parametrize("a", [-2.0, -0.5, 0.0, 1.0, 3.0])
def test_scalar_plant_optimum(a):
    result = hinf_lti(scalar_plant(a), 1, 1)
    assert result.gamma_opt == pytest.approx(a + np.sqrt(a * a + 2), rel=1e-5)
    assert_achieves(result, scalar_plant(a), 1, 1)


def test_scherer_gahinet_chilali_example_7():
    result = hinf_lti(example7(), 1, 1)
    assert result.gamma_opt == pytest.approx(9.5081, rel=2e-5)
    assert result.gamma_opt == pytest.approx(9.5080855, rel=1e-5)   # SLICOT SB10AD
    assert result.gamma_opt == pytest.approx(slicot_hinfsyn(example7(), 1, 1)[1], rel=1e-5)
    assert_achieves(result, example7(), 1, 1)


def check_against_slicot(seed: int) -> None:
    P = random_regular_plant(seed)
    result = hinf_lti(P, 2, 2)
    assert_achieves(result, P, 2, 2)
    K, reported = slicot_hinfsyn(P, 2, 2)
    slicot_norm = achieved(P, K, 2, 2)
    # no worse than SLICOT's controller (any stabilizing controller bounds the optimum), to
    # the LMI optimum's accuracy: where the infimum is approached only with X or Y unbounded,
    # Clarabel stops (status optimal, gap 1e-8) above it, by up to 5.9e-5 on seeds 0, 3, 15
    # and 16 of the slow test (seed 0: 7.447206 against SLICOT's 7.447003)
    assert result.gamma_opt <= slicot_norm * (1 + 1e-4)
    if slicot_norm <= reported * (1 + 1e-3):   # SLICOT's controller achieves what it reports
        assert result.gamma_opt == pytest.approx(reported, rel=1e-3)


@pytest.mark.parametrize("seed", [1, 4, 7])
def test_random_regular_plants_against_slicot(seed):
    check_against_slicot(seed)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(20))
def test_many_random_regular_plants_against_slicot(seed):
    check_against_slicot(seed)


def test_d22_loop_shift():
    P0 = random_regular_plant(3)
    D = np.array(P0.D)
    D[3:, 3:] = [[0.5, -0.3], [0.2, 0.4]]
    P = control.ss(P0.A, P0.B, P0.C, D)   # same plant with D22 != 0: same optimum
    result = hinf_lti(P, 2, 2)
    assert result.gamma_opt == pytest.approx(hinf_lti(P0, 2, 2).gamma_opt, rel=1e-5)
    assert_achieves(result, P, 2, 2)


def test_nonzero_d11():
    P = random_regular_plant(4)
    D = np.array(P.D)
    D[:3, :3] = 0.4 * np.random.default_rng(9).standard_normal((3, 3))
    P = control.ss(P.A, P.B, P.C, D)
    result = hinf_lti(P, 2, 2)
    # z1 is not reached by u (first row of D12 is zero): ||T_zw|| >= |T_zw(inf)| >= ||D11[0]||
    assert result.gamma_opt >= np.linalg.norm(D[0, :3]) * (1 - 1e-6)
    assert_achieves(result, P, 2, 2)
    K, _ = slicot_hinfsyn(P, 2, 2)
    assert result.gamma_opt <= achieved(P, K, 2, 2) * (1 + 1e-5)


def singular_plant() -> control.StateSpace:
    """Rank-deficient D12 (u2 not penalized) and D21 (one noise for two sensors)."""
    rng = np.random.default_rng(1)
    D12 = np.zeros((3, 2))
    D12[2, 0] = 1.0
    D21 = np.array([[0, 0, 1.0], [0, 0, 0.5]])
    return plant(rng.standard_normal((4, 4)), rng.standard_normal((4, 3)),
                 rng.standard_normal((4, 2)), rng.standard_normal((3, 4)),
                 rng.standard_normal((2, 4)), np.zeros((3, 3)), D12, D21)


def slicot_outcome(P: control.StateSpace, timeout: float = 20.0) -> str:
    """Run control.hinfsyn in a separate process (it can hang): 'ok', 'error' or 'timeout'."""
    code = textwrap.dedent(f"""
        import numpy as np, control
        P = control.ss(np.array({np.asarray(P.A).tolist()}), np.array({np.asarray(P.B).tolist()}),
                       np.array({np.asarray(P.C).tolist()}), np.array({np.asarray(P.D).tolist()}))
        control.hinfsyn(P, 2, 2)
    """)
    try:
        run = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout"
    return "ok" if run.returncode == 0 else "error"


def test_singular_problem_slicot_rejects():
    P = singular_plant()
    assert slicot_outcome(P) in ("error", "timeout")
    result = hinf_lti(P, 2, 2)
    assert_achieves(result, P, 2, 2)
    # independent bound: penalizing u and adding sensor noise (eps) makes the problem regular and
    # can only raise the optimum; SLICOT solves that one
    eps = 1e-2
    D = np.array(P.D)
    C = np.vstack([np.asarray(P.C)[:3], np.zeros((2, 4)), np.asarray(P.C)[3:]])
    Dreg = np.vstack([D[:3], np.hstack([np.zeros((2, 3)), eps * np.eye(2)]), D[3:]])
    Dreg[5:, :2] += eps * np.eye(2)
    Preg = control.ss(P.A, P.B, C, Dreg)
    K, _ = slicot_hinfsyn(Preg, 2, 2)
    assert result.gamma_opt <= achieved(Preg, K, 2, 2) * (1 + 1e-5)


def test_pole_region_bounds_closed_loop_poles():
    P = singular_plant()
    free = hinf_lti(P, 2, 2)
    assert np.max(np.abs(free.closed_loop_poles)) > 1e3      # singular optimum: fast poles
    region = pole_region(rmax=50.0, alpha=0.01)
    result = hinf_lti(P, 2, 2, pole_region=region)
    assert all(region.contains(s) for s in result.closed_loop_poles)
    assert result.gamma_opt >= free.gamma_opt * (1 - 1e-5)
    assert_achieves(result, P, 2, 2)


def test_strictly_proper_controller():
    P = example7()
    result = hinf_lti(P, 1, 1, strictly_proper=True)
    assert np.all(np.asarray(result.controller.D) == 0)
    assert result.gamma_opt >= 9.5080855 * (1 - 1e-5)
    assert_achieves(result, P, 1, 1)


def test_unstabilizable_plant_is_infeasible():
    # unstable mode (+1) neither controllable from u nor observable from y
    P = plant([[1, 0], [0, -1]], [[1], [1]], [[0], [1]], [[1, 1]], [[0, 1]], [[0]], [[1]], [[1]])
    with pytest.raises(InfeasibleError, match="infeasible"):
        hinf_lti(P, 1, 1)


def test_dimension_errors():
    with pytest.raises(ValueError, match="ncon"):
        hinf_lti(scalar_plant(1.0), 1, 3)
    with pytest.raises(ValueError, match="backoff"):
        hinf_lti(scalar_plant(1.0), 1, 1, backoff=1.0)


def test_the_designs_verification_is_the_closed_loop_norm_against_gamma():
    # the scalar plant x' = x + w1 + u, z = [x, u], y = x + w2 under u = -k x (static, DK = -k):
    # stable iff k > 1; frozen_norms gives python-control's norm, and refuses a level below it
    # or an unstable loop
    from acstudy.synthesis.verification import frozen_norms
    P = Partition.from_statespace(scalar_plant(1.0), 1, 1)
    K = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-3.0]]))
    norm = float(control.norm(closed_loop(P, control.ss([], [], [], K[3])), "inf", tol=1e-10))
    assert frozen_norms([P, P], [K, K], norm) == pytest.approx([norm, norm], rel=1e-6)
    with pytest.raises(InfeasibleError, match="does not achieve gamma"):
        frozen_norms([P], [K], norm / 1.01)
    with pytest.raises(InfeasibleError, match="at point 1"):
        frozen_norms([P, P], [K, (*K[:3], np.array([[-0.5]]))], 10 * norm)
