"""Control off while a clutch is released, and the bumpless restart (docs/protocols.md, "Clutch:
control off and restart").

A plant with a ``Clutch`` role (``SignalRoles.clutch``) is engaged at sample t_k when the
scenario's ``clutch`` schedule (if any) is at least 0.5 at t_k and the plant's own clutch signal
(if it reports one) reads at least 0.5 over the sample that ends at t_k. While released, the loop
neither updates the estimators nor steps the controller (their states, integrators included,
stay as they were) and holds the inputs at their last applied values (forced inputs, limits and
slews as ever). A release by the plant's own clutch leaves the clutch's input held (the plant
multiplies it by its clutch; at the engagement the compressor turns at that speed at once, as a
clutch engages); a release by the schedule is applied as 0 to the clutch's input at once (a
stop, no slew), so the restart after it is a start-up from standstill. At the first engaged
sample after a release the estimators and the controller are ``reset`` at the restart point
(``restart_point``), then run as at t = 0: the protocol's bumpless start is a bumpless restart
from the inputs applied while released. The trace logs the engagement as
``internal/clutch.engaged`` (1 engaged, 0.5 through a hand-over, 0 released) and the command
as NaN while control is off.

A scenario's ``startup`` (``StartupDecl``) declares the start-up strategy every controller
meets alike: start values the inputs take while released; a hand-over, the open-loop start
phase after each engagement (the inputs at their start values, control off as while released)
until the measured outputs it names read inside their ranges (the controllers' design region),
for a declared hold time, or a declared time has passed; references ramped from the restart point (the hand-over) to the
set-points at declared rates; and a thermostat with minimum on and off times that releases the
clutch by the schedule's stop.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy.protocols import OperatingPoint, PlantSignals, Signal
from acstudy.signals import SignalSource

#: the trace's internal signal of the engagement (``internal/clutch.engaged``)
ENGAGED = Signal("clutch.engaged", "-", "1 while the controller controls, 0.5 through a "
                 "hand-over (clutch engaged, control off), 0 while the clutch is released")


class ClutchError(ValueError):
    """A clutch declaration or schedule the loop cannot follow."""


class StartupError(ClutchError):
    """A scenario's ``startup`` naming what the run does not have; the text starts with the
    key under ``startup``."""


class ThermostatDecl(BaseModel):
    """A clutch thermostat in the loop (the A/C controller's cycling logic): the clutch
    releases when ``signal`` falls below ``off_below`` after at least ``min_on`` s engaged and
    engages again when it rises above ``on_above`` after at least ``min_off`` s released."""

    model_config = ConfigDict(extra="forbid")
    signal: str = Field(description="The plant's internal signal read at each sample (e.g. "
                        "T_ea_out, the evaporator air outlet temperature), its unit.")
    off_below: float = Field(description="Releases below this, signal unit.")
    on_above: float = Field(description="Engages above this, signal unit (> off_below).")
    min_on: float = Field(0.0, ge=0, description="Shortest engagement, s.")
    min_off: float = Field(0.0, ge=0, description="Shortest release, s.")

    @model_validator(mode="after")
    def _band(self):
        if not self.on_above > self.off_below:
            raise ValueError(f"on_above ({self.on_above}) must be above off_below "
                             f"({self.off_below})")
        return self


class StartupDecl(BaseModel):
    """A scenario's start-up strategy (docs/protocols.md, "Start-up strategy")."""

    model_config = ConfigDict(extra="forbid")
    ramps: dict[str, float] = Field(
        default_factory=dict, description="Tracked output -> rate, output unit/s (> 0): at "
        "each start-up the reference starts at the output read at the restart point and "
        "ramps to the set-point at this rate.")
    inputs: dict[str, float] = Field(
        default_factory=dict, description="Input -> its start value, input unit: taken while "
        "released and through the hand-over (slew-limited), so each restart starts there "
        "(a valve's start opening; the clutch's input: the start speed, 0 while stopped).")
    handover: dict[str, tuple[float, float]] = Field(
        default_factory=dict, description="Measured output -> [low, high], output unit: after "
        "each engagement control stays off, the inputs at their start values, until every "
        "one reads inside (or handover_time has passed); then the controllers restart there.")
    handover_hold: float = Field(
        0.0, ge=0, description="The handover ranges must hold this long before the restart "
        "(every one inside at every sample), s: the start's transient over, not passing by; "
        "a run whose initial point reads inside them (a running trim) starts controlled.")
    handover_time: float = Field(60.0, gt=0, description="Longest open-loop start phase, s.")
    thermostat: ThermostatDecl | None = Field(
        None, description="Releases and engages the clutch by the schedule's stop (the "
        "clutch's input at 0), with minimum on and off times.")

    @model_validator(mode="after")
    def _positive_rates(self):
        bad = {name: rate for name, rate in self.ramps.items() if not rate > 0}
        if bad:
            raise ValueError(f"ramps: rates must be positive, found {bad}")
        empty = {name: band for name, band in self.handover.items() if not band[0] < band[1]}
        if empty:
            raise ValueError(f"handover: each range needs low < high, found {empty}")
        return self


class Engagement:
    """The engagement of one run, sample by sample (module docstring).

    signals: the plant's; schedule: the scenario's ``clutch`` signal or None; times: the
    run's sample times (s); startup: the scenario's start-up strategy or None; tracked: the
    outputs with a reference, in the order of the references' columns; measured: the names of
    the measurements ``update`` gets (None: every output, for validation). ClutchError when the
    scenario schedules a clutch the plant does not declare, or names an input, output or
    signal that is not the plant's.
    """

    def __init__(self, signals: PlantSignals, schedule: SignalSource | None,
                 times: np.ndarray, startup: StartupDecl | None = None,
                 tracked: Sequence[str] = (), measured: Sequence[str] | None = None):
        role = signals.roles.clutch
        if role is None:
            raise ClutchError("the scenario schedules a clutch or its start-up, but the plant "
                              "declares none (SignalRoles.clutch)")
        inputs = signals.names("inputs")
        if role.input not in inputs:
            raise ClutchError(f"the plant's clutch drives {role.input!r}, which is not one of "
                              f"its inputs ({', '.join(inputs)})")
        self.input = inputs.index(role.input)
        limits = signals.inputs[self.input]
        stops = schedule is not None or (startup is not None and startup.thermostat is not None)
        if stops and not limits.lower <= 0.0 <= limits.upper:
            raise ClutchError(f"the clutch's input {role.input!r} must admit 0 (released), its "
                              f"range is {limits.lower:g}-{limits.upper:g} {limits.unit}")
        internal = [s.name for s in signals.internal]
        if role.signal is not None and role.signal not in internal:
            raise ClutchError(f"the plant's clutch signal {role.signal!r} is not one of its "
                              f"internal signals ({', '.join(internal) or 'none'})")
        self._signal = None if role.signal is None else internal.index(role.signal)
        self._schedule = [True] * len(times) if schedule is None else \
            (np.asarray(schedule(times), dtype=float) >= 0.5).tolist()
        self._signals = signals
        self._times = np.asarray(times, dtype=float)
        startup = startup or StartupDecl()
        outputs = signals.names("outputs")
        self._ramps = [(_index(tracked, name, "ramps", "tracked output"),
                        outputs.index(name), rate) for name, rate in startup.ramps.items()]
        self._start = [(_index(inputs, name, "inputs", "input"), value)
                       for name, value in startup.inputs.items()]
        measured = outputs if measured is None else list(measured)
        self._handover = [(_index(measured, name, "handover", "measured output"), low, high)
                          for name, (low, high) in startup.handover.items()]
        self._handover_time, self._handover_hold = startup.handover_time, startup.handover_hold
        self._waiting, self._coupled, self._coupled_at = False, False, 0.0
        self._inside_at: float | None = None  # since when every handover range holds
        self._thermostat = startup.thermostat
        if self._thermostat is not None:
            self._sensor = _index(internal, self._thermostat.signal, "thermostat.signal",
                                  "internal signal")
        self._on, self._since = True, float(self._times[0]) if len(times) else 0.0
        self._setpoints: np.ndarray | None = None
        self.engaged = True  # the initial reset counts as the first start
        self.stopped = False  # released by the schedule or the thermostat: the input at 0
        self.starting = False  # this sample starts a start-up (the first, or a restart)
        self.level = 1.0  # logged as ENGAGED

    def update(self, k: int, plant_values: Sequence[float],
               measurements: Sequence[float] = ()) -> bool:
        """Whether sample k is engaged, the controller controlling (``plant_values``: the
        plant's internals over the sample that ends at t_k; ``measurements``: as read at t_k);
        sets ``engaged``, ``stopped`` and ``starting``, and returns True at a restart (the
        first engaged sample after a release or a hand-over)."""
        self.stopped = not self._schedule[k] or not self._thermostat_on(k, plant_values)
        coupled = not self.stopped and (self._signal is None
                                        or plant_values[self._signal] >= 0.5)
        t = float(self._times[k])
        if coupled and not self._coupled:  # the clutch engages: the hand-over begins
            self._waiting, self._coupled_at, self._inside_at = bool(self._handover), t, None
        self._coupled = coupled
        if self._waiting:
            inside = all(low <= measurements[i] <= high for i, low, high in self._handover)
            self._inside_at = (t if self._inside_at is None else self._inside_at) \
                if inside else None
            if t - self._coupled_at >= self._handover_time or inside and (
                    k == 0 or t - self._inside_at >= self._handover_hold - 1e-9):
                self._waiting = False
        engaged = coupled and not self._waiting
        self.level = 1.0 if engaged else 0.5 if coupled else 0.0
        restart = engaged and not self.engaged
        self.starting = engaged and (restart or k == 0)
        self.engaged = engaged
        return restart

    def _thermostat_on(self, k: int, plant_values: Sequence[float]) -> bool:
        th = self._thermostat
        if th is None:
            return True
        t, value = float(self._times[k]), plant_values[self._sensor]
        if self._on and value < th.off_below and t - self._since >= th.min_on or \
                not self._on and value > th.on_above and t - self._since >= th.min_off:
            self._on, self._since = not self._on, t
        return self._on

    def held(self, inputs: np.ndarray) -> np.ndarray:
        """The inputs asked for while released: those held, with the declared start values."""
        inputs = inputs.copy()
        for index, value in self._start:
            inputs[index] = value
        return inputs

    def ramp(self, references: np.ndarray, k: int, outputs: np.ndarray,
             measured: Sequence[str], measurements: np.ndarray) -> None:
        """At a start (``starting``), the ramped references from sample k on, in place
        (rows: samples, then the preview's repeats of the last; columns: ``tracked``): the
        set-point plus an offset that starts at the output read at the restart point minus
        the set-point and shrinks to 0 at the declared rate."""
        if not (self.starting and self._ramps):
            return
        if self._setpoints is None:
            self._setpoints = references.copy()
        n = len(self._times)
        read = self._read(outputs, measured, measurements)
        elapsed = self._times[k:] - self._times[k]
        writeable, references.flags.writeable = references.flags.writeable, True
        for j, output, rate in self._ramps:
            setpoint = self._setpoints[k:n, j]
            offset = read[output] - setpoint[0]
            references[k:n, j] = setpoint + np.sign(offset) * np.maximum(
                abs(offset) - rate * elapsed, 0.0)
            references[n:, j] = references[n - 1, j]
        references.flags.writeable = writeable

    def _read(self, outputs: np.ndarray, measured: Sequence[str],
              measurements: np.ndarray) -> np.ndarray:
        """The outputs with each measured one replaced by its measurement."""
        outputs = np.array(outputs, dtype=float)
        names = self._signals.names("outputs")
        for name, value in zip(measured, measurements):
            if name in names:
                outputs[names.index(name)] = value
        return outputs

    def restart_point(self, state: np.ndarray, inputs: np.ndarray, disturbances: np.ndarray,
                      outputs: np.ndarray, measured: Sequence[str],
                      measurements: np.ndarray) -> OperatingPoint:
        """The point the controller and the estimators restart at: the plant's state and
        disturbances at t_k, the inputs applied over the last sample (held while released),
        the outputs at t_k with each measured one replaced by its measurement (what the
        controller reads through its sensors)."""
        return OperatingPoint(self._signals, np.array(state, dtype=float),
                              np.array(inputs, dtype=float),
                              np.array(disturbances, dtype=float),
                              self._read(outputs, measured, measurements))


def _index(names: Sequence[str], name: str, key: str, what: str) -> int:
    if name not in names:
        raise StartupError(f"{key}: {name!r} is not a {what} of the run "
                           f"({', '.join(names) or 'none'})")
    return list(names).index(name)
