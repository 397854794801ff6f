"""Change-of-variables H-inf LMIs (Scherer, Gahinet & Chilali 1997) and controller reconstruction.

Closed-loop Lyapunov matrix P with ``P = [X N; N^T *]``, ``P^-1 = [Y M; M^T *]``, N M^T = I - X Y.
With the new variables (D22 = 0)::

    Ahat = N AK M^T + N BK C2 Y + X B2 CK M^T + X (A + B2 DK C2) Y
    Bhat = N BK + X B2 DK,   Chat = CK M^T + DK C2 Y,   Dhat = DK

the bounded-real lemma ``||T_zw||_inf < gamma`` becomes the LMI (linear in gamma)::

    [ A Y + B2 Chat + (.)^T   Ahat^T + A + B2 Dhat C2   B1 + B2 Dhat D21   (C1 Y + D12 Chat)^T    ]
    [ *                 X A + Bhat C2 + (.)^T + Xdot  X B1 + Bhat D21  (C1 + D12 Dhat C2)^T ]  < 0
    [ *                       *                         -gamma I           (D11 + D12 Dhat D21)^T ]
    [ *                       *                         *                  -gamma I               ]

with ``[Y I; I X] > 0``; Xdot = dX/dt for a parameter-dependent X(p(t)) with Y and M constant
(zero for LTI and quadratic designs). Pole regions use
``Pi^T P Pi = [Y I; I X]`` and
``Pi^T P A_cl Pi = [A Y + B2 Chat, A + B2 Dhat C2; Ahat, X A + Bhat C2]``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from acstudy.synthesis.lmi import InfeasibleError, SolverError, lmi_le, solve, sym
from acstudy.synthesis.plant import Partition
from acstudy.synthesis.regions import LMIRegion

#: the least-norm Dhat may exceed the least ||D11 + D12 Dhat D21|| by the first of these
#: (relative) that the solver reaches
_DHAT_SLACKS = (1e-6, 1e-4)


@dataclass(frozen=True)
class ControllerConstraints:
    """What a design asks of its controllers beyond gamma: closed-loop poles in
    ``pole_region``, DK = 0 (``strictly_proper``), and the change-of-variables unknowns named in
    ``common`` ("Bhat", "Chat") shared by every point. Any of them couples the controller
    variables to X and Y (the change-of-variables stages of :mod:`acstudy.synthesis.design`)."""

    pole_region: LMIRegion | None = None
    strictly_proper: bool = False
    common: frozenset[str] = frozenset()

    @property
    def projected(self) -> bool:
        """None of them: the projected LMIs (X and Y only) apply."""
        return self.pole_region is None and not self.strictly_proper and not self.common


@dataclass(frozen=True, eq=False)
class ControllerVariables:
    """cvxpy variables Ahat (n x n), Bhat (n x ny), Chat (nu x n), Dhat (nu x ny) of one point."""

    Ahat: cp.Expression
    Bhat: cp.Expression
    Chat: cp.Expression
    Dhat: cp.Expression

    @classmethod
    def create(cls, n: int, nu: int, ny: int, strictly_proper: bool) -> ControllerVariables:
        Dhat = cp.Constant(np.zeros((nu, ny))) if strictly_proper else cp.Variable((nu, ny))
        return cls(cp.Variable((n, n)), cp.Variable((n, ny)), cp.Variable((nu, n)), Dhat)

    @classmethod
    def family(cls, count: int, n: int, nu: int, ny: int, strictly_proper: bool,
               common: frozenset[str] = frozenset()) -> list[ControllerVariables]:
        """Variables of ``count`` points; those named in ``common`` ("Bhat", "Chat") are one
        variable shared by every point."""
        unknown = set(common) - {"Bhat", "Chat"}
        if unknown:
            raise ValueError(f"only Bhat and Chat can be common, got {sorted(unknown)}")
        first = cls.create(n, nu, ny, strictly_proper)
        return [first] + [
            cls(cp.Variable((n, n)),
                first.Bhat if "Bhat" in common else cp.Variable((n, ny)),
                first.Chat if "Chat" in common else cp.Variable((nu, n)),
                first.Dhat if strictly_proper else cp.Variable((nu, ny)))
            for _ in range(count - 1)]

    def values(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        return tuple(np.asarray(v.value, dtype=float)  # type: ignore[return-value]
                     for v in (self.Ahat, self.Bhat, self.Chat, self.Dhat))


def hinf_lmi(p: Partition, X: cp.Expression, Y: cp.Expression, v: ControllerVariables,
             gamma: cp.Expression, Xdot: cp.Expression | None = None) -> cp.Expression:
    """The (2n + nw + nz) square bounded-real LMI matrix above (must be < 0). D22 is ignored."""
    A, B1, B2, C1, C2, D11, D12, D21 = p.A, p.B1, p.B2, p.C1, p.C2, p.D11, p.D12, p.D21
    Ah, Bh, Ch, Dh = v.Ahat, v.Bhat, v.Chat, v.Dhat
    a11 = A @ Y + B2 @ Ch
    a22 = X @ A + Bh @ C2
    b22 = a22 + a22.T if Xdot is None else a22 + a22.T + Xdot
    return sym([
        [a11 + a11.T, Ah.T + A + B2 @ Dh @ C2, B1 + B2 @ Dh @ D21, (C1 @ Y + D12 @ Ch).T],
        [None, b22, X @ B1 + Bh @ D21, (C1 + D12 @ Dh @ C2).T],
        [None, None, -gamma * np.eye(p.nw), (D11 + D12 @ Dh @ D21).T],
        [None, None, None, -gamma * np.eye(p.nz)],
    ])


def feedthrough_dhat(p: Partition, gamma: float, solvers: Sequence[str]) -> np.ndarray:
    """Dhat minimizing ||D11 + D12 Dhat D21||_2 (zero when D11 = 0): of the minimizers (a flat
    optimum, e.g. where D12 or D21 is rank-deficient, or the norm is set by directions Dhat
    cannot reach) the one of least Frobenius norm, within ``_DHAT_SLACKS`` (relative) of the
    minimum, a strictly convex choice that rounding cannot move along the optimum (the
    minimizer itself where the solver reaches neither). Raises InfeasibleError when that
    minimum is not below gamma."""
    if not np.any(p.D11) or not np.any(p.D12) or not np.any(p.D21):
        Dhat = np.zeros((p.nu, p.ny))
    else:
        what = "closed-loop feedthrough D11 + D12 DK D21"
        D = cp.Variable((p.nu, p.ny))
        norm = cp.sigma_max(p.D11 + p.D12 @ D @ p.D21)
        least = cp.Problem(cp.Minimize(norm))
        solve(least, what, solvers)
        Dhat = np.asarray(D.value, dtype=float)
        for slack in _DHAT_SLACKS:
            level = float(least.value) * (1.0 + slack) + slack * np.abs(p.D11).max()
            try:
                solve(cp.Problem(cp.Minimize(cp.sum_squares(D)), [norm <= level]), what,
                      solvers)
            except SolverError:
                continue
            Dhat = np.asarray(D.value, dtype=float)
            break
    if np.linalg.norm(p.D11 + p.D12 @ Dhat @ p.D21, 2) >= gamma:
        raise InfeasibleError("closed-loop feedthrough D11 + D12 DK D21",
                              f"its norm cannot be made smaller than gamma = {gamma:.6g}")
    return Dhat


def fixed_lyapunov_variables(p: Partition, X: np.ndarray, Y: np.ndarray,
                             Xdots: Sequence[np.ndarray | None], gamma: float,
                             solvers: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                              np.ndarray]:
    """Ahat, Bhat, Chat, Dhat for fixed X, Y by one LMI solve: minimize the largest eigenvalue t
    of :func:`hinf_lmi` (relative to gamma) at every Xdot. The fallback of the closed-form gains
    when those fail on a singular problem (rank-deficient D12 or D21). Raises InfeasibleError
    when t >= 0 (X, Y do not certify gamma)."""
    v = ControllerVariables.create(p.n, p.nu, p.ny, strictly_proper=False)
    t = cp.Variable()
    size = 2 * p.n + p.nw + p.nz
    constraints = [lmi_le(hinf_lmi(p, cp.Constant(X), cp.Constant(Y), v, gamma,
                                   None if Xdot is None else cp.Constant(Xdot))
                          - t * gamma * np.eye(size)) for Xdot in Xdots]
    constraints.append(t >= -1.0)
    what = "controller reconstruction (LMI in the controller variables, X and Y fixed)"
    solve(cp.Problem(cp.Minimize(t), constraints), what, solvers)
    if not float(t.value) < 0:
        raise InfeasibleError(what, f"X, Y do not certify gamma = {gamma:.6g} (margin "
                              f"{float(t.value):.3g} >= 0)")
    return v.values()


def central_chat(p: Partition, Y: np.ndarray, Dhat: np.ndarray, gamma: float) -> np.ndarray:
    """Chat making the (Y side, w, z) rows/columns of :func:`hinf_lmi` negative definite.

    By the Schur complement on the (w, z) block, that matrix L(Chat) is < 0 iff
    ``H + G Chat + Chat^T G^T + Chat^T R Chat < 0``. Chat = -(R + rho I)^-1 G^T (rho -> 0: the
    completion of squares; rho > 0 also covers a singular R, i.e. a rank-deficient D12), with the
    largest rho (smallest gain) whose max eigenvalue of L is within half of the best over rho.
    """
    Dcl = p.D11 + p.D12 @ Dhat @ p.D21
    Mrr = np.block([[-gamma * np.eye(p.nw), Dcl.T], [Dcl, -gamma * np.eye(p.nz)]])
    Q = -np.linalg.inv(Mrr)
    Psi1r = np.hstack([p.B1 + p.B2 @ Dhat @ p.D21, Y @ p.C1.T])
    Ur = np.vstack([np.zeros((p.nw, p.nu)), p.D12])

    def lmi(K: np.ndarray) -> list[np.ndarray]:
        a11 = p.A @ Y + p.B2 @ K.T
        m1r = Psi1r + K @ Ur.T
        return [np.block([[a11 + a11.T, m1r], [m1r.T, Mrr]])]

    G = p.B2 + Psi1r @ Q @ Ur
    return _central_gain(lmi, G, Ur.T @ Q @ Ur).T


def central_bhat(p: Partition, X: np.ndarray, Dhat: np.ndarray, gamma: float,
                 Xdots: Sequence[np.ndarray | None]) -> np.ndarray:
    """Bhat making the (X side, w, z) rows/columns of :func:`hinf_lmi` negative definite at every
    Xdot (the dual of :func:`central_chat`)."""
    Dcl = p.D11 + p.D12 @ Dhat @ p.D21
    Mrr = np.block([[-gamma * np.eye(p.nw), Dcl.T], [Dcl, -gamma * np.eye(p.nz)]])
    Q = -np.linalg.inv(Mrr)
    Psi1r = np.hstack([X @ p.B1, (p.C1 + p.D12 @ Dhat @ p.C2).T])
    Vr = np.hstack([p.D21, np.zeros((p.ny, p.nz))])

    def lmi(K: np.ndarray) -> list[np.ndarray]:
        a22 = X @ p.A + K @ p.C2
        m1r = Psi1r + K @ Vr
        return [np.block([[a22 + a22.T + (0 if Xdot is None else Xdot), m1r], [m1r.T, Mrr]])
                for Xdot in Xdots]

    G = p.C2.T + Psi1r @ Q @ Vr.T
    return _central_gain(lmi, G, Vr @ Q @ Vr.T)


def _central_gain(lmi: Callable[[np.ndarray], list[np.ndarray]], G: np.ndarray,
                  R: np.ndarray) -> np.ndarray:
    """K = -G (R + rho I)^-1 with rho chosen as in :func:`central_chat` (``lmi(K)`` < 0 wanted)."""
    m = R.shape[0]

    def gain(rho: float) -> np.ndarray:
        return -np.linalg.solve(R + rho * np.eye(m), G.T).T

    def worst(K: np.ndarray) -> float:
        return max(float(np.linalg.eigvalsh((L + L.T) / 2).max()) for L in lmi(K))

    scale = max(float(np.linalg.norm(R, 2)), float(np.linalg.norm(G, 2)) ** 2, 1e-300)
    rhos = scale * 10.0 ** -np.arange(-2, 14, 0.5)
    values = [worst(gain(rho)) for rho in rhos]
    best = min(values)
    if best >= 0:
        raise InfeasibleError("controller reconstruction",
                              "no gain makes the side LMI negative definite (X, Y not strictly "
                              "feasible; numerical trouble)")
    return gain(next(rho for rho, v in zip(rhos, values) if v <= 0.5 * best))


def explicit_ahat(p: Partition, X: np.ndarray, Y: np.ndarray, Bhat: np.ndarray, Chat: np.ndarray,
                  Dhat: np.ndarray, gamma: float) -> np.ndarray:
    """The Ahat that zeroes the (Y side, X side) block of the Schur complement of :func:`hinf_lmi`
    with respect to its (w, z) block: ``Ahat^T = M1r Mrr^-1 M2r^T - (A + B2 Dhat C2)``.

    With it, :func:`hinf_lmi` < 0 iff :func:`y_side_lmi` < 0 and :func:`x_side_lmi` < 0.
    """
    Dcl = p.D11 + p.D12 @ Dhat @ p.D21
    Mrr = np.block([[-gamma * np.eye(p.nw), Dcl.T], [Dcl, -gamma * np.eye(p.nz)]])
    M1r = np.hstack([p.B1 + p.B2 @ Dhat @ p.D21, (p.C1 @ Y + p.D12 @ Chat).T])
    M2r = np.hstack([X @ p.B1 + Bhat @ p.D21, (p.C1 + p.D12 @ Dhat @ p.C2).T])
    return (M1r @ np.linalg.solve(Mrr, M2r.T)).T - (p.A + p.B2 @ Dhat @ p.C2).T


def region_lmi(p: Partition, X: cp.Expression, Y: cp.Expression, v: ControllerVariables,
               region: LMIRegion) -> cp.Expression:
    """Chilali-Gahinet region matrix of the closed loop in the new variables (must be < 0)."""
    n = p.n
    I = np.eye(n)
    lyap = cp.bmat([[Y, I], [I, X]])
    phi = cp.bmat([[p.A @ Y + p.B2 @ v.Chat, p.A + p.B2 @ v.Dhat @ p.C2],
                   [v.Ahat, X @ p.A + v.Bhat @ p.C2]])
    k = region.L.shape[0]
    blocks = [[region.L[i, j] * lyap + region.M[i, j] * phi + region.M[j, i] * phi.T
               for j in range(k)] for i in range(k)]
    return cp.bmat(blocks)


def coupling_lmi(X: cp.Expression, Y: cp.Expression, tau: float | cp.Expression) -> cp.Expression:
    """``[Y tau I; tau I X]`` (must be > 0; tau > 1 keeps I - X Y away from singular)."""
    I = np.eye(X.shape[0])
    return sym([[Y, tau * I], [None, X]])


def reconstruct(p: Partition, X: np.ndarray, Y: np.ndarray, M: np.ndarray,
                Ahat: np.ndarray, Bhat: np.ndarray, Chat: np.ndarray,
                Dhat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Controller (AK, BK, CK, DK) for D22 = 0 from the new variables; N = (I - X Y) M^-T."""
    n = p.n
    Mt = M.T
    N = np.linalg.solve(M, (np.eye(n) - X @ Y).T).T
    DK = Dhat
    CK = np.linalg.solve(Mt.T, (Chat - DK @ p.C2 @ Y).T).T
    BK = np.linalg.solve(N, Bhat - X @ p.B2 @ DK)
    inner = Ahat - N @ BK @ p.C2 @ Y - X @ p.B2 @ CK @ Mt - X @ (p.A + p.B2 @ DK @ p.C2) @ Y
    AK = np.linalg.solve(Mt.T, np.linalg.solve(N, inner).T).T
    return AK, BK, CK, DK
