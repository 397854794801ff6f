"""The NMPC's prediction model: a plant's symbolic model (``acstudy.symbolic``) discretized by
Radau IIA collocation, with its derivatives compiled to C once per model structure.

Per shooting interval of length h with the input held, the s stage derivatives V_j solve the
collocation equations G_j = r(X_j, V_j, u, d, theta) = 0 with X_j = x + h sum_l a_jl V_l
(r = M(x) xdot - f, the model's residual); the interval ends at x+ = X_s (Radau IIA: the last
stage is the end point). This is orthogonal collocation on the right Radau points written as
the equivalent implicit Runge-Kutta method: L-stable, order 2 s - 1, so the model's fast
modes (time constants of about 10 ms on the A/C cycle) are damped on intervals of seconds.

``Discretization.linearize`` gives per interval the affine map of (x, u) deviations to the
end state deviation through one Newton step on the stages (the lifted collocation of a
real-time iteration); ``Discretization.simulate`` solves the stages to convergence (the
observer's one-sample prediction) by a simplified Newton iteration: the stage Jacobian is
factored once and reused, over iterations and over calls, while the steps contract (the
residual alone costs about a sixteenth of the residual with its Jacobian on the A/C model).

Compiled (``acstudy.codegen``, cached per machine by a hash of the source): the residual with
its Jacobian in (x, xdot, u) and the outputs with their Jacobian in (x, u), dense, for the
real-time iteration, and the residual alone for the simplified Newton iteration; and the
residual and outputs with their ``jac_`` functions for CasADi's ``external``, so that IPOPT
evaluates them compiled. theta is an input, so every variant of a plant shares the library.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import lapack, lu_factor

from acstudy.codegen import bind, compile_library
from acstudy.symbolic import SymbolicModel

STEM = "acstudy_nmpc"
CONTRACTION = 0.25  # the least shrink per simplified Newton step that keeps the Jacobian


def radau_tableau(stages: int) -> np.ndarray:
    """The Radau IIA matrix A (stages x stages) from the right Radau points c:
    a_jl = int_0^c_j of the Lagrange polynomial l_l on c."""
    c = np.array(ca.collocation_points(stages, "radau"))
    A = np.zeros((stages, stages))
    for l in range(stages):
        others = np.delete(c, l)
        poly = np.poly1d(np.poly(others) / np.prod(c[l] - others))
        integral = np.polyint(poly)
        A[:, l] = integral(c) - integral(0.0)
    return A


def library_functions(model: SymbolicModel) -> list[ca.Function]:
    """The compiled functions: ``acstudy_nmpc_residual`` and ``acstudy_nmpc_outputs`` with
    their ``jac_`` functions (for ``ca.external``), and the dense evaluators
    ``acstudy_nmpc_stage`` (r, dr/d[x, xdot, u]) and ``acstudy_nmpc_output_jac`` (y,
    dy/d[x, u])."""
    nx, nu, nd, nt = (len(model.states), len(model.inputs), len(model.disturbances),
                      len(model.parameters))
    x, v, u = ca.MX.sym("x", nx), ca.MX.sym("xdot", nx), ca.MX.sym("u", nu)
    d, th = ca.MX.sym("d", nd), ca.MX.sym("theta", nt)
    res = ca.Function(f"{STEM}_residual", [x, v, u, d, th], [model.residual(x, v, u, d, th)],
                      ["x", "xdot", "u", "d", "theta"], ["r"])
    out = ca.Function(f"{STEM}_outputs", [x, u, d, th],
                      [model.output_function(x, u, d, th)], ["x", "u", "d", "theta"], ["y"])
    jres, jout = res.jacobian(), out.jacobian()
    r = res(x, v, u, d, th)
    Jx, Jv, Ju, _, _ = jres(x, v, u, d, th, r)
    stage = ca.Function(f"{STEM}_stage", [x, v, u, d, th],
                        [r, ca.densify(ca.horzcat(Jx, Jv, Ju))])
    y = out(x, u, d, th)
    Yx, Yu, _, _ = jout(x, u, d, th, y)
    output_jac = ca.Function(f"{STEM}_output_jac", [x, u, d, th],
                             [y, ca.densify(ca.horzcat(Yx, Yu))])
    return [res, jres, out, jout, stage, output_jac]


@dataclass
class CompiledModel:
    """The compiled evaluators (``bind``) and the CasADi functions for IPOPT (``external``
    on the library, or the symbolic functions where no compiler is found)."""

    stage: object
    output_jac: object
    stage_residual: object
    residual: ca.Function
    outputs: ca.Function


_LIBRARIES: dict[str, tuple] = {}


def _library(key: str, model: SymbolicModel) -> tuple:
    """(functions, library path) of a model structure, once per process."""
    if key not in _LIBRARIES:
        functions = library_functions(model)
        _LIBRARIES[key] = functions, compile_library(functions, STEM)
    return _LIBRARIES[key]


def compiled_model(model: SymbolicModel) -> CompiledModel:
    """The model's compiled library (built on first use, ~5 min on 2 cores; cached)."""
    key = model.residual.serialize() + model.output_function.serialize()
    functions, path = _library(key, model)
    fns = bind([functions[0], *functions[4:]], path)
    if path is None:
        residual, outputs = functions[0], functions[2]
    else:
        residual = ca.external(f"{STEM}_residual", str(path))
        outputs = ca.external(f"{STEM}_outputs", str(path))
    return CompiledModel(fns[f"{STEM}_stage"], fns[f"{STEM}_output_jac"],
                         fns[f"{STEM}_residual"], residual, outputs)


@dataclass
class IntervalLinearization:
    """x+ = x_end + Ax (x - x_ref) + Bu (u - u_ref) to first order; ``V`` the stage
    derivatives after the Newton step for the guess, ``dV`` their sensitivities
    (dV = V - V_guess + SVx dx + SVu du)."""

    x_end: np.ndarray
    Ax: np.ndarray
    Bu: np.ndarray
    V: np.ndarray
    SVx: np.ndarray
    SVu: np.ndarray


class Discretization:
    """Radau IIA collocation of a symbolic model on intervals of ``interval`` s with
    ``stages`` stages, evaluated by the compiled functions (module docstring)."""

    def __init__(self, model: SymbolicModel, compiled: CompiledModel, *, stages: int):
        self.model, self.compiled = model, compiled
        self.stages = stages
        self.A = radau_tableau(stages)
        self.nx, self.nu = len(model.states), len(model.inputs)
        self.theta = np.asarray(model.theta, dtype=float)
        self.scales = np.asarray(model.state_scales, dtype=float)

    def _at_stages(self, fn, x, V, u, d, h):
        """Call ``fn`` (a compiled stage function of (X_j, V_j, u, d, theta)) at each stage
        of V (s x nx), yielding the stage's rows of G after each call."""
        X = x + h * (self.A @ V)
        fn.inputs[2][:], fn.inputs[3][:], fn.inputs[4][:] = u, d, self.theta
        for j in range(self.stages):
            fn.inputs[0][:], fn.inputs[1][:] = X[j], V[j]
            fn()
            yield j, slice(j * self.nx, (j + 1) * self.nx)

    def _stage_system(self, x, V, u, d, h):
        """G (s nx) and its Jacobians G_V, G_x, G_u at the stages V (s x nx)."""
        nx, s, fn = self.nx, self.stages, self.compiled.stage
        G = np.empty(s * nx)
        GV = np.zeros((s * nx, s * nx))
        Gx = np.empty((s * nx, nx))
        Gu = np.empty((s * nx, self.nu))
        for j, rows in self._at_stages(fn, x, V, u, d, h):
            G[rows] = fn.outputs[0]
            J = fn.outputs[1].reshape(nx, 2 * nx + self.nu, order="F")
            Jx, Jv = J[:, :nx], J[:, nx:2 * nx]
            Gx[rows], Gu[rows] = Jx, J[:, 2 * nx:]
            for l in range(s):
                GV[rows, l * nx:(l + 1) * nx] = h * self.A[j, l] * Jx
            GV[rows, j * nx:(j + 1) * nx] += Jv
        return G, GV, Gx, Gu

    def linearize(self, x, V, u, d, h) -> IntervalLinearization:
        """One Newton step on the stages at the guess (x, V, u) and the sensitivities of the
        end state to x and u (implicit function theorem on the linearized stages)."""
        G, GV, Gx, Gu = self._stage_system(x, V, u, d, h)
        lu = np.linalg.solve(GV, np.column_stack([G, Gx, Gu]))
        nx, s = self.nx, self.stages
        step, SVx, SVu = -lu[:, 0], -lu[:, 1:1 + nx], -lu[:, 1 + nx:]
        V_new = V + step.reshape(s, nx)
        hA = h * self.A[-1]
        x_end = x + hA @ V_new
        Ax = np.eye(nx) + sum(hA[l] * SVx[l * nx:(l + 1) * nx] for l in range(s))
        Bu = sum(hA[l] * SVu[l * nx:(l + 1) * nx] for l in range(s))
        return IntervalLinearization(x_end, Ax, Bu, V_new, SVx, SVu)

    def _stage_residuals(self, x, V, u, d, h) -> np.ndarray:
        """G (s nx) at the stages V (s x nx), without its Jacobians."""
        fn = self.compiled.stage_residual
        G = np.empty(self.stages * self.nx)
        for _, rows in self._at_stages(fn, x, V, u, d, h):
            G[rows] = fn.outputs[0]
        return G

    def simulate(self, x, u, d, h, V=None, jacobian=None, *, iterations: int = 12,
                 tolerance: float = 1e-9) -> tuple[np.ndarray, np.ndarray, tuple]:
        """The end state of one interval, its stages and the factored stage Jacobian last
        used, by simplified Newton from ``V`` (default zero) with ``jacobian`` (a previous
        call's, for the same ``h``; default: factored at ``V``), factored afresh at the current
        stages whenever a step shrinks by less than ``CONTRACTION``, and from ``V`` again if
        the given one fails. Converged when a step is below ``tolerance`` of the state scales;
        ValueError if not in ``iterations``."""
        V = np.zeros((self.stages, self.nx)) if V is None else V
        try:
            return self._newton(x, u, d, h, V, jacobian, iterations, tolerance)
        except ValueError:
            if jacobian is None:
                raise
            return self._newton(x, u, d, h, V, None, iterations, tolerance)

    def _newton(self, x, u, d, h, V, jacobian, iterations, tolerance):
        previous = np.inf
        for _ in range(iterations):
            if jacobian is None:
                G, GV, _, _ = self._stage_system(x, V, u, d, h)
                jacobian = lu_factor(GV)
            else:
                G = self._stage_residuals(x, V, u, d, h)
            step = -_lu_solved(jacobian, G).reshape(self.stages, self.nx)
            V = V + step
            size = np.max(np.abs(h * step) / self.scales)
            if size < tolerance:
                return x + h * (self.A[-1] @ V), V, jacobian
            if not np.isfinite(size):
                break
            if size > CONTRACTION * previous:
                jacobian = None
            previous = size
        raise ValueError(f"collocation Newton did not converge in {iterations} iterations "
                         f"(last step {size:.3g} of the scales)")

    def outputs(self, x, u, d) -> tuple[np.ndarray, np.ndarray]:
        """y and dy/d[x, u] (outputs x (nx + nu))."""
        fn = self.compiled.output_jac
        fn.inputs[0][:], fn.inputs[1][:], fn.inputs[2][:], fn.inputs[3][:] = x, u, d, self.theta
        fn()
        ny = len(self.model.outputs)
        return fn.outputs[0].copy(), fn.outputs[1].reshape(ny, self.nx + self.nu, order="F")


def _lu_solved(factored: tuple[np.ndarray, np.ndarray], b: np.ndarray) -> np.ndarray:
    """x of A x = b from ``lu_factor(A)``: LAPACK's getrs called directly, as
    ``scipy.linalg.lu_solve`` calls it, without that wrapper's checks (a tenth of its 26 us
    on a 36 x 36 system); a non-finite b gives a non-finite x, which the Newton iteration
    stops on."""
    lu, piv = factored
    x, info = lapack.dgetrs(lu, piv, b)
    if info:
        raise ValueError(f"LAPACK getrs: illegal value in argument {-info}")
    return x
