"""A switching controller's partition of its scheduling box, as the report draws it.

A switched controller (e.g. one LPV controller per subset of the scheduling box, switched with
hysteresis) may offer ``switching_partition() -> SwitchingPartition`` (the
``SwitchingController`` capability of :mod:`acstudy.protocols`). The runner stores it with each
run record (``partition``); the report then draws the mode sequence on the partition: every
mode's box, the switching thresholds, the scheduling trajectory coloured by the active mode and
the switch events on it (:func:`acstudy.figures.partition_figure`).

Modes are numbered from 1, in the order of ``modes``, as in the controller's internal signal
``mode``. Values are in SI units, like the traces.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class SwitchingThreshold:
    """Mode ``source`` switches to mode ``target`` (both 1-based) when scheduling signal
    ``signal`` crosses ``value`` (SI unit): upwards when target > source, downwards
    otherwise."""

    source: int
    target: int
    signal: str
    value: float


@dataclass(frozen=True)
class SwitchingPartition:
    """modes: per mode its box, scheduling signal -> (lower, upper) (SI; boxes may overlap);
    thresholds: where the controller switches; schedule: scheduling signal -> the trace column
    holding the value the switching logic sees (default ``output/SIGNAL``, e.g. an internal
    signal with the filtered, clipped scheduling value)."""

    modes: tuple[Mapping[str, tuple[float, float]], ...]
    thresholds: tuple[SwitchingThreshold, ...] = ()
    schedule: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.modes:
            raise ValueError("a switching partition needs at least one mode")
        names = set(self.modes[0])
        for i, box in enumerate(self.modes, start=1):
            if set(box) != names:
                raise ValueError(f"mode {i} bounds {sorted(box)}, mode 1 bounds {sorted(names)}: "
                                 "every mode must bound the same scheduling signals")
            for name, (lower, upper) in box.items():
                if not (math.isfinite(lower) and math.isfinite(upper) and lower <= upper):
                    raise ValueError(f"mode {i}: {name} interval [{lower}, {upper}] must be "
                                     "finite and increasing")
        for t in self.thresholds:
            if not (1 <= t.source <= len(self.modes) and 1 <= t.target <= len(self.modes)
                    and t.source != t.target):
                raise ValueError(f"threshold {t.source} -> {t.target} must name two different "
                                 f"modes of 1..{len(self.modes)}")
            if t.signal not in names or not math.isfinite(t.value):
                raise ValueError(f"threshold {t.source} -> {t.target} on {t.signal!r} must be a "
                                 f"finite value of a scheduling signal ({', '.join(sorted(names))})")
        unknown = sorted(set(self.schedule) - names)
        if unknown:
            raise ValueError(f"schedule names {unknown}, which no mode bounds")

    @property
    def signals(self) -> tuple[str, ...]:
        """The scheduling signals, in the modes' order."""
        return tuple(self.modes[0])

    @property
    def switching_signals(self) -> tuple[str, ...]:
        """The scheduling signals along which the modes differ (or that a threshold is on)."""
        return tuple(n for n in self.signals
                     if len({tuple(box[n]) for box in self.modes}) > 1
                     or any(t.signal == n for t in self.thresholds))

    def column(self, signal: str) -> str:
        """The trace column with the scheduling value of ``signal``."""
        return self.schedule.get(signal, f"output/{signal}")

    def to_record(self) -> dict[str, Any]:
        """JSON-ready form (the run record's ``partition``)."""
        return {"modes": [{n: [float(a), float(b)] for n, (a, b) in box.items()}
                          for box in self.modes],
                "thresholds": [{"source": t.source, "target": t.target, "signal": t.signal,
                                "value": float(t.value)} for t in self.thresholds],
                "schedule": dict(self.schedule)}

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> SwitchingPartition:
        """The partition of a run record's ``partition`` (ValueError when malformed)."""
        try:
            return cls(modes=tuple({n: (float(a), float(b)) for n, (a, b) in box.items()}
                                   for box in record["modes"]),
                       thresholds=tuple(SwitchingThreshold(int(t["source"]), int(t["target"]),
                                                           str(t["signal"]), float(t["value"]))
                                        for t in record.get("thresholds", ())),
                       schedule={str(k): str(v) for k, v in record.get("schedule", {}).items()})
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"malformed switching partition: {exc}") from None
