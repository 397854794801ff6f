"""induced_l2_bound and hinf_norm against python-control."""

from __future__ import annotations

import control
import numpy as np
import pytest

from acstudy.synthesis import InfeasibleError, blend, hinf_norm, induced_l2_bound


def stable_system(seed: int, n: int = 4, m: int = 2, p: int = 3) -> control.StateSpace:
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 0.5) * np.eye(n)
    return control.ss(A, rng.standard_normal((n, m)), rng.standard_normal((p, n)),
                      0.3 * rng.standard_normal((p, m)))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_single_system_bound_is_its_hinf_norm(seed):
    sys = stable_system(seed)
    bound = induced_l2_bound([sys])
    assert bound.gamma == pytest.approx(float(control.norm(sys, p="inf")), rel=1e-5)
    assert np.all(np.linalg.eigvalsh(bound.P) > 0)


def test_stiff_system_bound():
    sys = control.ss(np.diag([-1e-3, -0.12, -190.0]), [[1], [1], [1]], [[1, 1, 1]], [[0]])
    expected = float(control.norm(sys, p="inf"))
    assert induced_l2_bound([sys]).gamma == pytest.approx(expected, rel=1e-5)


def test_polytope_bound_dominates_every_frozen_system():
    base = stable_system(3)
    rng = np.random.default_rng(5)
    vertices = [control.ss(np.asarray(base.A) + 0.1 * rng.standard_normal((4, 4)), base.B, base.C,
                           base.D) for _ in range(4)]
    bound = induced_l2_bound(vertices).gamma
    norms = [hinf_norm(V) for V in vertices]
    norms += [hinf_norm(blend(vertices, w)) for w in rng.dirichlet(np.ones(4), size=10)]
    assert bound >= max(norms) * (1 - 1e-6)


def test_unstable_vertex_has_no_bound():
    sys = control.ss([[0.5]], [[1]], [[1]], [[0]])
    with pytest.raises(InfeasibleError, match="not stable"):
        induced_l2_bound([sys])


def test_hinf_norm_of_unstable_system_is_inf():
    assert hinf_norm(control.ss([[0.5]], [[1]], [[1]], [[0]])) == float("inf")
