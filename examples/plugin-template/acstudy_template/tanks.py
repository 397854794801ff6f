"""The quadruple-tank process (Johansson 2000): a nonlinear plant with trim and linearize.

Four tanks; pump j (voltage v_j, V) delivers k_j v_j (m3/s), split by valve gamma_j between a
lower tank and the upper tank on the other side; tank i drains through an outlet of area a_i
(Torricelli, q_i = a_i sqrt(2 g h_i)). With an extra inflow d1 (m3/s) into tank 1:

    A1 dh1/dt = -q1 + q3 + gamma1 k1 v1 + d1
    A2 dh2/dt = -q2 + q4 + gamma2 k2 v2
    A3 dh3/dt = -q3 + (1 - gamma2) k2 v2
    A4 dh4/dt = -q4 + (1 - gamma1) k1 v1

Outputs: the lower levels h1, h2 (m). Defaults: the paper's minimum-phase setting P-
(gamma1 + gamma2 > 1), in SI units. Reference: K. H. Johansson, "The quadruple-tank process: a
multivariable laboratory process with an adjustable zero", IEEE Trans. Control Systems
Technology 8(3), 456-465, 2000.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy.integrate import solve_ivp

from acstudy import Linearization, OperatingPoint, PlantError, PlantSignals, Signal


class TankParams(BaseModel):
    """Geometry and pumps of the quadruple tank (defaults: Johansson's P-, in SI units)."""

    model_config = ConfigDict(extra="forbid")
    area: tuple[float, float, float, float] = Field(
        (28e-4, 32e-4, 28e-4, 32e-4), description="Cross-section A_i of tanks 1-4, m2.")
    outlet: tuple[float, float, float, float] = Field(
        (0.071e-4, 0.057e-4, 0.071e-4, 0.057e-4), description="Outlet area a_i, m2.")
    pump_gain: tuple[float, float] = Field((3.33e-6, 3.35e-6),
                                           description="k_j, m3/(V s): flow per pump volt.")
    split: tuple[float, float] = Field((0.70, 0.60), description="Valve splits gamma_j "
                                       "(fraction to the lower tank), -.")
    gravity: float = Field(9.81, gt=0, description="Gravitational acceleration, m/s2.")
    max_voltage: float = Field(10.0, gt=0, description="Pump voltage limit, V.")


class QuadrupleTank:
    """The plant "quadruple-tank": states h1..h4 (m), inputs v1, v2 (V), disturbance d1."""

    def __init__(self, params: TankParams):
        self.A, self.a = np.array(params.area), np.array(params.outlet)
        self.k, self.gamma, self.g = np.array(params.pump_gain), np.array(params.split), \
            params.gravity
        g1, g2 = self.gamma
        k1, k2 = self.k
        # pump flows into tanks 1-4 per volt of (v1, v2)
        self.pump = np.array([[g1 * k1, 0.0], [0.0, g2 * k2], [0.0, (1 - g2) * k2],
                              [(1 - g1) * k1, 0.0]])
        levels = [Signal(f"h{i}", "m", f"level of tank {i}", 0.0, 1.0, 0.1) for i in range(1, 5)]
        self.signals = PlantSignals(
            states=tuple(levels),
            inputs=tuple(Signal(f"v{j}", "V", f"pump {j} voltage", 0.0, params.max_voltage,
                                3.0) for j in (1, 2)),
            disturbances=(Signal("d1", "m3/s", "extra inflow into tank 1", -1e-5, 1e-5, 0.0),),
            outputs=levels[:2])

    def derivatives(self, h: np.ndarray, v: np.ndarray, d: np.ndarray) -> np.ndarray:
        """dh/dt, m/s (levels below 0 drain nothing)."""
        q = self.a * np.sqrt(2 * self.g * np.maximum(h, 0.0))
        inflow = self.pump @ v + np.array([q[2] + d[0], q[3], 0.0, 0.0])
        return (inflow - q) / self.A

    def trim(self, targets: Mapping[str, float],
             disturbances: Mapping[str, float] | None = None) -> OperatingPoint:
        """Equilibrium with two of h1, h2, v1, v2 at ``targets``.

        At rest the outflows q = a sqrt(2 g h) are linear in (v, q): q3, q4 are the upper
        tanks' pump flows and q1 = gamma1 k1 v1 + q3 + d1, q2 = gamma2 k2 v2 + q4; two targets
        fix the rest (a linear solve).
        """
        d = self.signals.nominal_disturbances()
        for name, value in (disturbances or {}).items():
            d[self.signals.index("disturbances", name)] = value
        if len(targets) != 2:
            raise PlantError(f"trim needs 2 targets (one per input), got {dict(targets)}")
        # unknowns z = (v1, v2, q1, q2); balances of tanks 1 and 2 at rest
        rows = [np.r_[self.pump[0] + self.pump[2], -1.0, 0.0],
                np.r_[self.pump[1] + self.pump[3], 0.0, -1.0]]
        rhs = [-d[0], 0.0]
        for name, value in targets.items():
            row = np.zeros(4)
            if name in ("v1", "v2"):
                row[int(name[1]) - 1] = 1.0
                rhs.append(value)
            elif name in ("h1", "h2"):
                i = int(name[1]) - 1
                if value < 0:
                    raise PlantError(f"trim target {name} = {value} m is below the tank bottom")
                row[2 + i] = 1.0
                rhs.append(self.a[i] * np.sqrt(2 * self.g * value))
            else:
                raise PlantError(f"trim target {name!r} is none of h1, h2, v1, v2")
            rows.append(row)
        matrix = np.vstack(rows)
        if np.linalg.matrix_rank(matrix) < 4:
            raise PlantError(f"targets {dict(targets)} do not fix a unique equilibrium")
        v1, v2, q1, q2 = np.linalg.solve(matrix, np.array(rhs))
        v = np.array([v1, v2])
        q = np.array([q1, q2, *(self.pump[2:] @ v)])
        for s, value in zip(self.signals.inputs, v):
            if not s.lower <= value <= s.upper:
                raise PlantError(f"targets {dict(targets)} need {s.name} = {value:.4g} V, "
                                 f"outside {s.lower:g}-{s.upper:g} V")
        if np.any(q < 0):
            raise PlantError(f"targets {dict(targets)} need a negative outflow (no equilibrium)")
        h = (q / self.a) ** 2 / (2 * self.g)
        return OperatingPoint(self.signals, h, v, d, h[:2].copy())

    def linearize(self, point: OperatingPoint) -> Linearization:
        """Jacobians at ``point``: d q_i / d h_i = a_i g / sqrt(2 g h_i) = A_i / T_i."""
        h = np.maximum(point.state, 1e-12)
        slope = self.a * self.g / np.sqrt(2 * self.g * h)  # m2/s
        A = np.diag(-slope / self.A)
        A[0, 2], A[1, 3] = slope[2] / self.A[0], slope[3] / self.A[1]
        B = self.pump / self.A[:, None]
        Bd = np.array([[1.0 / self.A[0]], [0.0], [0.0], [0.0]])
        C = np.eye(2, 4)
        return Linearization(point, self.signals.states, A, B, Bd, C, np.zeros((2, 2)),
                             np.zeros((2, 1)))

    def simulator(self, sample_time: float) -> TankSimulator:
        return TankSimulator(self, sample_time)


class TankSimulator:
    """Integrates the levels over each sample with inputs held (scipy's LSODA, rtol 1e-9)."""

    def __init__(self, plant: QuadrupleTank, sample_time: float):
        self.plant, self.sample_time = plant, sample_time
        self._h = np.zeros(4)
        self.time = 0.0

    def reset(self, point: OperatingPoint) -> None:
        self._h, self.time = np.array(point.state, dtype=float), 0.0

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        result = solve_ivp(lambda t, h: self.plant.derivatives(h, inputs, disturbances),
                           (0.0, self.sample_time), self._h, method="LSODA", rtol=1e-9,
                           atol=1e-12)
        if not result.success:
            raise PlantError(f"integration failed: {result.message}", time=self.time,
                             state=self._h.copy())
        self._h = result.y[:, -1]
        self.time += self.sample_time

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        return self._h[:2].copy()

    @property
    def state(self) -> np.ndarray:
        return self._h.copy()
