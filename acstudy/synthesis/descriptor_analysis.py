"""Analysis of descriptor systems ``E x' = A x + B w, z = C x + D w``: admissibility
(regular, impulse-free, stable), the slow subsystem and H-inf norm of an impulse-free system, the
least gamma of the descriptor bounded real lemma (Masubuchi, Kamitane, Ohara & Suda 1997), and
the plant check and scaling used by :mod:`acstudy.synthesis.descriptor`."""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import control
import cvxpy as cp
import numpy as np
from scipy.linalg import eig, null_space

from acstudy.synthesis.lmi import CLARABEL_ATTEMPTS, InfeasibleError, SolverError
from acstudy.synthesis.norm import hinf_norm

RANK_TOL = 1e-9  # relative singular-value threshold of the rank tests


# -- cvxpy plumbing (Clarabel's attempts: acstudy.synthesis.lmi) -----------------------------
def sym(M):
    return (M + M.T) / 2


def neg(M) -> cp.Constraint:
    return sym(M) << 0


def solve(problem: cp.Problem, what: str, gap: float | None = None,
          loose: bool = False) -> None:
    """Clarabel, then with looser tolerances (1e-7 and stronger regularization); an inaccurate
    last answer is kept (every design is checked a posteriori). ``gap``: the duality-gap
    tolerances (absolute and relative), for problems that need a strictly feasible point more
    than an accurate optimum. ``loose``: the looser attempt only, for problems on which the
    first one stalls (the gridded gamma minimization: its answer then is the looser one's).
    InfeasibleError on an infeasible status, else SolverError."""
    gaps = {} if gap is None else {"tol_gap_abs": gap, "tol_gap_rel": gap}
    for options in CLARABEL_ATTEMPTS[1:] if loose else CLARABEL_ATTEMPTS:
        try:
            with warnings.catch_warnings():
                warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                problem.solve(solver="CLARABEL", **{**options, **gaps})
        except cp.error.SolverError:
            continue
        if problem.status == cp.OPTIMAL:
            return
        if problem.status == cp.INFEASIBLE:
            raise InfeasibleError(what, f"Clarabel status {problem.status}")
    if problem.status == cp.OPTIMAL_INACCURATE:  # the a posteriori checks decide
        return
    raise SolverError(f"{what}: Clarabel returned status {problem.status}")


@dataclass(frozen=True)
class Admissibility:
    """regular: det(s E - A) not identically zero; impulse_free: rank [E 0; A E] = n + rank E;
    stable: every finite generalized eigenvalue in Re < 0 (``max_real``, 1/s); n: the order;
    cond_E: sigma_1 / sigma_r of E with the pencil equilibrated (its conditioning on its range);
    index: 0 for a nonsingular E, 1 for a singular E without impulsive modes, None otherwise."""

    regular: bool
    impulse_free: bool
    stable: bool
    max_real: float
    rank_E: int
    n: int
    cond_E: float

    @property
    def admissible(self) -> bool:
        return self.regular and self.impulse_free and self.stable

    @property
    def index(self) -> int | None:
        if not (self.regular and self.impulse_free):
            return None
        return 0 if self.rank_E == self.n else 1


def pow2(v: np.ndarray) -> np.ndarray:
    return 2.0 ** np.round(np.log2(np.where(v > 0, v, 1.0)))


def rank(M: np.ndarray) -> int:
    s = np.linalg.svd(M, compute_uv=False)
    return int(np.sum(s > RANK_TOL * max(1.0, float(s[0])))) if s.size else 0


def equilibration(E: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row and column divisors (powers of two) making the largest entry of every row and
    column of [E A] (rows) and [E; A] (columns) about 1; the rank tests need them: the A/C
    pencil's singular values of E span 1e-13 unscaled."""
    rows, cols = np.ones(A.shape[0]), np.ones(A.shape[0])
    for _ in range(8):
        Es, As = E / rows[:, None] / cols[None, :], A / rows[:, None] / cols[None, :]
        rows = rows * pow2(np.abs(np.hstack([Es, As])).max(axis=1))
        Es, As = E / rows[:, None] / cols[None, :], A / rows[:, None] / cols[None, :]
        cols = cols * pow2(np.abs(np.vstack([Es, As])).max(axis=0))
    return rows, cols


def admissibility(E: np.ndarray, A: np.ndarray) -> Admissibility:
    """Regularity, impulse-freeness and stability of the pencil (A, E), on the pencil with
    rows and columns equilibrated (:func:`equilibration`) first."""
    n = A.shape[0]
    rows, cols = equilibration(E, A)
    E, A = E / rows[:, None] / cols[None, :], A / rows[:, None] / cols[None, :]
    rank_E = rank(E)
    impulse_free = rank(np.block([[E, np.zeros((n, n))], [A, E]])) == n + rank_E
    s0 = complex(np.pi, np.e)  # a regular pencil is singular at finitely many points only
    regular = rank(s0 * E - A) == n or rank((-1.3 + 0.7j) * E - A) == n
    alpha, beta = eig(A, E, right=False, homogeneous_eigvals=True)
    finite = np.abs(beta) > RANK_TOL * np.abs(alpha)
    poles = alpha[finite] / beta[finite]
    max_real = float(poles.real.max()) if poles.size else -np.inf
    s = np.linalg.svd(E, compute_uv=False)
    return Admissibility(regular, impulse_free, regular and max_real < 0, max_real, rank_E, n,
                         float(s[0] / s[rank_E - 1]) if rank_E else float("inf"))


def slow_subsystem(E, A, B, C, D) -> control.StateSpace:
    """The explicit system of an impulse-free descriptor system (regular, index <= 1): in the
    SVD coordinates of E (rows and columns equilibrated first), the algebraic equations solved
    for the algebraic variables."""
    rows, cols = equilibration(E, A)
    E, A = E / rows[:, None] / cols[None, :], A / rows[:, None] / cols[None, :]
    B, C = B / rows[:, None], C / cols[None, :]
    U, s, Vt = np.linalg.svd(E)
    r = int(np.sum(s > RANK_TOL * max(1.0, float(s[0]))))
    At, Bt, Ct = U.T @ A @ Vt.T, U.T @ B, C @ Vt.T  # E -> diag(s_1..s_r, 0)
    if r == len(s):
        return control.StateSpace(At / s[:, None], Bt / s[:, None], Ct, D)
    A22 = At[r:, r:]
    if rank(A22) < A22.shape[0]:
        raise ValueError("the descriptor system has impulsive modes (index > 1)")
    K, L = np.linalg.solve(A22, At[r:, :r]), np.linalg.solve(A22, Bt[r:])
    Si = 1.0 / s[:r, None]
    return control.StateSpace(Si * (At[:r, :r] - At[:r, r:] @ K), Si * (Bt[:r] - At[:r, r:] @ L),
                              Ct[:, :r] - Ct[:, r:] @ K, D - Ct[:, r:] @ L)


@dataclass(frozen=True)
class ClosedLoopCheck:
    """One closed loop: its admissibility and H-inf norm (inf when not admissible)."""

    admissibility: Admissibility
    norm: float


def verify_closed_loop(E, A, B, C, D) -> ClosedLoopCheck:
    """Admissibility (generalized eigenvalues, rank test) then the H-inf norm of the loop."""
    adm = admissibility(E, A)
    norm = hinf_norm(slow_subsystem(E, A, B, C, D)) if adm.admissible else float("inf")
    return ClosedLoopCheck(adm, norm)


# -- plant checks and scaling (of DescriptorPlant) ---------------------------------------
def check_plant(p, what: str) -> None:
    """ValueError when the plant's pencil is not regular or has impulsive modes: the synthesis
    (a controller of the plant's order with these LMIs) needs an impulse-free plant."""
    adm = admissibility(p.E, p.A)
    if not adm.regular:
        raise ValueError(f"{what}: the descriptor plant is not regular (det(s E - A) = 0 for "
                         "every s)")
    if not adm.impulse_free:
        raise ValueError(f"{what}: the descriptor plant has impulsive modes: rank [E 0; A E] < "
                         f"n + rank E = {p.n + adm.rank_E} (index > 1; reduce it to index 1 "
                         "first)")


def equilibrate(plants: Sequence) -> tuple[np.ndarray, list[np.ndarray]]:
    """Column (state) scaling and row (equation) scaling shared by the plants, powers of two:
    the least-squares fit of log2 |entries| to zero (Curtis & Reid 1972) over the mean |E| +
    |A| and the couplings of rows to the inputs (|B|) and of columns to the outputs (|C|)."""
    n = plants[0].n
    blocks = [(np.mean([np.abs(p.E) + np.abs(p.A) for p in plants], axis=0), True, True),
              (np.mean([np.abs(np.hstack([p.B1, p.B2])) for p in plants], axis=0), True, False),
              (np.mean([np.abs(np.vstack([p.C1, p.C2])) for p in plants], axis=0).T, False,
               True)]
    lhs, rhs = [], []
    for M, by_row, by_col in blocks:
        for i, j in zip(*np.nonzero(M > 1e-12 * M.max())):
            e = np.zeros(2 * n)
            e[i if by_row else n + i] = 1.0
            if by_row and by_col:
                e[n + j] = 1.0
            lhs.append(e)
            rhs.append(-np.log2(M[i, j]))
    x = np.round(np.linalg.lstsq(np.array(lhs), np.array(rhs), rcond=None)[0])
    return 2.0 ** x[n:], [2.0 ** x[:n] for _ in plants]


# -- analysis ---------------------------------------------------------------------------------
def brl_gamma(E, A, B, C, D) -> float:
    """The least gamma of the descriptor bounded real lemma (an analysis of one system)."""
    n, m, q = A.shape[0], B.shape[1], C.shape[0]
    U = null_space(E.T)
    P = cp.Variable((n, n), symmetric=True)
    X = P @ E + (U @ cp.Variable((U.shape[1], n)) if U.shape[1] else 0)
    g = cp.Variable()
    L = cp.bmat([[A.T @ X + X.T @ A, X.T @ B, C.T],
                 [B.T @ X, -g * np.eye(m), D.T],
                 [C, D, -g * np.eye(q)]])
    solve(cp.Problem(cp.Minimize(g), [neg(L), sym(E.T @ P @ E) >> 0]), "descriptor BRL")
    return float(g.value)
