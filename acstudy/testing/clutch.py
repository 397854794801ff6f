"""A test double for the clutch contract (``acstudy.clutch``): any plant with a clutch that
releases over a declared interval, during which the plant stands still."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from acstudy.protocols import Clutch, OperatingPoint, Plant, Signal

CLUTCH = Signal("clutch", "-", "test clutch: 1 engaged, 0 released")


class ClutchedPlant:
    """``plant`` with a clutch on ``input`` that its simulator releases from ``off`` to ``on``
    (s): while released the state is held (so the outputs at the restart are those at the
    release) and the internal signal ``clutch`` reads 0. Trim and linearization are the
    plant's."""

    def __init__(self, plant: Plant, input: str, off: float, on: float):
        s = plant.signals
        self._plant, self._window = plant, (off, on)
        self.signals = replace(s, internal=s.internal + (CLUTCH,),
                               roles=replace(s.roles, clutch=Clutch(input, CLUTCH.name)))

    def trim(self, targets, disturbances=None) -> OperatingPoint:
        return self._plant.trim(targets, disturbances)

    def linearize(self, point: OperatingPoint):
        return self._plant.linearize(point)

    def simulator(self, sample_time: float) -> "_ClutchedSimulator":
        return _ClutchedSimulator(self._plant.simulator(sample_time), sample_time,
                                  self._window, len(self._plant.signals.internal))


class _ClutchedSimulator:
    def __init__(self, simulator, sample_time: float, window: tuple[float, float],
                 n_internal: int):
        self._sim, self.sample_time, self._window = simulator, sample_time, window
        self._internal = n_internal
        self._k = 0

    def _released(self) -> bool:
        off, on = self._window
        return off <= self._k * self.sample_time + 1e-9 * self.sample_time < on

    def reset(self, point: OperatingPoint) -> None:
        self._sim.reset(point)
        self._k = 0

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        if not self._released():
            self._sim.advance(inputs, disturbances)
        self._k += 1

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        return self._sim.outputs(inputs, disturbances)

    def internals(self) -> np.ndarray:
        own = np.asarray(self._sim.internals(), dtype=float) if self._internal else np.zeros(0)
        return np.r_[own, 0.0 if self._released() else 1.0]

    @property
    def state(self) -> np.ndarray:
        return self._sim.state
