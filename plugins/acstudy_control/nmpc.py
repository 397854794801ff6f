"""Controller "nmpc": nonlinear model predictive control on the plant's symbolic model.

The plant must offer ``acstudy.symbolic.SymbolicPlant`` ("vcc-mbm" does). The problem
(:mod:`acstudy_control.nmpc_ocp`): tracking of the referenced outputs with input-move
weights over a horizon of Radau IIA collocation intervals (:mod:`acstudy_control.nmpc_model`),
actuator bounds and rate limits (default: the plant's slews), soft lower bounds on outputs
(SH >= 2 K) with an exact L1 penalty. Solved every ``solve_every`` samples (default every
sample; in between the plan's first input is held, as the plan itself holds it over its first
interval), from the previous plan shifted by the samples since, by a real-time iteration (one
Gauss-Newton QP: qpOASES or OSQP) or by IPOPT. A failed solve (solver status, non-finite
values) applies the shifted previous plan and is counted.

Offset-free: the model's state is predicted one sample with the inputs applied (the
collocation integrator at the sample time, disturbances at the operating point's), and per
measured tracked or bounded output an integrating output disturbance d = y_meas - y_model is
estimated by a first-order filter (``disturbance_filter`` time constants) and added to the
predictions over the horizon: at steady state the measured outputs meet their references.

Internal signals: ``solve_time`` and ``solve_cpu`` (s, wall and CPU time of the solve; 0 at a
sample without one), ``iterations`` (QP or IPOPT iterations), ``status`` (0 solved, 1 failed: the shifted plan
applied), ``failures`` (count since reset), ``slack`` (largest soft-bound violation in the
plan, output unit) and the disturbance estimates ``d_<output>``.
"""

from __future__ import annotations

import time

import numpy as np

from acstudy import ControllerContext, OperatingPoint, Signal
from acstudy.symbolic import SymbolicPlant
from acstudy_control.nmpc_model import Discretization, compiled_model
from acstudy_control.nmpc_ocp import IpoptSolver, Plan, Problem, RtiSolver, shifted
from acstudy_control.nmpc_params import NmpcParams


def problem_of(params: NmpcParams, model, tracked: tuple[str, ...], sample_time: float,
               disturbances: np.ndarray, slews: dict[str, float]) -> Problem:
    """The OCP data of ``params`` on ``model`` (a ``SymbolicModel``), tracked outputs in the
    order of ``tracked``; ValueError naming the key for a mismatch."""
    outputs = [s.name for s in model.outputs]
    inputs = [s.name for s in model.inputs]
    if set(params.tracking) != set(tracked):
        raise ValueError(f"nmpc: params.tracking names {sorted(params.tracking)}, the "
                         f"scenario tracks {sorted(tracked)}: give one scale per tracked output")
    missing = set(inputs) - set(params.moves)
    if missing:
        raise ValueError(f"nmpc: params.moves lacks a scale for the inputs {sorted(missing)}")
    N = int(round(params.horizon / params.interval))
    rates = np.array([params.rate_limits.get(n, slews.get(n, np.inf)) for n in inputs])
    bounds = list(params.soft_bounds.items())
    return Problem(
        intervals=N, interval=params.interval, sample_time=sample_time, stages=params.stages,
        tracked=np.array([outputs.index(n) for n in tracked], dtype=int),
        tracking_scales=np.array([params.tracking[n] for n in tracked]),
        move_scales=np.array([params.moves[n] for n in inputs]),
        lower=np.array([s.lower for s in model.inputs]),
        upper=np.array([s.upper for s in model.inputs]), rates=rates,
        bounded=np.array([outputs.index(n) for n, _ in bounds], dtype=int),
        bound_lower=np.array([b.lower for _, b in bounds]),
        penalties=np.array([b.penalty for _, b in bounds]),
        disturbances=np.asarray(disturbances, dtype=float))


class Nmpc:
    """Nonlinear MPC (module docstring)."""

    def __init__(self, params: NmpcParams, context: ControllerContext):
        plant = context.plant
        if not isinstance(plant, SymbolicPlant):
            raise ValueError(f"nmpc needs a plant with a symbolic model (symbolic_model()); "
                             f"{type(plant).__name__} has none")
        if params.interval < context.sample_time - 1e-12:
            raise ValueError(f"nmpc: params.interval ({params.interval} s) is shorter than "
                             f"the sample time ({context.sample_time} s)")
        if params.solve_every * context.sample_time > params.interval + 1e-12:
            raise ValueError(f"nmpc: params.solve_every ({params.solve_every} samples of "
                             f"{context.sample_time} s) is longer than one interval "
                             f"({params.interval} s): the plan's first input would be held "
                             "past its interval")
        self.params, self.ts = params, context.sample_time
        model = plant.symbolic_model()
        point = context.point
        if point is None:
            raise ValueError("nmpc designs at the run's operating point: the context has none")
        self.problem = problem_of(params, model, context.tracked, context.sample_time,
                                  point.disturbances, context.signals.slew_limits())
        compiled = compiled_model(model)
        self.disc = Discretization(model, compiled, stages=params.stages)
        if params.solver == "rti":
            self.solver = RtiSolver(self.problem, self.disc, params.qp_solver)
        else:
            self.solver = IpoptSolver(self.problem, compiled.residual, compiled.outputs,
                                      model.theta, model.state_scales,
                                      {"max_iter": params.ipopt.max_iter,
                                       "tol": params.ipopt.tol,
                                       "hessian_approximation": params.ipopt.hessian})
        names = [s.name for s in model.outputs]
        self._estimated = [n for n in params.disturbance_filter if n in context.measured]
        self._out_index = np.array([names.index(n) for n in self._estimated], dtype=int)
        self._meas_index = np.array([context.measured.index(n) for n in self._estimated],
                                    dtype=int)
        self._gain = np.array([1 - np.exp(-self.ts / params.disturbance_filter[n])
                               for n in self._estimated])
        self.preview = int(round(params.horizon / self.ts)) if params.preview else 0
        self._nodes = np.array([int(round((k + 1) * params.interval / self.ts)) - 1
                                for k in range(self.problem.intervals)])
        self.internal_signals = (
            Signal("solve_time", "s", "wall time of the sample's solve"),
            Signal("solve_cpu", "s", "CPU time of the sample's solve (this process)"),
            Signal("iterations", "-", "QP or IPOPT iterations of the sample's solve"),
            Signal("status", "-", "0 solved, 1 failed (shifted previous plan applied)"),
            Signal("failures", "-", "failed solves since reset"),
            Signal("slack", "-", "largest soft-bound violation in the plan, output unit"),
            *(Signal(f"d_{n}", model.outputs[names.index(n)].unit,
                     f"output-disturbance estimate of {n}") for n in self._estimated))
        self.reset(point)

    def reset(self, point: OperatingPoint) -> None:
        self._x = np.array(point.state, dtype=float)
        self._V = self._jacobian = None
        self._u = np.array(point.inputs, dtype=float)
        self._d_hat = np.zeros(len(self.disc.model.outputs))
        self._plan = Plan.steady(self.problem, self._x, self._u)
        self._started = self._planned = False
        self._since = 0  # samples since the last solve
        self._failures = 0
        self.solver.reset()
        self._last = (0.0, 0.0, 0.0, 0.0, 0.0)

    def _estimate(self, measurements: np.ndarray) -> None:
        """Predict the model one sample with the applied inputs (not at the first sample),
        then filter the output disturbances."""
        d = self.problem.disturbances
        if self._started:
            self._x, self._V, self._jacobian = self.disc.simulate(
                self._x, self._u, d, self.ts, self._V, self._jacobian)
        y, _ = self.disc.outputs(self._x, self._u, d)
        i, m = self._out_index, self._meas_index
        self._d_hat[i] += self._gain * (measurements[m] - y[i] - self._d_hat[i])
        self._started = True

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray, *,
             preview: np.ndarray | None = None) -> np.ndarray:
        self._estimate(np.asarray(measurements, dtype=float))
        if self._planned and self._since < self.params.solve_every:
            self._since += 1
            self._last = (0.0, 0.0, 0.0, 0.0, self._last[4])
            return np.clip(self._plan.U[0], self.problem.lower, self.problem.upper).copy()
        if preview is not None and len(preview):
            rows = np.asarray(preview)[np.clip(self._nodes, 0, len(preview) - 1)]
        else:
            rows = np.tile(references, (self.problem.intervals, 1))
        guess = shifted(self._plan, self._since * self.ts / self.params.interval) \
            if self._planned else self._plan
        begun, begun_cpu = time.perf_counter(), time.process_time()
        try:
            outcome = self.solver.step(guess, self._x, self._u, rows, self._d_hat)
            ok = outcome.success
        except (RuntimeError, ValueError, np.linalg.LinAlgError):
            outcome, ok = None, False
        elapsed, cpu = time.perf_counter() - begun, time.process_time() - begun_cpu
        if ok:
            self._plan = outcome.plan
        else:
            self._failures += 1
            self._plan = guess
        self._planned, self._since = True, 1
        slack = float(self._plan.E.max()) if self._plan.E.size else 0.0
        self._last = (elapsed, cpu, float(outcome.iterations if outcome else 0),
                      0.0 if ok else 1.0, slack)
        return np.clip(self._plan.U[0], self.problem.lower, self.problem.upper).copy()

    def applied(self, inputs: np.ndarray) -> None:
        self._u = np.array(inputs, dtype=float)

    def internals(self) -> np.ndarray:
        elapsed, cpu, iterations, status, slack = self._last
        return np.array([elapsed, cpu, iterations, status, float(self._failures), slack,
                         *self._d_hat[self._out_index]])


def make_nmpc(params: NmpcParams, context: ControllerContext) -> Nmpc:
    return Nmpc(params, context)
