"""A test-fixture plant with an input dead time, linearized by a first-order Pade approximant.

A first-order lag with gain ``K`` and time constant ``TAU`` (s) driven by the input delayed by
``DEAD_TIME`` (s), and a disturbance d entering without delay:

    TAU dy/dt = -y + K u(t - DEAD_TIME) + d

The simulator integrates it exactly for inputs held over each sample (the dead time a whole
number of samples: it keeps the inputs of the last DEAD_TIME / h samples, those before t = 0
being the operating point's). The linearization replaces the delay by the Pade approximant
e^(-theta s) ~ (1 - theta s / 2) / (1 + theta s / 2), state w: u_delayed = 2 w - u,
dw/dt = (2 / theta) (u - w). Over one sample shorter than the dead time the plant has not
responded yet while the approximant already moves the other way, so the linearization holds
only over a longer horizon: ``declare_horizon`` (the default) states the window where it does.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping

import numpy as np

from acstudy import Linearization, OperatingPoint, PlantError, PlantSignals, Signal

K, TAU, DEAD_TIME = 2.0, 5.0, 0.5  # -, s, s
#: where the Pade step response matches the delayed one: from two dead times to four time
#: constants, s (measured: 0.2 % of the response's peak there; 1.4 % from t = 0.5 s)
HORIZON = (2 * DEAD_TIME, 4 * TAU)

SIGNALS = PlantSignals(
    states=(Signal("y", "K"),),
    inputs=(Signal("u", "W", lower=-10.0, upper=10.0),),
    disturbances=(Signal("d", "K"),),
    outputs=(Signal("y", "K"),))


class DeadTimeSimulator:
    def __init__(self, sample_time: float):
        delay = DEAD_TIME / sample_time
        if abs(delay - round(delay)) > 1e-9:
            raise PlantError(f"the dead time {DEAD_TIME} s is not a whole number of samples "
                             f"of {sample_time} s")
        self.sample_time = sample_time
        self._delay = round(delay)
        self._a = math.exp(-sample_time / TAU)
        self._y = 0.0
        self._past: deque[float] = deque()

    def reset(self, point: OperatingPoint) -> None:
        self._y = float(point.state[0])
        self._past = deque([float(point.inputs[0])] * self._delay)

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        self._past.append(float(inputs[0]))
        delayed = self._past.popleft()
        target = K * delayed + float(disturbances[0])
        self._y = self._a * self._y + (1 - self._a) * target

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        return np.array([self._y])

    @property
    def state(self) -> np.ndarray:
        return np.array([self._y])


class DeadTimePlant:
    """The plant; ``declare_horizon=False`` gives the same Pade linearization without
    declaring where it holds (as if it were the exact Jacobian)."""

    signals = SIGNALS

    def __init__(self, declare_horizon: bool = True):
        self.declare_horizon = declare_horizon

    def trim(self, targets: Mapping[str, float],
             disturbances: Mapping[str, float] | None = None) -> OperatingPoint:
        if set(targets) - {"u", "y"} or len(targets) != 1:
            raise PlantError(f"trim needs one target, u or y; got {sorted(targets)}")
        d = float((disturbances or {}).get("d", 0.0))
        u = targets["u"] if "u" in targets else (targets["y"] - d) / K
        y = K * u + d
        return OperatingPoint(SIGNALS, np.array([y]), np.array([float(u)]), np.array([d]),
                              np.array([y]))

    def linearize(self, point: OperatingPoint) -> Linearization:
        p = 2.0 / DEAD_TIME
        A = np.array([[-1.0 / TAU, 2 * K / TAU], [0.0, -p]])
        B = np.array([[-K / TAU], [p]])
        Bd = np.array([[1.0 / TAU], [0.0]])
        return Linearization(point, (Signal("y", "K"), Signal("w", "W", "Pade state")), A, B,
                             Bd, np.array([[1.0, 0.0]]), np.zeros((1, 1)), np.zeros((1, 1)),
                             horizon=HORIZON if self.declare_horizon else None)

    def simulator(self, sample_time: float) -> DeadTimeSimulator:
        return DeadTimeSimulator(sample_time)
