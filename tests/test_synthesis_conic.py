"""LMI problems built directly for the solver (acstudy.synthesis.conic) against closed forms."""

import numpy as np
import pytest
from scipy.linalg import solve_continuous_lyapunov

from acstudy.synthesis.conic import Space, Problem, bmat
from acstudy.synthesis.lmi import lmi_ge, lmi_le, solve


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
def test_the_least_upper_bound_of_a_symmetric_matrix_is_its_largest_eigenvalue(solver):
    rng = np.random.default_rng(1)
    M = rng.normal(size=(5, 5))
    M = M + M.T
    t = Space().scalar()
    solve(Problem(t, [lmi_ge(t * np.eye(5) - M)]), "largest eigenvalue", (solver,))
    assert float(t.value) == pytest.approx(np.linalg.eigvalsh(M)[-1], rel=1e-6)


def test_the_least_lyapunov_matrix_solves_the_lyapunov_equation():
    """min trace(P) s.t. A^T P + P A + Q <= 0 (A stable) is attained at A^T P + P A + Q = 0."""
    rng = np.random.default_rng(2)
    A = rng.normal(size=(4, 4)) - 4 * np.eye(4)
    Q = np.diag([1.0, 2.0, 3.0, 4.0])
    space = Space()
    P = space.symmetric(4)
    solve(Problem(P.trace(), [lmi_le(A.T @ P + P @ A + Q)]), "Lyapunov")
    assert P.value == pytest.approx(solve_continuous_lyapunov(A.T, -Q), rel=1e-6, abs=1e-8)


def test_a_block_lmi_is_maximized_as_its_schur_complement_says():
    """max t s.t. [[1, t], [t, 4]] >= 0 gives t = 2 (1 * 4 - t^2 = 0)."""
    space = Space()
    t = space.scalar()
    solve(Problem(t, [lmi_ge(bmat([[np.eye(1), t * np.eye(1)], [t * np.eye(1),
                                                                  4 * np.eye(1)]]))],
                  maximize=True), "Schur")
    assert float(t.value) == pytest.approx(2.0, rel=1e-7)
