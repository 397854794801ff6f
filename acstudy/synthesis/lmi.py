"""Plumbing for the LMI problems: errors, symmetric block matrices, solver calls, for cvxpy
problems and for those built directly (:mod:`acstudy.synthesis.conic`).

Every problem is solved by Clarabel first; when it fails numerically (solver error, or an
inaccurate status whose solution violates a constraint by more than ``ACCEPT_VIOLATION``) it is
tried again with stronger regularization and looser tolerances, then the next solver of the list
(SCS by default). An infeasible status is reported at once as :class:`InfeasibleError` (the
problems here are bounded, so "unbounded" is a numerical failure).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from types import MappingProxyType

import cvxpy as cp
import numpy as np

from acstudy.synthesis.conic import PSD, Affine, Problem, bmat

DEFAULT_SOLVERS: tuple[str, ...] = ("CLARABEL", "SCS")
ACCEPT_VIOLATION = 1e-7  # largest relative violation accepted from an "inaccurate" solution

#: Clarabel's settings pinned (its defaults may change between versions; "auto" could pick
#: another linear solver, and more threads another summation order, on another machine). The
#: KKT systems of the LMIs are dense per cone: faer's supernodal factorization takes a fifth to
#: a third of qdldl's time on them (the A/C designs, same iterates to 1e-9, measured)
_CLARABEL = MappingProxyType({"max_iter": 400, "tol_gap_abs": 1e-8, "tol_gap_rel": 1e-8,
                              "tol_feas": 1e-8, "tol_ktratio": 1e-6,
                              "static_regularization_constant": 1e-8,
                              "direct_solve_method": "faer", "max_threads": 1})
#: Clarabel's attempts in order: the pinned settings, then looser tolerances and stronger
#: regularization (also those of acstudy.synthesis.descriptor_analysis.solve)
CLARABEL_ATTEMPTS: tuple[Mapping[str, float | str], ...] = (
    _CLARABEL, MappingProxyType({**_CLARABEL, "static_regularization_constant": 1e-7,
                                 "tol_gap_abs": 1e-7, "tol_gap_rel": 1e-7, "tol_feas": 1e-7}))
#: attempts per solver, in order
_SOLVER_OPTIONS: Mapping[str, tuple[Mapping[str, float | str], ...]] = MappingProxyType({
    "CLARABEL": CLARABEL_ATTEMPTS,
    "SCS": (MappingProxyType({"eps": 1e-8, "max_iters": 20_000}),),
})
#: the solver option capping an attempt's time, s
_TIME_LIMIT_OPTION: Mapping[str, str] = MappingProxyType({"CLARABEL": "time_limit",
                                                          "SCS": "time_limit_secs"})


class InfeasibleError(RuntimeError):
    """An LMI problem has no solution; ``what`` names the problem."""

    def __init__(self, what: str, detail: str = "") -> None:
        self.what = what
        super().__init__(f"{what} is infeasible" + (f": {detail}" if detail else ""))


class SolverError(RuntimeError):
    """No solver returned an accurate solution of an LMI problem."""


def sym(blocks: Sequence[Sequence[cp.Expression | np.ndarray | None]]) -> cp.Expression:
    """Symmetric block matrix from its upper triangle (``None`` below the diagonal is mirrored).

    ``blocks[i][j]`` for j >= i is given; blocks below the diagonal may be None and are taken as
    the transposes of their mirror images. Diagonal blocks must be symmetric expressions.
    """
    k = len(blocks)
    rows = []
    for i in range(k):
        row = []
        for j in range(k):
            b = blocks[i][j] if j >= i else blocks[j][i]
            row.append(b if j >= i else b.T)
        rows.append(row)
    if any(isinstance(b, Affine) for row in rows for b in row):
        return bmat(rows)
    return cp.bmat(rows)


def lmi_le(expr: cp.Expression | Affine) -> cp.Constraint | PSD:
    """``expr <= 0`` (negative semidefinite) for a symmetric expression."""
    if isinstance(expr, Affine):
        return PSD(-expr)
    return -(expr + expr.T) / 2 >> 0


def lmi_ge(expr: cp.Expression | Affine) -> cp.Constraint | PSD:
    """``expr >= 0`` (positive semidefinite) for a symmetric expression."""
    if isinstance(expr, Affine):
        return PSD(expr)
    return (expr + expr.T) / 2 >> 0


def solve(problem: cp.Problem | Problem, what: str, solvers: Sequence[str] = DEFAULT_SOLVERS,
          time_limit: float | None = None, gap: float | None = None) -> str:
    """Solve ``problem``; return the name of the solver that succeeded.

    Raises InfeasibleError (naming ``what``) on an infeasible status and SolverError when every
    solver fails or is inaccurate. ``time_limit`` (s, Clarabel and SCS) caps every attempt: one
    that hits it counts as failed. ``gap``: Clarabel's absolute and relative duality-gap
    tolerances, for problems that need a feasible point more than an accurate optimum.
    """
    installed = set(cp.installed_solvers())
    failures = []
    for name in solvers:
        if name not in installed:
            failures.append(f"{name}: not installed")
            continue
        for options in _SOLVER_OPTIONS.get(name, ({},)):
            if time_limit is not None and name in _TIME_LIMIT_OPTION:
                options = {**options, _TIME_LIMIT_OPTION[name]: float(time_limit)}
            if gap is not None and name == "CLARABEL":
                options = {**options, "tol_gap_abs": float(gap), "tol_gap_rel": float(gap)}
            try:
                with warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message="Solution may be inaccurate")
                    problem.solve(solver=name, **options)
            except cp.error.SolverError as exc:
                failures.append(f"{name}: {exc}")
                continue
            status = problem.status
            if status == cp.OPTIMAL or (status == cp.OPTIMAL_INACCURATE
                                        and _violation(problem) <= ACCEPT_VIOLATION):
                return name
            if status == cp.INFEASIBLE:
                raise InfeasibleError(what, f"{name} status {status}")
            failures.append(f"{name}: status {status}")
    raise SolverError(f"{what}: no solver succeeded ({'; '.join(failures)})")


def _violation(problem: cp.Problem) -> float:
    """Largest constraint violation of the current solution, relative to the size of the
    constrained expression (inf when there is no solution)."""
    if isinstance(problem, Problem):
        return problem.violation()
    try:
        return max(float(np.max(c.violation())) / max(1.0, float(np.max(np.abs(c.args[0].value))))
                   for c in problem.constraints)
    except (TypeError, ValueError):
        return float("inf")
