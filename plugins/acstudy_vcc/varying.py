"""The plant parameters a study may vary ([variants], [uncertainty]) of the vcc plants.

Each is one field of ``VccParams`` (``VARYING``: name, field path, unit, bounds); its name is the
field's path with the dot replaced by ``_`` (``evaporator.ua_air`` -> ``evaporator_ua_air``), a
TOML bare key. Those that enter the equations (all but the charge, ``GRAPH``) are runtime inputs
of the compiled code: ``cycle.build_cycle`` makes them the symbolic vector theta appended to the
disturbance vector, d_internal = [d; theta], so one compiled library serves every variant. The
charge enters the trim (the equilibrium's total refrigerant mass) and, through the initial
state, the simulator's projection onto the charge (docs/model.md, "Varying parameters").

Bounds (the range within which a variant is accepted, relative to the declared value p0):
heat-transfer coefficients, air-side conductances and wall heat capacities 0.2 p0-5 p0; charge
0.5 p0-1.5 p0; displacement 0.5 p0-2 p0; the efficiency factors 0.5 f0 up to 1.5 f0 or the
factor that puts the map at 1 at the reference pressure ratio and speed, whichever is lower;
the valve discharge coefficient 0.2 p0 up to 5 p0 or 1, whichever is lower.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from acstudy import Parameter, PlantError
from acstudy_vcc.parameters import VccParams


def _volumetric_cap(params: VccParams) -> float:
    """f_v with f_v eta_v(PR_ref, N_ref) = 1."""
    c = params.compressor
    eta = c.eta_v_a - c.eta_v_b * c.pressure_ratio_ref ** (1 / c.eta_v_n)
    return 1 / eta if eta > 0 else math.inf


def _isentropic_cap(params: VccParams) -> float:
    """f_s with f_s eta_s(PR_ref) = 1."""
    eta = params.compressor.eta_s
    return 1 / eta if eta > 0 else math.inf


@dataclass(frozen=True)
class Varying:
    """A varying parameter: ``path`` in ``VccParams``; bounds ``low`` p0 to ``high`` p0 (p0 the
    declared value), the upper one at most ``cap(params)``; ``in_graph``: it enters the
    equations (False: the trim only)."""

    path: tuple[str, ...]
    unit: str
    description: str
    low: float
    high: float
    cap: Callable[[VccParams], float] | None = None
    in_graph: bool = True

    @property
    def name(self) -> str:
        return "_".join(self.path)

    def value(self, params: VccParams) -> Any:
        node: Any = params
        for key in self.path:
            node = getattr(node, key)
        return node

    def bounds(self, params: VccParams) -> tuple[float, float]:
        """(lower, upper) at ``params``, to 12 significant digits (0.2 x 0.8 is 0.16)."""
        p0 = float(self.value(params))
        upper = self.high * p0
        if self.cap is not None:
            upper = max(p0, min(upper, self.cap(params)))
        return _rounded(self.low * p0), _rounded(upper)


def _rounded(value: float) -> float:
    return float(f"{value:.12g}")


def _ratio(section: str, field: str, unit: str, text: str) -> Varying:
    return Varying((section, field), unit, text, 0.2, 5.0)


VARYING: tuple[Varying, ...] = (
    _ratio("evaporator", "alpha_two_phase", "W/m2/K",
           "evaporator two-phase zone refrigerant-side heat transfer coefficient"),
    _ratio("evaporator", "alpha_superheated", "W/m2/K",
           "evaporator superheated zone refrigerant-side heat transfer coefficient"),
    _ratio("evaporator", "ua_air", "W/K", "evaporator air-side conductance UA_a"),
    _ratio("evaporator", "wall_heat_capacity", "J/K", "evaporator wall heat capacity C_w"),
    _ratio("condenser", "alpha_superheated", "W/m2/K",
           "condenser superheated zone refrigerant-side heat transfer coefficient"),
    _ratio("condenser", "alpha_two_phase", "W/m2/K",
           "condenser two-phase zone refrigerant-side heat transfer coefficient"),
    _ratio("condenser", "alpha_subcooled", "W/m2/K",
           "condenser subcooled zone refrigerant-side heat transfer coefficient"),
    _ratio("condenser", "ua_air", "W/K", "condenser air-side conductance UA_a"),
    _ratio("condenser", "wall_heat_capacity", "J/K", "condenser wall heat capacity C_w"),
    Varying(("charge",), "kg", "refrigerant charge in the two heat exchangers (the trim's "
            "total mass, not an ODE coefficient)", 0.5, 1.5, in_graph=False),
    Varying(("compressor", "displacement"), "m3", "compressor displacement V_d per revolution",
            0.5, 2.0),
    Varying(("compressor", "volumetric_efficiency_factor"), "-",
            "factor f_v on the compressor volumetric efficiency map (1: the map)", 0.5, 1.5,
            _volumetric_cap),
    Varying(("compressor", "isentropic_efficiency_factor"), "-",
            "factor f_s on the compressor isentropic efficiency map (1: the map)", 0.5, 1.5,
            _isentropic_cap),
    Varying(("valve", "discharge_coefficient"), "-", "expansion valve discharge coefficient C_d",
            0.2, 5.0, lambda params: 1.0),
)
GRAPH: tuple[str, ...] = tuple(v.name for v in VARYING if v.in_graph)
"""The parameters in the equations, in the order of theta."""
BY_NAME: dict[str, Varying] = {v.name: v for v in VARYING}


def declared(params: VccParams) -> tuple[Parameter, ...]:
    """The plant's varying parameters at ``params`` (``PlantSignals.parameters``)."""
    return tuple(Parameter(v.name, v.unit, float(v.value(params)), *v.bounds(params),
                           v.description) for v in VARYING)


def replaced(params: VccParams, values: Mapping[str, Any]) -> VccParams:
    """``params`` with the named varying parameters at ``values`` (floats, or CasADi
    expressions for ``cycle.build_cycle``: the copies are not validated)."""
    changed: dict[str, dict[str, Any]] = {}
    top: dict[str, Any] = {}
    for name, value in values.items():
        path = BY_NAME[name].path
        if len(path) == 1:
            top[path[0]] = value
        else:
            changed.setdefault(path[0], {})[path[1]] = value
    for section, fields in changed.items():
        top[section] = getattr(params, section).model_copy(update=fields)
    return params.model_copy(update=top)


def theta(params: VccParams, names: Sequence[str] = GRAPH) -> np.ndarray:
    """The values of ``names`` at ``params``."""
    return np.array([float(BY_NAME[n].value(params)) for n in names], dtype=float)


def structure(params: VccParams) -> str:
    """A key of what fixes a parametric plant's graph and compiled code: ``params`` (JSON) with
    every varying parameter, the nominal disturbances, the actuators and the sensors (which the
    runner applies, outside the graph) at their defaults."""
    reference = type(params)()
    neutral = replaced(params, {v.name: v.value(reference) for v in VARYING})
    return neutral.model_copy(update={key: getattr(reference, key) for key in (
        "nominal", "actuators", "sensors")}).model_dump_json()


def checked(parameters: Sequence[Parameter], values: Mapping[str, float]) -> dict[str, float]:
    """Every declared parameter's value: ``values`` where named, else nominal; PlantError for
    an undeclared name or a value outside its bounds (or not finite)."""
    declared_names = [p.name for p in parameters]
    unknown = [name for name in values if name not in declared_names]
    if unknown:
        raise PlantError(f"the plant has no varying parameter {', '.join(map(repr, unknown))}; "
                         f"it declares {', '.join(declared_names) or 'none'}")
    result = {p.name: p.nominal for p in parameters}
    for p in parameters:
        if p.name not in values:
            continue
        try:
            value = float(values[p.name])
        except (TypeError, ValueError):
            raise PlantError(f"parameter {p.name} = {values[p.name]!r} is not a number") \
                from None
        if not (math.isfinite(value) and p.lower <= value <= p.upper):
            raise PlantError(f"parameter {p.name} = {value:g} {p.unit} is outside its bounds "
                             f"{p.lower:g}-{p.upper:g} {p.unit} (nominal {p.nominal:g})")
        result[p.name] = value
    return result
