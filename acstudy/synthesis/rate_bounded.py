"""Grid-based LPV H-inf synthesis with parameter-dependent Lyapunov matrices and bounded rates
(Wu, Yang, Packard & Becker 1996; Apkarian & Adams 1998).

Plant: a generalized plant P(p) given at grid points p_g (any point set in R^np; conventions of
:mod:`acstudy.synthesis.plant`), parameters with |dp_k/dt| <= nu_k. Lyapunov matrices::

    X(p) = X_0 + sum_j f_j(p) X_j,        Y constant,

with basis functions f_j (values and gradients declared by the caller). At every grid point the
change-of-variables / projected H-inf LMIs hold with ``Xdot = sum_j (grad f_j(p) . pdot) X_j`` at
every corner pdot of the rate box prod_k {-nu_k, +nu_k} (the LMIs are affine in pdot). Keeping Y
constant makes the controller independent of pdot: at grid point g it is the change-of-variables
reconstruction with X(p_g), Y and one constant M, so all grid controllers share one state
coordinate system. Between grid points :meth:`RateBoundedResult.controller_at` interpolates the
controller matrices multilinearly on a rectangular grid (the usual gridded-LPV implementation;
the guarantee holds at the grid points, check a dense grid a posteriori).
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import control
import numpy as np
from scipy.interpolate import RegularGridInterpolator

from acstudy.synthesis.cov import ControllerConstraints
from acstudy.synthesis.design import design
from acstudy.synthesis.lmi import DEFAULT_SOLVERS
from acstudy.synthesis.lyapunov import LyapunovFamily
from acstudy.synthesis.plant import partitions, shift_d22
from acstudy.synthesis.regions import LMIRegion
from acstudy.synthesis.scaling import Scaling


@dataclass(frozen=True)
class BasisFunction:
    """A scalar basis function f(p) of the Lyapunov matrix and its gradient df/dp (shape (np,))."""

    value: Callable[[np.ndarray], float]
    gradient: Callable[[np.ndarray], np.ndarray]


def affine_basis(n_params: int) -> list[BasisFunction]:
    """f_k(p) = p_k, k = 0..n_params-1: X(p) = X_0 + sum_k p_k X_k."""
    return [BasisFunction(value=lambda p, k=k: float(p[k]),
                          gradient=lambda p, k=k: np.eye(n_params)[k])
            for k in range(n_params)]


@dataclass(frozen=True, eq=False)
class RateBoundedResult:
    """Result of :func:`hinf_rate_bounded`.

    gamma: level certified at the grid points for every parameter trajectory with the declared
    rate bounds (backoff * gamma_opt); gamma_opt: optimal level; points: (G x np) grid points;
    controllers: controller at each grid point (y -> u, same order); X: X(p_g), the plant-state
    block of the closed-loop Lyapunov matrix, and Y, that of its inverse, in the plant's state
    coordinates; frozen_norms: closed-loop H-inf norms (:func:`~acstudy.synthesis.hinf_norm`)
    of the frozen LTI loops at the grid points;
    diagnostics: solver, solve_seconds, coupling, coupling_condition, backoff (the one used).
    """

    gamma: float
    gamma_opt: float
    points: np.ndarray
    controllers: list[control.StateSpace]
    X: list[np.ndarray]
    Y: np.ndarray
    frozen_norms: np.ndarray
    diagnostics: dict

    def controller_at(self, p: Sequence[float]) -> control.StateSpace:
        """Controller at ``p`` by multilinear interpolation of the grid controllers' matrices.

        Needs the grid points to form a full rectangular grid and ``p`` inside it.
        """
        axes = [np.unique(self.points[:, k]) for k in range(self.points.shape[1])]
        shape = tuple(len(a) for a in axes)
        if int(np.prod(shape)) != len(self.points):
            raise ValueError("controller_at needs the grid points to form a full rectangular grid")
        index = [tuple(int(np.searchsorted(a, v)) for a, v in zip(axes, pt)) for pt in self.points]
        mats = []
        for name in ("A", "B", "C", "D"):
            stack = np.empty(shape + np.shape(getattr(self.controllers[0], name)))
            for i, K in zip(index, self.controllers):
                stack[i] = np.asarray(getattr(K, name))
            mats.append(RegularGridInterpolator(axes, stack)(np.atleast_2d(p))[0])
        return control.StateSpace(*mats)


def hinf_rate_bounded(grid_plants: Sequence[tuple[Sequence[float], control.StateSpace]],
                      nmeas: int, ncon: int, basis: Sequence[BasisFunction],
                      rate_bounds: Sequence[float], *, backoff: float = 1.03,
                      pole_region: LMIRegion | None = None, strictly_proper: bool = False,
                      solvers: Sequence[str] = DEFAULT_SOLVERS) -> RateBoundedResult:
    """Rate-bounded LPV H-inf synthesis on a grid.

    grid_plants: list of (p, P(p)) pairs, p of length np (any point set; a rectangular grid for
    :meth:`RateBoundedResult.controller_at`); basis: the f_j of X(p) (empty: constant X, i.e. a
    quadratic design on the grid); rate_bounds: nu_k >= 0, one per parameter. B2, C2, D12, D21
    and D22 may vary with p (D22 by a pointwise loop shift). ``pole_region`` holds for the frozen
    closed loops at the grid points. Stages as :func:`acstudy.synthesis.hinf_lti`.
    """
    if len(grid_plants) == 0:
        raise ValueError("hinf_rate_bounded needs at least one grid point")
    points = np.array([np.asarray(p, dtype=float).ravel() for p, _ in grid_plants])
    n_params = points.shape[1]
    nu = np.asarray(rate_bounds, dtype=float).ravel()
    if nu.shape != (n_params,) or np.any(nu < 0):
        raise ValueError(f"rate_bounds must be {n_params} nonnegative numbers, got {rate_bounds}")
    parts = partitions([P for _, P in grid_plants], nmeas, ncon, what="grid point")
    scaling = Scaling.fit(parts)
    F = np.array([[f.value(p) for f in basis] for p in points]).reshape(len(points), len(basis))
    corners = np.array(list(itertools.product(*[(-v, v) if v > 0 else (0.0,) for v in nu])))
    rates = [np.array([[float(np.dot(f.gradient(p), c)) for f in basis] for c in corners])
             .reshape(len(corners), len(basis)) for p in points]
    family = LyapunovFamily(F, rates) if len(basis) else LyapunovFamily()
    sol = design([scaling.apply(p.without_d22()) for p in parts], lyapunov=family,
                 controller=ControllerConstraints(pole_region, strictly_proper),
                 backoff=backoff, solvers=solvers,
                 what=f"rate-bounded LPV H-inf synthesis ({len(points)} grid points)")
    controllers = [control.StateSpace(*shift_d22(*scaling.controller(*K), part.D22))
                   for part, K in zip(parts, sol.controllers)]
    t_inv = 1.0 / scaling.t
    return RateBoundedResult(
        gamma=sol.gamma, gamma_opt=sol.gamma_opt, points=points, controllers=controllers,
        X=[X * t_inv[:, None] * t_inv[None, :] for X in sol.X],
        Y=sol.Y * scaling.t[:, None] * scaling.t[None, :], frozen_norms=sol.frozen_norms,
        diagnostics=sol.diagnostics())
