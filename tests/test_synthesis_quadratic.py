"""Regression: a polytope whose vertices are each fine but that has no common Lyapunov matrix.

A pure input integrator (xi' = u) drives an unstable state (x' = 0.5 x + b xi) with b = +1 at one
vertex and b = -1 at the other: each vertex is stabilizable, but the mid point (b = 0) is not, so
no quadratic (constant X, Y) controller exists. The synthesis must say so at once (InfeasibleError
naming the failed quadratic stabilizability), not fail numerically in the gamma minimization.
"""

import time

import control
import numpy as np
import pytest

from acstudy.synthesis import InfeasibleError, hinf_lti, hinf_polytopic
from acstudy.synthesis.margins import quadratic_margins
from acstudy.synthesis.plant import Partition


def _vertex(b: float) -> control.StateSpace:
    A = np.array([[0.5, b], [0.0, 0.0]])           # states x, xi (pure input integrator)
    B1 = np.array([[1.0, 0.0], [0.0, 0.0]])        # w = [disturbance, noise]
    B2 = np.array([[0.0], [1.0]])
    C1 = np.array([[1.0, 0.0], [0.0, 0.0]])        # z = [x, u]
    D12 = np.array([[0.0], [1.0]])
    C2 = np.array([[1.0, 0.0]])
    D21 = np.array([[0.0, 0.1]])
    return control.StateSpace(A, np.hstack([B1, B2]), np.vstack([C1, C2]),
                              np.block([[np.zeros((2, 2)), D12], [D21, np.zeros((1, 1))]]))


def test_each_vertex_alone_is_fine():
    for b in (1.0, -1.0):
        assert np.isfinite(hinf_lti(_vertex(b), 1, 1).gamma)


def test_margins_detect_the_missing_common_lyapunov_matrix():
    parts = [Partition.from_statespace(_vertex(b), 1, 1) for b in (1.0, -1.0)]
    t_r, _ = quadratic_margins(parts)
    assert t_r > 1e-3
    t_r1, t_s1 = quadratic_margins(parts[:1] * 2)
    assert t_r1 < 0 and t_s1 < 0


def test_polytope_without_common_lyapunov_matrix_is_infeasible_fast():
    t0 = time.perf_counter()
    with pytest.raises(InfeasibleError, match="quadratically stabilizable"):
        hinf_polytopic([_vertex(1.0), _vertex(-1.0)], 1, 1)
    assert time.perf_counter() - t0 < 15
