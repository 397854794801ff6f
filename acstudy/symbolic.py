"""Symbolic model capability: a plant's dynamics as CasADi functions, for optimization-based
controllers (nonlinear MPC) and estimators.

A plant that offers it is a ``SymbolicPlant``: ``symbolic_model() -> SymbolicModel``. The model
is implicit, M(x, theta) xdot = f(x, u, d, theta) with M nonsingular (an ODE: M = I is
allowed), in the plant's units and signal order:

- ``residual(x, xdot, u, d, theta) -> r = M xdot - f`` (the form collocation needs);
- ``xdot(x, u, d, theta)``: the explicit right-hand side M^-1 f;
- ``outputs(x, u, d, theta) -> y``: every output of the plant's ``signals.outputs``.

``states``, ``inputs``, ``disturbances``, ``outputs`` are the plant's signals (names, units,
bounds: the inputs' actuator limits); ``state_scales`` typical magnitudes of the states (for
scaling an optimization problem); ``parameters`` the names of theta and ``theta`` their values
at this plant (a variant's values for a variant's plant). ``step`` and ``check_prediction``
compare the model with the plant's simulator over samples.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from acstudy.protocols import OperatingPoint, Signal


@dataclass(frozen=True)
class SymbolicModel:
    """M(x, theta) xdot = f(x, u, d, theta), y = h(x, u, d, theta) as CasADi functions (module
    docstring)."""

    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    disturbances: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    residual: ca.Function
    xdot: ca.Function
    output_function: ca.Function
    state_scales: np.ndarray
    parameters: tuple[str, ...] = ()
    theta: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        nx, nu, nd, nt = (len(self.states), len(self.inputs), len(self.disturbances),
                          len(self.parameters))
        expected = {"residual": (self.residual, (nx, nx, nu, nd, nt), nx),
                    "xdot": (self.xdot, (nx, nu, nd, nt), nx),
                    "output_function": (self.output_function, (nx, nu, nd, nt),
                                        len(self.outputs))}
        for name, (fn, sizes, n_out) in expected.items():
            found = tuple(fn.numel_in(i) for i in range(fn.n_in()))
            if found != sizes or fn.numel_out(0) != n_out:
                raise ValueError(f"SymbolicModel.{name}: inputs of sizes {found} -> "
                                 f"{fn.numel_out(0)}, expected {sizes} -> {n_out}")
        if np.shape(self.theta) != (nt,) or np.shape(self.state_scales) != (nx,):
            raise ValueError(f"SymbolicModel: theta needs {nt} values and state_scales {nx}")

    def step(self, state: np.ndarray, inputs: np.ndarray, disturbances: np.ndarray,
             duration: float, *, rtol: float = 1e-10, atol: float = 1e-10) -> np.ndarray:
        """The state after ``duration`` s with inputs and disturbances held, by CasADi's
        "cvodes" (BDF, variable order and step) on ``xdot``."""
        x = ca.MX.sym("x", len(self.states))
        p = ca.MX.sym("p", len(self.inputs) + len(self.disturbances))
        nu = len(self.inputs)
        ode = {"x": x, "p": p, "ode": self.xdot(x, p[:nu], p[nu:], self.theta)}
        solver = ca.integrator("step", "cvodes", ode, 0.0, duration,
                               {"reltol": rtol, "abstol": atol})
        out = solver(x0=state, p=np.concatenate([inputs, disturbances]))
        return np.asarray(out["xf"], dtype=float).ravel()

    def outputs_at(self, state: np.ndarray, inputs: np.ndarray,
                   disturbances: np.ndarray) -> np.ndarray:
        """The outputs y at a state (numbers)."""
        return np.asarray(self.output_function(state, inputs, disturbances, self.theta),
                          dtype=float).ravel()


@runtime_checkable
class SymbolicPlant(Protocol):
    """A plant with a symbolic model (module docstring)."""

    def symbolic_model(self) -> SymbolicModel: ...


def check_prediction(plant, point: OperatingPoint, inputs: np.ndarray, *, sample_time: float,
                     steps: int) -> float:
    """Largest deviation of the symbolic model's prediction from the plant's simulator over
    ``steps`` samples from ``point`` with ``inputs`` and the point's disturbances held, each
    output relative to its value at the point (max(|y|, 1)): the model is integrated from the
    plant's state at every sample (one-step prediction)."""
    model = plant.symbolic_model()
    sim = plant.simulator(sample_time)
    sim.reset(point)
    worst = 0.0
    scale = np.maximum(np.abs(point.outputs), 1.0)
    for _ in range(steps):
        start = np.array(sim.state, dtype=float)
        predicted = model.step(start, inputs, point.disturbances, sample_time)
        sim.advance(inputs, point.disturbances)
        y_plant = np.asarray(sim.outputs(inputs, point.disturbances), dtype=float)
        y_model = model.outputs_at(predicted, inputs, point.disturbances)
        worst = max(worst, float(np.max(np.abs(y_model - y_plant) / scale)))
    return worst
