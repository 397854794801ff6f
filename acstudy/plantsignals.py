"""The declared signals of a plant: named, unit-carrying signals, sensors and derived
measurements, the parameters a study may vary, and the roles the core reads by.

Units are SI (Pa, K, kg/s, W, s) except the actuators' conventional units (compressor speed in
rpm, valve opening in %).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Signal:
    """A named scalar signal.

    name: identifier used in study files (``pe``, ``Nc``); unit: SI or conventional unit string;
    lower/upper: hard limits (for inputs: actuator limits the runner enforces);
    nominal: a typical value (default disturbance level, scaling hint); slew: for an input, the
    actuator's largest rate of change, unit/s (inf: none), which the runner enforces per sample
    after the limits (``acstudy.simulate``).
    """

    name: str
    unit: str
    description: str = ""
    lower: float = -math.inf
    upper: float = math.inf
    nominal: float = 0.0
    slew: float = math.inf

    def __post_init__(self):
        if not self.slew > 0:
            raise ValueError(f"signal {self.name}: slew must be positive ({self.unit}/s) or "
                             f"inf (no limit), got {self.slew!r}")


@dataclass(frozen=True)
class Sensor:
    """An output a real installation measures, with its default white-noise standard deviation
    (output unit; a scenario's ``noise`` table overrides it) and its time constant, s (0: none):
    the reading lags the true output as a first-order sensor (``acstudy.measurements``)."""

    output: str
    noise_std: float = 0.0
    time_constant: float = 0.0

    def __post_init__(self):
        if not self.time_constant >= 0:
            raise ValueError(f"sensor {self.output}: time_constant must be >= 0 s, got "
                             f"{self.time_constant!r}")


@dataclass(frozen=True)
class DerivedMeasurement:
    """A measurement computed from sensor readings, standing for the plant output ``output``
    (e.g. SH = T_eo - Tsat(pe)): ``compute(*readings)`` with one noisy reading per name in
    ``sources`` (sensed outputs), in the output's unit."""

    output: str
    sources: tuple[str, ...]
    compute: Callable[..., float]


@dataclass(frozen=True)
class Parameter:
    """A plant parameter a study may vary (``[variants]``, ``[uncertainty]``).

    nominal: its value at the plant's declared params; lower/upper: the range within which the
    model holds (a variant outside it is refused); unit: SI, or "-" for a factor.
    """

    name: str
    unit: str
    nominal: float
    lower: float = -math.inf
    upper: float = math.inf
    description: str = ""


@dataclass(frozen=True)
class SafetyBound:
    """A bound the process must keep: output ``signal`` stays ``side`` ("above" or "below")
    ``threshold`` (the output's unit)."""

    signal: str
    side: str
    threshold: float


@dataclass(frozen=True)
class Clutch:
    """A clutch between an actuator and the plant (a compressor's): the plant is driven by
    ``input`` only while the clutch is engaged, and the controller controls only then.

    input: the input the clutch couples (the compressor speed; a scenario's schedule releases
    the clutch by applying 0 to it, so its range must hold 0); signal:
    the plant's internal signal reporting its own clutch (1 engaged, 0 released, e.g. a
    thermostat's), or None when only a scenario's ``clutch`` schedule releases it. The loop's
    rules: docs/protocols.md, "Clutch: control off and restart".
    """

    input: str
    signal: str | None = None


@dataclass(frozen=True)
class SignalRoles:
    """What the core's metrics and displays read of a plant by role, not by signal name.

    useful_heat: the output that is the useful heat flow, W (a cooling cycle's evaporator duty, a
    heat pump's condenser duty); input_power: the output that is the power drawn, W;
    efficiency: an output that is their ratio (COP), shown beside them; safety: the bounds the
    safety metric watches and displays draw; display: signal name -> (display unit, scale),
    displayed value = stored value * scale (overrides the display's own choice of unit);
    clutch: the plant's ``Clutch``. None: the plant has no such signal.
    """

    useful_heat: str | None = None
    input_power: str | None = None
    efficiency: str | None = None
    safety: tuple[SafetyBound, ...] = ()
    display: Mapping[str, tuple[str, float]] = field(default_factory=dict)
    clutch: Clutch | None = None


@dataclass(frozen=True)
class PlantSignals:
    """The signals of a plant, in vector order.

    sensors: the outputs a real installation measures (empty: every output is measurable,
    without default noise); derived: measurements computed from sensor readings. Controllers
    and estimators receive only measurements (``acstudy.measurements``); traces and metrics see
    every output. modes: the names of the plant's discrete modes (see ``OperatingPoint.mode``),
    empty for a single-mode plant. internal: signals the simulator reports each sample besides
    the outputs (active mode, events), in ``PlantSimulator.internals()`` order.
    """

    states: tuple[Signal, ...]
    inputs: tuple[Signal, ...]
    disturbances: tuple[Signal, ...]
    outputs: tuple[Signal, ...]
    sensors: tuple[Sensor, ...] = ()
    derived: tuple[DerivedMeasurement, ...] = ()
    modes: tuple[str, ...] = ()
    internal: tuple[Signal, ...] = ()
    parameters: tuple[Parameter, ...] = ()
    roles: SignalRoles = SignalRoles()

    def names(self, kind: str) -> tuple[str, ...]:
        """Names of ``kind`` ("states", "inputs", "disturbances" or "outputs")."""
        return tuple(s.name for s in getattr(self, kind))

    def index(self, kind: str, name: str) -> int:
        """Position of signal ``name`` in the ``kind`` vector; KeyError naming the choices."""
        names = self.names(kind)
        if name not in names:
            raise KeyError(f"no {kind[:-1]} named {name!r}; the plant has {', '.join(names)}")
        return names.index(name)

    def nominal_disturbances(self) -> np.ndarray:
        return np.array([s.nominal for s in self.disturbances], dtype=float)

    def slew_limits(self) -> dict[str, float]:
        """Input name -> its declared slew (unit/s), for the inputs that have one: what no
        controller's applied input exceeds (e.g. a default for a controller's own rate limits)."""
        return {s.name: s.slew for s in self.inputs if math.isfinite(s.slew)}

    def sensor_time_constants(self) -> dict[str, float]:
        """Sensed output -> its sensor's time constant (s), for the sensors that lag."""
        return {s.output: s.time_constant for s in self.sensors if s.time_constant > 0}


SIDES = ("above", "below")


def roles_record(roles: SignalRoles) -> dict:
    """``roles`` as JSON-ready data (the ``roles`` of a trace file's metadata)."""
    return {"useful_heat": roles.useful_heat, "input_power": roles.input_power,
            "efficiency": roles.efficiency,
            "safety": [{"signal": b.signal, "side": b.side, "threshold": b.threshold}
                       for b in roles.safety],
            "display": {name: [unit, scale] for name, (unit, scale) in roles.display.items()}}


def roles_from_record(record: object) -> SignalRoles:
    """The ``SignalRoles`` of ``roles_record`` data (None: no roles, ``SignalRoles()``);
    ValueError naming the key that is not what ``roles_record`` writes."""
    if record is None:
        return SignalRoles()
    if not isinstance(record, dict):
        raise ValueError(f"roles: expected an object, found {type(record).__name__}")
    names = {}
    for key in ("useful_heat", "input_power", "efficiency"):
        value = record.get(key)
        if value is not None and not isinstance(value, str):
            raise ValueError(f"roles.{key}: expected a signal name or null, found {value!r}")
        names[key] = value
    bounds = []
    for index, bound in enumerate(record.get("safety") or []):
        where = f"roles.safety[{index}]"
        if not isinstance(bound, dict) or not isinstance(bound.get("signal"), str) or \
                bound.get("side") not in SIDES or \
                not isinstance(bound.get("threshold"), (int, float)) or \
                isinstance(bound.get("threshold"), bool):
            raise ValueError(f"{where}: expected {{signal: name, side: 'above' or 'below', "
                             f"threshold: number}}, found {bound!r}")
        bounds.append(SafetyBound(bound["signal"], bound["side"], float(bound["threshold"])))
    display = {}
    for name, entry in (record.get("display") or {}).items():
        if not (isinstance(entry, (list, tuple)) and len(entry) == 2
                and isinstance(entry[0], str) and isinstance(entry[1], (int, float))
                and not isinstance(entry[1], bool)):
            raise ValueError(f"roles.display.{name}: expected [unit, scale], found {entry!r}")
        display[name] = (entry[0], float(entry[1]))
    return SignalRoles(**names, safety=tuple(bounds), display=display)
