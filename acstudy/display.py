"""How a study's signals are shown, shared by the Rerun recording and the report: display units
and which signals of a scenario go where.

Display units follow the field's habits; the stored traces stay SI. Per signal (all its groups,
every run) the typical magnitude ``m`` (median of the finite absolute values) decides:

- ``Pa``: kPa if m < 1 MPa (evaporator side), bar otherwise (condenser side);
- ``K``: degC if m > 100 K (an absolute temperature), kelvin otherwise (a temperature
  difference: superheat, subcooling);
- ``W``: kW if m >= 100 W;
- anything else unchanged;

unless the plant's ``SignalRoles.display`` names the signal's unit and scale.

Layout of a scenario: its tracked outputs (with references and, for the signals of the safety
metric's bounds, the thresholds); the inputs; the disturbances the scenario declares; energy
(the plant's useful heat, input power and efficiency, ``energy_signals``); the other outputs;
each controller's internal signals in groups by name prefix (see ``internal_groups``).
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np

from acstudy.plantsignals import SafetyBound, SignalRoles

TRUTH_GROUPS = ("output", "state", "disturbance")  # where an estimate's true value may be
NOMINAL = "nominal"  # the variant of the runs of a study without variants


@dataclass(frozen=True)
class DisplayUnit:
    """A display unit: displayed value = stored SI value * scale + offset."""

    unit: str
    scale: float = 1.0
    offset: float = 0.0

    def __call__(self, values: np.ndarray) -> np.ndarray:
        return np.asarray(values, dtype=np.float64) * self.scale + self.offset


def display_unit(unit: str, typical: float) -> DisplayUnit:
    """The display unit of a signal stored in ``unit`` whose typical magnitude is ``typical``."""
    if unit == "Pa":
        return DisplayUnit("kPa", 1e-3) if typical < 1e6 else DisplayUnit("bar", 1e-5)
    if unit == "K" and typical > 100.0:
        return DisplayUnit("degC", 1.0, -273.15)
    if unit == "W" and typical >= 100.0:
        return DisplayUnit("kW", 1e-3)
    return DisplayUnit(unit)


def run_variant(run: dict) -> str:
    """A manifest run's variant (``nominal`` in a manifest without variants)."""
    return run.get("variant") or NOMINAL


def variant_names(manifest: dict) -> list[str]:
    """Variants in declaration order (``manifest["variants"]``), then any only runs mention."""
    names = list(manifest.get("variants") or {})
    names += [run_variant(run) for run in manifest["runs"]]
    return list(dict.fromkeys(names))


#: most variants whose runs a recording and the report's trace figures show
MAX_SHOWN_VARIANTS = 24


def shown_variants(manifest: dict, overall=None) -> list[str]:
    """The variants whose runs are drawn: every one up to ``MAX_SHOWN_VARIANTS``; beyond, the
    main one, the declared ones and, per scenario and controller, the plant with the largest
    and the one with the median mean J over its seeds (``overall``: a DataFrame of the J rows,
    columns controller, scenario, variant, value), in declaration order."""
    names = variant_names(manifest)
    if len(names) <= MAX_SHOWN_VARIANTS:
        return names
    kinds = manifest.get("variants") or {}
    keep = {main_variant(manifest)} | {n for n in names
                                       if (kinds.get(n) or {}).get("kind") == "declared"}
    if overall is not None and len(overall):
        plants = overall.groupby(["scenario", "controller", "variant"])["value"].mean()
        for _, group in plants.groupby(level=["scenario", "controller"]):
            ordered = group.sort_values(kind="stable")
            keep |= {ordered.index[-1][2], ordered.index[(len(ordered) - 1) // 2][2]}
    return [n for n in names if n in keep]


def main_variant(manifest: dict) -> str:
    """The variant shown as a study without variants is: nominal, else the first."""
    names = variant_names(manifest)
    return NOMINAL if NOMINAL in names or not names else names[0]


def base_signal(name: str) -> str:
    """The signal a column name is about: ``E.X`` (estimator E's estimate of X) is about X."""
    return name.rsplit(".", 1)[-1]


def display_units(
    columns: Iterable[tuple[str, np.ndarray]], units: dict[str, str],
    roles: SignalRoles = SignalRoles(),
) -> dict[str, DisplayUnit]:
    """Display unit per column ``group/signal``, one per (base signal, SI unit) so that an
    output, its reference, measurement and estimates always agree. ``columns`` yields
    (column, values) pairs, possibly repeated over runs; ``units`` gives each column's SI unit;
    ``roles.display`` (signal -> (unit, scale)) overrides the choice for its signals."""
    magnitudes: dict[tuple[str, str], list[np.ndarray]] = {}
    names = []
    for column, values in columns:
        key = (base_signal(column.split("/", 1)[1]), units.get(column, ""))
        values = np.abs(np.asarray(values, dtype=np.float64))
        magnitudes.setdefault(key, []).append(values[np.isfinite(values)])
        names.append((column, key))
    typical = {
        key: float(np.median(np.concatenate(parts))) if sum(map(len, parts)) else 0.0
        for key, parts in magnitudes.items()
    }
    overrides = {name: DisplayUnit(unit, scale) for name, (unit, scale) in roles.display.items()}
    return {column: overrides.get(key[0]) or display_unit(key[1], typical[key])
            for column, key in names}


def energy_signals(roles: SignalRoles) -> list[str]:
    """The energy group's signals: useful heat, input power, efficiency (those declared)."""
    return [s for s in (roles.useful_heat, roles.input_power, roles.efficiency) if s]


def prefix(name: str) -> str:
    """The group prefix of an internal signal: the estimator of ``E.X``, else the name up to its
    first underscore (``I_Nc`` -> ``I``), else the name without trailing digits (``w3`` -> ``w``)."""
    if "." in name:
        return name.split(".", 1)[0]
    if "_" in name.strip("_"):
        return name.strip("_").split("_", 1)[0]
    return re.sub(r"\d+$", "", name) or name


@dataclass(frozen=True)
class InternalGroup:
    """Internal signals of one controller that share a prefix and a unit (one view or panel);
    ``truths`` holds the ``group/signal`` columns of the true values the estimates among them
    are about."""

    prefix: str
    unit: str
    signals: tuple[str, ...]
    truths: tuple[str, ...] = ()

    @property
    def title(self) -> str:
        return f"{self.prefix} [{self.unit}]" if self.unit and self.unit != "-" else self.prefix


def internal_groups(
    signals: list[str], units: dict[str, str], present: set[str]
) -> list[InternalGroup]:
    """Internal ``signals`` (in order) grouped by (prefix, unit); ``units`` by signal name,
    ``present`` the columns of the controller's traces (to find true values of estimates)."""
    groups: dict[tuple[str, str], list[str]] = {}
    for signal in signals:
        groups.setdefault((prefix(signal), units.get(signal, "")), []).append(signal)
    out = []
    for (pre, unit), members in groups.items():
        truths = [
            f"{group}/{base_signal(s)}"
            for s in members if "." in s
            for group in TRUTH_GROUPS if f"{group}/{base_signal(s)}" in present
        ]
        out.append(InternalGroup(pre, unit, tuple(members), tuple(dict.fromkeys(truths))))
    return out


@dataclass(frozen=True)
class ScenarioLayout:
    """Which signals of a scenario are shown where (names, in display order); bounds: the
    safety bounds drawn as thresholds on their (shown) outputs."""

    tracked: list[str]
    inputs: list[str]
    disturbances: list[str]
    energy: list[str]
    others: list[str]
    internals: dict[str, list[InternalGroup]] = field(default_factory=dict)
    bounds: list[SafetyBound] = field(default_factory=list)


def scenario_layout(
    outputs: list[str], inputs: list[str], tracked: list[str], declared_disturbances: list[str],
    disturbances: list[str], internals: dict[str, list[InternalGroup]],
    energy_group: Sequence[str] = (), bounds: Sequence[SafetyBound] = (),
) -> ScenarioLayout:
    """The layout from the signals found in a scenario's traces (``outputs``, ``inputs``,
    ``disturbances``), the scenario's tracked outputs and declared disturbances, the plant's
    energy signals (``energy_signals``) and the safety metric's bounds."""
    first = [s for s in tracked if s in outputs]
    energy = [s for s in energy_group if s in outputs and s not in first]
    others = [s for s in outputs if s not in first and s not in energy]
    shown = [s for s in disturbances if s in declared_disturbances]
    drawn = [b for b in bounds if b.signal in outputs]
    return ScenarioLayout(first, list(inputs), shown, energy, others, internals, drawn)
