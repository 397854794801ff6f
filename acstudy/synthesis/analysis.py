"""Analysis: quadratic induced-L2 bounds of polytopic systems (H-inf norms of LTI systems:
:mod:`acstudy.synthesis.norm`)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import control
import cvxpy as cp
import numpy as np

from acstudy.synthesis.lmi import DEFAULT_SOLVERS, InfeasibleError, lmi_ge, lmi_le, solve, sym
from acstudy.synthesis.scaling import balance_states


@dataclass(frozen=True, eq=False)
class GainBound:
    """gamma: bound on the induced L2 gain; P: the common Lyapunov matrix (V = x^T P x, original
    state coordinates)."""

    gamma: float
    P: np.ndarray


def induced_l2_bound(vertices: Sequence[control.StateSpace], *,
                     solvers: Sequence[str] = DEFAULT_SOLVERS) -> GainBound:
    """Quadratic bound on the induced L2 gain of the polytopic system ``co{vertices}``.

    Bounded-real lemma with one P > 0 at every vertex i (dx/dt = A_i x + B_i w, z = C_i x + D_i w)::

        [A_i^T P + P A_i, P B_i, C_i^T; B_i^T P, -gamma I, D_i^T; C_i, D_i, -gamma I] <= 0,

    minimizing gamma (the vertices are checked to be stable first, so the infimum over the
    non-strict LMIs is the strict one). For one stable LTI system this is its H-inf norm. The bound
    holds for arbitrarily fast variation of the convex weights. Raises InfeasibleError when no
    common quadratic Lyapunov function exists (e.g. an unstable vertex).
    """
    if len(vertices) == 0:
        raise ValueError("induced_l2_bound needs at least one vertex")
    mats = [tuple(np.asarray(M, dtype=float) for M in (V.A, V.B, V.C, V.D)) for V in vertices]
    shape = tuple(M.shape for M in mats[0])
    for i, m in enumerate(mats):
        if tuple(M.shape for M in m) != shape:
            raise ValueError(f"vertex {i} has shapes {[M.shape for M in m]}, "
                             f"vertex 0 has {list(shape)}")
    for i, (A, *_) in enumerate(mats):
        if np.max(np.linalg.eigvals(A).real) >= 0:
            raise InfeasibleError("quadratic induced-L2 bound", f"vertex {i} is not stable: "
                                  "no common quadratic Lyapunov function")
    n, nw, nz = shape[0][0], shape[1][1], shape[2][0]
    t = balance_states(*zip(*[(A, B, C) for A, B, C, _ in mats]))
    mats = [(A * t[None, :] / t[:, None], B / t[:, None], C * t[None, :], D) for A, B, C, D in mats]
    P = cp.Variable((n, n), symmetric=True)
    gamma = cp.Variable(nonneg=True)
    constraints = [lmi_ge(P)]
    for A, B, C, D in mats:
        constraints.append(lmi_le(sym([[A.T @ P + P @ A, P @ B, C.T],
                                       [None, -gamma * np.eye(nw), D.T],
                                       [None, None, -gamma * np.eye(nz)]])))
    problem = cp.Problem(cp.Minimize(gamma), constraints)
    try:
        solve(problem, "quadratic induced-L2 bound", solvers)
    except InfeasibleError as exc:
        raise InfeasibleError("quadratic induced-L2 bound",
                              "no common quadratic Lyapunov function") from exc
    Ps = np.asarray(P.value, dtype=float)
    return GainBound(gamma=float(gamma.value), P=Ps / t[:, None] / t[None, :])
