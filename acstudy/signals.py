"""Built-in signal kinds (references, disturbances, forced inputs) and measurement noise.

A signal is declared in a study as ``{ kind = "ramps", points = [[0, 2e5], [300, 2.1e5]] }``:
``kind`` names a registered signal plugin, the other keys are its params. A built signal maps
time t (s; float or numpy array) to values in the signal's own unit.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import numpy as np
from pydantic import (AfterValidator, BaseModel, ConfigDict, Field, ValidationInfo,
                      field_validator, model_validator)

from acstudy.hookspecs import hookimpl
from acstudy.params import StudyPath, shorten

SignalSource = Callable[[np.ndarray | float], np.ndarray]


@dataclass(frozen=True)
class SignalContext:
    """What a signal factory gets: the folder of the study file (for relative paths)."""

    study_dir: Path


class _Params(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ConstantParams(_Params):
    value: float = Field(description="Value, in the signal's unit.")


def _time_ordered(pairs: list[tuple[float, float]]) -> list[tuple[float, float]]:
    times = [t for t, _ in pairs]
    if any(b < a for a, b in zip(times, times[1:])):
        raise ValueError("times must be non-decreasing")
    return pairs


TimedValues = Annotated[list[tuple[float, float]], AfterValidator(_time_ordered)]


class StepsParams(_Params):
    initial: float = Field(description="Value before the first step.")
    steps: TimedValues = Field(
        description="[[t_s, value], ...]: from time t_s (s) on, the signal is value.")


class RampsParams(_Params):
    points: TimedValues = Field(
        min_length=1,
        description="[[t_s, value], ...] corners of a piecewise-linear signal; held constant "
                    "before the first and after the last point.")


class PulseParams(_Params):
    base: float = Field(description="Level between pulses.")
    amplitude: float = Field(description="Added to base during a pulse.")
    period: float = Field(gt=0, description="Pulse period, s.")
    width: float = Field(gt=0, description="Pulse width, s (<= period).")
    start: float = Field(0.0, description="Time of the first pulse's rising edge, s.")

    @model_validator(mode="after")
    def _width(self):
        if self.width > self.period:
            raise ValueError(f"width ({self.width} s) must not exceed period ({self.period} s)")
        return self


class SineParams(_Params):
    offset: float = Field(0.0, description="Mean value.")
    amplitude: float = Field(description="Amplitude.")
    period: float = Field(gt=0, description="Period, s.")
    phase: float = Field(0.0, description="Phase, rad.")


class TableParams(_Params):
    time_column: str = Field("time_s", description="Column holding time, s (strictly "
                                                   "increasing).")
    value_column: str = Field(description="Column holding the values.")
    scale: float = Field(1.0, description="Values are multiplied by scale, then offset added.")
    offset: float = 0.0
    file: StudyPath = Field(description="CSV file with a header row, relative to the study "
                                        "file; every time and value a finite number.")

    @field_validator("file")
    @classmethod
    def _readable(cls, file: Path, info: ValidationInfo) -> Path:
        if {"time_column", "value_column"} <= set(info.data):  # else their own errors show
            read_table(file, info.data["time_column"], info.data["value_column"])
        return file


def read_table(path: Path, time_column: str, value_column: str) -> tuple[np.ndarray, np.ndarray]:
    """(times, values) from a CSV file; ValueError says what is wrong with it and where."""
    import io

    import pandas as pd

    raw = Path(path).read_bytes()
    if b"\x00" in raw:
        raise ValueError(f"{path} is a binary file, not a CSV table")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise ValueError(f"{path} is not a UTF-8 text CSV file") from None
    if not text.strip():
        raise ValueError(f"{path} is empty")
    try:
        frame = pd.read_csv(io.StringIO(text), dtype=str, keep_default_na=False,
                            skipinitialspace=True)
    except (pd.errors.ParserError, ValueError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"{path} is not a CSV table: {reason}") from None
    columns = [str(c) for c in frame.columns]
    for column in (time_column, value_column):
        if column not in columns:
            listed = ", ".join(columns)
            listed = listed if len(listed) <= 80 else listed[:77] + "..."
            raise ValueError(f"{path} has no column {column!r} (columns: {listed})")
    if frame.empty:
        raise ValueError(f"{path} has a header but no data rows")
    arrays = []
    for column in (time_column, value_column):
        cells = frame.iloc[:, columns.index(column)]
        numbers = pd.to_numeric(cells, errors="coerce").to_numpy(dtype=float)
        bad = ~np.isfinite(numbers)
        if bad.any():
            row = int(np.argmax(bad))
            cell = cells.iloc[row]
            what = shorten(cell) if cell.strip() else "an empty cell"
            raise ValueError(f"{path}, line {row + 2}, column {column!r}: {what} is not a "
                             "finite number")
        arrays.append(numbers)
    times, values = arrays
    steps = np.diff(times)
    if (steps <= 0).any():
        row = int(np.argmax(steps <= 0)) + 1
        raise ValueError(f"{path}, line {row + 2}: time {times[row]:g} does not follow "
                         f"{times[row - 1]:g}; the time column must increase strictly")
    return times, values


def constant(params: ConstantParams, context: SignalContext) -> SignalSource:
    return lambda t: np.full(np.shape(t), params.value, dtype=float)


def steps(params: StepsParams, context: SignalContext) -> SignalSource:
    times = np.array([t for t, _ in params.steps], dtype=float)
    values = np.array([params.initial] + [v for _, v in params.steps], dtype=float)
    return lambda t: values[np.searchsorted(times, np.asarray(t, dtype=float), side="right")]


def ramps(params: RampsParams, context: SignalContext) -> SignalSource:
    times = np.array([t for t, _ in params.points], dtype=float)
    values = np.array([v for _, v in params.points], dtype=float)
    return lambda t: np.interp(np.asarray(t, dtype=float), times, values)


def pulse(params: PulseParams, context: SignalContext) -> SignalSource:
    def source(t):
        phase = np.mod(np.asarray(t, dtype=float) - params.start, params.period)
        started = np.asarray(t, dtype=float) >= params.start
        return params.base + params.amplitude * (started & (phase < params.width))
    return source


def sine(params: SineParams, context: SignalContext) -> SignalSource:
    omega = 2 * np.pi / params.period
    return lambda t: params.offset + params.amplitude * np.sin(
        omega * np.asarray(t, dtype=float) + params.phase)


def table(params: TableParams, context: SignalContext) -> SignalSource:
    times, values = read_table(params.file, params.time_column, params.value_column)
    values = values * params.scale + params.offset
    return lambda t: np.interp(np.asarray(t, dtype=float), times, values)


def gaussian_noise(std: np.ndarray, n_samples: int, seed: np.random.SeedSequence) -> np.ndarray:
    """White Gaussian measurement noise, shape (n_samples, len(std)), reproducible from seed."""
    rng = np.random.default_rng(seed)
    return rng.standard_normal((n_samples, len(std))) * np.asarray(std, dtype=float)


@hookimpl
def acstudy_register_signals(register):
    register("constant", constant, params=ConstantParams, summary="constant value")
    register("steps", steps, params=StepsParams, summary="steps at given times")
    register("ramps", ramps, params=RampsParams, summary="piecewise-linear through points")
    register("pulse", pulse, params=PulseParams, summary="periodic rectangular pulse")
    register("sine", sine, params=SineParams, summary="sinusoid")
    register("table", table, params=TableParams, summary="interpolated from a CSV file")

