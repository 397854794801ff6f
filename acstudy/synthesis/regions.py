"""LMI regions of the complex plane (Chilali & Gahinet 1996) for closed-loop pole placement.

An LMI region is ``D = {s : L + M s + M^T conj(s) < 0}`` with L symmetric (k x k) and M (k x k).
All eigenvalues of A lie in D iff there is P > 0 with
``L (x) P + M (x) (P A) + M^T (x) (P A)^T < 0`` (Kronecker products, block (i, j) =
L_ij P + M_ij P A + M_ji A^T P). Intersections stack L and M block-diagonally.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import block_diag


@dataclass(frozen=True, eq=False)
class LMIRegion:
    """``{s : L + M s + M^T conj(s) < 0}``; combine regions with ``&``."""

    L: np.ndarray
    M: np.ndarray
    description: str = ""

    def __post_init__(self) -> None:
        L, M = np.atleast_2d(np.asarray(self.L, float)), np.atleast_2d(np.asarray(self.M, float))
        if L.shape != M.shape or L.shape[0] != L.shape[1]:
            raise ValueError(f"L and M must be square of one size, got {L.shape} and {M.shape}")
        if not np.allclose(L, L.T):
            raise ValueError("L must be symmetric")
        object.__setattr__(self, "L", L)
        object.__setattr__(self, "M", M)

    def __and__(self, other: LMIRegion) -> LMIRegion:
        desc = " and ".join(d for d in (self.description, other.description) if d)
        return LMIRegion(block_diag(self.L, other.L), block_diag(self.M, other.M), desc)

    def shifted(self, decay: float) -> LMIRegion:
        """The region of s + decay for s in this region (poles of A + decay I)."""
        if decay == 0:
            return self
        return LMIRegion(self.L - decay * (self.M + self.M.T), self.M, self.description)

    def contains(self, s: complex, tol: float = 0.0) -> bool:
        """True when ``s`` lies in the region (characteristic function < -tol)."""
        F = self.L + self.M * s + self.M.T * np.conj(s)
        return bool(np.max(np.linalg.eigvalsh((F + F.conj().T) / 2)) < -tol)


def pole_region(*, alpha: float | None = None, rmax: float | None = None,
                radius: float | None = None, damping: float | None = None) -> LMIRegion:
    """Intersection of the requested pole regions (units 1/s).

    alpha: Re(s) < -alpha (decay rate); rmax: Re(s) > -rmax (no poles faster than rmax);
    radius: |s| < radius; damping: poles in the sector of damping ratio >= ``damping``.
    """
    parts: list[LMIRegion] = []
    if alpha is not None:
        parts.append(LMIRegion([[2.0 * alpha]], [[1.0]], f"Re(s) < {-alpha:g}"))
    if rmax is not None:
        if rmax <= 0:
            raise ValueError(f"rmax must be positive, got {rmax}")
        parts.append(LMIRegion([[-2.0 * rmax]], [[-1.0]], f"Re(s) > {-rmax:g}"))
    if radius is not None:
        if radius <= 0:
            raise ValueError(f"radius must be positive, got {radius}")
        parts.append(LMIRegion(-radius * np.eye(2), [[0.0, 1.0], [0.0, 0.0]], f"|s| < {radius:g}"))
    if damping is not None:
        if not 0 < damping < 1:
            raise ValueError(f"damping must lie in (0, 1), got {damping}")
        sin, cos = np.sqrt(1 - damping**2), damping
        parts.append(LMIRegion(np.zeros((2, 2)), [[sin, cos], [-cos, sin]],
                               f"damping >= {damping:g}"))
    if not parts:
        raise ValueError("pole_region needs at least one of alpha, rmax, radius, damping")
    region = parts[0]
    for part in parts[1:]:
        region = region & part
    return region
