"""A continuous-time LTI plant: dx/dt = A x + B u + Bd d, y = C x + D u + Dd d.

Matrices come from the study file or from an .npz file (2-d float arrays A, B, C, D and optional
Bd, Dd, finite; loaded without pickle). Simulation is exact for zero-order-hold inputs (matrix exponential of the augmented system).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator
from scipy.linalg import expm

from acstudy import (Linearization, Name, OperatingPoint, PlantError, PlantSignals, Signal,
                     StudyPath)

MATRICES = ("A", "B", "C", "D", "Bd", "Dd")


class SignalSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: Name
    unit: str = ""
    description: str = ""
    lower: float = Field(-math.inf, description="Lower limit (inputs: enforced by the runner).")
    upper: float = Field(math.inf, description="Upper limit.")
    nominal: float = Field(0.0, description="Nominal value (disturbances: default level).")

    @model_validator(mode="after")
    def _limits(self):
        if self.lower > self.upper:
            raise ValueError(f"lower ({self.lower}) exceeds upper ({self.upper})")
        return self

    def signal(self) -> Signal:
        return Signal(self.name, self.unit, self.description, self.lower, self.upper,
                      self.nominal)


Matrix = list[list[float]]


class LtiParams(BaseModel):
    """Either the matrices or ``file``; signal lists give names, units and limits."""

    model_config = ConfigDict(extra="forbid")
    file: StudyPath | None = Field(None, description=".npz with A, B, C, D (and Bd, Dd).")
    A: Matrix | None = None
    B: Matrix | None = None
    C: Matrix | None = None
    D: Matrix | None = None
    Bd: Matrix | None = None
    Dd: Matrix | None = None
    states: list[SignalSpec] = Field(description="One per state.")
    inputs: list[SignalSpec] = Field(description="One per input (column of B).")
    outputs: list[SignalSpec] = Field(description="One per output (row of C).")
    disturbances: list[SignalSpec] = Field(default_factory=list,
                                           description="One per column of Bd.")

    @field_validator("file")
    @classmethod
    def _npz(cls, file: Path | None) -> Path | None:
        if file is not None:
            load_npz(file)
        return file

    @model_validator(mode="after")
    def _shapes(self):
        inline = [k for k in MATRICES if getattr(self, k) is not None]
        if self.file is not None and inline:
            raise ValueError(f"give either file or the matrices, not both (got file and "
                             f"{', '.join(inline)})")
        for kinds in (("states",), ("inputs",), ("outputs",), ("disturbances",),
                      ("inputs", "outputs")):
            names = [s.name for kind in kinds for s in getattr(self, kind)]
            twice = sorted({n for n in names if names.count(n) > 1})
            if twice:
                raise ValueError(f"{' and '.join(kinds)} name {', '.join(twice)} more than "
                                 "once (names must be unique)")
        m = self.matrices()
        n, nu, ny, nd = (len(self.states), len(self.inputs), len(self.outputs),
                         len(self.disturbances))
        expected = {"A": (n, n), "B": (n, nu), "C": (ny, n), "D": (ny, nu), "Bd": (n, nd),
                    "Dd": (ny, nd)}
        for key, shape in expected.items():
            if m[key].shape != shape:
                raise ValueError(f"{key} has shape {m[key].shape}, expected {shape} from the "
                                 f"declared states, inputs, outputs and disturbances")
        return self

    def matrices(self) -> dict[str, np.ndarray]:
        if self.file is not None:
            given = load_npz(self.file)
        else:
            given = {k: _inline_matrix(k, getattr(self, k))
                     for k in MATRICES if getattr(self, k) is not None}
        for key in ("A", "B", "C", "D"):
            if key not in given:
                raise ValueError(f"matrix {key} is missing (give it, or a file holding it)")
        n, ny = given["A"].shape[0], given["C"].shape[0]
        nd = len(self.disturbances)
        given.setdefault("Bd", np.zeros((n, nd)))
        given.setdefault("Dd", np.zeros((ny, nd)))
        return given


def _inline_matrix(key: str, rows: Matrix) -> np.ndarray:
    if len({len(row) for row in rows}) > 1:
        raise ValueError(f"{key}: rows have different lengths")
    return np.array(rows, dtype=float).reshape(len(rows), len(rows[0]) if rows else 0)


def load_npz(path: Path) -> dict[str, np.ndarray]:
    """The matrices of an .npz archive; ValueError says what is wrong with the file."""
    try:
        archive = np.load(path, allow_pickle=False)
    except Exception as exc:  # empty, truncated, not numpy, pickled objects
        raise ValueError(f"{path} cannot be read as an .npz archive: "
                         f"{_reason(exc)}") from None
    if not isinstance(archive, np.lib.npyio.NpzFile):
        raise ValueError(f"{path} holds a single array (.npy), not an .npz archive of the "
                         f"matrices {', '.join(MATRICES)}")
    with archive:
        unknown = sorted(set(archive.files) - set(MATRICES))
        if unknown:
            raise ValueError(f"{path}: unknown arrays {', '.join(unknown)} (expected "
                             f"{', '.join(MATRICES)})")
        matrices = {}
        for key in archive.files:
            try:
                array = archive[key]
            except Exception as exc:
                raise ValueError(f"{path}: array {key} cannot be read: {_reason(exc)}") from None
            if not isinstance(array, np.ndarray):
                raise ValueError(f"{path}: member {key} is not a .npy array")
            if array.dtype.kind not in "biuf":
                raise ValueError(f"{path}: {key} holds {array.dtype} values, not real numbers")
            if array.ndim != 2:
                raise ValueError(f"{path}: {key} is a {array.ndim}-d array, expected a matrix")
            if not np.isfinite(array).all():
                raise ValueError(f"{path}: {key} has non-finite entries")
            matrices[key] = array.astype(float)
    return matrices


def _reason(exc: Exception) -> str:
    text = str(exc).strip()
    return f"{type(exc).__name__}: {text.splitlines()[0]}" if text else type(exc).__name__


def lti_signals(params: LtiParams) -> PlantSignals:
    """The signals ``params`` declares (no matrices loaded)."""
    return PlantSignals(*(tuple(s.signal() for s in getattr(params, kind))
                          for kind in ("states", "inputs", "disturbances", "outputs")))


class LtiPlant:
    """The LTI plant of ``LtiParams``."""

    def __init__(self, params: LtiParams):
        m = params.matrices()
        self.A, self.B, self.C, self.D, self.Bd, self.Dd = (
            m[k] for k in ("A", "B", "C", "D", "Bd", "Dd"))
        self.signals = lti_signals(params)

    def output(self, x: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        return self.C @ x + self.D @ u + self.Dd @ d

    def trim(self, targets: Mapping[str, float],
             disturbances: Mapping[str, float] | None = None) -> OperatingPoint:
        s = self.signals
        n, m = self.A.shape[0], self.B.shape[1]
        d = s.nominal_disturbances()
        for name, value in (disturbances or {}).items():
            d[s.index("disturbances", name)] = value
        if len(targets) != m:
            raise PlantError(f"trim needs {m} targets (one per input), got {dict(targets)}")
        rows, rhs = [np.hstack([self.A, self.B])], [-self.Bd @ d]
        for name, value in targets.items():
            if name in s.names("inputs"):
                row = np.zeros(n + m)
                row[n + s.index("inputs", name)] = 1.0
                rows.append(row[None, :])
                rhs.append(np.array([value]))
            elif name in s.names("outputs"):
                j = s.index("outputs", name)
                rows.append(np.hstack([self.C[j], self.D[j]])[None, :])
                rhs.append(np.array([value - self.Dd[j] @ d]))
            else:
                raise PlantError(f"trim target {name!r} is neither an input nor an output")
        matrix, vector = np.vstack(rows), np.concatenate(rhs)
        if np.linalg.matrix_rank(matrix) < n + m:
            raise PlantError(f"no unique equilibrium with targets {dict(targets)} "
                             "(the trim equations are singular)")
        z = np.linalg.solve(matrix, vector)
        x, u = z[:n], z[n:]
        return OperatingPoint(s, x, u, d, self.output(x, u, d))

    def linearize(self, point: OperatingPoint) -> Linearization:
        return Linearization(point, self.signals.states, self.A, self.B, self.Bd, self.C,
                             self.D, self.Dd)

    def simulator(self, sample_time: float) -> LtiSimulator:
        return LtiSimulator(self, sample_time)


class LtiSimulator:
    """Exact ZOH stepping: x+ = Ad x + Bd_u u + Bd_d d."""

    def __init__(self, plant: LtiPlant, sample_time: float):
        self.plant = plant
        self.sample_time = sample_time
        n, m, nd = plant.A.shape[0], plant.B.shape[1], plant.Bd.shape[1]
        augmented = np.zeros((n + m + nd, n + m + nd))
        augmented[:n, :n], augmented[:n, n:n + m], augmented[:n, n + m:] = (
            plant.A, plant.B, plant.Bd)
        phi = expm(augmented * sample_time)
        self._Ad, self._Bu, self._Bdist = phi[:n, :n], phi[:n, n:n + m], phi[:n, n + m:]
        self._x = np.zeros(n)

    def reset(self, point: OperatingPoint) -> None:
        self._x = np.array(point.state, dtype=float)

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        self._x = self._Ad @ self._x + self._Bu @ inputs + self._Bdist @ disturbances

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        return self.plant.output(self._x, inputs, disturbances)

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()
