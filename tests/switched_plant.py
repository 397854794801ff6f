"""A test-fixture plant with two linear modes, switching on a threshold with hysteresis.

A tank whose outflow path changes above a level (an overflow weir): level x (m), inflow command
u (m/s), inflow disturbance d (m/s),

    mode "low":   dx/dt = -a_low x + b_low u + d
    mode "high":  dx/dt = -a_high x + b_high u + d

switching low -> high when x rises through ``UP`` and high -> low when it falls through ``DOWN``
(DOWN < UP: hysteresis). One state vector in both modes; the mode is the simulator's discrete
state. Inside a sample the simulator integrates exactly (ZOH, closed-form exponential) to the
crossing instant, switches and goes on, so a switch is placed exactly, not at the sample grid.
Outputs: the level ``x`` (sensed, 0.01 m noise by default) and the outflow ``q = a_mode x``
(not measured). Internal signals: ``mode`` (0 low, 1 high) and ``switches`` (mode changes
inside the last sample).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from acstudy import (Linearization, OperatingPoint, PlantError, PlantSignals, Sensor, Signal,
                     hookimpl)

MODES = ("low", "high")
RATES = {"low": (0.5, 1.0), "high": (1.0, 1.0)}  # (a, b) per mode, 1/s and -
UP, DOWN = 1.2, 0.8  # m

SIGNALS = PlantSignals(
    states=(Signal("x", "m", "level"),),
    inputs=(Signal("u", "m/s", "inflow command", lower=0.0, upper=5.0),),
    disturbances=(Signal("d", "m/s", "inflow disturbance"),),
    outputs=(Signal("x", "m", "level"), Signal("q", "m/s", "outflow")),
    sensors=(Sensor("x", 0.01),),
    modes=MODES,
    internal=(Signal("mode", "-", "0 low, 1 high"),
              Signal("switches", "-", "mode changes inside the last sample")),
)


def _valid(mode: str, x: float) -> bool:
    return x <= UP if mode == "low" else x >= DOWN


class SwitchedTank:
    signals = SIGNALS

    def trim(self, targets: Mapping[str, float], disturbances: Mapping[str, float] | None = None,
             mode: str | None = None) -> OperatingPoint:
        d = float((disturbances or {}).get("d", 0.0))
        (name, value), = targets.items()
        if name not in ("x", "u"):
            raise PlantError(f"trim targets x or u, got {name!r}")
        candidates = MODES if mode is None else (mode,)
        for m in candidates:
            a, b = RATES[m]
            x = value if name == "x" else (b * value + d) / a
            u = (a * x - d) / b if name == "x" else value
            if _valid(m, x):
                return self.point(np.array([x]), np.array([u]), np.array([d]), m)
        raise PlantError(f"no equilibrium with {name} = {value} in mode "
                         f"{mode or 'low or high'}")

    def point(self, state, inputs, disturbances, mode) -> OperatingPoint:
        a = RATES[mode][0]
        return OperatingPoint(SIGNALS, state, inputs, disturbances,
                              np.array([state[0], a * state[0]]), mode)

    def linearize(self, point: OperatingPoint) -> Linearization:
        a, b = RATES[point.mode]
        return Linearization(point, SIGNALS.states, np.array([[-a]]), np.array([[b]]),
                             np.array([[1.0]]), np.array([[1.0], [a]]), np.zeros((2, 1)),
                             np.zeros((2, 1)), mode=point.mode)

    def simulator(self, sample_time: float) -> TankSimulator:
        return TankSimulator(sample_time)


class TankSimulator:
    def __init__(self, sample_time: float):
        self.sample_time = sample_time
        self._x, self.mode, self._switches = 0.0, "low", 0

    def reset(self, point: OperatingPoint) -> None:
        self._x, self.mode, self._switches = float(point.state[0]), point.mode or "low", 0

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        u, d = float(inputs[0]), float(disturbances[0])
        left, self._switches = self.sample_time, 0
        while left > 0:
            a, b = RATES[self.mode]
            target = (b * u + d) / a  # the mode's equilibrium
            threshold = UP if self.mode == "low" else DOWN
            crossing = math.inf  # time to reach the threshold, if the trajectory does
            if (target - threshold) * (self._x - threshold) < 0:
                crossing = math.log((self._x - target) / (threshold - target)) / a
            if crossing >= left:
                self._x = target + (self._x - target) * math.exp(-a * left)
                break
            self._x = threshold
            left -= crossing
            self.mode = "high" if self.mode == "low" else "low"
            self._switches += 1
            if self._switches > 1000:
                raise PlantError("chattering between modes", time=None,
                                 state=np.array([self._x]))

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        return np.array([self._x, RATES[self.mode][0] * self._x])

    def internals(self) -> np.ndarray:
        return np.array([float(MODES.index(self.mode)), float(self._switches)])

    @property
    def state(self) -> np.ndarray:
        return np.array([self._x])


@hookimpl
def acstudy_register_plants(register):
    register("switched-tank", lambda params: SwitchedTank(),
             summary="test fixture: two linear modes with hysteresis")
