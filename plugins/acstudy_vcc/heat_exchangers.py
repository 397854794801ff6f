"""Moving-boundary heat exchangers: zone storages and heat flows as CasADi expressions.

Each zone is described by what it stores (refrigerant mass m_k, kg, and enthalpy H_k = m_k h_k,
J), its volume V_k (m3), its inlet/outlet boundary enthalpies and its heat flows. The balance
rows of the model are built from these storages by automatic differentiation (``cycle.py``), so
the total refrigerant charge sum_k m_k is an exact invariant of the equations.

Assumptions (docs/model.md): 1-D flow, no pressure drop, no axial conduction, one lumped
wall temperature per zone, linear enthalpy in single-phase zones, Zivi slip mean void fraction in
two-phase zones, dry coil, cross-flow air split by zone length over a uniform wall.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from acstudy_vcc.parameters import CondenserParams, EvaporatorParams
from acstudy_vcc.properties import Refrigerant


@dataclass
class Zone:
    """One zone: storages, wall and heat flows (heat into the refrigerant is positive)."""

    length: ca.MX          # zone length fraction zeta_k, -
    mass: ca.MX            # refrigerant mass m_k, kg
    enthalpy: ca.MX        # refrigerant enthalpy H_k, J
    volume: ca.MX          # V zeta_k, m3
    wall_temperature: ca.MX  # Tw_k, K
    heat_to_refrigerant: ca.MX  # Q_k = alpha_k A_i zeta_k (Tw_k - Tr_k), W
    heat_from_air: ca.MX   # Qa_k = zeta_k eps m_a cp_a (Ta_in - Tw_k), W


@dataclass
class HeatExchanger:
    """Zones in flow order plus the saturation state at the exchanger pressure."""

    zones: list[Zone]
    pressure: ca.MX
    saturation: dict
    wall_heat_capacity: float


def zivi_mean_void_fraction(x_in, x_out, density_ratio):
    """Mean void fraction over a linear quality profile x_in -> x_out, Zivi slip.

    c = (rho_g / rho_f)^(2/3); F(x) = x/(1-c) - c ln(c + (1-c) x)/(1-c)^2;
    gamma = (F(x_out) - F(x_in)) / (x_out - x_in).
    """
    c = density_ratio ** (2.0 / 3.0)

    def F(x):
        return x / (1 - c) - c * ca.log(c + (1 - c) * x) / (1 - c) ** 2

    return (F(x_out) - F(x_in)) / (x_out - x_in)


def _air_effectiveness(ua_air: float, m_air, cp_air: float):
    """Air-side effectiveness eps = 1 - exp(-UA_a / (m_a cp_a)) of a uniform-wall coil."""
    return 1 - ca.exp(-ua_air / (m_air * cp_air))


def _two_phase(length, volume, sat, gamma):
    """Mass and enthalpy of a two-phase zone with mean void fraction gamma."""
    liquid = sat["rho_f"] * (1 - gamma)
    vapour = sat["rho_g"] * gamma
    return volume * length * (liquid + vapour), \
        volume * length * (liquid * sat["h_f"] + vapour * sat["h_g"])


def evaporator(props: Refrigerant, par: EvaporatorParams, *, length_two_phase, pressure, sat,
               outlet_enthalpy, wall_temperatures, inlet_enthalpy, air_flow, air_temperature,
               air_cp: float) -> HeatExchanger:
    """Evaporator: zone 1 two-phase (inlet quality -> 1), zone 2 superheated to ``outlet_enthalpy``.

    The inlet enthalpy (condenser outlet) enters the zone-1 void fraction, hence its storages.
    ``sat`` = props.saturation(pressure).
    """
    x_in = (inlet_enthalpy - sat["h_f"]) / (sat["h_g"] - sat["h_f"])
    gamma = zivi_mean_void_fraction(x_in, 1.0, sat["rho_g"] / sat["rho_f"])
    eps = _air_effectiveness(par.ua_air, air_flow, air_cp)
    Tw1, Tw2 = wall_temperatures
    z1, z2 = length_two_phase, 1 - length_two_phase

    m1, H1 = _two_phase(z1, par.volume, sat, gamma)
    h2 = (sat["h_g"] + outlet_enthalpy) / 2
    vap = props.vapour(pressure, h2, sat)
    m2 = par.volume * z2 * vap["rho"]
    a = par.inner_area
    zones = [
        Zone(z1, m1, H1, par.volume * z1, Tw1, par.alpha_two_phase * a * z1 * (Tw1 - sat["T"]),
             z1 * eps * air_flow * air_cp * (air_temperature - Tw1)),
        Zone(z2, m2, m2 * h2, par.volume * z2, Tw2,
             par.alpha_superheated * a * z2 * (Tw2 - vap["T"]),
             z2 * eps * air_flow * air_cp * (air_temperature - Tw2)),
    ]
    return HeatExchanger(zones, pressure, sat, par.wall_heat_capacity)


def condenser(props: Refrigerant, par: CondenserParams, *, lengths, pressure, sat,
              outlet_enthalpy,
              wall_temperatures, inlet_enthalpy, air_flow, air_temperature,
              air_cp: float) -> HeatExchanger:
    """Condenser: zone 1 superheated (inlet -> h_g), zone 2 two-phase (1 -> 0), zone 3 subcooled.

    ``lengths`` = (zeta1, zeta2); zeta3 = 1 - zeta1 - zeta2. The inlet enthalpy (compressor
    discharge) enters the zone-1 mean enthalpy, hence its storages. ``sat`` =
    props.saturation(pressure).
    """
    gamma = zivi_mean_void_fraction(0.0, 1.0, sat["rho_g"] / sat["rho_f"])
    eps = _air_effectiveness(par.ua_air, air_flow, air_cp)
    z1, z2 = lengths
    z3 = 1 - z1 - z2
    Tw1, Tw2, Tw3 = wall_temperatures
    V, a = par.volume, par.inner_area

    h1 = (inlet_enthalpy + sat["h_g"]) / 2
    vap = props.vapour(pressure, h1, sat)
    m1 = V * z1 * vap["rho"]
    m2, H2 = _two_phase(z2, V, sat, gamma)
    h3 = (sat["h_f"] + outlet_enthalpy) / 2
    liq = props.liquid(pressure, h3, sat)
    m3 = V * z3 * liq["rho"]

    def air(z, Tw):
        return z * eps * air_flow * air_cp * (air_temperature - Tw)

    zones = [
        Zone(z1, m1, m1 * h1, V * z1, Tw1, par.alpha_superheated * a * z1 * (Tw1 - vap["T"]),
             air(z1, Tw1)),
        Zone(z2, m2, H2, V * z2, Tw2, par.alpha_two_phase * a * z2 * (Tw2 - sat["T"]),
             air(z2, Tw2)),
        Zone(z3, m3, m3 * h3, V * z3, Tw3, par.alpha_subcooled * a * z3 * (Tw3 - liq["T"]),
             air(z3, Tw3)),
    ]
    return HeatExchanger(zones, pressure, sat, par.wall_heat_capacity)
