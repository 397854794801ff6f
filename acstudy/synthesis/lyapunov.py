"""The decision variables of the shared design (:mod:`acstudy.synthesis.design`) and the LMIs
over them: ``X(p_g) = X_0 + sum_j F[g, j] X_j`` and Y, with the H-inf conditions once per rate
corner ``Xdot = sum_j rates[g][r, j] X_j``, in projected form (X and Y only,
:mod:`acstudy.synthesis.projected`) or in change-of-variables form
(:mod:`acstudy.synthesis.cov`, with the controller variables of every point).

A constraint builder ``build(plants, gamma, tau, margin=None)`` returns the LMIs at gamma with
coupling factor tau (and the family's orderings); with a margin t (an expression) every H-inf
(and region) matrix must be <= -t I and the coupling >= t I.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from acstudy.synthesis.conic import Affine, Space
from acstudy.synthesis.cov import ControllerVariables, coupling_lmi, hinf_lmi, region_lmi
from acstudy.synthesis.lmi import lmi_ge, lmi_le
from acstudy.synthesis.projected import (kernels, projectors, r_lmi, r_lmi_fixed, s_lmi,
                                         s_lmi_fixed)
from acstudy.synthesis.regions import LMIRegion

Constraints = Callable[..., list[cp.Constraint]]


@dataclass(frozen=True, eq=False)
class LyapunovFamily:
    """How X depends on the points g: ``X(p_g) = X_0 + sum_j F[g, j] X_j`` (F None: one
    constant X), the H-inf conditions imposed once per row r of ``rates[g]`` with ``Xdot =
    sum_j rates[g][r, j] X_j``, and ``sum_j c_j X_j >= 0`` for every row c of ``orderings``
    (e.g. X(p_a) >= X(p_b) for c = F[a] - F[b]; needs F)."""

    F: np.ndarray | None = None
    rates: Sequence[np.ndarray] | None = None
    orderings: Sequence[np.ndarray] = ()

    def __post_init__(self) -> None:
        if len(self.orderings) and self.F is None:
            raise ValueError("orderings need a parameter-dependent X (F)")


class Lyapunov:
    """Decision variables X_0, X_j (n x n, J = F's columns, none without F) and Y of a
    ``family``, and the rate corners of every point; cvxpy variables, or those of ``space``
    (problems built directly, :mod:`acstudy.synthesis.conic`)."""

    def __init__(self, n: int, family: LyapunovFamily, space: Space | None = None) -> None:
        F = family.F
        self.F, self.rates, self.J = F, family.rates, 0 if F is None else F.shape[1]
        self._orderings = family.orderings
        new = (lambda: cp.Variable((n, n), symmetric=True)) if space is None else \
            (lambda: space.symmetric(n))
        self.X0 = new()
        self.Xj = [new() for _ in range(self.J)]
        self.Y = new()
        self.vertices = [0] if F is None else hull_vertices(F)

    def X_at(self, g: int) -> cp.Expression:
        if self.J == 0:
            return self.X0
        return self.X0 + sum(self.F[g, j] * self.Xj[j] for j in range(self.J))

    def Xdots(self, g: int) -> list[cp.Expression | None]:
        """dX/dt at every rate corner of point g (None: zero)."""
        if self.J == 0 or self.rates is None:
            return [None]
        return [sum(r[j] * self.Xj[j] for j in range(self.J) if r[j] != 0) if np.any(r) else None
                for r in self.rates[g]]

    def Xdot_values(self, g: int) -> list[np.ndarray | None]:
        return [None if e is None else np.asarray(e.value, dtype=float) for e in self.Xdots(g)]

    def orderings(self) -> list[cp.Constraint]:
        """``sum_j c_j X_j >= 0`` for every nonzero row c of the family's orderings."""
        return [lmi_ge(sum(float(c[j]) * self.Xj[j] for j in range(self.J) if c[j] != 0))
                for c in self._orderings if np.any(c)]

    def trace(self, G: int) -> cp.Expression | Affine:
        trace = cp.trace if isinstance(self.Y, cp.Expression) else Space.trace
        return trace(self.Y) + sum(trace(self.X_at(g)) for g in range(G)) / G


def hull_vertices(F: np.ndarray) -> list[int]:
    """The points g whose rows F[g] are vertices of the convex hull of F's rows (the first of
    equal rows). An LMI affine in X(p_g) alone (the coupling with Y, a bound) holds at every
    point when it holds at these: X(p_g) is then the same convex combination of their X; on a
    rectangular grid with an affine X(p) they are the box corners (4 of 9 points in 2-D)."""
    from scipy.optimize import linprog
    rows = [g for g in range(len(F)) if not any(np.array_equal(F[g], F[h]) for h in range(g))]
    vertices = []
    for g in rows:
        others = [h for h in rows if h != g]
        if not others:
            vertices.append(g)
            continue
        A_eq = np.vstack([F[others].T, np.ones(len(others))])
        b_eq = np.concatenate([F[g], [1.0]])
        lp = linprog(np.zeros(len(others)), A_eq=A_eq, b_eq=b_eq, bounds=(0, None),
                     method="highs")
        if lp.status != 0 or np.abs(A_eq @ lp.x - b_eq).max() > 1e-12 * max(1.0, np.abs(F).max()):
            vertices.append(g)
    return vertices


def projected_constraints(lyap: Lyapunov) -> Constraints:
    """Projected LMIs; at a fixed (float) gamma the variables stand for gamma X and gamma Y."""
    def build(plants, gamma, tau, margin=None):
        out = []
        for g, p in enumerate(plants):
            Xg = lyap.X_at(g)
            if isinstance(gamma, float):
                N_R, N_S = kernels(p)
                out.append(_le(r_lmi_fixed(p, N_R, lyap.Y, gamma), margin))
                out += [_le(s_lmi_fixed(p, N_S, Xg, gamma, Xdot), margin)
                        for Xdot in lyap.Xdots(g)]
            else:
                W_R, W_S = projectors(p)
                out.append(_le(r_lmi(p, W_R, lyap.Y, gamma), margin))
                out += [_le(s_lmi(p, W_S, Xg, gamma, Xdot), margin) for Xdot in lyap.Xdots(g)]
            if g in lyap.vertices:  # (see hull_vertices)
                out.append(_ge(coupling_lmi(Xg, lyap.Y, gamma * tau if isinstance(gamma, float)
                                            else tau), margin))
        return out + lyap.orderings()
    return build


def cov_constraints(lyap: Lyapunov, variables: Sequence[ControllerVariables],
                    region: LMIRegion | None, shift: float) -> Constraints:
    """Full LMIs; ``shift`` is the decay the plants passed to ``build`` are shifted by."""
    def build(plants, gamma, tau, margin=None):
        out = []
        for g, (p, v) in enumerate(zip(plants, variables)):
            Xg = lyap.X_at(g)
            out += [_le(hinf_lmi(p, Xg, lyap.Y, v, gamma, Xdot), margin)
                    for Xdot in lyap.Xdots(g)]
            if g in lyap.vertices:
                out.append(_ge(coupling_lmi(Xg, lyap.Y, tau), margin))
            if region is not None:
                out.append(_le(region_lmi(p, Xg, lyap.Y, v, region.shifted(shift)), margin))
        return out + lyap.orderings()
    return build


def _le(matrix: cp.Expression, margin: cp.Expression | None) -> cp.Constraint:
    """``matrix <= 0``, or ``matrix <= -margin I``."""
    if margin is None:
        return lmi_le(matrix)
    return lmi_le(matrix + margin * np.eye(matrix.shape[0]))


def _ge(matrix: cp.Expression, margin: cp.Expression | None) -> cp.Constraint:
    """``matrix >= 0``, or ``matrix >= margin I``."""
    return _le(-matrix, margin)
