"""H-inf synthesis for descriptor systems ``E x' = A x + B1 w + B2 u`` (E may be singular).

Generalized plant (:class:`DescriptorPlant`, D22 = 0)::

    E x' = A x  + B1 w  + B2 u,     z = C1 x + D11 w + D12 u,     y = C2 x + D21 w

Bounded real lemma (Masubuchi, Kamitane, Ohara & Suda 1997): the system is admissible (regular,
impulse-free, stable) with ||G||_inf < gamma iff some X has ``E^T X = X^T E >= 0`` and::

    [A^T X + X^T A, X^T B, C^T; *, -gamma I, D^T; *, *, -gamma I] < 0.

X is parametrized without equality constraints as ``X = P E + U Q`` (P symmetric, Q free, U a
basis of ker E^T): then ``E^T X = E^T P E`` (Uezato & Ikeda 1999; Xu & Lam 2006). The dual form
(the transposed system) uses ``Y = R E^T + V S`` with V a basis of ker E, ``E Y = E R E^T``.

Output feedback: a controller ``E_K xk' = A_K xk + B_K y, u = C_K xk + D_K y`` of order n. With
``Pi1 = [Y I; M^T 0]``, ``Pi2 = [I X; 0 N^T]`` and the closed-loop multiplier ``X_c = Pi2 Pi1^-1``
the congruence of the closed-loop lemma by diag(Pi1, I, I) is the change-of-variables LMI of
Scherer, Gahinet & Chilali (1997) with X^T in place of X::

    [He(A Y + B2 Ch), A + B2 Dh C2 + Ah^T, B1 + B2 Dh D21,  (C1 Y + D12 Ch)^T;
     *,  He(X^T A + Bh C2) + E^T Pdot E,   X^T B1 + Bh D21, (C1 + D12 Dh C2)^T;
     *,  *,  -gamma I, (D11 + D12 Dh D21)^T;  *, *, *, -gamma I] < 0,
    [E R E^T, E; E^T, E^T P E] >= 0          (= Pi1^T E_c^T X_c Pi1, symmetric)

and the symmetry of E_c^T X_c fixes ``N E_K M^T = E^T - X^T E Y = E^T (I - P E R E^T)``. Its
range is the row space of E (dimension r): with N constant, ``E_K = diag(I_r, 0)`` and M per
point, the controller has r differential and n - r algebraic states; the algebraic ones are
eliminated (their block of A_K must be nonsingular), leaving an r-state controller. Gridded LPV
form (after Rehm & Allgower 2000; Masubuchi & Shimemura 1997): the LMIs at every grid point with
one R and ``P(p) = P_0 + sum_j f_j(p) P_j`` (constant without a basis), Q, S and the controller
variables per point; an affine P adds ``E^T Pdot E`` at every corner of the rate box. The points'
E must share one row space (algebraic variables in the same coordinates), which keeps N, and so
the controllers' state basis, common. What is certified: the closed-loop storage is
``V = xc^T E_c^T X_c xc = xi^T [E R E^T, E; E^T, E^T P E] xi`` with ``xc = Pi1 xi``, which
depends on p through E(p) and M(p) (M follows from ``E^T (I - P E R E^T)``; S drops out as
``E Y = E R E^T``). With E and P constant, V is one storage for every point (any rate, as the
explicit designs' constant X, Y); otherwise the LMIs bound no term of dV/dt in the rate of E(p)
or M(p), and the certificate is for frozen parameters: every frozen loop at a design point
admissible with norm < gamma (the affine P's ``E^T Pdot E`` is one term of that derivative,
not all of it).

State feedback ``u = K x``: ``[He(A Y + B2 W), B1, (C1 Y + D12 W)^T; *, -gamma I, D11^T; *, *,
-gamma I] < 0`` with ``E Y = E R E^T >= 0``, ``K = W Y^-1``.

Stages as the explicit designs: minimize gamma on the projected LMIs (the controller variables
eliminated: the Y side on ker [B2^T D12^T], the X side on ker [C2 D21]; Gahinet & Apkarian
1994); then, at gamma_s = gamma_opt (1 + 0.75 (backoff - 1)), the margin stage: maximize t with
every projected LMI <= -t I, the coupling (tau = 1) >= t I and every E^T P(p_g) E and E_g R
E_g^T <= 10 x their largest stage-1 eigenvalue; a t > 0 is a well-centred, strictly feasible
point (a trace minimization there, as the explicit designs' default, ends in a numerical
failure of the solver on the A/C grid); with X, Y fixed the controller variables of each point
follow from the change-of-variables LMI at backoff * gamma_opt, the
level certified. Every closed loop is verified (:func:`verify_closed_loop`): regular
(det(s E - A) not identically zero), impulse-free (rank [E 0; A E] = n + rank E), stable (finite
generalized eigenvalues of (A, E) in Re < 0), and its H-inf norm (slow subsystem,
:func:`acstudy.synthesis.hinf_norm`) at most gamma.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import control
import cvxpy as cp
import numpy as np
from scipy.linalg import block_diag, null_space, orth

from acstudy.synthesis.descriptor_analysis import (RANK_TOL, Admissibility, ClosedLoopCheck,
                                                   admissibility, brl_gamma, check_plant,
                                                   equilibrate, neg, rank, slow_subsystem,
                                                   solve, sym, verify_closed_loop)
from acstudy.synthesis.lmi import InfeasibleError, SolverError
from acstudy.synthesis.plant import Partition

__all__ = ["Admissibility", "ClosedLoopCheck", "DescriptorPlant", "DescriptorResult",
           "StateFeedbackResult", "admissibility", "brl_gamma", "closed_loop", "equilibrate",
           "hinf_descriptor", "hinf_descriptor_state_feedback", "slow_subsystem",
           "verify_closed_loop"]

_STRICT, _TAU_GUESS = 0.75, 0.3  # stage 2 at gamma_opt (1 + _STRICT (backoff - 1)), tau
_BACKOFFS = (1.1, 1.3, 2.0)  # tried in turn when the requested back-off fails a posteriori
_CHECK_TOL = 1e-3  # the verified norm may exceed gamma by this (relative)
_MARGIN_BOUND = 10.0  # centring: E^T P(p_g) E, E_g R E_g^T <= this x their stage-1 size
_MARGIN_GAP = 1e-3  # the margin stage's duality gap (tighter: Clarabel fails numerically)


@dataclass(frozen=True, eq=False)
class DescriptorPlant:
    """The blocks of a descriptor generalized plant (float arrays), D22 = 0."""

    E: np.ndarray
    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D11: np.ndarray
    D12: np.ndarray
    D21: np.ndarray

    @classmethod
    def from_statespace(cls, E: np.ndarray, P: control.StateSpace, nmeas: int,
                        ncon: int) -> DescriptorPlant:
        """E with the (A, B, C, D) of ``P`` (last ``nmeas`` outputs measured, last ``ncon``
        inputs controlled; D22 must be zero)."""
        p = Partition.from_statespace(P, nmeas, ncon)  # its checks and split
        if np.any(p.D22):
            raise ValueError("descriptor synthesis needs D22 = 0 (no feedthrough u -> y)")
        return cls(np.asarray(E, dtype=float), p.A, p.B1, p.B2, p.C1, p.C2, p.D11, p.D12, p.D21)

    @property
    def n(self) -> int:
        return self.A.shape[0]

    def scaled(self, rows: np.ndarray, cols: np.ndarray) -> DescriptorPlant:
        """Equations times diag(rows), states x = diag(cols) xs (w, z, u, y unchanged)."""
        r, c = rows[:, None], cols[None, :]
        return replace(self, E=r * self.E * c, A=r * self.A * c, B1=r * self.B1,
                       B2=r * self.B2, C1=self.C1 * c, C2=self.C2 * c)


# -- state feedback ---------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class StateFeedbackResult:
    """gamma (certified, checked a posteriori), gamma_opt, gains K (u = K x, one per point in
    the given order) and the closed-loop checks."""

    gamma: float
    gamma_opt: float
    gains: list[np.ndarray]
    checks: list[ClosedLoopCheck]


def hinf_descriptor_state_feedback(plants: Sequence[DescriptorPlant], *, backoff: float = 1.03
                                   ) -> StateFeedbackResult:
    """Gridded state-feedback synthesis with one R (module doc) at every point."""
    what = f"descriptor state-feedback H-inf synthesis ({len(plants)} points)"
    for p in plants:
        check_plant(p, what)
    cols, rows = equilibrate(plants)
    sc = [p.scaled(r, cols) for p, r in zip(plants, rows)]
    n = sc[0].n
    R = cp.Variable((n, n), symmetric=True)
    Ys, Ws = [], []
    for p in sc:
        V = null_space(p.E)
        Ys.append(R @ p.E.T + (V @ cp.Variable((V.shape[1], n)) if V.shape[1] else 0))
        Ws.append(cp.Variable((p.B2.shape[1], n)))

    def lmis(gamma, tau=1.0):
        out = []
        for p, Y, W in zip(sc, Ys, Ws):
            a = p.A @ Y + p.B2 @ W
            c = p.C1 @ Y + p.D12 @ W
            out.append(neg(cp.bmat([[a + a.T, p.B1, c.T],
                                     [p.B1.T, -gamma * np.eye(p.B1.shape[1]), p.D11.T],
                                     [c, p.D11, -gamma * np.eye(p.C1.shape[0])]])))
            U = orth(p.E, rcond=RANK_TOL)
            out.append(sym(U.T @ p.E @ R @ p.E.T @ U) - (tau - 1) * sym(U.T @ p.E @ p.E.T @ U)
                       >> 0)
        return out
    g = cp.Variable()
    solve(cp.Problem(cp.Minimize(g), lmis(g)), what + " (gamma minimization)")
    gamma_opt = float(g.value)
    for b in (backoff, *[b for b in _BACKOFFS if b > backoff]):
        gamma_s = gamma_opt * (1 + _STRICT * (b - 1))
        solve(cp.Problem(cp.Minimize(sum(cp.trace(p.E @ R @ p.E.T) for p in sc)),
                          lmis(gamma_s, 1 + _TAU_GUESS * (b - 1))), what + " (trace)")
        gains = [np.asarray(W.value) @ np.linalg.inv(np.asarray(Y.value)) / cols[None, :]
                 for W, Y in zip(Ws, Ys)]
        checks = [verify_closed_loop(p.E, p.A + p.B2 @ K, p.B1, p.C1 + p.D12 @ K, p.D11)
                  for p, K in zip(plants, gains)]
        if all(c.norm <= b * gamma_opt * (1 + _CHECK_TOL) for c in checks):
            return StateFeedbackResult(b * gamma_opt, gamma_opt, gains, checks)
    raise InfeasibleError(what, "no back-off gave gains achieving gamma a posteriori")


# -- output feedback --------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class DescriptorResult:
    """Result of :func:`hinf_descriptor`.

    gamma: level certified at every point (backoff * gamma_opt) and checked a posteriori;
    gamma_opt: optimal level; controllers: explicit controllers (r states, y -> u, u = K y), one
    per point in the given order, in one state basis; checks: the closed loops' admissibility
    and norms; order: r, the rank of E; solve_seconds: cpu time of the LMI solves and checks.
    """

    gamma: float
    gamma_opt: float
    controllers: list[control.StateSpace]
    checks: list[ClosedLoopCheck]
    order: int
    backoff: float
    solve_seconds: float


def _row_space(plants: Sequence[DescriptorPlant], what: str) -> np.ndarray:
    """Orthonormal basis (n x r) of the row space of E shared by every point."""
    W = orth(plants[0].E.T, rcond=RANK_TOL)
    for g, p in enumerate(plants[1:], start=1):
        Et = p.E.T
        if rank(p.E) != W.shape[1] or np.linalg.norm(Et - W @ (W.T @ Et)) > \
                1e-8 * max(1.0, np.linalg.norm(Et)):
            raise ValueError(f"{what}: the row space of E at point {g} differs from point 0's: "
                             "the algebraic variables must be the same coordinates at every "
                             "point")
    return W


class _Variables:
    """R, P(p) = P_0 + sum_j F[g, j] P_j and, per point, Q and S (in X and Y). P lives on the
    span of the ranges of the E_g and R on their row spaces: their other components do not
    enter the LMIs (free directions an interior-point solver stalls on)."""

    def __init__(self, plants: Sequence[DescriptorPlant], F: np.ndarray | None):
        n = plants[0].n
        self.F, self.J = F, 0 if F is None else F.shape[1]
        TP = orth(np.hstack([p.E for p in plants]), rcond=RANK_TOL)
        TR = orth(np.hstack([p.E.T for p in plants]), rcond=RANK_TOL)

        def on(T):
            return T @ cp.Variable((T.shape[1], T.shape[1]), symmetric=True) @ T.T
        self.R = on(TR)
        self.P = [on(TP) for _ in range(1 + self.J)]
        self.X, self.Y = [], []
        for g, p in enumerate(plants):
            U, V = null_space(p.E.T), null_space(p.E)
            self.X.append(self.P_at(g) @ p.E + (U @ cp.Variable((U.shape[1], n))
                                                 if U.shape[1] else 0))
            self.Y.append(self.R @ p.E.T + (V @ cp.Variable((V.shape[1], n))
                                             if V.shape[1] else 0))

    def P_at(self, g: int) -> cp.Expression:
        return self.P[0] + sum(self.F[g, j] * self.P[1 + j] for j in range(self.J))

    def Pdots(self, g: int, rates: Sequence[np.ndarray] | None) -> list[cp.Expression | None]:
        if self.J == 0 or rates is None:
            return [None]
        return [sum(r[j] * self.P[1 + j] for j in range(self.J)) for r in rates[g]]


def _cov(p: DescriptorPlant, X, Y, hats, gamma, Pdot=None) -> cp.Expression:
    """The change-of-variables matrix of the module doc at one point (must be < 0)."""
    Ah, Bh, Ch, Dh = hats
    nw, nz = p.B1.shape[1], p.C1.shape[0]
    a11 = p.A @ Y + p.B2 @ Ch
    a12 = p.A + p.B2 @ Dh @ p.C2 + Ah.T
    a22 = X.T @ p.A + Bh @ p.C2
    b22 = a22 + a22.T + (0 if Pdot is None else p.E.T @ Pdot @ p.E)
    a13, a23 = p.B1 + p.B2 @ Dh @ p.D21, X.T @ p.B1 + Bh @ p.D21
    c1, c2, d = p.C1 @ Y + p.D12 @ Ch, p.C1 + p.D12 @ Dh @ p.C2, p.D11 + p.D12 @ Dh @ p.D21
    return cp.bmat([[a11 + a11.T, a12, a13, c1.T], [a12.T, b22, a23, c2.T],
                    [a13.T, a23.T, -gamma * np.eye(nw), d.T], [c1, c2, d, -gamma * np.eye(nz)]])


def _projected_lmis(plants, v: _Variables, rates, gamma, tau,
                    margin=None) -> list[cp.Constraint]:
    """The LMIs with the controller variables eliminated (Gahinet & Apkarian 1994): the
    Y side on ker [B2^T D12^T], the X side on ker [C2 D21], and the coupling; with a
    ``margin`` t the first two are <= -t I and the coupling >= t I."""
    def le(M):
        return neg(M if margin is None else M + margin * np.eye(M.shape[0]))
    out = []
    for g, p in enumerate(plants):
        X, Y = v.X[g], v.Y[g]
        nw, nz = p.B1.shape[1], p.C1.shape[0]
        WR = block_diag(null_space(np.hstack([p.B2.T, p.D12.T])), np.eye(nw))
        AY = p.A @ Y
        MR = cp.bmat([[AY + AY.T, (p.C1 @ Y).T, p.B1], [p.C1 @ Y, -gamma * np.eye(nz), p.D11],
                      [p.B1.T, p.D11.T, -gamma * np.eye(nw)]])
        out.append(le(WR.T @ MR @ WR))
        WS = block_diag(null_space(np.hstack([p.C2, p.D21])), np.eye(nz))
        XA = X.T @ p.A
        for Pdot in v.Pdots(g, rates):
            lyap = XA + XA.T + (0 if Pdot is None else p.E.T @ Pdot @ p.E)
            MS = cp.bmat([[lyap, X.T @ p.B1, p.C1.T], [(X.T @ p.B1).T, -gamma * np.eye(nw),
                                                      p.D11.T],
                          [p.C1, p.D11, -gamma * np.eye(nz)]])
            out.append(le(WS.T @ MS @ WS))
        out.append(le(-_coupling(p, v.R, v.P_at(g), tau)))
    return out


def _bounded(plants, v: _Variables, bound) -> list[cp.Constraint]:
    """E^T P(p_g) E <= bound I and E_g R E_g^T <= bound I at every point."""
    return [neg(M - bound * np.eye(p.n)) for g, p in enumerate(plants)
            for M in (p.E.T @ v.P_at(g) @ p.E, p.E @ v.R @ p.E.T)]


def _size(plants, v: _Variables) -> float:
    """Largest eigenvalue of the E^T P(p_g) E and E_g R E_g^T of the current solution."""
    R = np.asarray(v.R.value)
    return max(float(np.linalg.eigvalsh(sym(M))[-1]) for g, p in enumerate(plants)
               for M in (p.E.T @ np.asarray(v.P_at(g).value) @ p.E, p.E @ R @ p.E.T))


def _centre(plants, v: _Variables, rates, gamma: float, bound: float, what: str) -> None:
    """The centring stage: maximize t with every projected LMI at ``gamma`` <= -t I, the
    coupling (tau = 1) >= t I and the Lyapunov variables bounded (:func:`_bounded`); a t > 0
    is a well-centred, strictly feasible point. InfeasibleError when the best t is <= 0."""
    t = cp.Variable()
    solve(cp.Problem(cp.Maximize(t), _projected_lmis(plants, v, rates, gamma, 1.0, t)
                     + _bounded(plants, v, bound)), what, gap=_MARGIN_GAP)
    if not float(t.value) > 0:
        raise InfeasibleError(what, f"no strictly feasible point (best margin "
                              f"{float(t.value):.3g})")


def _support(M: np.ndarray) -> np.ndarray:
    return orth(M, rcond=RANK_TOL)


def _coupling(p: DescriptorPlant, R, P, tau) -> cp.Expression:
    """[E R E^T, tau E; tau E^T, E^T P E] on its support (range E, row space of E): the
    full matrix is singular for a singular E, the compressed one can be definite."""
    U, V = _support(p.E), _support(p.E.T)
    F = U.T @ p.E @ V
    return cp.bmat([[sym(U.T @ p.E @ R @ p.E.T @ U), tau * F],
                    [tau * F.T, sym(V.T @ p.E.T @ P @ p.E @ V)]])


def _controller_variables(p: DescriptorPlant, X, Y, Pdots, gamma, what) -> tuple:
    """Ah, Bh, Ch, Dh with X, Y fixed: minimize the largest eigenvalue t of :func:`_cov`
    (relative to gamma) at every Pdot. A t >= 0 (the solver's rounding at a thin feasible
    set) is left to the a posteriori check of the closed loop."""
    n, nu, ny = p.n, p.B2.shape[1], p.C2.shape[0]
    hats = (cp.Variable((n, n)), cp.Variable((n, ny)), cp.Variable((nu, n)),
            cp.Variable((nu, ny)))
    t = cp.Variable()
    size = 2 * n + p.B1.shape[1] + p.C1.shape[0]
    cons = [neg(_cov(p, X, Y, hats, gamma, Pdot) - t * gamma * np.eye(size))
            for Pdot in Pdots] + [t >= -1.0]
    solve(cp.Problem(cp.Minimize(t), cons), what + " (controller variables)")
    return tuple(np.asarray(h.value) for h in hats)


def _controller(p: DescriptorPlant, X, Y, hats, W, N1) -> control.StateSpace:
    """The reconstruction of the module doc at one point, algebraic states eliminated."""
    n, r = p.n, W.shape[1]
    Ah, Bh, Ch, Dh = hats
    Ztop = W.T @ (p.E.T - X.T @ p.E @ Y)
    N = np.hstack([W @ N1, null_space(W.T)]) if r < n else W @ N1
    Mt = np.linalg.solve(N1, Ztop)
    if r < n:
        Mt = np.vstack([Mt, null_space(Ztop).T])
    DK = Dh
    CK = np.linalg.solve(Mt.T, (Ch - DK @ p.C2 @ Y).T).T
    BK = np.linalg.solve(N, Bh - X.T @ p.B2 @ DK)
    inner = Ah - X.T @ (p.A + p.B2 @ DK @ p.C2) @ Y - X.T @ p.B2 @ CK @ Mt - N @ BK @ p.C2 @ Y
    AK = np.linalg.solve(N, np.linalg.solve(Mt.T, inner.T).T)
    if r == n:
        return control.StateSpace(AK, BK, CK, DK)
    A22 = AK[r:, r:]
    if rank(A22) < n - r:
        raise InfeasibleError("controller reconstruction", "the controller's algebraic "
                              "equations are singular")
    K, L = np.linalg.solve(A22, AK[r:, :r]), np.linalg.solve(A22, BK[r:])
    return control.StateSpace(AK[:r, :r] - AK[:r, r:] @ K, BK[:r] - AK[:r, r:] @ L,
                              CK[:, :r] - CK[:, r:] @ K, DK - CK[:, r:] @ L)


def closed_loop(p: DescriptorPlant, K: control.StateSpace) -> tuple[np.ndarray, ...]:
    """(E, A, B, C, D) of the loop w -> z with u = K y, states [x; xk] (K explicit)."""
    AK, BK, CK, DK = (np.asarray(M, dtype=float) for M in (K.A, K.B, K.C, K.D))
    k = AK.shape[0]
    E = np.block([[p.E, np.zeros((p.n, k))], [np.zeros((k, p.n)), np.eye(k)]])
    A = np.block([[p.A + p.B2 @ DK @ p.C2, p.B2 @ CK], [BK @ p.C2, AK]])
    B = np.vstack([p.B1 + p.B2 @ DK @ p.D21, BK @ p.D21])
    C = np.hstack([p.C1 + p.D12 @ DK @ p.C2, p.D12 @ CK])
    return E, A, B, C, p.D11 + p.D12 @ DK @ p.D21


def hinf_descriptor(plants: Sequence[DescriptorPlant], *, F: np.ndarray | None = None,
                    rates: Sequence[np.ndarray] | None = None, backoff: float = 1.03,
                    what: str = "descriptor H-inf synthesis") -> DescriptorResult:
    """Gridded output-feedback synthesis (module doc). ``F`` (G x J): the basis values
    f_j(p_g) of P(p) (None: constant P); ``rates[g]``: rows d f_j / dt at the corners of the
    rate box at point g. Raises ValueError for a plant with impulsive modes (or points whose E
    differ in row space), InfeasibleError when no controller certifies a finite gamma."""
    if not backoff > 1:
        raise ValueError(f"backoff must be > 1, got {backoff}")
    what = f"{what} ({len(plants)} point{'s' if len(plants) > 1 else ''})"
    for g, p in enumerate(plants):
        check_plant(p, what if len(plants) == 1 else f"{what}, point {g}")
    t0 = time.process_time()
    cols, rows = equilibrate(plants)
    sc = [p.scaled(r, cols) for p, r in zip(plants, rows)]
    W = _row_space(sc, what)
    v = _Variables(sc, F)
    g = cp.Variable()
    # several points: Clarabel stalls short of 1e-8 (both A/C grids of the studies, 27-30
    # iterations) and the looser attempt's answer was kept: that attempt only
    solve(cp.Problem(cp.Minimize(g), _projected_lmis(sc, v, rates, g, 1.0)),
          what + " (gamma minimization)", loose=len(sc) > 1)
    gamma_opt = float(g.value)
    bound = _MARGIN_BOUND * _size(sc, v)
    failure = None
    for b in (backoff, *[b for b in _BACKOFFS if b > backoff]):
        try:
            _centre(sc, v, rates, gamma_opt * (1 + _STRICT * (b - 1)), bound,
                    what + f" (margin maximization at the back-off {b})")
            Xs = [np.asarray(X.value) for X in v.X]
            Ys = [np.asarray(Y.value) for Y in v.Y]
            hats = [_controller_variables(p, X, Y, [None if D is None else np.asarray(D.value)
                                                    for D in v.Pdots(k, rates)],
                                          b * gamma_opt, what)
                    for k, (p, X, Y) in enumerate(zip(sc, Xs, Ys))]
            Ztops = [W.T @ (p.E.T - X.T @ p.E @ Y) for p, X, Y in zip(sc, Xs, Ys)]
            U, s, _ = np.linalg.svd(np.mean(Ztops, axis=0))
            N1 = (U * np.sign(U[np.abs(U).argmax(axis=0), np.arange(len(s))])) * np.sqrt(s)
            Ks = [_controller(p, X, Y, h, W, N1) for p, X, Y, h in zip(sc, Xs, Ys, hats)]
        except (InfeasibleError, SolverError, np.linalg.LinAlgError) as exc:
            failure = exc
            continue
        checks = [verify_closed_loop(*closed_loop(p, K)) for p, K in zip(plants, Ks)]
        if all(c.norm <= b * gamma_opt * (1 + _CHECK_TOL) for c in checks):
            return DescriptorResult(b * gamma_opt, gamma_opt, Ks, checks, W.shape[1], b,
                                    time.process_time() - t0)
        failure = InfeasibleError(what, f"at the back-off {b} a closed loop has norm "
                                  f"{max(c.norm for c in checks):.6g} > gamma "
                                  f"{b * gamma_opt:.6g} (numerical trouble)")
    raise failure
