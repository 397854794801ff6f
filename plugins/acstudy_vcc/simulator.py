"""Sampled simulation of the cycle with the compiled fixed-step integrators
(``acstudy_vcc.integrator``): ``ExponentialSimulator`` (the vcc plants) and
``FixedStepSimulator`` (SDIRK3 alone).

Parametric plants: the compiled functions' argument d is [d; theta] (``cycle.build_cycle``);
a simulator given ``parameters`` = theta writes them once into the tail of every d buffer (and
into the theta argument of ``charge`` and ``charge_projection``, ``integrator`` module
docstring) and the disturbances of each sample into the head, so a variant's simulator is the
shared compiled code with its own buffers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from acstudy import OperatingPoint, PlantError
from acstudy.codegen import NumericFunction
from acstudy_vcc.integrator import phi_products
from acstudy_vcc.parameters import SimulationParams

REFRESH_RATE = 0.2  # refresh the Newton matrix when the Newton contraction rate exceeds this
NOISE_FRACTION = 1e-3  # ... unless the last correction is this far below the tolerance
STALE_RATE = 0.2  # exponential scheme: refresh L when h |N(a) - N(x)| / |a - x| exceeds this
FAILED_RATE = 1.0  # ... and redo the sample when it exceeds this (N too stiff for the step)


def finite(x: np.ndarray) -> bool:
    """Every entry of x finite (a sum of Python floats: several times cheaper than numpy's sum
    on a short vector)."""
    return math.isfinite(sum(x.tolist()))


def accepted(step_outputs) -> bool:
    """An exponential step's outputs (x_next, w, rate, ...) are usable: the rate at most
    ``FAILED_RATE`` and the state finite."""
    return step_outputs[2][0] <= FAILED_RATE and finite(step_outputs[0])


def disturbance_views(parameters: Sequence[float], functions) -> list[np.ndarray]:
    """For each (function, index of its argument d): theta = ``parameters`` written into the
    tail of that input buffer, the view of its head (where the disturbances go)."""
    theta = np.asarray(parameters, dtype=float).ravel()
    views = []
    for f, i in functions:
        buffer = f.inputs[i]
        nd = buffer.size - theta.size
        buffer[nd:] = theta
        views.append(buffer[:nd])
    return views


def parameter_inputs(parameters: Sequence[float], functions) -> None:
    """theta (its last entries) into the last argument of each (function, number of its
    arguments without theta) that has one more (``integrator``: charge, charge_projection)."""
    theta = np.asarray(parameters, dtype=float).ravel()
    for f, n in functions:
        if len(f.inputs) > n:
            buffer = f.inputs[-1]
            buffer[:] = theta[theta.size - buffer.size:]


class _SampledState:
    """The compiled ``outputs`` function at the simulator's state ``_x``."""

    _x: np.ndarray
    _outputs: NumericFunction
    _d_outputs: np.ndarray

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        f = self._outputs
        f.inputs[0][:], f.inputs[1][:], self._d_outputs[:] = self._x, inputs, disturbances
        f()
        return f.outputs[0].copy()

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()


class FixedStepSimulator(_SampledState):
    """Advances the plant by ``sample_time`` per call (zero-order-hold inputs/disturbances).

    Fast path: ``substeps`` SDIRK3 steps with a reused Newton matrix (refreshed when Newton
    contracts slowly). If a step does not converge it is redone with a fresh Newton matrix, then
    with ``robust_substeps`` smaller steps; if that fails too, PlantError with time and state.
    ``w`` carries the last stage derivative (and the descriptor form's algebraic mass flows).
    """

    def __init__(self, functions: dict[str, NumericFunction], sample_time: float,
                 settings: SimulationParams, initial_algebraic, *,
                 parameters: Sequence[float] = ()):
        self.sample_time = float(sample_time)
        self._inverse = functions["newton_inverse"]
        self._fast = functions["fast_step"]
        self._robust = functions["robust_step"]
        self._outputs = functions["outputs"]
        self._d_inverse, self._d_fast, self._d_robust, self._d_outputs = \
            disturbance_views(parameters, ((self._inverse, 3), (self._fast, 3),
                                           (self._robust, 3), (self._outputs, 2)))
        self._tolerance = settings.residual_tolerance
        self._initial_algebraic = initial_algebraic
        self._nx = self._outputs.inputs[0].size
        self._x = np.zeros(self._nx)
        self._w = np.zeros(self._fast.inputs[1].size)
        self._stale = True
        self.time = 0.0
        self.newton_refreshes = 0
        self.robust_steps = 0

    def reset(self, point: OperatingPoint) -> None:
        self._x = np.array(point.state, dtype=float)
        self._w = np.zeros_like(self._w)
        self._w[self._nx:] = self._initial_algebraic(point)
        self._stale = True
        self.time = 0.0

    def _refresh(self, inputs, disturbances) -> None:
        f = self._inverse
        f.inputs[0][:], f.inputs[1][:], f.inputs[2][:], self._d_inverse[:] = \
            self._x, self._w, inputs, disturbances
        f()
        self._fast.inputs[4][:] = f.outputs[0]
        self._stale = False
        self.newton_refreshes += 1

    def _try(self, step: NumericFunction, inputs, disturbances) -> bool:
        ins = step.inputs
        ins[0][:], ins[1][:], ins[2][:] = self._x, self._w, inputs
        (self._d_fast if step is self._fast else self._d_robust)[:] = disturbances
        step()
        out = step.outputs
        correction, rate = out[2][0], out[3][0]
        if not (correction <= self._tolerance and math.isfinite(out[0].sum())):
            return False
        self._x[:] = out[0]
        self._w[:] = out[1]
        if rate > REFRESH_RATE and correction > NOISE_FRACTION * self._tolerance:
            self._stale = True
        return True

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        if self._stale:
            self._refresh(inputs, disturbances)
        if not self._try(self._fast, inputs, disturbances):
            self._refresh(inputs, disturbances)
            if not self._try(self._fast, inputs, disturbances):
                self.robust_steps += 1
                if not self._try(self._robust, inputs, disturbances):
                    raise PlantError(
                        f"integration failed over t = {self.time:g}-"
                        f"{self.time + self.sample_time:g} s (Newton did not converge: a zone "
                        f"may be vanishing) with inputs {np.round(inputs, 4).tolist()} and "
                        f"disturbances {np.round(disturbances, 4).tolist()}",
                        time=self.time, state=self._x.copy())
                self._stale = True
        self.time += self.sample_time


class ExponentialSimulator(_SampledState):
    """Advances the plant by ``sample_time`` per call (zero-order-hold inputs/disturbances) with
    the charge-projected exponential scheme (``exponential_functions``).

    L = dg/dx is reused across samples and refreshed (with its phi products, ``phi(h L)`` ->
    (phi_1, phi_2)) when the step's ``rate`` exceeds ``stale_rate``; a sample whose rate exceeds
    ``FAILED_RATE`` or whose state is not finite is redone with a fresh L, then (while
    ``robust``) by the SDIRK3 ``robust_step`` (projected onto the charge too); if that fails,
    PlantError with time and state. The charge M0 is the one of the state given to ``reset``
    (or the charge given there), so it is kept over the whole run, not from sample to sample.
    ``step_outputs()``: the compiled step's outputs where the last sample ended with it.
    ``outputs_in_step``: the step's last output is
    y = outputs(x_next, u, d), which ``outputs`` returns without a call when asked with the
    step's own inputs and disturbances (the usual case: the disturbances seldom change).
    Otherwise the same constructor and methods as ``FixedStepSimulator`` (``parameters``: the
    plant's theta, module docstring).
    """

    def __init__(self, functions: dict[str, NumericFunction], sample_time: float,
                 settings: SimulationParams, initial_algebraic, *,
                 outputs_in_step: bool = False, parameters: Sequence[float] = (),
                 phi=phi_products, stale_rate: float = STALE_RATE, robust: bool = True):
        self.sample_time = float(sample_time)
        self._phi, self._stale_rate, self.robust = phi, stale_rate, robust
        self._jacobian = functions["rate_jacobian"]
        self._step = functions["exponential_step"]
        self._project = functions["charge_projection"]
        self._charge = functions["charge"]
        self._robust = functions["robust_step"]
        self._outputs = functions["outputs"]
        self._d_jacobian, self._d_step, self._d_robust, self._d_outputs = \
            disturbance_views(parameters, ((self._jacobian, 2), (self._step, 2),
                                           (self._robust, 3), (self._outputs, 2)))
        parameter_inputs(parameters, ((self._charge, 1), (self._project, 2)))
        self._tolerance = settings.residual_tolerance
        self._nx = self._outputs.inputs[0].size
        self._x = self._step.inputs[0]  # the state is the step's input buffer (no copy per try)
        self._w = np.zeros(self._robust.inputs[1].size)
        self._y = self._step.outputs[-1] if outputs_in_step else None
        self._y_at_state = False  # _y holds the outputs at the state (the last step's end)
        self._exponential = False  # the last sample ended with the exponential step
        self._stale = True
        self.time = 0.0
        self.newton_refreshes = 0  # refreshes of L (the name FixedStepSimulator reports)
        self.robust_steps = 0

    def reset(self, point: OperatingPoint, charge: float | None = None) -> None:
        """Start from ``point``; ``charge`` (kg): the one every sample is projected onto (e.g. a
        run's across switches), else the point's."""
        self._x[:] = point.state
        if charge is None:
            f = self._charge
            f.inputs[0][:] = self._x
            f()
            charge = f.outputs[0][0]
        self._step.inputs[6][0] = self._project.inputs[1][0] = charge
        self._y_at_state = self._exponential = False
        self._stale = True
        self.time = 0.0

    @property
    def charge(self) -> float:
        """The charge every sample is projected onto (kg, from the state given to reset)."""
        return float(self._step.inputs[6][0])

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        if self._y_at_state:
            ins = self._step.inputs
            if (np.asarray(disturbances).tolist() == self._d_step.tolist()
                    and np.asarray(inputs).tolist() == ins[1].tolist()):
                return self._y.copy()
        return super().outputs(inputs, disturbances)

    def _refresh(self, inputs, disturbances) -> None:
        f = self._jacobian
        f.inputs[0][:], f.inputs[1][:], self._d_jacobian[:] = self._x, inputs, disturbances
        f()
        step = self._step.inputs
        step[3][:] = f.outputs[0]
        phi1, phi2 = self._phi(f.outputs[0].reshape(self._nx, self._nx, order="F"))
        step[4][:], step[5][:] = phi1.ravel(order="F"), phi2.ravel(order="F")
        self._stale = False
        self.newton_refreshes += 1

    def step_outputs(self) -> list[np.ndarray] | None:
        """The compiled exponential step's outputs (buffers) where the last sample ended with
        that step (not after ``reset`` nor the SDIRK3 fallback), else None."""
        return self._step.outputs if self._exponential else None

    def _try(self, inputs, disturbances) -> bool:
        step = self._step
        step.inputs[1][:], self._d_step[:] = inputs, disturbances
        step()
        out = step.outputs
        if not accepted(out):
            self._y_at_state = self._exponential = False  # the step's y is not the state's
            return False
        self._x[:] = out[0]
        self._w[:] = out[1]
        self._y_at_state, self._exponential = self._y is not None, True
        if out[2][0] > self._stale_rate:
            self._stale = True
        return True

    def _try_robust(self, inputs, disturbances) -> bool:
        self._y_at_state = self._exponential = False
        if not self.robust:
            return False
        f = self._robust
        f.inputs[0][:], f.inputs[1][:], f.inputs[2][:], self._d_robust[:] = \
            self._x, self._w, inputs, disturbances
        f()
        x_next, correction = f.outputs[0], f.outputs[2][0]
        if not (correction <= self._tolerance and math.isfinite(x_next.sum())):
            return False
        p = self._project
        p.inputs[0][:] = x_next
        p()
        if not math.isfinite(p.outputs[0].sum()):
            return False
        self._x[:] = p.outputs[0]
        self._w[:] = f.outputs[1]
        return True

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        if self._stale:
            self._refresh(inputs, disturbances)
        if not self._try(inputs, disturbances):
            self._refresh(inputs, disturbances)
            if not self._try(inputs, disturbances):
                self.robust_steps += 1
                if not self._try_robust(inputs, disturbances):
                    raise PlantError(
                        f"integration failed over t = {self.time:g}-"
                        f"{self.time + self.sample_time:g} s (the step is far from linear and "
                        f"Newton did not converge: a zone may be vanishing) with inputs "
                        f"{np.round(inputs, 4).tolist()} and disturbances "
                        f"{np.round(disturbances, 4).tolist()}",
                        time=self.time, state=self._x.copy())
                self._stale = True
        self.time += self.sample_time
