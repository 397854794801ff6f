"""State-space matrices of one LTI system and their stacked system-matrix layout.

The stacked system matrix of a model with n states, m inputs, md disturbances and q outputs is::

    S = [[A, B, Bd],      rows    n + q (+ n when descriptor)
         [C, D, Dd],      columns n + m + md
         [E, 0, 0 ]]      (last block row only for descriptor models)

Linear combinations of stacked matrices (interpolation, convex blending) keep this structure.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import control
import numpy as np


@dataclass(frozen=True)
class Dimensions:
    """Sizes of a model: states n, inputs m, disturbances md, outputs q, descriptor or not."""

    n_states: int
    n_inputs: int
    n_outputs: int
    n_disturbances: int = 0
    descriptor: bool = False

    @property
    def rows(self) -> int:
        return self.n_states + self.n_outputs + (self.n_states if self.descriptor else 0)

    @property
    def cols(self) -> int:
        return self.n_states + self.n_inputs + self.n_disturbances

    def to_json(self) -> dict:
        return {"n_states": self.n_states, "n_inputs": self.n_inputs,
                "n_outputs": self.n_outputs, "n_disturbances": self.n_disturbances,
                "descriptor": self.descriptor}


@dataclass(frozen=True, eq=False)
class SystemMatrices:
    """``E dx/dt = A x + B u + Bd d``, ``y = C x + D u + Dd d``.

    Unpacks, indexes and has the length of the tuple ``(A, B, C, D)``. ``Bd`` (n, md) and
    ``Dd`` (q, md) are None without disturbance channels; ``E`` (n, n) is None unless the model
    is a descriptor system.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    Bd: np.ndarray | None = None
    Dd: np.ndarray | None = None
    E: np.ndarray | None = None

    def __iter__(self) -> Iterator[np.ndarray]:
        return iter((self.A, self.B, self.C, self.D))

    def __len__(self) -> int:
        return 4

    def __getitem__(self, index: int) -> np.ndarray:
        return (self.A, self.B, self.C, self.D)[index]

    def statespace(self, *, disturbances: bool = False, states=None, inputs=None,
                   outputs=None) -> control.StateSpace:
        """python-control system; inputs [u, d] when ``disturbances``.

        A descriptor system is returned in standard form (:func:`standard_form`): with E
        nonsingular on all states, else on its differential states only (the algebraic ones
        eliminated). ``states``/``inputs``/``outputs``: signal names (default python-control's).
        """
        B, D = self.B, self.D
        if disturbances and self.Bd is not None:
            B, D = np.hstack([B, self.Bd]), np.hstack([D, self.Dd])
        A, B, C, D, kept = standard_form(self.A, B, self.C, D, self.E)
        if states:
            states = [states[i] for i in kept]
        names = {key: list(value) for key, value in
                 (("states", states), ("inputs", inputs), ("outputs", outputs)) if value}
        return control.ss(A, B, C, D, **names)


def standard_form(A, B, C, D, E=None):
    """``dx/dt = A x + B u, y = C x + D u`` from ``E dx/dt = A x + B u``.

    Returns (A, B, C, D, kept): kept = indices of the states of the result. E nonsingular:
    ``E^-1 A, E^-1 B`` on all states. E singular with its null space spanned by zero columns
    (algebraic variables x_a, the others differential x_d) and index 1: with N a basis of the
    left null space of E_d and P one of its range, ``0 = N^T (A_d x_d + A_a x_a + B u)`` gives
    x_a, and ``P^T E_d dx_d/dt = P^T (...)`` the dynamics. Otherwise ValueError.
    """
    n = A.shape[0]
    if E is None:
        return A, B, C, D, list(range(n))
    rank = np.linalg.matrix_rank(E)
    if rank == n:
        return np.linalg.solve(E, A), np.linalg.solve(E, B), C, D, list(range(n))
    algebraic = np.flatnonzero(~np.any(E != 0.0, axis=0))
    if algebraic.size != n - rank:
        raise ValueError(f"descriptor matrix E is singular (rank {rank} of {n}) and its null "
                         f"space is not spanned by algebraic variables (zero columns of E): "
                         f"no standard state-space form")
    kept = [i for i in range(n) if i not in set(algebraic)]
    U, _, _ = np.linalg.svd(E[:, kept])
    P, N = U[:, :rank], U[:, rank:]  # range and left null space of E_d
    constraint = N.T @ A[:, algebraic]
    if np.linalg.cond(constraint) > 1e12:
        raise ValueError(f"descriptor system has index > 1 (the algebraic variables "
                         f"{list(algebraic)} are not determined by the algebraic equations)")
    # x_a = Xd x_d + Xu u
    Xd = -np.linalg.solve(constraint, N.T @ A[:, kept])
    Xu = -np.linalg.solve(constraint, N.T @ B)
    A_full = A[:, kept] + A[:, algebraic] @ Xd
    B_full = B + A[:, algebraic] @ Xu
    lhs = P.T @ E[:, kept]
    return (np.linalg.solve(lhs, P.T @ A_full), np.linalg.solve(lhs, P.T @ B_full),
            C[:, kept] + C[:, algebraic] @ Xd, D + C[:, algebraic] @ Xu, kept)


def stack(dims: Dimensions, A, B, C, D, Bd=None, Dd=None, E=None) -> np.ndarray:
    """Stacked system matrices, shape ``batch + (dims.rows, dims.cols)``.

    Every block carries the same leading batch shape (e.g. a grid shape).
    """
    n, m, q, md = dims.n_states, dims.n_inputs, dims.n_outputs, dims.n_disturbances
    batch = np.shape(A)[:-2]
    S = np.zeros(batch + (dims.rows, dims.cols))
    S[..., :n, :n] = A
    S[..., :n, n:n + m] = B
    S[..., n:n + q, :n] = C
    S[..., n:n + q, n:n + m] = D
    if md:
        S[..., :n, n + m:] = Bd
        S[..., n:n + q, n + m:] = Dd
    if dims.descriptor:
        S[..., n + q:, :n] = E
    return S


def split(dims: Dimensions, S: np.ndarray) -> SystemMatrices:
    """Blocks of one stacked system matrix (views, no copy)."""
    n, m, q, md = dims.n_states, dims.n_inputs, dims.n_outputs, dims.n_disturbances
    return SystemMatrices(
        A=S[..., :n, :n], B=S[..., :n, n:n + m], C=S[..., n:n + q, :n],
        D=S[..., n:n + q, n:n + m],
        Bd=S[..., :n, n + m:] if md else None, Dd=S[..., n:n + q, n + m:] if md else None,
        E=S[..., n + q:, :n] if dims.descriptor else None)
