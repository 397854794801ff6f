"""The shared LMI design behind the LTI, polytopic and rate-bounded syntheses.

Points g = 0..G-1 (an LTI plant, polytope vertices or grid points) share Y and the coefficients of
``X(p_g) = X_0 + sum_j F[g, j] X_j``; each point has its own controller variables. At point g the
H-inf conditions are imposed once per row of ``rates[g]`` with ``Xdot = sum_j rates[g][r, j] X_j``
(d f_j / dt at a corner of the rate box), with the coupling ``[Y tau I; tau I X(p_g)] >= 0``.

Stages: (1) minimize gamma (tau = 1) -> gamma_opt; the result is certified at gamma_b =
backoff * gamma_opt. (3) minimize ``trace(Y) + mean_g trace(X(p_g))`` with a fixed tau > 1, at
gamma_s = gamma_opt (1 + 0.75 (backoff - 1)) < gamma_b and for the plants shifted to A + d I
(d = 1e-3 x the slowest plant mode). tau is 1 + 0.3 (backoff - 1) or, when that is infeasible,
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

Without a pole region the stages use the projected LMIs (:mod:`acstudy.synthesis.projected`, X and
Y only); then, point by point with X and Y fixed, Dhat, Bhat, Chat and Ahat follow in closed form
at gamma_b for the plant shifted by d / 2 (:func:`acstudy.synthesis.cov.central_chat`,
:func:`~acstudy.synthesis.cov.central_bhat`, :func:`~acstudy.synthesis.cov.explicit_ahat`). A pole
region (or DK = 0) couples the controller variables to X and Y, so then every stage solves the
full change-of-variables LMIs (much slower) and the controller comes from stage 3.

Singular and degenerate problems (rank-deficient D12 or D21, an optimum of 0). Every plant mode
with Re >= 0 must pass the PBH rank tests for u and y (else InfeasibleError at once). For one plant
(G = 1), a singular optimum is approached with X or Y unbounded and the solver stops early: while
cond(X) or cond(Y) exceeds 1e3, stage 1 is re-solved in the state coordinates where X = Y is
diagonal (:func:`_balancing`; at most 3 times, kept while gamma_opt drops by over 1e-3, then
1e-4; stages 2-3 fall back to the given coordinates when they fail in these). A gamma_opt below
1e-5 x the plant scale (:func:`_plant_scale`) is backed off from that floor, then from 1e-4,
1e-3, 1e-2 x the scale. Where the closed-form gains fail, the controller variables
come from the change-of-variables LMI with X, Y fixed
(:func:`acstudy.synthesis.cov.fixed_lyapunov_variables`), and ``accept`` can reject a
reconstruction a posteriori: each failure moves on to the next floor or back-off.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import cvxpy as cp
import numpy as np
from scipy.linalg import null_space

from acstudy.synthesis.cov import (ControllerVariables, central_bhat, central_chat,
                                   coupling_lmi, explicit_ahat, feedthrough_dhat,
                                   fixed_lyapunov_variables, hinf_lmi, reconstruct, region_lmi)
from acstudy.synthesis.lmi import (DEFAULT_SOLVERS, InfeasibleError, SolverError, lmi_ge,
                                   lmi_le, solve)
from acstudy.synthesis.plant import Partition
from acstudy.synthesis.projected import (kernels, projectors, r_lmi, r_lmi_fixed, s_lmi,
                                         s_lmi_fixed)
from acstudy.synthesis.regions import LMIRegion

_TAU_GUESS = 0.3  # stage 3 first tries tau = 1 + _TAU_GUESS (backoff - 1)
_TAU_MAX = 2.0  # upper bound on the coupling factor tau in stage 2
_STRICT = 0.75  # stages 2-3 run at gamma_opt (1 + _STRICT (backoff - 1)) < gamma_b
_DECAY = 1e-3  # certified decay rate of stages 2-3, relative to the slowest plant mode
_BACKOFF_STEPS = (1.1, 1.3, 2.0)  # larger back-offs tried when stages 2-3 fail at the requested one
_MARGIN_TOL = 1e-6  # a quadratic stabilizability / detectability margin above this fails at once
_ZERO_LEVELS = (1e-5, 1e-4, 1e-3, 1e-2)  # floors backed off from when gamma_opt is below them,
# relative to the plant scale (_plant_scale), tried in turn
_PBH_TOL = 1e-10  # relative singular-value threshold of the PBH rank test
_REBALANCE_COND = 1e3  # LTI: stage 1 is re-solved in balanced coordinates when cond(X), cond(Y)
_REBALANCE_GAIN = 1e-3  # exceeds this, kept when gamma_opt drops by more than this (relative;
# a tenth of it for the later steps), at most _REBALANCE_STEPS times
_REBALANCE_STEPS = 3
_MARGIN_BOUND = 10.0  # centring "margin": X(p_g), Y <= this x their largest stage-1 eigenvalue
_MARGIN_GAP = 1e-3  # and the margin to this relative accuracy (only t > 0 matters; Clarabel
# stalled with a numerical error short of 1e-8 on the A/C problem, its iterates feasible)

Matrices = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


@dataclass(frozen=True, eq=False)
class DesignSolution:
    """Solution of the design; matrices in the coordinates of the given plants.

    ``X[g]`` is X(p_g); ``controllers[g]`` = (AK, BK, CK, DK) for the plant of point g with D22 = 0,
    all in one controller-state coordinate system (constant M); method: "projected" or "change of
    variables" (with a pole region or DK = 0).
    """

    gamma_opt: float
    gamma: float
    X: list[np.ndarray]
    Y: np.ndarray
    controllers: list[Matrices]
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


class _Lyapunov:
    """Decision variables X_0, X_j, Y and the rate corners."""

    def __init__(self, n: int, F: np.ndarray | None, rates: Sequence[np.ndarray] | None) -> None:
        self.F, self.rates, self.J = F, rates, 0 if F is None else F.shape[1]
        self.X0 = cp.Variable((n, n), symmetric=True)
        self.Xj = [cp.Variable((n, n), symmetric=True) for _ in range(self.J)]
        self.Y = cp.Variable((n, n), symmetric=True)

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

    def trace(self, G: int) -> cp.Expression:
        return cp.trace(self.Y) + sum(cp.trace(self.X_at(g)) for g in range(G)) / G


Constraints = Callable[..., list[cp.Constraint]]
# build(plants, gamma, tau, margin=None): the LMIs at gamma with coupling tau; with a margin t
# (expression) the H-inf (and region) matrices must be <= -t I and the coupling >= t I


def _projected_constraints(lyap: _Lyapunov) -> Constraints:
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
            if lyap.J or g == 0:   # X(p_g) differs between points only with a basis
                out.append(_ge(coupling_lmi(Xg, lyap.Y, gamma * tau if isinstance(gamma, float)
                                            else tau), margin))
        return out
    return build


def _cov_constraints(lyap: _Lyapunov, variables: Sequence[ControllerVariables],
                     region: LMIRegion | None, shift: float) -> Constraints:
    """Full LMIs; ``shift`` is the decay the plants passed to ``build`` are shifted by."""
    def build(plants, gamma, tau, margin=None):
        out = []
        for g, (p, v) in enumerate(zip(plants, variables)):
            Xg = lyap.X_at(g)
            out += [_le(hinf_lmi(p, Xg, lyap.Y, v, gamma, Xdot), margin)
                    for Xdot in lyap.Xdots(g)]
            if lyap.J or g == 0:
                out.append(_ge(coupling_lmi(Xg, lyap.Y, tau), margin))
            if region is not None:
                out.append(_le(region_lmi(p, Xg, lyap.Y, v, region.shifted(shift)), margin))
        return out
    return build


def _le(matrix: cp.Expression, margin: cp.Expression | None) -> cp.Constraint:
    """``matrix <= 0``, or ``matrix <= -margin I``."""
    if margin is None:
        return lmi_le(matrix)
    return lmi_le(matrix + margin * np.eye(matrix.shape[0]))


def _ge(matrix: cp.Expression, margin: cp.Expression | None) -> cp.Constraint:
    """``matrix >= 0``, or ``matrix >= margin I``."""
    return _le(-matrix, margin)


def _ordered(build: Constraints, lyap: _Lyapunov, orderings: Sequence[np.ndarray]) -> Constraints:
    """``build`` plus ``sum_j c_j X_j >= 0`` for every row c of ``orderings``."""
    if not len(orderings):
        return build

    def with_orderings(plants, gamma, tau, margin=None):
        extra = [lmi_ge(sum(float(c[j]) * lyap.Xj[j] for j in range(lyap.J) if c[j] != 0))
                 for c in orderings if np.any(c)]
        return build(plants, gamma, tau, margin) + extra
    return with_orderings


def design(plants: Sequence[Partition], *, F: np.ndarray | None = None,
           rates: Sequence[np.ndarray] | None = None, backoff: float = 1.03,
           pole_region: LMIRegion | None = None, strictly_proper: bool = False,
           solvers: Sequence[str] = DEFAULT_SOLVERS, what: str = "H-inf synthesis",
           accept: Callable[[list[Matrices], float], bool] | None = None,
           orderings: Sequence[np.ndarray] = (),
           common: frozenset[str] = frozenset(), centring: str = "trace",
           time_limit: float | None = None) -> DesignSolution:
    """Run the stages on ``plants`` (their D22 is ignored: shift it before/after).

    ``accept(controllers, gamma)``, when given, checks the reconstructed controllers a
    posteriori; a rejected reconstruction is retried at the next back-off. ``orderings``: rows
    c (length J, needs F) each adding ``sum_j c_j X_j >= 0`` to every stage (homogeneous, so
    the scaled variables of the projected stages keep it), e.g. X(p_a) >= X(p_b) for
    ``c = F(p_a) - F(p_b)``. ``common`` ("Bhat", "Chat"): change-of-variables unknowns shared
    by every point (forces the change-of-variables stages).
    ``centring``: how stage 3 picks X, Y inside the feasible set at
    gamma_s: "trace" (minimize the trace, the default) or "margin" (maximize t with every H-inf
    matrix <= -t I, the coupling [Y I; I X(p_g)] >= t I and X(p_g), Y <= ``_MARGIN_BOUND`` x
    their stage-1 size: a well-centred point, for problems where the trace minimization fails
    numerically). ``time_limit`` (s)
    caps every solver attempt of stages 1-3 (a capped attempt counts as failed).
    """
    if not backoff > 1:
        raise ValueError(f"backoff must be > 1 (e.g. 1.03), got {backoff}")
    if centring not in ("trace", "margin"):
        raise ValueError(f"centring must be 'trace' or 'margin', got {centring!r}")
    p0, G = plants[0], len(plants)
    lyap = _Lyapunov(p0.n, F, rates)
    decay = _decay_margin(plants)
    projected = pole_region is None and not strictly_proper and not common
    if len(orderings) and lyap.J == 0:
        raise ValueError("orderings need a parameter-dependent X (F)")
    if projected:
        build = _ordered(_projected_constraints(lyap), lyap, orderings)
    else:
        variables = ControllerVariables.family(G, p0.n, p0.nu, p0.ny, strictly_proper, common)
        build = _ordered(_cov_constraints(lyap, variables, pole_region, 0.0), lyap, orderings)
    t0 = time.perf_counter()
    _check_modes(plants, what)
    if G > 1:
        _check_quadratic(plants, decay, F is None, what, solvers)

    scale = _plant_scale(plants)  # an optimum "about 0" is backed off from floors instead
    gamma = cp.Variable()

    def minimize_gamma(points: Sequence[Partition]) -> float:
        solve(cp.Problem(cp.Minimize(gamma), build(points, gamma, 1.0)),
              f"{what} (gamma minimization)", solvers, time_limit)
        return max(float(gamma.value), 0.0)

    def stage1_size() -> float:
        """Largest eigenvalue of Y and of the X(p_g) of the last stage-1 solution."""
        return max(float(np.linalg.eigvalsh(_symmetric(M.value))[-1])
                   for M in [lyap.Y, *(lyap.X_at(g) for g in range(G))])

    gamma_opt = minimize_gamma(plants)
    sizes = {False: stage1_size()}  # by "rebalanced coordinates": the margin stage's bound
    T = np.eye(p0.n)  # plant state x = T xi of the stages below (see _rebalance)
    for _ in range(_REBALANCE_STEPS if G == 1 else 0):
        X0, Y0 = _symmetric(lyap.X_at(0).value), _symmetric(lyap.Y.value)
        if max(np.linalg.cond(X0), np.linalg.cond(Y0)) < _REBALANCE_COND:
            break
        step = _balancing(X0, Y0)
        if step is None:
            break
        try:
            candidate = minimize_gamma([_similar(p, T @ step) for p in [p0]])
        except (InfeasibleError, SolverError):
            break
        first = np.array_equal(T, np.eye(p0.n))
        if not candidate < gamma_opt * (1 - (_REBALANCE_GAIN if first else _REBALANCE_GAIN / 10)):
            break
        gamma_opt, T = candidate, T @ step
        sizes[True] = stage1_size()
    # stages 2-3 in the rebalanced coordinates, then (when they fail there) in the given ones
    frames = [T] if np.array_equal(T, np.eye(p0.n)) else [T, np.eye(p0.n)]
    levels = sorted({max(gamma_opt, z * scale) for z in _ZERO_LEVELS})
    given = plants
    if not projected:
        build = _ordered(_cov_constraints(lyap, variables, pole_region, decay), lyap,
                         orderings)

    def certify(shifted: list[Partition], level: float, backoff: float,
                rebalanced: bool) -> tuple[float, float, str]:
        """Stages 2-3 at ``backoff`` x ``level``: (gamma_s, tau, solver)."""
        gamma_s = level * (1 + _STRICT * (backoff - 1))
        where = f"at the back-off gamma = {backoff * level:.6g} (gamma_opt = {gamma_opt:.6g})"

        def trace_minimization(tau: float) -> str:
            return solve(cp.Problem(cp.Minimize(lyap.trace(G)), build(shifted, gamma_s, tau)),
                         f"{what} (trace minimization {where})", solvers, time_limit)

        if centring == "margin":  # tau = 1: the margin keeps the coupling strict
            return gamma_s, 1.0, margin_maximization(shifted, gamma_s, where, sizes[rebalanced])
        tau = 1.0 + _TAU_GUESS * (backoff - 1)
        try:
            return gamma_s, tau, trace_minimization(tau)
        except InfeasibleError:
            try:
                t = cp.Variable()
                solve(cp.Problem(cp.Maximize(t), [t <= _TAU_MAX, *build(shifted, gamma_s, t)]),
                      f"{what} (coupling maximization {where})", solvers, time_limit)
                tau = 1.0 + 0.5 * max(float(t.value) - 1.0, 0.0)
                return gamma_s, tau, trace_minimization(tau)
            except InfeasibleError as exc:
                raise InfeasibleError(
                    what, f"no strictly feasible solution {where}: the plant may not be "
                    f"stabilizable from u or detectable from y"
                    f"{' within the pole region' if pole_region else ''}") from exc

    def margin_maximization(shifted: list[Partition], gamma_s: float, where: str,
                            size: float) -> str:
        """Stage 3 with centring "margin"; InfeasibleError when the best margin is <= 0."""
        t = cp.Variable()
        bound = _MARGIN_BOUND * size * (gamma_s if projected else 1.0)  # the projected stage
        # solves for gamma_s X, gamma_s Y
        I = np.eye(p0.n)
        limits = [lmi_le(M - bound * I) for M in [lyap.Y, *(lyap.X_at(g) for g in range(G))]]
        name = solve(cp.Problem(cp.Maximize(t), [*limits, *build(shifted, gamma_s, 1.0, t)]),
                     f"{what} (margin maximization {where})", solvers, time_limit,
                     gap=_MARGIN_GAP)
        if not float(t.value) > 0:
            raise InfeasibleError(what, f"no strictly feasible solution {where} (best margin "
                                  f"{float(t.value):.3g})")
        return name

    def controllers_at(plants: list[Partition], shifted: list[Partition], gamma_b: float,
                       gamma_s: float) -> tuple[list[Matrices], list, np.ndarray, float, float]:
        """Reconstruction after stages 2-3: (controllers, Xs, Y, decay used, cond(I - X Y))."""
        unit = gamma_s if projected else 1.0  # the projected stages 2-3 solve for gamma_s X, ...
        Xs = [_symmetric(lyap.X_at(g).value) / unit for g in range(G)]
        Y = _symmetric(lyap.Y.value) / unit
        used = decay
        if projected:
            used = decay / 2
            points = [_shift(p, used) for p in plants]
            values = [_controller_variables(p, X, Y, [None if D is None else D / unit
                                                      for D in lyap.Xdot_values(g)],
                                            gamma_b, solvers)
                      for g, (p, X) in enumerate(zip(points, Xs))]
        else:
            points, values = shifted, [v.values() for v in variables]
        M, cond = _common_factor(Xs, Y)
        controllers = []
        for p, X, v in zip(points, Xs, values):
            AK, BK, CK, DK = reconstruct(p, X, Y, M, *v)
            controllers.append((AK - used * np.eye(AK.shape[0]), BK, CK, DK))
        if accept is not None and not accept(controllers, gamma_b):
            raise InfeasibleError("controller reconstruction",
                                  f"the controller does not achieve gamma = {gamma_b:.6g} a "
                                  f"posteriori (numerical trouble)")
        return controllers, Xs, Y, used, cond

    attempts = [(level, backoff, T) for level in levels for T in frames]
    attempts += [(levels[-1], b, T) for b in _BACKOFF_STEPS if b > backoff for T in frames]
    for level, attempt, T in attempts:
        plants = [_similar(p, T) for p in given]
        shifted = [_shift(p, decay) for p in plants]
        try:
            gamma_s, tau_used, solver = certify(shifted, level, attempt,
                                                not np.array_equal(T, np.eye(p0.n)))
            controllers, Xs, Y, used, cond = controllers_at(plants, shifted, attempt * level,
                                                            gamma_s)
            break
        except (InfeasibleError, SolverError) as exc:
            failure = exc
    else:
        raise failure
    seconds = time.perf_counter() - t0
    Ti = np.linalg.inv(T)
    Xs, Y = [Ti.T @ X @ Ti for X in Xs], T @ Y @ T.T
    return DesignSolution(gamma_opt=gamma_opt, gamma=attempt * level, X=Xs, Y=Y,
                          controllers=controllers, coupling=tau_used, solver=solver,
                          solve_seconds=seconds, coupling_condition=cond,
                          method="projected" if projected else "change of variables",
                          backoff=attempt)


def _balancing(X: np.ndarray, Y: np.ndarray) -> np.ndarray | None:
    """T with T^T X T = T^-1 Y T^-T diagonal (None when X is not positive definite)."""
    try:
        R = np.linalg.cholesky(X).T  # X = R^T R
    except np.linalg.LinAlgError:
        return None
    U, s, _ = np.linalg.svd(R @ Y @ R.T)
    if not s[-1] > 0:
        return None
    return np.linalg.solve(R, U) * s[None, :] ** 0.25


def _similar(p: Partition, T: np.ndarray) -> Partition:
    """The plant in the state coordinates xi, x = T xi."""
    Ti = np.linalg.inv(T)
    return replace(p, A=Ti @ p.A @ T, B1=Ti @ p.B1, B2=Ti @ p.B2, C1=p.C1 @ T, C2=p.C2 @ T)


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


def quadratic_margins(plants: Sequence[Partition], decay: float = 0.0,
                      solvers: Sequence[str] = DEFAULT_SOLVERS,
                      sides: str = "RS") -> tuple[float, float]:
    """Margins t_R, t_S of the gamma-free necessary conditions for a common Y, X.

    ``t_R = min max_g lambda_max(N_g^T (A_g Y + Y A_g^T) N_g)`` over ``Y >= I`` (and t >= -1),
    N_g an orthonormal basis of ker B2_g^T: the Y-side LMIs restricted to z = 0, w = 0, i.e.
    quadratic stabilizability from u. t_S likewise for X with ker C2_g and A_g^T (quadratic
    detectability from y); both for the plants shifted to A + decay I. The conditions are
    homogeneous, so a common Y (X) satisfying the strict LMIs exists iff t_R < 0 (t_S < 0): a
    positive margin proves that the synthesis LMIs are infeasible for every gamma. NaN when the
    solver gives no accurate answer or the side is not in ``sides``.
    """
    n = plants[0].n
    out = []
    for side in ("R", "S"):
        if side not in sides:
            out.append(float("nan"))
            continue
        P, t = cp.Variable((n, n), symmetric=True), cp.Variable()
        cons = [P >> np.eye(n), t >= -1.0]
        for p in plants:
            A = p.A + decay * np.eye(n)
            if side == "R":
                N, M = null_space(p.B2.T), A @ P + P @ A.T
            else:
                N, M = null_space(p.C2), P @ A + A.T @ P
            if N.shape[1]:
                cons.append(lmi_le(N.T @ M @ N - t * np.eye(N.shape[1])))
        try:
            solve(cp.Problem(cp.Minimize(t), cons), "quadratic margin", solvers)
            out.append(float(t.value))
        except (InfeasibleError, SolverError):
            out.append(float("nan"))
    return out[0], out[1]


def _check_quadratic(plants: Sequence[Partition], decay: float, constant_x: bool, what: str,
                     solvers: Sequence[str]) -> None:
    """Raise InfeasibleError when no common Y (or, for ``constant_x``, X) exists."""
    t_r, t_s = quadratic_margins(plants, decay, solvers, "RS" if constant_x else "R")
    failed = []
    if t_r > _MARGIN_TOL:
        failed.append(f"stabilizable from u (margin {t_r:.3g} > 0)")
    if constant_x and t_s > _MARGIN_TOL:
        failed.append(f"detectable from y (margin {t_s:.3g} > 0)")
    if failed:
        raise InfeasibleError(
            what, f"the {len(plants)} plants are not quadratically {' nor '.join(failed)}: no "
            f"common Lyapunov matrix, hence no controller with constant X, Y, exists for any "
            f"gamma (each plant alone may be fine); use fewer or tighter vertices, or a "
            f"parameter-dependent X (rate-bounded synthesis)")


def _shift(p: Partition, decay: float) -> Partition:
    """The plant with A + decay I: an LMI certificate for it proves decay rate ``decay``."""
    return replace(p, A=p.A + decay * np.eye(p.n))


def _controller_variables(p: Partition, X: np.ndarray, Y: np.ndarray,
                          Xdots: Sequence[np.ndarray | None], gamma: float,
                          solvers: Sequence[str]) -> Matrices:
    """Ahat, Bhat, Chat, Dhat for fixed X, Y: in closed form (central gains, explicit Ahat), or,
    when that fails, from the change-of-variables LMI with X and Y fixed
    (:func:`acstudy.synthesis.cov.fixed_lyapunov_variables`)."""
    try:
        Dhat = feedthrough_dhat(p, gamma, solvers)
        Bhat = central_bhat(p, X, Dhat, gamma, Xdots)
        Chat = central_chat(p, Y, Dhat, gamma)
        values = explicit_ahat(p, X, Y, Bhat, Chat, Dhat, gamma), Bhat, Chat, Dhat
        if _lmi_margin(p, X, Y, values, gamma, Xdots) < 0:
            return values
    except InfeasibleError:
        pass
    return fixed_lyapunov_variables(p, X, Y, Xdots, gamma, solvers)


def _lmi_margin(p: Partition, X: np.ndarray, Y: np.ndarray, values: Matrices, gamma: float,
                Xdots: Sequence[np.ndarray | None]) -> float:
    """Largest eigenvalue of the bounded-real LMI matrices at the given controller variables,
    relative to their size (< 0: the reconstruction certifies gamma)."""
    v = ControllerVariables(*(cp.Constant(M) for M in values))
    worst = -np.inf
    for Xdot in Xdots:
        L = np.asarray(hinf_lmi(p, cp.Constant(X), cp.Constant(Y), v, gamma,
                                None if Xdot is None else cp.Constant(Xdot)).value)
        L = (L + L.T) / 2
        worst = max(worst, float(np.linalg.eigvalsh(L)[-1]) / max(1.0, np.abs(L).max()))
    return worst


def _symmetric(value: np.ndarray) -> np.ndarray:
    value = np.asarray(value, dtype=float)
    return (value + value.T) / 2


def _common_factor(Xs: Sequence[np.ndarray], Y: np.ndarray) -> tuple[np.ndarray, float]:
    """Constant M (balanced SVD factor of I - X Y at the mean X) and the worst cond(I - X(p) Y)."""
    n = Y.shape[0]
    _, s, Vt = np.linalg.svd(np.eye(n) - np.mean(Xs, axis=0) @ Y)
    M = Vt.T * np.sqrt(s)[None, :]
    cond = max(float(np.linalg.cond(np.eye(n) - X @ Y)) for X in Xs)
    return M, cond
