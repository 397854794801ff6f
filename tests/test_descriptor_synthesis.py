"""Known answers of the descriptor H-inf synthesis (acstudy.synthesis.descriptor)."""

import control
import numpy as np
import pytest

from acstudy.synthesis import hinf_lti
from acstudy.synthesis.descriptor import (DescriptorPlant, admissibility, brl_gamma,
                                          closed_loop, hinf_descriptor,
                                          hinf_descriptor_state_feedback, slow_subsystem)

# Scherer, Gahinet & Chilali 1997, Example 7: optimal gamma 9.5081 (SLICOT SB10AD 9.5080855)
A = np.array([[0.0, 10.0, 2.0], [-1.0, 1.0, 0.0], [0.0, 2.0, -5.0]])
B1, B2 = np.array([[1.0], [0.0], [1.0]]), np.array([[0.0], [1.0], [0.0]])
C1, C2 = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]])
D11, D12, D21 = np.zeros((2, 1)), np.array([[0.0], [1.0]]), np.array([[2.0]])


def example7(E=None) -> DescriptorPlant:
    return DescriptorPlant(np.eye(3) if E is None else E, A, B1, B2, C1, C2, D11, D12, D21)


def index_one(a33: float = -5.0) -> DescriptorPlant:
    """Example 7 with an algebraic variable z = c x (x' = (A - a c) x + a z, 0 = c x - z), its
    equations mixed by a random nonsingular T: the explicit reduction is Example 7."""
    a, c = np.array([[1.0], [-2.0], [0.5]]), np.array([[0.3, -1.0, 2.0]])
    E = np.zeros((4, 4))
    E[:3, :3] = np.eye(3)
    T = np.random.default_rng(1).normal(size=(4, 4))
    A0 = A.copy()
    A0[2, 2] = a33
    Ad = np.block([[A0 - a @ c, a], [c, -np.ones((1, 1))]])
    pad = np.zeros((1, 1))
    return DescriptorPlant(T @ E, T @ Ad, T @ np.vstack([B1, pad]), T @ np.vstack([B2, pad]),
                           np.hstack([C1, np.zeros((2, 1))]), np.hstack([C2, pad]),
                           D11, D12, D21)


def explicit_gamma_opt() -> float:
    P = control.ss(A, np.hstack([B1, B2]), np.vstack([C1, C2]),
                   np.block([[D11, D12], [D21, np.zeros((1, 1))]]))
    return hinf_lti(P, 1, 1).gamma_opt


def test_identity_E_gives_the_explicit_gamma_opt():
    result = hinf_descriptor([example7()])
    assert result.gamma_opt == pytest.approx(explicit_gamma_opt(), rel=1e-4)
    assert result.gamma_opt == pytest.approx(9.5081, rel=1e-4)


def test_index_one_system_and_its_explicit_reduction_agree():
    plant = index_one()
    adm = admissibility(plant.E, plant.A)
    assert (adm.rank_E, adm.index) == (3, 1)
    result = hinf_descriptor([plant])
    assert result.gamma_opt == pytest.approx(explicit_gamma_opt(), rel=1e-4)
    assert result.order == 3 and result.controllers[0].nstates == 3


def test_impulsive_plant_is_refused():
    """x2' = x1 with 0 = x2 + u-free input: E nilpotent (index 2), an impulsive mode."""
    E = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    plant = DescriptorPlant(E, np.eye(3), B1, B2, C1, C2, D11, D12, D21)
    assert not admissibility(plant.E, plant.A).impulse_free
    with pytest.raises(ValueError, match="impulsive modes"):
        hinf_descriptor([plant])
    with pytest.raises(ValueError, match="impulsive modes"):
        hinf_descriptor_state_feedback([plant])


def _descriptor_norm(E, A, B, C, D):
    """H-inf norm by an independent route: the slow subsystem of E = diag(I, 0) after the
    orthogonal row compression of E, as a python-control system, peak over a dense grid."""
    U, s, Vt = np.linalg.svd(E)
    r = int(np.sum(s > 1e-9 * s[0]))
    At, Bt, Ct = U.T @ A @ Vt.T, U.T @ B, C @ Vt.T
    solve = np.linalg.solve
    A22 = At[r:, r:]
    slow = control.ss(
        (At[:r, :r] - At[:r, r:] @ solve(A22, At[r:, :r])) / s[:r, None],
        (Bt[:r] - At[:r, r:] @ solve(A22, Bt[r:])) / s[:r, None],
        Ct[:, :r] - Ct[:, r:] @ solve(A22, At[r:, :r]), D - Ct[:, r:] @ solve(A22, Bt[r:]))
    assert np.all(slow.poles().real < 0)
    G = control.frequency_response(slow, np.logspace(-3, 3, 20001)).frdata  # (p, m, k)
    return float(np.max(np.linalg.svd(np.moveaxis(G, -1, 0), compute_uv=False)))


def test_certified_gamma_bounds_the_closed_loop_norm():
    plant = index_one()
    result = hinf_descriptor([plant])
    loop = closed_loop(plant, result.controllers[0])
    norm = _descriptor_norm(*loop)
    assert result.gamma_opt * (1 - 1e-3) <= norm <= result.gamma * (1 + 1e-6)
    assert brl_gamma(*loop) == pytest.approx(norm, rel=1e-3)  # the lemma itself, analysed
    adm = admissibility(loop[0], loop[1])
    assert adm.regular and adm.impulse_free and adm.stable


def test_state_feedback_on_the_index_one_plant():
    """Full information on x: a level below the output-feedback one; the gains achieve the
    certified gamma."""
    plant = index_one()
    sf = hinf_descriptor_state_feedback([plant])
    assert sf.gamma_opt < hinf_descriptor([plant]).gamma_opt
    K = sf.gains[0]
    norm = _descriptor_norm(plant.E, plant.A + plant.B2 @ K, plant.B1, plant.C1 + plant.D12 @ K,
                            plant.D11)
    assert sf.gamma_opt * (1 - 1e-3) <= norm <= sf.gamma * (1 + 1e-6)


def test_gridded_constant_and_affine_lyapunov():
    """Two points sharing E's row space: the affine P certifies no more than the constant one,
    and both closed loops are admissible."""
    plants = [index_one(), index_one(-3.0)]
    const = hinf_descriptor(plants)
    F = np.array([[-1.0], [1.0]])
    affine = hinf_descriptor(plants, F=F, rates=[np.array([[0.0]])] * 2)
    assert affine.gamma_opt <= const.gamma_opt * (1 + 1e-6)
    assert all(c.admissibility.admissible for c in const.checks + affine.checks)



def test_slow_subsystem_of_a_badly_scaled_pencil():
    """States scaled by 1e-12 .. 1e2 (E's singular values spread over 1e14, as the A/C
    plant's unscaled E): the slow subsystem keeps every differential state, and its response
    is C (jw E - A)^-1 B computed directly."""
    p = index_one()
    scale = np.array([1e-12, 1.0, 1e2, 1e-3])
    E, A, B, C = p.E * scale, p.A * scale, np.hstack([p.B1, p.B2]), np.vstack([p.C1, p.C2]) * scale
    assert np.linalg.svd(E, compute_uv=False)[2] < 1e-9 * np.linalg.norm(E, 2)
    D = np.zeros((C.shape[0], B.shape[1]))
    slow = slow_subsystem(E, A, B, C, D)
    assert slow.nstates == 3
    for w in (1e-2, 1.0, 1e2):
        G = C @ np.linalg.solve(1j * w * E - A, B)
        assert np.allclose(control.frequency_response(slow, [w]).frdata[..., 0], G, rtol=1e-8,
                           atol=1e-10 * np.abs(G).max())


class _InaccurateProblem:
    """Records the options of every solve; Clarabel's answer is always inaccurate."""

    status = "optimal_inaccurate"

    def __init__(self):
        self.calls = []

    def solve(self, solver, **options):
        self.calls.append(options)


def test_an_inaccurate_answer_is_solved_again_looser_and_loose_starts_there():
    from acstudy.synthesis.descriptor_analysis import solve
    both, loose = _InaccurateProblem(), _InaccurateProblem()
    solve(both, "p")  # the last inaccurate answer is kept: no error
    solve(loose, "p", loose=True)
    assert [c["tol_feas"] for c in both.calls] == [1e-8, 1e-7]
    assert loose.calls == both.calls[1:]
