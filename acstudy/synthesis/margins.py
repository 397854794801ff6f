"""Gamma-free necessary conditions of the multi-point designs (:mod:`acstudy.synthesis.design`):
quadratic stabilizability from u and detectability from y of a set of plants, by one LMI each.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.linalg import null_space

from acstudy.synthesis.conic import Problem, Space
from acstudy.synthesis.lmi import (DEFAULT_SOLVERS, InfeasibleError, SolverError, lmi_ge,
                                   lmi_le, solve)
from acstudy.synthesis.plant import Partition

_MARGIN_TOL = 1e-6  # a quadratic stabilizability / detectability margin above this fails at once


def quadratic_margins(plants: Sequence[Partition], decay: float = 0.0,
                      solvers: Sequence[str] = DEFAULT_SOLVERS,
                      sides: str = "RS") -> tuple[float, float]:
    """Margins t_R, t_S of the gamma-free necessary conditions for a common Y, X.

    ``t_R = min max_g lambda_max(N_g^T (A_g Y + Y A_g^T) N_g)`` over ``Y >= I`` (and t >= -1),
    N_g an orthonormal basis of ker B2_g^T: the Y-side LMIs restricted to z = 0, w = 0, i.e.
    quadratic stabilizability from u. t_S likewise for X with ker C2_g and A_g^T (quadratic
    detectability from y); both for the plants shifted to A + decay I. The conditions are
    homogeneous, so a common Y (X) satisfying the strict LMIs exists iff t_R < 0 (t_S < 0): a
    positive margin proves that the synthesis LMIs are infeasible for every gamma. NaN when the
    solver gives no accurate answer or the side is not in ``sides``.
    """
    n = plants[0].n
    out = []
    for side in ("R", "S"):
        if side not in sides:
            out.append(float("nan"))
            continue
        space = Space()
        P, t = space.symmetric(n), space.scalar()
        cons = [lmi_ge(P - np.eye(n)), t >= -1.0]
        for p in plants:
            A = p.A + decay * np.eye(n)
            if side == "R":
                N, M = null_space(p.B2.T), A @ P + P @ A.T
            else:
                N, M = null_space(p.C2), P @ A + A.T @ P
            if N.shape[1]:
                cons.append(lmi_le(N.T @ M @ N - t * np.eye(N.shape[1])))
        try:
            solve(Problem(t, cons), "quadratic margin", solvers)
            out.append(float(t.value))
        except (InfeasibleError, SolverError):
            out.append(float("nan"))
    return out[0], out[1]


def check_quadratic(plants: Sequence[Partition], decay: float, constant_x: bool, what: str,
                     solvers: Sequence[str]) -> None:
    """Raise InfeasibleError when no common Y (or, for ``constant_x``, X) exists."""
    t_r, t_s = quadratic_margins(plants, decay, solvers, "RS" if constant_x else "R")
    failed = []
    if t_r > _MARGIN_TOL:
        failed.append(f"stabilizable from u (margin {t_r:.3g} > 0)")
    if constant_x and t_s > _MARGIN_TOL:
        failed.append(f"detectable from y (margin {t_s:.3g} > 0)")
    if failed:
        raise InfeasibleError(
            what, f"the {len(plants)} plants are not quadratically {' nor '.join(failed)}: no "
            f"common Lyapunov matrix, hence no controller with constant X, Y, exists for any "
            f"gamma (each plant alone may be fine); use fewer or tighter vertices, or a "
            f"parameter-dependent X (rate-bounded synthesis)")
