"""Time-varying input bounds a scenario declares (``[scenarios.NAME] limits``).

``limits = { Nc = { max = { kind = "sc03-compressor-speed" } } }``: an input's ``max`` and/or
``min`` is a signal (in the input's unit) that narrows the plant's static input range at every
sample, e.g. the speed a belt-driven compressor cannot exceed at the engine's speed. The runner
saturates the controller's command to it at the saturation step, before the slew limit
(``acstudy.simulate``), so the plant, the controller (through ``applied``, its anti-windup)
and the trace all see the bounded input; the trace logs the bound as ``input_max/NAME`` and
``input_min/NAME``. Validation (``limit_errors``): the input exists and is not forced by the
scenario, the bound stays inside the input's static range and min never exceeds max over the
scenario's samples.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy.errors import hint
from acstudy.protocols import PlantSignals
from acstudy.signals import SignalContext, SignalSource

#: a bound's side -> the trace group that logs it
SIDES = MappingProxyType({"min": "input_min", "max": "input_max"})


class LimitDecl(BaseModel):
    """One input's time-varying bounds: signals in the input's unit."""

    model_config = ConfigDict(extra="forbid", strict=True)

    max: dict[str, Any] | None = Field(
        None, description='Upper bound: a signal { kind = "<signal plugin>", <its params> }, '
                          "inside the input's static range.")
    min: dict[str, Any] | None = Field(
        None, description="Lower bound: a signal as max, at most max at every sample.")

    @model_validator(mode="after")
    def _some_bound(self):
        if self.max is None and self.min is None:
            raise ValueError("give max, min or both")
        return self

    def signals(self) -> dict[str, dict[str, Any]]:
        """Side ("min", "max") -> the declared signal, for the sides given."""
        return {side: getattr(self, side) for side in SIDES if getattr(self, side) is not None}


def build_signal(registry: Any, decl: dict[str, Any], study_dir: Path) -> SignalSource:
    """The source of a declared signal ``{kind, params...}`` whose kind and params the study
    validated (``registry``: an ``acstudy.plugins.Registry``)."""
    component = registry.get("signal", decl["kind"])
    params = {k: v for k, v in decl.items() if k != "kind"}
    validated = component.params.model_validate(params, context={"study_dir": study_dir}) \
        if component.params else None
    return component.factory(validated, SignalContext(study_dir))


def limit_errors(scenario_key: str, scenario: Any, signals: PlantSignals,
                 build: Callable[[dict[str, Any]], SignalSource]) -> list[tuple[str, str]]:
    """(key, message) for each problem of ``scenario.limits`` (``scenario_key``: e.g.
    "scenarios.sc03") on a plant with ``signals``; ``build`` makes a declared signal's
    source (its kind and params already validated)."""
    errors = []
    inputs = signals.names("inputs")
    times = np.arange(round(scenario.duration / scenario.sample_time) + 1) * scenario.sample_time
    for name, limit in scenario.limits.items():
        key = f"{scenario_key}.limits.{name}"
        if name not in inputs:
            errors.append((key, f"the plant has no input {name!r} (it has: {', '.join(inputs)})"
                           + hint(name, inputs)))
            continue
        if name in scenario.inputs:
            errors.append((key, f"{name} is forced by {scenario_key}.inputs.{name}: a forced "
                                "input takes no limits"))
            continue
        s = signals.inputs[inputs.index(name)]
        values = {}
        for side, decl in limit.signals().items():
            v = values[side] = np.broadcast_to(np.asarray(build(decl)(times), dtype=float),
                                               times.shape)
            outside = ~((v >= s.lower) & (v <= s.upper))  # NaN counts as outside
            if outside.any():
                k = int(np.argmax(outside))
                errors.append((f"{key}.{side}", f"the bound is {v[k]:g} {s.unit} at t = "
                               f"{times[k]:g} s, outside {name}'s range {s.lower:g}-{s.upper:g} "
                               f"{s.unit}"))
        if len(values) == 2 and (values["min"] > values["max"]).any():
            k = int(np.argmax(values["min"] > values["max"]))
            errors.append((key, f"min ({values['min'][k]:g} {s.unit}) exceeds max "
                                f"({values['max'][k]:g} {s.unit}) at t = {times[k]:g} s"))
    return errors


def input_bounds(signals: PlantSignals, limits: Mapping[str, Mapping[str, SignalSource]],
                 times: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Per sample the inputs' (lower, upper) bounds, arrays (samples x inputs): the static
    range narrowed by ``limits`` (input -> side -> source); and the declared bounds as trace
    columns ("input_max/Nc" -> values at ``times``)."""
    lower = np.tile([s.lower for s in signals.inputs], (len(times), 1)).astype(float)
    upper = np.tile([s.upper for s in signals.inputs], (len(times), 1)).astype(float)
    columns = {}
    for name, sides in limits.items():
        j = signals.index("inputs", name)
        for side, source in sides.items():
            bound = lower if side == "min" else upper
            clip = np.maximum if side == "min" else np.minimum
            bound[:, j] = clip(bound[:, j], source(times))
            columns[f"{SIDES[side]}/{name}"] = bound[:, j].copy()
    return lower, upper, columns


def initial_outside(point, signals: PlantSignals, limits: Mapping[str, object],
                    lower: np.ndarray, upper: np.ndarray) -> str | None:
    """Why the initial point's inputs lie outside the scenario's bounds at t = 0 (the run would
    start with a step of the saturated input), or None."""
    for name in limits:
        j = signals.index("inputs", name)
        u, lo, hi = float(point.inputs[j]), float(lower[j]), float(upper[j])
        if not lo <= u <= hi:
            return (f"the initial point's {name} = {u:g} lies outside the bounds {lo:g}-{hi:g} "
                    f"at t = 0 (trim at other initial targets)")
    return None
