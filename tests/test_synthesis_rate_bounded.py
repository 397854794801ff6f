"""hinf_rate_bounded: reduction to the quadratic design, frozen and rate monotonicity."""

from __future__ import annotations

import control
import numpy as np
import pytest

from acstudy.synthesis import (BasisFunction, affine_basis, hinf_norm, hinf_polytopic,
                               hinf_rate_bounded, pole_region)
from acstudy.synthesis.plant import Partition, closed_loop

_RNG = np.random.default_rng(0)
A0 = _RNG.standard_normal((3, 3)) - np.eye(3)
A1, A2 = _RNG.standard_normal((3, 3)), _RNG.standard_normal((3, 3))
B1, B2 = _RNG.standard_normal((3, 2)), _RNG.standard_normal((3, 1))
C1, C2 = _RNG.standard_normal((2, 3)), _RNG.standard_normal((1, 3))
D = np.array([[0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])


def affine_plant(p) -> control.StateSpace:
    """A(p) = A0 + p1 A1 + p2 A2 on the box [-1, 1]^2; B2, C2, D12, D21 constant."""
    return control.ss(A0 + p[0] * A1 + p[1] * A2, np.hstack([B1, B2]), np.vstack([C1, C2]), D)


GRID = [((a, b), affine_plant((a, b))) for a in (-1.0, 0.0, 1.0) for b in (-1.0, 0.0, 1.0)]
CORNERS = [affine_plant((a, b)) for a in (-1.0, 1.0) for b in (-1.0, 1.0)]


@pytest.fixture(scope="module")
def quadratic():
    return hinf_polytopic(CORNERS, 1, 1, n_verify=0)


def test_constant_basis_reduces_to_the_quadratic_design(quadratic):
    # affine dependence: the box corners are the polytope vertices, the grid adds interior points
    result = hinf_rate_bounded(GRID, 1, 1, basis=[], rate_bounds=[0.0, 0.0])
    assert result.gamma_opt == pytest.approx(quadratic.gamma_opt, rel=1e-4)
    # with X constant the rate bound is irrelevant
    fast = hinf_rate_bounded(GRID, 1, 1, basis=[], rate_bounds=[5.0, 5.0])
    assert fast.gamma_opt == pytest.approx(result.gamma_opt, rel=1e-5)


def test_frozen_and_rate_bounded_gammas_are_ordered(quadratic):
    gammas = [hinf_rate_bounded(GRID, 1, 1, affine_basis(2), [nu, nu]).gamma_opt
              for nu in (0.0, 1.0, 300.0)]
    assert gammas[0] <= quadratic.gamma_opt * (1 + 1e-5)        # frozen beats quadratic
    assert all(b >= a * (1 - 1e-5) for a, b in zip(gammas, gammas[1:]))   # monotone in nu
    assert gammas[-1] <= quadratic.gamma_opt * (1 + 1e-4)       # never worse than quadratic
    assert gammas[0] < 0.9 * quadratic.gamma_opt                # this example gains from X(p)


def test_grid_controllers_achieve_gamma_frozen():
    result = hinf_rate_bounded(GRID, 1, 1, affine_basis(2), [0.5, 0.5])
    assert np.all(result.frozen_norms <= result.gamma * (1 + 1e-3))
    for (p, P), K in zip(GRID, result.controllers):
        assert hinf_norm(closed_loop(Partition.from_statespace(P, 1, 1), K)) <= result.gamma * 1.001
    # interpolation reproduces the grid controllers and stays in one state coordinate system
    K = result.controller_at([1.0, 0.0])
    np.testing.assert_allclose(np.asarray(K.A), np.asarray(result.controllers[7].A), atol=1e-9)
    mid = result.controller_at([0.5, -0.5])
    expected = sum(np.asarray(result.controllers[i].A) for i in (3, 4, 6, 7)) / 4
    np.testing.assert_allclose(np.asarray(mid.A), expected, atol=1e-9)
    # the Lyapunov matrices follow the declared basis: X(p) affine in p, Y > 0
    X = dict(zip([p for p, _ in GRID], result.X))
    np.testing.assert_allclose(X[(0.0, 0.0)], (X[(1.0, 0.0)] + X[(-1.0, 0.0)]) / 2, atol=1e-6)
    assert np.all(np.linalg.eigvalsh(result.Y) > 0)


def test_nonlinear_basis_and_varying_b2():
    # B2 varies with p (allowed on a grid); basis f(p) = p1^2 with its gradient
    grid = [((a,), control.ss(A0 + a * A1, np.hstack([B1, B2 * (1 + 0.3 * a)]),
                              np.vstack([C1, C2]), D)) for a in np.linspace(-1, 1, 5)]
    basis = [BasisFunction(lambda p: float(p[0] ** 2), lambda p: np.array([2 * p[0]]))]
    result = hinf_rate_bounded(grid, 1, 1, basis, [1.0])
    assert np.all(result.frozen_norms <= result.gamma * (1 + 1e-3))


def test_rate_bound_validation():
    with pytest.raises(ValueError, match="rate_bounds"):
        hinf_rate_bounded(GRID, 1, 1, affine_basis(2), [1.0])
    with pytest.raises(ValueError, match="rate_bounds"):
        hinf_rate_bounded(GRID, 1, 1, affine_basis(2), [1.0, -1.0])


@pytest.mark.slow
def test_frozen_pole_region_with_rate_bounds():
    region = pole_region(rmax=20.0)
    result = hinf_rate_bounded(GRID, 1, 1, affine_basis(2), [0.5, 0.5], pole_region=region)
    assert result.diagnostics["method"] == "change of variables"
    for (_, P), K in zip(GRID, result.controllers):
        poles = np.linalg.eigvals(closed_loop(Partition.from_statespace(P, 1, 1), K).A)
        assert all(region.contains(s) for s in poles)
    assert np.all(result.frozen_norms <= result.gamma * (1 + 1e-3))


def test_the_coupling_is_imposed_at_the_hull_vertices_of_the_basis_values():
    """On a 3 x 3 grid with X(p) affine in p the coupling LMI is needed at the 4 box corners
    only (the other points' X are convex combinations of theirs); with a basis value off the
    chord (p^2) the middle point is a vertex too; an equal row counts once."""
    from acstudy.synthesis.lyapunov import hull_vertices
    axis = np.array([-1.0, 0.0, 1.0])
    grid = np.array([[a, b] for a in axis for b in axis])
    assert hull_vertices(grid) == [0, 2, 6, 8]
    curved = np.column_stack([axis, axis ** 2])
    assert hull_vertices(curved) == [0, 1, 2]
    assert hull_vertices(np.vstack([grid, grid[4]])) == [0, 2, 6, 8]
    assert hull_vertices(np.array([[0.5], [0.5]])) == [0]
