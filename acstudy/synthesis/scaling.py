"""Conditioning of generalized plants before synthesis.

One common scaling for a family of plants (LTI plant, polytope vertices or grid points):

- states: diagonal similarity x = T xs (powers of two, exact), balancing the magnitudes of A and
  of the coupling of each state to the inputs and outputs;
- controls and measurements: u = Su us, ys = Sy^-1 y with unit-norm columns of [B2; D12] and rows
  of [C2, D21] (averaged over the family).

w and z are left alone, so closed-loop H-inf norms are unchanged. A controller Ks designed for
the scaled plant (ys -> us) is ``K = Su Ks Sy^-1`` for the original one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import matrix_balance

from acstudy.synthesis.plant import Partition


@dataclass(frozen=True, eq=False)
class Scaling:
    """x = diag(t) xs, u = diag(su) us, y = diag(sy) ys."""

    t: np.ndarray
    su: np.ndarray
    sy: np.ndarray

    @classmethod
    def fit(cls, plants: Sequence[Partition]) -> Scaling:
        t = balance_states([p.A for p in plants], [np.hstack([p.B1, p.B2]) for p in plants],
                           [np.vstack([p.C1, p.C2]) for p in plants])
        su = _unit(np.mean([np.linalg.norm(np.vstack([p.B2 / t[:, None], p.D12]), axis=0)
                            for p in plants], axis=0))
        sy = 1.0 / _unit(np.mean([np.linalg.norm(np.hstack([p.C2 * t[None, :], p.D21]), axis=1)
                                  for p in plants], axis=0))
        return cls(t=t, su=su, sy=sy)

    def apply(self, p: Partition) -> Partition:
        t, su, sy = self.t, self.su, self.sy
        return Partition(
            A=p.A * t[None, :] / t[:, None], B1=p.B1 / t[:, None],
            B2=p.B2 * su[None, :] / t[:, None],
            C1=p.C1 * t[None, :], C2=p.C2 * t[None, :] / sy[:, None],
            D11=p.D11, D12=p.D12 * su[None, :], D21=p.D21 / sy[:, None],
            D22=p.D22 * su[None, :] / sy[:, None])

    def controller(self, AK: np.ndarray, BK: np.ndarray, CK: np.ndarray,
                   DK: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Controller of the original plant from the one of the scaled plant."""
        return (AK, BK / self.sy[None, :], CK * self.su[:, None],
                DK * self.su[:, None] / self.sy[None, :])


def _unit(norms: np.ndarray) -> np.ndarray:
    """1 / norm as a power of two (1 for zero norms)."""
    safe = np.where(norms > 0, norms, 1.0)
    return 2.0 ** -np.round(np.log2(safe))


def balance_states(As: Sequence[np.ndarray], Bs: Sequence[np.ndarray],
                   Cs: Sequence[np.ndarray]) -> np.ndarray:
    """Diagonal state scaling t (x = diag(t) xs) balancing mean |A| against the I/O coupling.

    The graph [|A|, |B| row norms; |C| column norms, 0] is balanced (scipy matrix_balance, powers
    of two) with one node standing for all inputs and outputs, whose scale is fixed to 1.
    """
    n = As[0].shape[0]
    graph = np.zeros((n + 1, n + 1))
    graph[:n, :n] = np.mean([np.abs(A) for A in As], axis=0)
    graph[:n, n] = np.mean([np.linalg.norm(B, axis=1) for B in Bs], axis=0)
    graph[n, :n] = np.mean([np.linalg.norm(C, axis=0) for C in Cs], axis=0)
    _, (scale, _perm) = matrix_balance(graph, permute=False, separate=True)
    return scale[:n] / scale[n]
