"""hinf_polytopic: reduction to LTI, a posteriori checks, filtering or common unknowns,
blending."""

from __future__ import annotations

import control
import numpy as np
import pytest

from acstudy.synthesis import (InfeasibleError, blend, hinf_lti, hinf_norm, hinf_polytopic,
                               pole_region, verify)
from acstudy.synthesis.plant import Partition, closed_loop


def example7() -> control.StateSpace:
    A = [[0, 10, 2], [-1, 1, 0], [0, 2, -5]]
    B = [[1, 0], [0, 1], [1, 0]]
    C = [[1, 0, 0], [0, 0, 0], [0, 1, 0]]
    D = [[0, 0], [0, 1], [2, 0]]
    return control.ss(A, B, C, D)


def random_polytope(seed: int, n_vertices: int = 3, n: int = 3, vary_b2: bool = False,
                    vary_c2: bool = False, d22: bool = False) -> list[control.StateSpace]:
    """Vertices sharing B2, C2, D12, D21 (unless asked to vary), nw = nz = 2, nu = ny = 1."""
    rng = np.random.default_rng(seed)
    A0 = rng.standard_normal((n, n)) - 1.5 * np.eye(n)
    B1, B2 = rng.standard_normal((n, 2)), rng.standard_normal((n, 1))
    C1, C2 = rng.standard_normal((2, n)), rng.standard_normal((1, n))
    vertices = []
    for _ in range(n_vertices):
        A = A0 + 0.4 * rng.standard_normal((n, n))
        B2v = B2 * (1 + 0.5 * rng.uniform(-1, 1)) if vary_b2 else B2
        C2v = C2 * (1 + 0.5 * rng.uniform(-1, 1)) if vary_c2 else C2
        D = np.array([[0, 0, 0], [0, 0, 1.0], [0, 1.0, 0.3 if d22 else 0.0]])
        vertices.append(control.ss(A, np.hstack([B1, B2v]), np.vstack([C1, C2v]), D))
    return vertices


def lti_gamma(P: control.StateSpace) -> float:
    return hinf_lti(P, 1, 1).gamma_opt


def test_equal_vertices_give_the_lti_gamma():
    result = hinf_polytopic([example7()] * 3, 1, 1)
    assert result.gamma_opt == pytest.approx(hinf_lti(example7(), 1, 1).gamma_opt, rel=1e-5)
    assert result.filter is None
    assert result.verification.passed


@pytest.mark.parametrize("seed", [0, 1, 3])
def test_polytopic_design_passes_independent_checks(seed):
    vertices = random_polytope(seed)
    result = hinf_polytopic(vertices, 1, 1)
    assert result.verification.passed
    assert result.verification.worst_norm <= result.gamma * (1 + 1e-3)
    # one quadratic controller family is at least as hard as the hardest vertex alone
    assert result.gamma_opt >= max(lti_gamma(P) for P in vertices) * (1 - 1e-5)
    again = verify(result, vertices, n_random=15, seed=7)   # other interior points
    assert again.passed and np.all(np.isfinite(again.interior_norms))
    assert again.max_pole_real < 0


def test_blended_controller_is_affine_in_the_vertices():
    vertices = random_polytope(4)
    result = hinf_polytopic(vertices, 1, 1, n_verify=-1)
    assert result.verification is None
    w = np.array([0.2, 0.5, 0.3])
    K = blend(result.controllers, w)
    for name in "ABCD":
        expected = sum(wi * np.asarray(getattr(Ki, name)) for wi, Ki in zip(w, result.controllers))
        np.testing.assert_allclose(np.asarray(getattr(K, name)), expected)
    cl = closed_loop(Partition.from_statespace(blend(vertices, w), 1, 1), K)
    assert hinf_norm(cl) <= result.gamma * (1 + 1e-3)


def test_blend_rejects_bad_weights():
    vertices = random_polytope(0)
    with pytest.raises(ValueError, match="sum to 1"):
        blend(vertices, [0.5, 0.5, 0.5])
    with pytest.raises(ValueError, match="weights for"):
        blend(vertices, [1.0])


def test_varying_b2_c2_d22_are_filtered():
    vertices = random_polytope(1, vary_b2=True, vary_c2=True, d22=True)
    result = hinf_polytopic(vertices, 1, 1, filter_bandwidth=50.0)
    assert result.filtered_inputs == (0,) and result.filtered_outputs == (0,)
    assert result.filter.bandwidth == 50.0
    K = result.controllers[0]
    assert (K.ninputs, K.noutputs) == (1, 1)                  # y -> u of the real plant
    assert K.nstates == vertices[0].nstates + 2 * 2           # augmented plant order + filters
    # the augmented plant is affine in the vertex data with constant B2, C2, D12, D21
    aug = [Partition.from_statespace(result.augment(P), 1, 1) for P in vertices]
    for name in ("B2", "C2", "D12", "D21", "D22"):
        for p in aug[1:]:
            np.testing.assert_allclose(getattr(p, name), getattr(aug[0], name))
    assert not np.any(aug[0].D22)
    # the guarantee is checked on the original vertices with the filters inside the controller
    assert result.verification.passed
    for P, K in zip(vertices, result.controllers):
        assert hinf_norm(closed_loop(Partition.from_statespace(P, 1, 1), K)) <= result.gamma * 1.001
    # wrapping commutes with blending
    w = [0.3, 0.3, 0.4]
    K_blend = blend(result.controllers, w)
    K_wrap = result.filter.wrap(blend(result.core_controllers, w))
    np.testing.assert_allclose(np.asarray(K_blend.A), np.asarray(K_wrap.A), atol=1e-9)


@pytest.mark.parametrize("seed", [1, 2])
def test_varying_b2_c2_d22_with_common_unknowns_hold_over_the_polytope(seed):
    """vertex_io = "common": no filter states, BK and CK shared (D22 != 0), DK = 0, and the
    norm bound holds at random interior points of the polytope, not only at the vertices."""
    vertices = random_polytope(seed, vary_b2=True, vary_c2=True, d22=True)
    result = hinf_polytopic(vertices, 1, 1, vertex_io="common", n_verify=-1)
    assert result.filter is None
    for K in result.controllers:
        assert K.nstates == vertices[0].nstates
        np.testing.assert_array_equal(np.asarray(K.D), 0.0)
        np.testing.assert_allclose(np.asarray(K.B), np.asarray(result.controllers[0].B))
        np.testing.assert_allclose(np.asarray(K.C), np.asarray(result.controllers[0].C))
    rng = np.random.default_rng(seed)
    for w in [np.eye(3)[i] for i in range(3)] + list(rng.dirichlet(np.ones(3), size=8)):
        P = Partition.from_statespace(blend(vertices, w), 1, 1)   # D22(w) in the loop
        cl = closed_loop(P, blend(result.controllers, w))
        assert np.max(np.linalg.eigvals(cl.A).real) < 0
        assert hinf_norm(cl) <= result.gamma * (1 + 1e-3)
    # restricting the controller class can only cost: never below the hardest vertex alone
    assert result.gamma_opt >= max(lti_gamma(P) for P in vertices) * (1 - 1e-5)


def test_common_unknowns_without_varying_blocks_is_the_plain_design():
    vertices = random_polytope(0)
    plain = hinf_polytopic(vertices, 1, 1, n_verify=-1)
    common = hinf_polytopic(vertices, 1, 1, vertex_io="common", n_verify=-1)
    assert common.gamma_opt == pytest.approx(plain.gamma_opt, rel=1e-4)
    with pytest.raises(ValueError, match="vertex_io"):
        hinf_polytopic(vertices, 1, 1, vertex_io="shared")


def test_pole_region_holds_over_the_polytope():
    vertices = random_polytope(3)
    region = pole_region(rmax=30.0)
    result = hinf_polytopic(vertices, 1, 1, pole_region=region, n_verify=5)
    assert result.verification.passed
    rng = np.random.default_rng(0)
    for w in [np.eye(3)[i] for i in range(3)] + list(rng.dirichlet(np.ones(3), size=5)):
        P = Partition.from_statespace(blend(vertices, w), 1, 1)
        poles = np.linalg.eigvals(closed_loop(P, blend(result.controllers, w)).A)
        assert all(region.contains(s) for s in poles)


def test_mismatched_vertices_are_rejected():
    with pytest.raises(ValueError, match="dimensions"):
        hinf_polytopic([example7(), random_polytope(0)[0]], 1, 1)


def test_unstabilizable_polytope_is_infeasible():
    P = control.ss([[1, 0], [0, -1]], [[1, 0], [1, 1]], [[1, 1], [0, 1]], [[0, 1], [1, 0]])
    with pytest.raises(InfeasibleError, match="polytopic"):
        hinf_polytopic([P, P], 1, 1)
