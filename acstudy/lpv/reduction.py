"""Pointwise model reduction of a grid LPV model into output coordinates.

At every grid point the frozen system (restricted to chosen outputs, inputs and disturbances) is
balanced (square-root method, Laub et al. 1987; Moore 1981) and reduced to order r, either by
truncation or by singular perturbation of the weak states (Liu & Anderson 1989: the DC gain is
kept exactly). Balanced coordinates are not unique along the grid (signs, rotations of equal
Hankel values), so the reduced model is then put into *output coordinates*: with r equal to the
number of kept outputs and C_r invertible, z = C_r x_r, which gives

    dz/dt = C_r A_r C_r^-1 z + C_r B_r u,    y = z + D_r u.

That realization is unique for a transfer function, so the coordinates are the same at every
grid point and interpolating (or TP-transforming) the reduced matrices is meaningful.

The states are first scaled by powers of 2 (LAPACK's balancing of A, exact in floating point):
states in Pa next to void fractions make the Gramians span 17 decades unscaled, beyond double
precision, and the Hankel singular values then move by 1e-5 relative for a 1e-9 change of A.
Scaled, they move by about the change of A (measured on the vcc linearizations), and the result
does not depend on the scaling (output coordinates).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.linalg as sla

from acstudy.lpv.grid import GridLPV
from acstudy.lpv.matrices import standard_form

Method = Literal["truncation", "residualization"]
METHODS: tuple[str, ...] = ("truncation", "residualization")


class ReductionError(ValueError):
    """A grid point cannot be reduced as asked (unstable, or singular output coordinates)."""


@dataclass(frozen=True)
class ReducedSystem:
    """One reduced frozen system in output coordinates; ``hankel``: the full system's Hankel
    singular values (descending)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    hankel: np.ndarray


def _psd_factor(W: np.ndarray) -> np.ndarray:
    """L with L L^T = W for a symmetric positive semidefinite W (eigenvalues clipped at 0)."""
    values, vectors = np.linalg.eigh((W + W.T) / 2)
    return vectors * np.sqrt(np.clip(values, 0.0, None))


def balanced_projection(A: np.ndarray, B: np.ndarray, C: np.ndarray, order: int
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Square-root balancing of a stable (A, B, C): V1 (n, r), W1 (n, r) with W1^T V1 = I
    spanning the r dominant balanced states, and all n Hankel singular values."""
    if np.max(np.linalg.eigvals(A).real) >= 0:
        raise ReductionError("balanced reduction needs a stable system (max Re(eig A) = "
                             f"{np.max(np.linalg.eigvals(A).real):.3g} 1/s)")
    Wc = sla.solve_continuous_lyapunov(A, -B @ B.T)
    Wo = sla.solve_continuous_lyapunov(A.T, -C.T @ C)
    Lc, Lo = _psd_factor(Wc), _psd_factor(Wo)
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    if s[order - 1] <= 1e-14 * s[0]:
        raise ReductionError(f"the system has fewer than {order} controllable and observable "
                             f"states (Hankel singular values {s[:order + 1]})")
    root = 1.0 / np.sqrt(s[:order])
    V1 = Lc @ Vt[:order].T * root
    W1 = Lo @ U[:, :order] * root
    return V1, W1, s


def reduce_system(A, B, C, D, order: int, method: Method = "residualization", *,
                  input_scale=None, output_scale=None) -> ReducedSystem:
    """Balanced reduction of a stable (A, B, C, D) to ``order`` states in output coordinates
    (``order`` must equal the number of outputs). ``residualization`` keeps the DC gain.

    input_scale, output_scale: typical magnitude of each input and output (default 1): the
    balancing sees u / input_scale and y / output_scale, so that signals of different units
    weigh alike; the result is in the original units.
    """
    A, B, C, D = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C, D))
    su = np.ones(B.shape[1]) if input_scale is None else np.asarray(input_scale, dtype=float)
    sy = np.ones(C.shape[0]) if output_scale is None else np.asarray(output_scale, dtype=float)
    B, C, D = B * su, C / sy[:, None], D / sy[:, None] * su
    _, (sx, _) = sla.matrix_balance(A, permute=False, separate=True)  # exact: powers of 2
    A, B, C = A * sx / sx[:, None], B / sx[:, None], C * sx
    if method not in METHODS:
        raise ValueError(f"unknown reduction method {method!r}; one of {', '.join(METHODS)}")
    if order != C.shape[0]:
        raise ValueError(f"output coordinates need the order ({order}) to equal the number of "
                         f"kept outputs ({C.shape[0]})")
    n = A.shape[0]
    if order > n:
        raise ValueError(f"order {order} exceeds the {n} states")
    V1, W1, hankel = balanced_projection(A, B, C, order)
    if order == n:
        T, Tinv = V1, W1.T
    else:
        V2 = sla.null_space(W1.T)            # the weak states: W1^T V2 = 0
        T = np.hstack([V1, V2])
        Tinv = np.linalg.inv(T)
    Ab, Bb, Cb = Tinv @ A @ T, Tinv @ B, C @ T
    r = order
    if method == "truncation" or order == n:
        Ar, Br, Cr, Dr = Ab[:r, :r], Bb[:r], Cb[:, :r], D
    else:
        A12, A21, A22 = Ab[:r, r:], Ab[r:, :r], Ab[r:, r:]
        solve_a21 = np.linalg.solve(A22, A21)
        solve_b2 = np.linalg.solve(A22, Bb[r:])
        Ar = Ab[:r, :r] - A12 @ solve_a21
        Br = Bb[:r] - A12 @ solve_b2
        Cr = Cb[:, :r] - Cb[:, r:] @ solve_a21
        Dr = D - Cb[:, r:] @ solve_b2
    if np.linalg.cond(Cr) > 1e10:
        raise ReductionError(f"the reduced output matrix is singular (condition "
                             f"{np.linalg.cond(Cr):.3g}): the kept outputs cannot serve as "
                             f"states")
    # output coordinates z = sy * Cr x_r (physical units)
    Cr, Br, Dr = Cr * sy[:, None], Br / su, Dr * sy[:, None] / su
    return ReducedSystem(Cr @ Ar @ np.linalg.inv(Cr), Cr @ Br, np.eye(r), Dr, hankel)


def reduce_grid(grid: GridLPV, order: int, *, outputs: Sequence[str],
                disturbances: Sequence[str] | None = None,
                method: Method = "residualization",
                scales: Mapping[str, float] | None = None) -> tuple[GridLPV, np.ndarray]:
    """Reduce every grid point of ``grid`` (inputs u and the kept disturbances reduced jointly)
    to ``order`` states in the coordinates of the kept ``outputs``.

    Returns the reduced GridLPV (states named ``x_<output>``) and the Hankel singular values,
    ``grid_shape + (n,)``. scales: typical magnitude per input, disturbance or output name
    (others 1), see :func:`reduce_system`. Descriptor models are reduced in their standard form.
    """
    scales = dict(scales or {})
    missing = [name for name in outputs if name not in grid.output_names]
    if missing:
        raise ValueError(f"outputs {missing} are not outputs of the grid model "
                         f"({', '.join(grid.output_names)})")
    disturbances = grid.disturbance_names if disturbances is None else tuple(disturbances)
    unknown = [name for name in disturbances if name not in grid.disturbance_names]
    if unknown:
        raise ValueError(f"disturbances {unknown} are not disturbances of the grid model "
                         f"({', '.join(grid.disturbance_names) or 'none'})")
    rows = [grid.output_names.index(name) for name in outputs]
    kept_d = [grid.disturbance_names.index(name) for name in disturbances]
    m, md = grid.dims.n_inputs, len(kept_d)
    shape = grid.grid_shape
    A = np.empty(shape + (order, order))
    B = np.empty(shape + (order, m))
    Bd = np.empty(shape + (order, md))
    D = np.empty(shape + (order, m))
    Dd = np.empty(shape + (order, md))
    input_scale = [scales.get(name, 1.0) for name in grid.input_names + tuple(disturbances)]
    output_scale = [scales.get(name, 1.0) for name in outputs]
    hankel = None
    blocks = grid.matrices
    for index in np.ndindex(shape):
        Af, Bf, Cf, Df = blocks.A[index], blocks.B[index], blocks.C[index], blocks.D[index]
        Bdf = blocks.Bd[index][:, kept_d] if md else np.zeros((Af.shape[0], 0))
        Ddf = blocks.Dd[index][:, kept_d] if md else np.zeros((Cf.shape[0], 0))
        inputs_b = np.hstack([Bf, Bdf])
        feedthrough = np.hstack([Df, Ddf])
        if blocks.E is not None:
            Af, inputs_b, Cf, feedthrough, _ = standard_form(Af, inputs_b, Cf, feedthrough,
                                                             blocks.E[index])
        point = ", ".join(f"{name} = {axis[i]:g}" for (name, axis), i
                          in zip(grid.axes.items(), index))
        try:
            reduced = reduce_system(Af, inputs_b, Cf[rows], feedthrough[rows], order, method,
                                    input_scale=input_scale, output_scale=output_scale)
        except ReductionError as exc:
            raise ReductionError(f"grid point [{point}]: {exc}") from None
        if hankel is None:
            hankel = np.empty(shape + reduced.hankel.shape)
        hankel[index] = reduced.hankel
        A[index] = reduced.A
        B[index], Bd[index] = reduced.B[:, :m], reduced.B[:, m:]
        D[index], Dd[index] = reduced.D[:, :m], reduced.D[:, m:]
    C = np.broadcast_to(np.eye(order), shape + (order, order))
    model = GridLPV(grid.axes, A, B, C, D, Bd=Bd if md else None, Dd=Dd if md else None,
                    state_names=[f"x_{name}" for name in outputs],
                    input_names=grid.input_names, output_names=list(outputs),
                    disturbance_names=disturbances, method=grid.method)
    return model, hankel
