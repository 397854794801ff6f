"""Controller "hold": keeps every input at its value at the initial operating point (open loop;
scenarios force the inputs they drive)."""

import numpy as np

from acstudy import ControllerContext, OperatingPoint


class Hold:
    internal_signals = ()

    def __init__(self, params: None, context: ControllerContext):
        self._u = np.zeros(len(context.signals.inputs))

    def reset(self, point: OperatingPoint) -> None:
        self._u = np.array(point.inputs, dtype=float)

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray) -> np.ndarray:
        return self._u.copy()

    def applied(self, inputs: np.ndarray) -> None:
        pass

    def internals(self) -> np.ndarray:
        return np.zeros(0)
