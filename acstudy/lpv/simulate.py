"""Time response of an LPV model along a given scheduling trajectory.

``dx/dt = A(p(t)) x + B(p(t)) u + Bd(p(t)) d``, ``y = C(p(t)) x + D(p(t)) u + Dd(p(t)) d`` for
any model with ``evaluate(p) -> SystemMatrices`` (:class:`acstudy.lpv.GridLPV`,
:class:`acstudy.lpv.TPModel`); descriptor models are taken in standard form
(:func:`acstudy.lpv.matrices.standard_form`).

Per sample interval the matrices are frozen at the mean of their values at the two ends and the
inputs are interpolated linearly; the interval is then solved exactly by one matrix exponential.
This is exact for an LTI model with piecewise-linear inputs (the same solution as
``control.forced_response``), second-order accurate in the sample time for the parameter
variation, and stable for stiff models however fast their modes (the A/C model has eigenvalues
down to about -400 1/s): no step-size limit, no ringing.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.linalg import matrix_balance

from acstudy.lpv.matrices import SystemMatrices, standard_form


_PADE13 = (64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
           129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
           40840800.0, 960960.0, 16380.0, 182.0, 1.0)
_THETA13 = 5.371920351148152
"""Coefficients of the degree-13 Pade approximant of exp and the 1-norm it is accurate to
double precision within (Higham 2005, table 2.3)."""


def expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring with the degree-13 Pade approximant (Higham,
    SIAM J. Matrix Anal. Appl. 26(4), 2005), in numpy alone: for the small matrices here it is
    several times faster than ``scipy.linalg.expm``, whose LAPACK calls slow down badly when
    its BLAS threads compete for the cores."""
    norm = float(np.abs(M).sum(axis=0).max())
    squarings = max(0, int(np.ceil(np.log2(norm / _THETA13)))) if norm > _THETA13 else 0
    A = M / 2.0 ** squarings
    b, identity = _PADE13, np.eye(M.shape[0])
    A2 = A @ A
    A4 = A2 @ A2
    A6 = A4 @ A2
    U = A @ (A6 @ (b[13] * A6 + b[11] * A4 + b[9] * A2) + b[7] * A6 + b[5] * A4 + b[3] * A2
             + b[1] * identity)
    V = (A6 @ (b[12] * A6 + b[10] * A4 + b[8] * A2) + b[6] * A6 + b[4] * A4 + b[2] * A2
         + b[0] * identity)
    result = np.linalg.solve(V - U, V + U)
    for _ in range(squarings):
        result = result @ result
    return result


class LPVSystem(Protocol):
    """What :func:`simulate` needs: the system matrices at one scheduling point."""

    def evaluate(self, p) -> SystemMatrices: ...


@dataclass(frozen=True, eq=False)
class LPVResponse:
    """time (N,) [s]; states (N, n) and outputs (N, q) at the sample times, in the model's
    units (deviations when the model is a linearization). For a descriptor model with singular
    E the states are its differential ones (the standard form's)."""

    time: np.ndarray
    states: np.ndarray
    outputs: np.ndarray


def _samples(name: str, values, count: int, width: int | None) -> np.ndarray:
    array = np.asarray(values, dtype=float)
    if array.ndim == 1 and width in (None, 1):
        array = array[:, None]
    if array.ndim != 2 or array.shape[0] != count or (width is not None
                                                      and array.shape[1] != width):
        expected = f"({count}, {'k' if width is None else width})"
        raise ValueError(f"{name} must have shape {expected} (one row per time sample), "
                         f"got {np.shape(values)}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name} contains non-finite values")
    return array


def _explicit(matrices: SystemMatrices, disturbed: bool):
    """(A, B, C, D) of the standard form, B and D with the disturbance columns appended when
    ``disturbed``, and the kept state indices."""
    B, D = matrices.B, matrices.D
    if disturbed:
        B, D = np.hstack([B, matrices.Bd]), np.hstack([D, matrices.Dd])
    return standard_form(matrices.A, B, matrices.C, D, matrices.E)


def simulate(model: LPVSystem, time, p, u, d=None, x0=None) -> LPVResponse:
    """Response of ``model`` along the scheduling trajectory ``p`` to the inputs ``u`` (``d``).

    time: (N,) strictly increasing sample times [s] (need not be evenly spaced); p: (N, N_p)
    scheduling values in the model's axes order (every point inside its box); u: (N, m) inputs
    and d: (N, md) disturbances (None: no disturbance channels used), both linearly
    interpolated between samples; a 1-D array stands for one column; x0: (n,) initial state
    (default zeros). One ``evaluate`` and one matrix exponential of size n + 2 (m + md) per
    sample.
    """
    time = np.asarray(time, dtype=float)
    if time.ndim != 1 or time.size < 2 or not np.all(np.diff(time) > 0):
        raise ValueError(f"time must be a strictly increasing 1-D array of >= 2 samples, "
                         f"got shape {time.shape}")
    count = time.size
    p = _samples("p", p, count, None)
    matrices = [model.evaluate(point) for point in p]
    inputs = _samples("u", u, count, matrices[0].B.shape[1])
    if d is not None:
        if matrices[0].Bd is None:
            raise ValueError("disturbances given for a model without disturbance channels")
        inputs = np.hstack([inputs, _samples("d", d, count, matrices[0].Bd.shape[1])])
    systems = [_explicit(system, d is not None) for system in matrices]
    kept = systems[0][4]
    if any(system[4] != kept for system in systems):
        raise ValueError("the descriptor model's algebraic states change along the "
                         "trajectory: no common standard form")
    A, B, C, D = (np.stack([system[k] for system in systems]) for k in range(4))
    n, m = B.shape[1], B.shape[2]
    x = np.zeros((count, n))
    if x0 is not None:
        x[0] = np.asarray(x0, dtype=float).reshape(n)
    # a fixed power-of-2 state scaling (exact in floating point) keeps the exponentials of
    # physically scaled models (entries from 1e-3 to 1e7) well conditioned
    _, (scale, _) = matrix_balance(A.mean(axis=0), permute=False, separate=True)
    z = x[0] / scale
    block = np.zeros((n + 2 * m, n + 2 * m))
    block[n:n + m, n + m:] = np.eye(m)
    for k in range(count - 1):
        dt = time[k + 1] - time[k]
        block[:n, :n] = 0.5 * (A[k] + A[k + 1]) / scale[:, None] * scale * dt
        block[:n, n:n + m] = 0.5 * (B[k] + B[k + 1]) / scale[:, None] * dt
        transition = expm(block)
        rise = transition[:n, n + m:]
        z = (transition[:n, :n] @ z + (transition[:n, n:n + m] - rise) @ inputs[k]
             + rise @ inputs[k + 1])
        x[k + 1] = scale * z
    outputs = np.einsum("kqn,kn->kq", C, x) + np.einsum("kqm,km->kq", D, inputs)
    return LPVResponse(time=time, states=x, outputs=outputs)
