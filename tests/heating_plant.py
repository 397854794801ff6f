"""A test-fixture heat pump whose roles differ from the A/C cycle's: the useful heat is the
condenser's, and the bound is an upper one, on the discharge temperature.

The condenser (heat capacity ``C``, J/K) at temperature T_c (K) receives the heat the compressor
pumps, Q_c = K_Q N (W, speed N in rpm), and loses UA (T_c - T_a) to the air at T_a:

    C dT_c/dt = K_Q N - UA (T_c - T_a)

Outputs: T_c; Q_c; the compressor power W = K_W N + C_W (T_c - T_a) (W, growing with the lift);
COP = Q_c / W; the discharge temperature T_d = T_c + DELTA N (K), which must stay below
``T_D_MAX``. The simulator integrates exactly (zero-order hold, closed-form exponential).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from acstudy import (Linearization, OperatingPoint, PlantError, PlantSignals, SafetyBound,
                     Signal, SignalRoles, hookimpl)

C, UA = 2.0e4, 200.0        # J/K, W/K: time constant C / UA = 100 s
K_Q, K_W, C_W = 1.0, 0.25, 20.0  # W/rpm, W/rpm, W/K
DELTA = 0.01                # K/rpm
T_AIR = 280.0               # K, nominal air temperature
T_D_MAX = 320.0             # K

ROLES = SignalRoles(useful_heat="Q_c", input_power="W", efficiency="COP",
                    safety=(SafetyBound("T_d", "below", T_D_MAX),),
                    display={"W": ("W", 1.0)})  # the power in W, not the default kW
SIGNALS = PlantSignals(
    states=(Signal("T_c", "K", "condenser temperature"),),
    inputs=(Signal("N", "rpm", "compressor speed", lower=0.0, upper=6000.0),),
    disturbances=(Signal("T_a", "K", "air temperature", nominal=T_AIR),),
    outputs=(Signal("T_c", "K", "condenser temperature"),
             Signal("Q_c", "W", "condenser heat to the air (useful heat)"),
             Signal("W", "W", "compressor power"),
             Signal("COP", "-", "heating COP Q_c / W"),
             Signal("T_d", "K", "discharge temperature")),
    roles=ROLES,
)


def outputs(t_c: float, n: float, t_a: float) -> np.ndarray:
    q, w = K_Q * n, K_W * n + C_W * (t_c - t_a)
    return np.array([t_c, q, w, q / w, t_c + DELTA * n])


class HeatPump:
    signals = SIGNALS

    def trim(self, targets: Mapping[str, float],
             disturbances: Mapping[str, float] | None = None) -> OperatingPoint:
        t_a = float((disturbances or {}).get("T_a", T_AIR))
        (name, value), = targets.items()
        gains = {"N": 1.0, "T_c": K_Q / UA, "T_d": K_Q / UA + DELTA}  # d(target)/dN
        offsets = {"N": 0.0, "T_c": t_a, "T_d": t_a}
        if name not in gains:
            raise PlantError(f"trim targets N, T_c or T_d, got {name!r}")
        n = (value - offsets[name]) / gains[name]
        t_c = t_a + K_Q * n / UA
        return OperatingPoint(SIGNALS, np.array([t_c]), np.array([n]), np.array([t_a]),
                              outputs(t_c, n, t_a))

    def linearize(self, point: OperatingPoint) -> Linearization:
        (t_c,), (n,), (t_a,) = point.state, point.inputs, point.disturbances
        q, w = K_Q * n, K_W * n + C_W * (t_c - t_a)
        # rows T_c, Q_c, W, COP, T_d; COP = q / w: d = dq / w - q dw / w^2
        cx = np.array([[1.0], [0.0], [C_W], [-q * C_W / w ** 2], [1.0]])
        du = np.array([[0.0], [K_Q], [K_W], [K_Q / w - q * K_W / w ** 2], [DELTA]])
        dd = np.array([[0.0], [0.0], [-C_W], [q * C_W / w ** 2], [0.0]])
        return Linearization(point, SIGNALS.states, np.array([[-UA / C]]),
                             np.array([[K_Q / C]]), np.array([[UA / C]]), cx, du, dd)

    def simulator(self, sample_time: float) -> HeatPumpSimulator:
        return HeatPumpSimulator(sample_time)


class HeatPumpSimulator:
    def __init__(self, sample_time: float):
        self.sample_time, self._t_c = sample_time, T_AIR

    def reset(self, point: OperatingPoint) -> None:
        self._t_c = float(point.state[0])

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        final = float(disturbances[0]) + K_Q * float(inputs[0]) / UA
        self._t_c = final + (self._t_c - final) * math.exp(-UA / C * self.sample_time)

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        return outputs(self._t_c, float(inputs[0]), float(disturbances[0]))

    @property
    def state(self) -> np.ndarray:
        return np.array([self._t_c])


@hookimpl
def acstudy_register_plants(register):
    register("heat-pump", lambda params: HeatPump(),
             summary="test fixture: first-order heat pump, useful heat at the condenser")
