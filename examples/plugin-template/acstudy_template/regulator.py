"""Davison's tuning regulator: u = u0 + epsilon G(0)^-1 integral(r - y) dt.

G(0) (tracked outputs x inputs, must be square and invertible) is the steady-state gain of the
plant linearized at the run's operating point (``context.point``). The design (the decoupler
G(0)^-1) is computed once in the factory through ``context.design_cache``, which the runner keys
by the declaration, the operating point and the code; ``reset`` only restarts the state.
"""

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from acstudy import ControllerContext, OperatingPoint, Signal


class RegulatorParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    epsilon: float = Field(0.05, gt=0, description="Integral gain on the decoupled error, 1/s.")


class TuningRegulator:
    def __init__(self, params: RegulatorParams, context: ControllerContext):
        self.epsilon = params.epsilon
        self.context = context
        outputs = [context.signals.index("outputs", name) for name in context.tracked]
        if len(outputs) != len(context.signals.inputs):
            raise ValueError("the tuning regulator needs one tracked output per input")
        if context.point is None:
            raise ValueError("the tuning regulator designs at ControllerContext.point")
        # measurements arrive in context.measured order (the plant's measured outputs)
        self._outputs = [context.measured.index(name) for name in context.tracked]
        self.internal_signals = tuple(Signal(f"z_{name}", "", "integrated error")
                                      for name in context.tracked)

        def design() -> dict[str, np.ndarray]:
            lin = context.plant.linearize(context.point)
            gain = lin.D - lin.C @ np.linalg.solve(lin.A, lin.B)
            return {"decoupler": np.linalg.inv(gain[outputs])}
        self._decoupler = context.design_cache(design)["decoupler"]

    def reset(self, point: OperatingPoint) -> None:
        self._u0 = np.array(point.inputs, dtype=float)
        self._z = np.zeros(len(self._outputs))
        self._error = np.zeros(len(self._outputs))

    def step(self, t, measurements, references):
        self._error = references - measurements[self._outputs]
        self._command = self._u0 + self.epsilon * self._decoupler @ self._z
        return self._command

    def applied(self, inputs) -> None:
        # conditional integration (anti-windup): hold the integrators while an input saturates
        if np.allclose(inputs, self._command, rtol=0, atol=1e-12):
            self._z += self.context.sample_time * self._error

    def internals(self):
        return self._z.copy()
