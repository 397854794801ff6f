"""The shared LMI design behind the LTI, polytopic, rate-bounded and switched syntheses.

Points g = 0..G-1 (an LTI plant, polytope vertices or grid points) share Y and the coefficients of
``X(p_g) = X_0 + sum_j F[g, j] X_j``; each point has its own controller variables. At point g the
H-inf conditions are imposed once per row of ``rates[g]`` with ``Xdot = sum_j rates[g][r, j] X_j``
(d f_j / dt at a corner of the rate box), with the coupling ``[Y tau I; tau I X(p_g)] >= 0``
(imposed, like the bounds on X(p_g) below, at the points whose F rows are the vertices of their
convex hull, :func:`acstudy.synthesis.lyapunov.hull_vertices`: it then holds at every point;
the corners of a grid, 8 of the switched design's 18 points).

Stages: (1) minimize gamma (tau = 1) -> gamma_opt; the result is certified at gamma_b =
backoff * gamma_opt. With several points and centring "trace", stage 1 is solved again with
X(p_g), Y <= B I (the plants are scaled, :mod:`acstudy.synthesis.scaling`) for B = 1e4, 1e5,
1e6 until gamma_opt costs at most 2e-3 over the unbounded one (at once, without a solve, when
the unbounded solution already meets the bound: it is then the bounded optimum); a multi-point
optimum is often approached only with X unbounded, where the solver stops at an X of 1e5 or more
at a gamma that another BLAS kernel moves by 1e-5 (measured on a 9-vertex TP design); bounded,
the optimum is attained, and reproduced to 1e-7 at B = 1e4. Centring "margin" (the switched
designs) keeps stage 1 unbounded: bounded, Clarabel failed on an 18-point switched design. (3)
minimize ``trace(Y) + mean_g trace(X(p_g))`` with a fixed tau > 1, at gamma_s = gamma_opt (1 + 0.75
(backoff - 1)) < gamma_b and for the plants shifted to A + d I (d = 1e-3 x the slowest plant
mode). tau is 1 + 0.3 (backoff - 1) or, when that is infeasible,
halfway between 1 and the largest feasible tau (<= 2), found by (2) maximizing tau. The trace
keeps X and Y small; tau > 1 keeps the eigenvalues of X Y away from 1 (X >= tau^2 Y^-1), so
I - X Y and the controller reconstruction are well conditioned; gamma_s < gamma_b and the shift
leave the reconstruction strictly feasible, and the shift certifies a closed-loop decay rate.
Near gamma_opt the feasible set of stages 2-3 can be too thin for the solver (a multi-point
design with common X, Y typically is): they are then repeated at the back-offs 1.1, 1.3 and 2,
and the solution reports the back-off that was used. Where the trace minimization itself fails
numerically (large gridded designs: it drives X or Y towards singular directions), centring
"margin" replaces stages 2-3: maximize t with every H-inf matrix <= -t I, the coupling (tau = 1)
>= t I, and X(p_g), Y bounded by a multiple of their stage-1 size; a t > 0 is a well-centred,
strictly feasible point, and the reconstruction below is the same.

The variables and LMIs are those of :mod:`acstudy.synthesis.lyapunov`. Without a pole region the
stages use the projected LMIs (:mod:`acstudy.synthesis.projected`, X and Y only); then, point by
point with X and Y fixed, Dhat, Bhat, Chat and Ahat follow in closed form at gamma_b for the plant
shifted by d / 2 (:mod:`acstudy.synthesis.reconstruction`). A pole region, DK = 0 or unknowns
common to the points (:class:`acstudy.synthesis.cov.ControllerConstraints`) couple the
controller variables to X and Y, so then every stage solves the full change-of-variables LMIs
(much slower) and the controller comes from stage 3.

Verification: every reconstruction is checked a posteriori, the frozen closed loop at each
point stable with H-inf norm (:func:`acstudy.synthesis.hinf_norm`) <= gamma_b (1 + 1e-3)
(:func:`acstudy.synthesis.verification.frozen_norms`); the solution carries these norms.

Singular and degenerate problems (rank-deficient D12 or D21, an optimum of 0). Every plant mode
with Re >= 0 must pass the PBH rank tests for u and y (else InfeasibleError at once). For one plant
(G = 1), a singular optimum is approached with X or Y unbounded and the solver stops early: while
cond(X) or cond(Y) exceeds 1e3, stage 1 is re-solved in the state coordinates where X = Y is
diagonal (:func:`acstudy.synthesis.reconstruction.balancing`; at most 3 times, kept while
gamma_opt drops by over 1e-3, then 1e-4; stages 2-3 fall back to the given coordinates when they
fail in these). A gamma_opt below 1e-5 x the plant scale (:func:`_plant_scale`) is backed off
from that floor, then from 1e-4, 1e-3, 1e-2 x the scale. Where the closed-form gains fail, the
controller variables come from the change-of-variables LMI with X, Y fixed
(:func:`acstudy.synthesis.reconstruction.controller_variables`), and the verification can
reject a reconstruction: each failure moves on to the next floor or back-off.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import cvxpy as cp
import numpy as np
from threadpoolctl import threadpool_limits

from acstudy.synthesis.conic import Affine, Problem, Space
from acstudy.synthesis.cov import ControllerConstraints, ControllerVariables, reconstruct
from acstudy.synthesis.lmi import DEFAULT_SOLVERS, InfeasibleError, SolverError, lmi_le, solve
from acstudy.synthesis.lyapunov import (Lyapunov, LyapunovFamily, cov_constraints,
                                        projected_constraints)
from acstudy.synthesis.margins import check_quadratic
from acstudy.synthesis.plant import Partition
from acstudy.synthesis.reconstruction import (Matrices, balancing, common_factor,
                                              controller_variables, shift, similar, symmetric)
from acstudy.synthesis.verification import frozen_norms

_TAU_GUESS = 0.3  # stage 3 first tries tau = 1 + _TAU_GUESS (backoff - 1)
_TAU_MAX = 2.0  # upper bound on the coupling factor tau in stage 2
_STRICT = 0.75  # stages 2-3 run at gamma_opt (1 + _STRICT (backoff - 1)) < gamma_b
_DECAY = 1e-3  # certified decay rate of stages 2-3, relative to the slowest plant mode
_BACKOFF_STEPS = (1.1, 1.3, 2.0)  # larger back-offs tried when stages 2-3 fail at the requested one
_ZERO_LEVELS = (1e-5, 1e-4, 1e-3, 1e-2)  # floors backed off from when gamma_opt is below them,
# relative to the plant scale (_plant_scale), tried in turn
_PBH_TOL = 1e-10  # relative singular-value threshold of the PBH rank test
_REBALANCE_COND = 1e3  # LTI: stage 1 is re-solved in balanced coordinates when cond(X), cond(Y)
_REBALANCE_GAIN = 1e-3  # exceeds this, kept when gamma_opt drops by more than this (relative;
# a tenth of it for the later steps), at most _REBALANCE_STEPS times
_REBALANCE_STEPS = 3
_STAGE1_BOUNDS = (1e4, 1e5, 1e6)  # multi-point stage 1: X(p_g), Y <= B I (scaled plants), the
_STAGE1_COST = 2e-3  # first B costing at most this (relative) over the unbounded gamma_opt
_MARGIN_BOUND = 10.0  # centring "margin": X(p_g), Y <= this x their largest stage-1 eigenvalue
_MARGIN_GAP = 1e-2  # and the margin to this accuracy (only t > 0 matters, and gamma does not
# depend on it; Clarabel stalled with a numerical error short of 1e-8 on the A/C problem, its
# iterates feasible; on the switched A/C design 1e-2 stops at 27 iterations, t 0.036, where
# 1e-3 took 32 for t 0.037)


@threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
def design(plants: Sequence[Partition], *, lyapunov: LyapunovFamily = LyapunovFamily(),
           controller: ControllerConstraints = ControllerConstraints(), backoff: float = 1.03,
           centring: str = "trace", solvers: Sequence[str] = DEFAULT_SOLVERS,
           time_limit: float | None = None, what: str = "H-inf synthesis") -> DesignSolution:
    """Run the stages on ``plants`` (their D22 is ignored: shift it before/after) for X(p) of
    the ``lyapunov`` family and the ``controller`` constraints; verify every reconstruction
    (:func:`acstudy.synthesis.verification.frozen_norms`; a failure tries the next floor or
    back-off).

    ``centring``: how stage 3 picks X, Y inside the feasible set at gamma_s: "trace" (minimize
    the trace, the default) or "margin" (maximize t with every H-inf matrix <= -t I, the
    coupling [Y I; I X(p_g)] >= t I and X(p_g), Y <= ``_MARGIN_BOUND`` x their stage-1 size: a
    well-centred point, for problems where the trace minimization fails numerically).
    ``time_limit`` (s) caps every solver attempt of stages 1-3 (a capped attempt counts as
    failed).
    """
    if not backoff > 1:
        raise ValueError(f"backoff must be > 1 (e.g. 1.03), got {backoff}")
    if centring not in ("trace", "margin"):
        raise ValueError(f"centring must be 'trace' or 'margin', got {centring!r}")
    stages = _Stages(plants, lyapunov, controller, solvers, what, time_limit)
    stages.bounded = len(plants) > 1 and centring == "trace"
    t0 = time.perf_counter()
    _check_modes(plants, what)
    if len(plants) > 1:
        check_quadratic(plants, stages.decay, lyapunov.F is None, what, solvers)

    scale = _plant_scale(plants)  # an optimum "about 0" is backed off from floors instead
    gamma_opt, T, sizes = stages.minimize_gamma()
    # stages 2-3 in the rebalanced coordinates, then (when they fail there) in the given ones
    identity = np.eye(plants[0].n)
    frames = [T] if np.array_equal(T, identity) else [T, identity]
    levels = sorted({max(gamma_opt, z * scale) for z in _ZERO_LEVELS})
    attempts = [(level, backoff, T) for level in levels for T in frames]
    attempts += [(levels[-1], b, T) for b in _BACKOFF_STEPS if b > backoff for T in frames]
    for level, attempt, T in attempts:
        points = [similar(p, T) for p in plants]
        shifted = [shift(p, stages.decay) for p in points]
        size = sizes[not np.array_equal(T, identity)]
        try:
            if centring == "margin":  # tau = 1: the margin keeps the coupling strict
                gamma_s, tau_used, solver = stages.margin_maximization(
                    shifted, level, attempt, gamma_opt, size)
            else:
                gamma_s, tau_used, solver = stages.trace_minimization(
                    shifted, level, attempt, gamma_opt, controller.pole_region is not None)
            controllers, Xs, Y, cond = stages.controllers(points, shifted, attempt * level,
                                                          gamma_s)
            norms = frozen_norms(points, controllers, attempt * level)
            break
        except (InfeasibleError, SolverError) as exc:
            failure = exc
    else:
        raise failure
    seconds = time.perf_counter() - t0
    Ti = np.linalg.inv(T)
    Xs, Y = [Ti.T @ X @ Ti for X in Xs], T @ Y @ T.T
    return DesignSolution(gamma_opt=gamma_opt, gamma=attempt * level, X=Xs, Y=Y,
                          controllers=controllers, frozen_norms=norms, coupling=tau_used,
                          solver=solver,
                          solve_seconds=seconds, coupling_condition=cond,
                          method="projected" if stages.projected else "change of variables",
                          backoff=attempt)


class _Stages:
    """The LMI problems of one design (module doc): its variables, constraint builder and
    solver settings. The constraints of stage 1 are at the given plants; from
    :meth:`minimize_gamma` on, those of the change-of-variables stages hold for the plants
    shifted by ``decay`` (the pole region moves with them)."""

    def __init__(self, plants: Sequence[Partition], lyapunov: LyapunovFamily,
                 controller: ControllerConstraints, solvers: Sequence[str], what: str,
                 time_limit: float | None) -> None:
        p0 = plants[0]
        self.plants, self.G, self.n = plants, len(plants), p0.n
        self.solvers, self.what, self.time_limit = solvers, what, time_limit
        self.bounded = False  # stage 1 bounded (_bounded_gamma)
        self.projected = controller.projected
        # the projected stages' problems of several points are built directly, the others by
        # cvxpy (one plant's singular cases, e.g. COMPleib AC1, were tuned on cvxpy's problem:
        # another variable order moves its reconstruction across the a posteriori check)
        self.space = Space() if self.projected and self.G > 1 else None
        self.lyap = lyap = Lyapunov(p0.n, lyapunov, self.space)
        self.decay = _decay_margin(plants)
        self._region = controller.pole_region
        if self.projected:
            self.build = projected_constraints(lyap)
        else:
            self.variables = ControllerVariables.family(self.G, p0.n, p0.nu, p0.ny,
                                                        controller.strictly_proper,
                                                        controller.common)
            self.build = cov_constraints(lyap, self.variables, self._region, 0.0)

    def _scalar(self) -> cp.Variable | Affine:
        return cp.Variable() if self.space is None else self.space.scalar()

    def _solve(self, objective, constraints: list, stage: str, maximize: bool = False,
               gap: float | None = None) -> str:
        """Minimize (``maximize``: maximize) ``objective``; the solver's name."""
        if self.space is None:
            problem = cp.Problem(cp.Maximize(objective) if maximize else cp.Minimize(objective),
                                 constraints)
        else:
            problem = Problem(objective, constraints, maximize)
        return solve(problem, f"{self.what} ({stage})", self.solvers, self.time_limit, gap=gap)

    def _gamma_at(self, points: Sequence[Partition], bound: float | None = None) -> float:
        """Least gamma at ``points``, with X(p_g), Y <= bound I when a bound is given."""
        limits = [] if bound is None else [
            lmi_le(M - bound * np.eye(self.n))
            for M in [self.lyap.Y, *(self.lyap.X_at(g) for g in self.lyap.vertices)]]
        self._solve(self._gamma, self.build(points, self._gamma, 1.0) + limits,
                    "gamma minimization")
        return max(float(self._gamma.value), 0.0)

    def _bounded_gamma(self, free: float) -> float:
        """Stage 1 bounded (module doc): the least gamma with X(p_g), Y <= B I for the first B
        of ``_STAGE1_BOUNDS`` whose gamma is within ``_STAGE1_COST`` of the unbounded one
        (``free``); ``free`` when none is or the solver fails, and at once when the unbounded
        solution already meets a bound (it is then the bounded optimum too)."""
        size = self._stage1_size()
        for bound in _STAGE1_BOUNDS:
            if size <= bound:
                return free
            try:
                gamma = self._gamma_at(self.plants, bound)
            except (InfeasibleError, SolverError):
                break
            if gamma <= free * (1 + _STAGE1_COST):
                return gamma
        return self._gamma_at(self.plants)

    def _stage1_size(self) -> float:
        """Largest eigenvalue of Y and of the X(p_g) of the last stage-1 solution."""
        lyap = self.lyap
        return max(float(np.linalg.eigvalsh(symmetric(M.value))[-1])
                   for M in [lyap.Y, *(lyap.X_at(g) for g in range(self.G))])

    def minimize_gamma(self) -> tuple[float, np.ndarray, dict[bool, float]]:
        """Stage 1 and, for one plant, its re-solution in balanced coordinates: gamma_opt, T
        (plant state x = T xi of the stages after) and the stage-1 size (the margin stage's
        bound) by "in rebalanced coordinates"."""
        self._gamma = self._scalar()
        gamma_opt = self._gamma_at(self.plants)
        if self.bounded:
            gamma_opt = self._bounded_gamma(gamma_opt)
        sizes = {False: self._stage1_size()}
        T = np.eye(self.n)
        p0 = self.plants[0]
        for _ in range(_REBALANCE_STEPS if self.G == 1 else 0):
            X0, Y0 = symmetric(self.lyap.X_at(0).value), symmetric(self.lyap.Y.value)
            if max(np.linalg.cond(X0), np.linalg.cond(Y0)) < _REBALANCE_COND:
                break
            step = balancing(X0, Y0)
            if step is None:
                break
            try:
                candidate = self._gamma_at([similar(p, T @ step) for p in [p0]])
            except (InfeasibleError, SolverError):
                break
            first = np.array_equal(T, np.eye(self.n))
            if not candidate < gamma_opt * (1 - (_REBALANCE_GAIN if first
                                                 else _REBALANCE_GAIN / 10)):
                break
            gamma_opt, T = candidate, T @ step
            sizes[True] = self._stage1_size()
        if not self.projected:
            self.build = cov_constraints(self.lyap, self.variables, self._region, self.decay)
        return gamma_opt, T, sizes

    def trace_minimization(self, shifted: list[Partition], level: float, backoff: float,
                           gamma_opt: float, region: bool) -> tuple[float, float, str]:
        """Stages 2-3 at ``backoff`` x ``level`` (centring "trace"): (gamma_s, tau, solver)."""
        gamma_s = level * (1 + _STRICT * (backoff - 1))
        where = f"at the back-off gamma = {backoff * level:.6g} (gamma_opt = {gamma_opt:.6g})"
        tau = 1.0 + _TAU_GUESS * (backoff - 1)
        try:
            return gamma_s, tau, self._minimize_trace(shifted, gamma_s, tau, where)
        except InfeasibleError:
            try:
                t = self._scalar()
                self._solve(t, [t <= _TAU_MAX, *self.build(shifted, gamma_s, t)],
                            f"coupling maximization {where}", maximize=True)
                tau = 1.0 + 0.5 * max(float(t.value) - 1.0, 0.0)
                return gamma_s, tau, self._minimize_trace(shifted, gamma_s, tau, where)
            except InfeasibleError as exc:
                raise InfeasibleError(
                    self.what, f"no strictly feasible solution {where}: the plant may not be "
                    f"stabilizable from u or detectable from y"
                    f"{' within the pole region' if region else ''}") from exc

    def _minimize_trace(self, shifted: list[Partition], gamma_s: float, tau: float,
                        where: str) -> str:
        """Stage 3 (centring "trace") at coupling factor tau: the solver's name."""
        return self._solve(self.lyap.trace(self.G), self.build(shifted, gamma_s, tau),
                           f"trace minimization {where}")

    def margin_maximization(self, shifted: list[Partition], level: float, backoff: float,
                            gamma_opt: float, size: float) -> tuple[float, float, str]:
        """Stage 3 with centring "margin" at ``backoff`` x ``level``: (gamma_s, 1, solver);
        InfeasibleError when the best margin is <= 0."""
        gamma_s = level * (1 + _STRICT * (backoff - 1))
        where = f"at the back-off gamma = {backoff * level:.6g} (gamma_opt = {gamma_opt:.6g})"
        lyap, t = self.lyap, self._scalar()
        bound = _MARGIN_BOUND * size * (gamma_s if self.projected else 1.0)  # the projected
        # stage solves for gamma_s X, gamma_s Y
        I = np.eye(self.n)
        limits = [lmi_le(M - bound * I)
                  for M in [lyap.Y, *(lyap.X_at(g) for g in lyap.vertices)]]
        name = self._solve(t, [*limits, *self.build(shifted, gamma_s, 1.0, t)],
                           f"margin maximization {where}", maximize=True, gap=_MARGIN_GAP)
        if not float(t.value) > 0:
            raise InfeasibleError(self.what, f"no strictly feasible solution {where} (best "
                                  f"margin {float(t.value):.3g})")
        return gamma_s, 1.0, name

    def controllers(self, plants: list[Partition], shifted: list[Partition], gamma_b: float,
                    gamma_s: float) -> tuple[list[Matrices], list[np.ndarray], np.ndarray, float]:
        """Reconstruction after stages 2-3: (controllers, Xs, Y, cond(I - X Y))."""
        lyap = self.lyap
        unit = gamma_s if self.projected else 1.0  # the projected stages 2-3 solve for gamma_s X
        Xs = [symmetric(lyap.X_at(g).value) / unit for g in range(self.G)]
        Y = symmetric(lyap.Y.value) / unit
        used = self.decay
        if self.projected:
            used = self.decay / 2
            points = [shift(p, used) for p in plants]
            values = [controller_variables(p, X, Y, [None if D is None else D / unit
                                                     for D in lyap.Xdot_values(g)],
                                           gamma_b, self.solvers)
                      for g, (p, X) in enumerate(zip(points, Xs))]
        else:
            points, values = shifted, [v.values() for v in self.variables]
        M, cond = common_factor(Xs, Y)
        controllers = []
        for p, X, v in zip(points, Xs, values):
            AK, BK, CK, DK = reconstruct(p, X, Y, M, *v)
            controllers.append((AK - used * np.eye(AK.shape[0]), BK, CK, DK))
        return controllers, Xs, Y, cond


@dataclass(frozen=True, eq=False)
class DesignSolution:
    """Solution of the design; matrices in the coordinates of the given plants.

    ``X[g]`` is X(p_g); ``controllers[g]`` = (AK, BK, CK, DK) for the plant of point g with D22 = 0,
    all in one controller-state coordinate system (constant M); ``frozen_norms[g]``: the
    closed-loop H-inf norm at point g (:func:`acstudy.synthesis.verification.frozen_norms`);
    method: "projected" or "change of variables" (with controller constraints).
    """

    gamma_opt: float
    gamma: float
    X: list[np.ndarray]
    Y: np.ndarray
    controllers: list[Matrices]
    frozen_norms: np.ndarray
    coupling: float
    solver: str
    solve_seconds: float
    coupling_condition: float
    method: str
    backoff: float

    def diagnostics(self) -> dict:
        """solver, solve_seconds, coupling, coupling_condition, method, backoff."""
        return {"solver": self.solver, "solve_seconds": self.solve_seconds,
                "coupling": self.coupling, "coupling_condition": self.coupling_condition,
                "method": self.method, "backoff": self.backoff}


def _plant_scale(plants: Sequence[Partition]) -> float:
    """Largest singular value of [[A, B1], [C1, D11]] over the (scaled) plants: the size of the
    performance channel that sets the smallest level :func:`design` backs off from."""
    return max(float(np.linalg.norm(np.block([[p.A, p.B1], [p.C1, p.D11]]), 2)) for p in plants)


def _check_modes(plants: Sequence[Partition], what: str) -> None:
    """Raise InfeasibleError when a plant has a mode with Re >= 0 that u cannot move or y cannot
    see (PBH rank test): then no controller stabilizes it, whatever gamma."""
    for g, p in enumerate(plants):
        for lam in np.linalg.eigvals(p.A):
            if lam.real < 0:
                continue
            shifted = p.A - lam * np.eye(p.n)
            for name, M in (("stabilizable from u", np.hstack([shifted, p.B2])),
                            ("detectable from y", np.vstack([shifted, p.C2]))):
                s = np.linalg.svd(M, compute_uv=False)
                if s[p.n - 1] <= _PBH_TOL * max(1.0, float(s[0])):
                    where = f"plant {g} " if len(plants) > 1 else "the plant "
                    raise InfeasibleError(what, f"{where}is not {name}: its mode "
                                          f"{lam:.6g} has Re >= 0 and fails the PBH rank test")


def _decay_margin(plants: Sequence[Partition]) -> float:
    """``_DECAY`` x the smallest nonzero |eigenvalue| of the plants' A (0 if there is none)."""
    mags = np.concatenate([np.abs(np.linalg.eigvals(p.A)) for p in plants])
    nonzero = mags[mags > 1e-9 * max(1.0, float(mags.max()))]
    return _DECAY * float(nonzero.min()) if nonzero.size else 0.0
