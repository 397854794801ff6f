"""From the Lyapunov matrices X(p_g), Y of the shared design (:mod:`acstudy.synthesis.design`)
to its controllers, and the plant coordinates and shifts the stages solve in.

With X and Y fixed, the controller variables follow point by point in closed form (central
gains, explicit Ahat) or from the change-of-variables LMI; one constant factor M of I - X Y
(:func:`common_factor`) keeps every point's controller in one state coordinate system.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import cvxpy as cp
import numpy as np

from acstudy.synthesis.cov import (ControllerVariables, central_bhat, central_chat,
                                   explicit_ahat, feedthrough_dhat, fixed_lyapunov_variables,
                                   hinf_lmi)
from acstudy.synthesis.lmi import InfeasibleError
from acstudy.synthesis.plant import Partition

Matrices = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def controller_variables(p: Partition, X: np.ndarray, Y: np.ndarray,
                         Xdots: Sequence[np.ndarray | None], gamma: float,
                         solvers: Sequence[str]) -> Matrices:
    """Ahat, Bhat, Chat, Dhat for fixed X, Y: in closed form (central gains, explicit Ahat), or,
    when that fails, from the change-of-variables LMI with X and Y fixed
    (:func:`acstudy.synthesis.cov.fixed_lyapunov_variables`)."""
    try:
        Dhat = feedthrough_dhat(p, gamma, solvers)
        Bhat = central_bhat(p, X, Dhat, gamma, Xdots)
        Chat = central_chat(p, Y, Dhat, gamma)
        values = explicit_ahat(p, X, Y, Bhat, Chat, Dhat, gamma), Bhat, Chat, Dhat
        if lmi_margin(p, X, Y, values, gamma, Xdots) < 0:
            return values
    except InfeasibleError:
        pass
    return fixed_lyapunov_variables(p, X, Y, Xdots, gamma, solvers)


def lmi_margin(p: Partition, X: np.ndarray, Y: np.ndarray, values: Matrices, gamma: float,
               Xdots: Sequence[np.ndarray | None]) -> float:
    """Largest eigenvalue of the bounded-real LMI matrices at the given controller variables,
    relative to their size (< 0: the reconstruction certifies gamma)."""
    v = ControllerVariables(*(cp.Constant(M) for M in values))
    worst = -np.inf
    for Xdot in Xdots:
        L = np.asarray(hinf_lmi(p, cp.Constant(X), cp.Constant(Y), v, gamma,
                                None if Xdot is None else cp.Constant(Xdot)).value)
        L = (L + L.T) / 2
        worst = max(worst, float(np.linalg.eigvalsh(L)[-1]) / max(1.0, np.abs(L).max()))
    return worst


def symmetric(value: np.ndarray) -> np.ndarray:
    """(value + value^T) / 2 as float."""
    value = np.asarray(value, dtype=float)
    return (value + value.T) / 2


def common_factor(Xs: Sequence[np.ndarray], Y: np.ndarray) -> tuple[np.ndarray, float]:
    """Constant M (balanced SVD factor of I - X Y at the mean X) and the worst cond(I - X(p) Y)."""
    n = Y.shape[0]
    _, s, Vt = np.linalg.svd(np.eye(n) - np.mean(Xs, axis=0) @ Y)
    M = _signed(Vt.T) * np.sqrt(s)[None, :]
    cond = max(float(np.linalg.cond(np.eye(n) - X @ Y)) for X in Xs)
    return M, cond


def balancing(X: np.ndarray, Y: np.ndarray) -> np.ndarray | None:
    """T with T^T X T = T^-1 Y T^-T diagonal (None when X is not positive definite)."""
    try:
        R = np.linalg.cholesky(X).T  # X = R^T R
    except np.linalg.LinAlgError:
        return None
    U, s, _ = np.linalg.svd(R @ Y @ R.T)
    if not s[-1] > 0:
        return None
    return np.linalg.solve(R, _signed(U)) * s[None, :] ** 0.25


def _signed(V: np.ndarray) -> np.ndarray:
    """V with each column's sign making its largest-magnitude entry positive: an SVD's signs
    are arbitrary and differ between LAPACK builds; this fixes the controller's state basis."""
    return V * np.sign(V[np.abs(V).argmax(axis=0), np.arange(V.shape[1])])


def similar(p: Partition, T: np.ndarray) -> Partition:
    """The plant in the state coordinates xi, x = T xi."""
    Ti = np.linalg.inv(T)
    return replace(p, A=Ti @ p.A @ T, B1=Ti @ p.B1, B2=Ti @ p.B2, C1=p.C1 @ T, C2=p.C2 @ T)


def shift(p: Partition, decay: float) -> Partition:
    """The plant with A + decay I: an LMI certificate for it proves decay rate ``decay``."""
    return replace(p, A=p.A + decay * np.eye(p.n))
