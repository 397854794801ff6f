"""Projected (elimination) H-inf LMIs in X and Y only (Gahinet & Apkarian 1994).

With N_R an orthonormal basis of ker [B2^T D12^T] and N_S one of ker [C2 D21], a controller with
``||T_zw||_inf < gamma`` exists iff, for the same X, Y as in :mod:`acstudy.synthesis.cov`::

    W_R^T [A Y + Y A^T, Y C1^T, B1; C1 Y, -gamma I, D11; B1^T, D11^T, -gamma I] W_R < 0
    W_S^T [X A + A^T X + Xdot, X B1, C1^T; B1^T X, -gamma I, D11^T; C1, D11, -gamma I] W_S < 0

with W_R = diag(N_R, I_nw), W_S = diag(N_S, I_nz) and ``[Y I; I X] > 0`` (Xdot = dX/dt for a
parameter-dependent X with Y constant). The LMIs are of size (n + nz - rank[B2; D12]) + nw and
(n + nw - rank[C2, D21]) + nz, and free of controller variables: far cheaper than the
change-of-variables LMI, whose controller variables are recovered afterwards point by point.

At a fixed gamma the unprojected -gamma I blocks are Schur-complemented away (``*_fixed``): in the
scaled variables Ys = gamma Y, Xs = gamma X (Xsdot = gamma Xdot)::

    N_R^T [A Ys + Ys A^T + B1 B1^T, Ys C1^T + B1 D11^T; *, D11 D11^T - gamma^2 I] N_R < 0
    N_S^T [Xs A + A^T Xs + Xsdot + C1^T C1, Xs B1 + C1^T D11; *, D11^T D11 - gamma^2 I] N_S < 0
    [Ys gamma I; gamma I Xs] > 0,

LMIs smaller by nw and nz rows.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
from scipy.linalg import block_diag, null_space

from acstudy.synthesis.lmi import sym
from acstudy.synthesis.plant import Partition


def kernels(p: Partition) -> tuple[np.ndarray, np.ndarray]:
    """N_R and N_S (orthonormal columns)."""
    return null_space(np.hstack([p.B2.T, p.D12.T])), null_space(np.hstack([p.C2, p.D21]))


def projectors(p: Partition) -> tuple[np.ndarray, np.ndarray]:
    """W_R = diag(N_R, I_nw) and W_S = diag(N_S, I_nz)."""
    N_R, N_S = kernels(p)
    return block_diag(N_R, np.eye(p.nw)), block_diag(N_S, np.eye(p.nz))


def r_lmi(p: Partition, W_R: np.ndarray, Y: cp.Expression,
          gamma: cp.Expression | float) -> cp.Expression:
    """The Y-side projected matrix (must be < 0)."""
    M = sym([[p.A @ Y + Y @ p.A.T, Y @ p.C1.T, p.B1],
             [None, -gamma * np.eye(p.nz), p.D11],
             [None, None, -gamma * np.eye(p.nw)]])
    return W_R.T @ M @ W_R


def s_lmi(p: Partition, W_S: np.ndarray, X: cp.Expression, gamma: cp.Expression | float,
          Xdot: cp.Expression | None = None) -> cp.Expression:
    """The X-side projected matrix (must be < 0)."""
    lyap = X @ p.A + p.A.T @ X if Xdot is None else X @ p.A + p.A.T @ X + Xdot
    M = sym([[lyap, X @ p.B1, p.C1.T],
             [None, -gamma * np.eye(p.nw), p.D11.T],
             [None, None, -gamma * np.eye(p.nz)]])
    return W_S.T @ M @ W_S


def r_lmi_fixed(p: Partition, N_R: np.ndarray, Ys: cp.Expression, gamma: float) -> cp.Expression:
    """The Y-side projected matrix at fixed gamma in Ys = gamma Y (must be < 0)."""
    M = sym([[p.A @ Ys + Ys @ p.A.T + p.B1 @ p.B1.T, Ys @ p.C1.T + p.B1 @ p.D11.T],
             [None, p.D11 @ p.D11.T - gamma**2 * np.eye(p.nz)]])
    return N_R.T @ M @ N_R


def s_lmi_fixed(p: Partition, N_S: np.ndarray, Xs: cp.Expression, gamma: float,
                Xsdot: cp.Expression | None = None) -> cp.Expression:
    """The X-side projected matrix at fixed gamma in Xs = gamma X (must be < 0)."""
    lyap = Xs @ p.A + p.A.T @ Xs + p.C1.T @ p.C1
    M = sym([[lyap if Xsdot is None else lyap + Xsdot, Xs @ p.B1 + p.C1.T @ p.D11],
             [None, p.D11.T @ p.D11 - gamma**2 * np.eye(p.nw)]])
    return N_S.T @ M @ N_S
