"""What a run measures: the sensed plant outputs with their noise, and the measurements derived
from them (e.g. superheat from a pressure and a temperature sensor).

The measurement vector that controllers and estimators receive is the sensed outputs (each plus
its sensor's constant bias and white Gaussian noise of its standard deviation) followed by every
derived measurement whose sources are all sensed (computed from the noisy readings). Metrics and
traces see every true output regardless.

Sensor lag: a sensor with a time constant T > 0 (``Sensor.time_constant``) reads the state s of
a first-order lag T ds/dt = y - s of the true output y, bias and noise added after it. Over the
sample interval (t_{k-1}, t_k] y is taken as its sampled value y_k, the loop's convention for the
outputs logged at t_k (they carry the inputs held over that interval), so the lag is
discretized exactly for it: s_k = y_k + exp(-Ts/T) (s_{k-1} - y_k). A step of the true output
then reads 1 - exp(-t/T) at the samples, t from the step; T -> 0 gives s_k = y_k. The sensor
starts in equilibrium with the first true output it reads (a run starts at a trimmed point).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from acstudy.protocols import PlantSignals


class MeasurementError(ValueError):
    """A measured list or noise table that the plant's sensors cannot provide."""


class Measurements:
    """The measurement model of a run.

    sensed: the outputs read directly (default: the plant's declared sensors, or every output
    when it declares none); noise_std: output -> standard deviation (output unit) overriding the
    sensor's default; bias: sensed output -> constant additive bias (output unit); sample_time:
    s, the interval between two calls of ``values``, for the declared sensor lags (None: the
    readings do not lag, e.g. for the noise tables alone). ``names``: the measurement vector's
    names; ``noise_std``: per sensed output; ``time_constants``: per sensed output, s (0: none).
    """

    def __init__(self, signals: PlantSignals, sensed: Sequence[str] | None = None,
                 noise_std: Mapping[str, float] | None = None,
                 bias: Mapping[str, float] | None = None, sample_time: float | None = None):
        outputs = signals.names("outputs")
        defaults = {s.output: s.noise_std for s in signals.sensors}
        if sensed is None:
            sensed = tuple(defaults) or outputs
        unknown = [name for name in sensed if name not in outputs]
        if unknown:
            raise MeasurementError(f"the plant has no output {', '.join(map(repr, unknown))} "
                                   f"(it has: {', '.join(outputs)})")
        self.sensed = tuple(sensed)
        derived = [d for d in signals.derived
                   if d.output not in self.sensed and all(s in self.sensed for s in d.sources)]
        self.derived = tuple(derived)
        noise_std = dict(noise_std or {})
        not_sensed = [name for name in noise_std if name not in self.sensed]
        if not_sensed:
            computed = {d.output: d.sources for d in derived}
            hints = [f"{n} is computed from {', '.join(computed[n])}: give their noise"
                     if n in computed else f"{n} is not measured" for n in not_sensed]
            raise MeasurementError("; ".join(hints))
        self.noise_std = np.array([noise_std.get(name, defaults.get(name, 0.0))
                                   for name in self.sensed])
        bias = dict(bias or {})
        unbiased = [name for name in bias if name not in self.sensed]
        if unbiased:
            raise MeasurementError(f"bias on {', '.join(unbiased)}, which is not sensed "
                                   f"(sensed: {', '.join(self.sensed)})")
        self._bias = [float(bias.get(name, 0.0)) for name in self.sensed]
        self.names = self.sensed + tuple(d.output for d in derived)
        self._index = np.array([outputs.index(name) for name in self.sensed], dtype=int)
        self._positions = self._index.tolist()
        self._derived = [(d.compute, [self.sensed.index(s) for s in d.sources])
                         for d in derived]
        lags = signals.sensor_time_constants()
        self.time_constants = tuple(lags.get(name, 0.0) for name in self.sensed)
        # (position in the sensed vector, position in the outputs, exp(-Ts/T)) of each lag
        self._lags = [] if sample_time is None else [
            (j, i, math.exp(-sample_time / T))
            for j, (i, T) in enumerate(zip(self._positions, self.time_constants)) if T > 0]
        self._lag_state: list[float] | None = None

    def reset(self) -> None:
        """Forget the sensor lags' state: the next reading starts in equilibrium."""
        self._lag_state = None

    def __call__(self, outputs: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """The measurement vector from the true outputs and this sample's sensor noise."""
        values, noise = np.asarray(outputs, dtype=float).tolist(), np.asarray(noise).tolist()
        if len(noise) != len(self.sensed):
            raise ValueError(f"noise has {len(noise)} values, expected one per sensed output "
                             f"({', '.join(self.sensed)})")
        return np.array(self.values(values, noise), dtype=float)

    def values(self, outputs: list[float], noise: list[float]) -> list[float]:
        """``__call__`` on lists (every output; one noise value per sensed output, unchecked):
        the simulation loop's per-sample path, scalar code since the vectors are short. With
        sensor lags, one call per sample advances them."""
        if self._lags:
            measured = [y + b + e for y, b, e in zip(self._lagged(outputs), self._bias, noise)]
        else:
            measured = [outputs[i] + b + e for i, b, e in zip(self._positions, self._bias,
                                                               noise)]
        for compute, sources in self._derived:
            measured.append(compute(*[measured[i] for i in sources]))
        return measured

    def _lagged(self, outputs: list[float]) -> list[float]:
        """The sensed outputs with each lagged sensor's state in place of its true output,
        advanced by one sample."""
        sensed = [outputs[i] for i in self._positions]
        state = self._lag_state
        if state is None:
            state = self._lag_state = [outputs[i] for _, i, _ in self._lags]
        for n, (j, i, decay) in enumerate(self._lags):
            y = outputs[i]
            sensed[j] = state[n] = y + decay * (state[n] - y)
        return sensed

    def noise_at(self, outputs: np.ndarray) -> dict[str, float]:
        """Standard deviation of each measurement at the true ``outputs``: the sensor's, or for
        a derived one its first-order propagation (central differences, independent sensors)."""
        std = dict(zip(self.sensed, self.noise_std.tolist()))
        sensed = outputs[self._index].astype(float).tolist()
        for d, (compute, index) in zip(self.derived, self._derived):
            variance = 0.0
            readings = [sensed[i] for i in index]
            for j, i in enumerate(index):
                step = 1e-6 * max(abs(sensed[i]), 1.0)
                plus, minus = readings.copy(), readings.copy()
                plus[j] += step
                minus[j] -= step
                slope = (compute(*plus) - compute(*minus)) / (2 * step)
                variance += (slope * self.noise_std[i]) ** 2
            std[d.output] = float(np.sqrt(variance))
        return std
