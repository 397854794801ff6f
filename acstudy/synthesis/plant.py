"""Partitioned generalized plants, closed loops and the D22 loop shift.

Generalized plant P, continuous time, inputs [w; u], outputs [z; y]::

    dx/dt = A x  + B1 w  + B2 u          x: n,  w: nw (exogenous), u: nu (controls)
    z     = C1 x + D11 w + D12 u         z: nz (performance)
    y     = C2 x + D21 w + D22 u         y: ny (measurements)

The measurements are the last ``nmeas`` outputs and the controls the last ``ncon`` inputs of a
python-control StateSpace. Controllers are positive feedback, ``u = K y``, as in
``control.hinfsyn``: dxk/dt = AK xk + BK y, u = CK xk + DK y.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import control
import numpy as np


@dataclass(frozen=True, eq=False)
class Partition:
    """The nine blocks of a generalized plant (numpy float64 arrays)."""

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D11: np.ndarray
    D12: np.ndarray
    D21: np.ndarray
    D22: np.ndarray

    @classmethod
    def from_statespace(cls, P: control.StateSpace, nmeas: int, ncon: int) -> Partition:
        """Split ``P`` (last ``nmeas`` outputs measured, last ``ncon`` inputs controlled)."""
        if not isinstance(P, control.StateSpace):
            raise TypeError("the generalized plant must be a control.StateSpace, "
                            f"got {type(P).__name__}")
        if not P.isctime():
            raise ValueError("the generalized plant must be continuous time (dt = 0)")
        A, B, C, D = (np.asarray(M, dtype=float) for M in (P.A, P.B, P.C, P.D))
        n, m, p = A.shape[0], B.shape[1], C.shape[0]
        if n == 0:
            raise ValueError("the generalized plant has no states")
        if not 0 < ncon < m:
            raise ValueError(f"ncon = {ncon} must leave at least one exogenous input "
                             f"(plant has {m} inputs)")
        if not 0 < nmeas < p:
            raise ValueError(f"nmeas = {nmeas} must leave at least one performance output "
                             f"(plant has {p} outputs)")
        nw, nz = m - ncon, p - nmeas
        return cls(A=A, B1=B[:, :nw], B2=B[:, nw:], C1=C[:nz], C2=C[nz:],
                   D11=D[:nz, :nw], D12=D[:nz, nw:], D21=D[nz:, :nw], D22=D[nz:, nw:])

    @property
    def n(self) -> int:
        return self.A.shape[0]

    @property
    def nw(self) -> int:
        return self.B1.shape[1]

    @property
    def nu(self) -> int:
        return self.B2.shape[1]

    @property
    def nz(self) -> int:
        return self.C1.shape[0]

    @property
    def ny(self) -> int:
        return self.C2.shape[0]

    def to_statespace(self) -> control.StateSpace:
        return control.StateSpace(self.A, np.hstack([self.B1, self.B2]),
                                  np.vstack([self.C1, self.C2]),
                                  np.block([[self.D11, self.D12], [self.D21, self.D22]]))

    def without_d22(self) -> Partition:
        return replace(self, D22=np.zeros_like(self.D22))

    def same_shape(self, other: Partition) -> bool:
        return all(getattr(self, k).shape == getattr(other, k).shape for k in _BLOCKS)


_BLOCKS = ("A", "B1", "B2", "C1", "C2", "D11", "D12", "D21", "D22")


def partitions(plants: Sequence[control.StateSpace], nmeas: int, ncon: int,
               what: str = "vertex") -> list[Partition]:
    """Partition every plant and check that they all have the same dimensions."""
    if len(plants) == 0:
        raise ValueError(f"no {what} plants given")
    parts = [Partition.from_statespace(P, nmeas, ncon) for P in plants]
    for i, p in enumerate(parts[1:], start=1):
        if not p.same_shape(parts[0]):
            raise ValueError(f"{what} {i} has dimensions (n, nw, nu, nz, ny) = "
                             f"{(p.n, p.nw, p.nu, p.nz, p.ny)}, {what} 0 has "
                             f"{(parts[0].n, parts[0].nw, parts[0].nu, parts[0].nz, parts[0].ny)}")
    return parts


def closed_loop(plant: Partition, K: control.StateSpace) -> control.StateSpace:
    """Closed loop w -> z of ``plant`` with ``u = K y`` (positive feedback), states [x; xk].

    Raises ValueError when the algebraic loop I - DK D22 is singular (ill-posed feedback).
    """
    AK, BK, CK, DK = (np.asarray(M, dtype=float) for M in (K.A, K.B, K.C, K.D))
    p = plant
    if DK.shape != (p.nu, p.ny):
        raise ValueError(f"controller is {DK.shape[1]} in x {DK.shape[0]} out, plant needs "
                         f"{p.ny} measurements in x {p.nu} controls out")
    loop = np.eye(p.nu) - DK @ p.D22
    if np.linalg.cond(loop) > 1e12:
        raise ValueError("ill-posed feedback: I - DK D22 is singular")
    E = np.linalg.inv(loop)
    # u = E (DK C2 x + CK xk + DK D21 w);  y = C2 x + D21 w + D22 u
    Ux, Uk, Uw = E @ DK @ p.C2, E @ CK, E @ DK @ p.D21
    Yx, Yk, Yw = p.C2 + p.D22 @ Ux, p.D22 @ Uk, p.D21 + p.D22 @ Uw
    A = np.block([[p.A + p.B2 @ Ux, p.B2 @ Uk], [BK @ Yx, AK + BK @ Yk]])
    B = np.vstack([p.B1 + p.B2 @ Uw, BK @ Yw])
    C = np.hstack([p.C1 + p.D12 @ Ux, p.D12 @ Uk])
    D = p.D11 + p.D12 @ Uw
    return control.StateSpace(A, B, C, D)


def shift_d22(AK: np.ndarray, BK: np.ndarray, CK: np.ndarray, DK: np.ndarray,
              D22: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Controller for the plant with ``D22`` from K0 designed for D22 = 0: K = K0 (I + D22 K0)^-1.

    K0 acts on y - D22 u; raises ValueError when I + DK D22 is singular.
    """
    if not np.any(D22):
        return AK, BK, CK, DK
    loop = np.eye(DK.shape[0]) + DK @ D22
    if np.linalg.cond(loop) > 1e12:
        raise ValueError("loop shift failed: I + DK D22 is singular; use strictly_proper=True")
    M = np.linalg.inv(loop)
    return (AK - BK @ D22 @ M @ CK, BK @ (np.eye(D22.shape[0]) - D22 @ M @ DK), M @ CK, M @ DK)

