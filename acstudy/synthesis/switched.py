"""Switched LPV H-inf synthesis with multiple parameter-dependent Lyapunov functions and
hysteresis switching (Lu & Wu, "Switching LPV control designs using multiple
parameter-dependent Lyapunov functions", Automatica 40, 2004; Lu, Wu & Kim, "Switching LPV
control of an F-16 aircraft via controller state reset", IEEE TCST 14, 2006).

The scheduling box is covered by overlapping subsets i = 0..S-1, each given by its grid points
p_g with generalized plants P(p_g) (conventions of :mod:`acstudy.synthesis.plant`). Subset i has
its own Lyapunov matrix ``X_i(p) = X_i0 + sum_j f_j(p) X_ij`` (the same basis functions f_j in
every subset); Y is common. In each subset the rate-bounded grid LMIs of
:func:`acstudy.synthesis.hinf_rate_bounded` hold at its points and rate corners. Switching from
subset i to j happens on a surface S_ij inside their overlap (with hysteresis S_ij and S_ji are
apart); there the Lyapunov function must not increase::

    X_j(p) <= X_i(p)   for p on S_ij.

Why this suffices (the convexified condition of Lu & Wu with Y_i = Y_j): with N M^T = I - X Y and
one constant M for every subset, the closed-loop Lyapunov function of subset i is
``V_i = x^T Y^-1 x + (x - xh)^T (X_i(p) - Y^-1) (x - xh)`` with xh = Y M^-T x_K, x_K the
controller state. All subsets' controllers share the state coordinates x_K, so the reset map the
method needs keeps x_K (hence xh) continuous: identity in these coordinates. Then
``V_j - V_i = (x - xh)^T (X_j - X_i) (x - xh) <= 0`` at every switch, V decreases along every
subset's flow for every admissible parameter trajectory, and the switched closed loop has
L2 gain below gamma for every switching sequence the hysteresis logic produces. A surface S_ij
is an axis-aligned box (a face of subset i's switching box); the LMI is imposed at its corners,
which is exact for basis functions affine in p (the LMI is then affine in p on the surface) and
is checked at a denser sample of the surface afterwards for any basis. With an affine basis,
moving S_ij and S_ji further apart (more hysteresis) never shrinks the feasible set: X_i - X_j,
affine along the switching direction, is >= 0 at S_ij and <= 0 at S_ji, so its slope is >= 0
and it keeps those signs further out. One surface used both ways only asks X_i = X_j there;
with a constant X (no basis) switching both ways makes every X_i equal: the single quadratic
design.

Verification: closed-loop H-inf norms of the frozen loops at every subset's points (within
gamma, by the design), and min eig(X_i - X_j) on the sampled surface points, relative to
||X_i|| (returned, not raised).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import control
import numpy as np

from acstudy.synthesis.design import design
from acstudy.synthesis.lmi import DEFAULT_SOLVERS
from acstudy.synthesis.lyapunov import LyapunovFamily
from acstudy.synthesis.plant import partitions, shift_d22
from acstudy.synthesis.rate_bounded import BasisFunction
from acstudy.synthesis.scaling import Scaling

_SURFACE_SAMPLES = 5  # verification points per free coordinate of a switching surface


@dataclass(frozen=True)
class SwitchingSurface:
    """Where the switch from subset ``source`` to subset ``target`` happens: the box
    [lower, upper] in parameter space (one coordinate with lower = upper: a face)."""

    source: int
    target: int
    lower: np.ndarray
    upper: np.ndarray

    def corners(self) -> np.ndarray:
        return np.array(list(itertools.product(*zip(self.lower, self.upper))))

    def samples(self, count: int = _SURFACE_SAMPLES) -> np.ndarray:
        axes = [np.linspace(a, b, count) if b > a else np.array([a])
                for a, b in zip(self.lower, self.upper)]
        return np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=1)


@dataclass(frozen=True, eq=False)
class SwitchedResult:
    """Result of :func:`hinf_switched`.

    gamma: L2-gain level certified for the switched closed loop (backoff x gamma_opt), in every
    subset and across every switch; points[i]: subset i's grid points; controllers[i][g]: the
    controller (y -> u) at point g of subset i, all in one controller-state basis (so the
    reset map at a switch is the identity on the controller state); X[i][g]: X_i(p_g) and Y
    (plant state coordinates); frozen_norms[i]: closed-loop norms at subset i's points;
    surface_margin: min over sampled surface points of eig_min(X_source - X_target) /
    ||X_source|| (>= about -1e-6 when the switching condition holds); diagnostics as
    :class:`acstudy.synthesis.RateBoundedResult`.
    """

    gamma: float
    gamma_opt: float
    points: list[np.ndarray]
    controllers: list[list[control.StateSpace]]
    X: list[list[np.ndarray]]
    Y: np.ndarray
    frozen_norms: list[np.ndarray]
    surface_margin: float
    diagnostics: dict

    def lyapunov_x(self, subset: int, p: Sequence[float]) -> np.ndarray:
        """X_subset(p) from the basis coefficients (plant state coordinates)."""
        coefficients = self.diagnostics["coefficients"][subset]
        values = np.concatenate([[1.0], [f.value(np.asarray(p, float))
                                         for f in self.diagnostics["basis"]]])
        return np.tensordot(values, coefficients, axes=1)


def hinf_switched(subsets: Sequence[Sequence[tuple[Sequence[float], control.StateSpace]]],
                  nmeas: int, ncon: int, basis: Sequence[BasisFunction],
                  rate_bounds: Sequence[float], surfaces: Sequence[SwitchingSurface], *,
                  backoff: float = 1.03, solvers: Sequence[str] = DEFAULT_SOLVERS,
                  centring: str = "trace", time_limit: float | None = None) -> SwitchedResult:
    """Switched LPV H-inf synthesis (see the module doc).

    subsets: per subset its (p, P(p)) grid pairs; basis: the f_j of every X_i(p) (empty: constant
    X_i, which with switching both ways equals the single quadratic design); rate_bounds: nu_k
    >= 0 per parameter; surfaces: the switching surfaces (source, target subset indices);
    centring, time_limit: as :func:`acstudy.synthesis.design.design` ("margin" where the trace
    minimization fails numerically, e.g. on large gridded plants).
    """
    S = len(subsets)
    if S == 0 or any(len(s) == 0 for s in subsets):
        raise ValueError("hinf_switched needs at least one subset, each with a grid point")
    for surface in surfaces:
        if not (0 <= surface.source < S and 0 <= surface.target < S
                and surface.source != surface.target):
            raise ValueError(f"switching surface {surface.source} -> {surface.target} does not "
                             f"name two different subsets of 0..{S - 1}")
    points = [np.array([np.asarray(p, dtype=float).ravel() for p, _ in s]) for s in subsets]
    n_params = points[0].shape[1]
    nu = np.asarray(rate_bounds, dtype=float).ravel()
    if nu.shape != (n_params,) or np.any(nu < 0):
        raise ValueError(f"rate_bounds must be {n_params} nonnegative numbers, got {rate_bounds}")
    J = len(basis)
    width = (S - 1) + S * J  # basis of the joint design: offsets of X_i0 - X_00, then f_j per i

    def row(i: int, p: np.ndarray) -> np.ndarray:
        """F row of subset i at p: X_i(p) - X_00 in the joint basis."""
        r = np.zeros(width)
        if i:
            r[i - 1] = 1.0
        r[S - 1 + i * J:S - 1 + (i + 1) * J] = [f.value(p) for f in basis]
        return r

    corners = np.array(list(itertools.product(*[(-v, v) if v > 0 else (0.0,) for v in nu])))
    F, rates, labels = [], [], []
    for i, pts in enumerate(points):
        for p in pts:
            F.append(row(i, p))
            r = np.zeros((len(corners), width))
            for c, corner in enumerate(corners):
                r[c, S - 1 + i * J:S - 1 + (i + 1) * J] = [float(np.dot(f.gradient(p), corner))
                                                           for f in basis]
            rates.append(r)
            labels.append(i)
    orderings = [row(s.source, p) - row(s.target, p) for s in surfaces for p in s.corners()]
    plants = [P for s in subsets for _, P in s]
    parts = partitions(plants, nmeas, ncon, what="grid point")
    scaling = Scaling.fit(parts)
    family = LyapunovFamily(np.array(F), rates, orderings) if width else LyapunovFamily()
    sol = design([scaling.apply(p.without_d22()) for p in parts], lyapunov=family,
                 backoff=backoff, centring=centring, solvers=solvers, time_limit=time_limit,
                 what=f"switched LPV H-inf synthesis ({S} subsets, {len(plants)} grid points)")
    t_inv = 1.0 / scaling.t
    Xs = [X * t_inv[:, None] * t_inv[None, :] for X in sol.X]
    controllers, X_by = [[] for _ in range(S)], [[] for _ in range(S)]
    for part, K, X, i in zip(parts, sol.controllers, Xs, labels):
        controllers[i].append(control.StateSpace(*shift_d22(*scaling.controller(*K), part.D22)))
        X_by[i].append(X)
    frozen = [sol.frozen_norms[np.array(labels) == i] for i in range(S)]
    coefficients = _coefficients(X_by, points, basis)
    result = SwitchedResult(
        gamma=sol.gamma, gamma_opt=sol.gamma_opt, points=points, controllers=controllers,
        X=X_by, Y=sol.Y * scaling.t[:, None] * scaling.t[None, :],
        frozen_norms=frozen, surface_margin=float("nan"),
        diagnostics={**sol.diagnostics(), "basis": list(basis), "coefficients": coefficients})
    margin = _surface_margin(result, surfaces)
    return SwitchedResult(**{**result.__dict__, "surface_margin": margin})


def _coefficients(X_by: list[list[np.ndarray]], points: list[np.ndarray],
                  basis: Sequence[BasisFunction]) -> list[np.ndarray]:
    """Per subset the stacked (X_i0, X_i1, ...) recovered from X_i at its grid points by least
    squares (exact: X_i(p_g) is affine in the basis values)."""
    out = []
    for Xs, pts in zip(X_by, points):
        V = np.array([[1.0, *[f.value(p) for f in basis]] for p in pts])
        stack = np.stack(Xs).reshape(len(Xs), -1)
        coef, *_ = np.linalg.lstsq(V, stack, rcond=None)
        out.append(coef.reshape((V.shape[1],) + Xs[0].shape))
    return out


def _surface_margin(result: SwitchedResult, surfaces: Sequence[SwitchingSurface]) -> float:
    worst = np.inf
    for s in surfaces:
        for p in s.samples():
            Xi, Xj = result.lyapunov_x(s.source, p), result.lyapunov_x(s.target, p)
            D = (Xi - Xj + (Xi - Xj).T) / 2
            worst = min(worst, float(np.linalg.eigvalsh(D)[0]) / float(np.linalg.norm(Xi, 2)))
    return worst
