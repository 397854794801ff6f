"""Sampled simulation of the cycle with the compiled fixed-step SDIRK3 integrator."""

from __future__ import annotations

import math

import numpy as np

from acstudy import OperatingPoint, PlantError
from acstudy_vcc.codegen import NumericFunction
from acstudy_vcc.parameters import SimulationParams

REFRESH_RATE = 0.2  # refresh the Newton matrix when the Newton contraction rate exceeds this
NOISE_FRACTION = 1e-3  # ... unless the last correction is this far below the tolerance


class FixedStepSimulator:
    """Advances the plant by ``sample_time`` per call (zero-order-hold inputs/disturbances).

    Fast path: ``substeps`` SDIRK3 steps with a reused Newton matrix (refreshed when Newton
    contracts slowly). If a step does not converge it is redone with a fresh Newton matrix, then
    with ``robust_substeps`` smaller steps; if that fails too, PlantError with time and state.
    ``w`` carries the last stage derivative (and the descriptor form's algebraic mass flows).
    """

    def __init__(self, functions: dict[str, NumericFunction], sample_time: float,
                 settings: SimulationParams, initial_algebraic):
        self.sample_time = float(sample_time)
        self._inverse = functions["newton_inverse"]
        self._fast = functions["fast_step"]
        self._robust = functions["robust_step"]
        self._outputs = functions["outputs"]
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
        f.inputs[0][:], f.inputs[1][:], f.inputs[2][:], f.inputs[3][:] = \
            self._x, self._w, inputs, disturbances
        f()
        self._fast.inputs[4][:] = f.outputs[0]
        self._stale = False
        self.newton_refreshes += 1

    def _try(self, step: NumericFunction, inputs, disturbances) -> bool:
        ins = step.inputs
        ins[0][:], ins[1][:], ins[2][:], ins[3][:] = self._x, self._w, inputs, disturbances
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

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        f = self._outputs
        f.inputs[0][:], f.inputs[1][:], f.inputs[2][:] = self._x, inputs, disturbances
        f()
        return f.outputs[0].copy()

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()
