"""Evaporator modes of "vcc-switched": its storages, balance rows, suction state and guard.

Slots (``cycle.STATES``): zeta_e1, pe, h_eo, Tw_e1, Tw_e2.

- "superheated" (mode 1): two-phase + superheated zones, the rows of ``cycle.build_cycle``; the
  two-phase zone's inlet quality is the valve's, (h_co - h_f) / h_fg at pe.
- "flooded" (mode 2): one two-phase zone over the whole evaporator; the ``h_eo`` slot holds the
  outlet enthalpy h_f + x_out h_fg (outlet quality x_out a state; x_out < 1 is a wet outlet, the
  compressor then draws the homogeneous mixture) and the ``zeta_e1`` slot (its length is 1)
  the zone's inlet quality x_in, a state of its own. x_in is carried in by the valve flow: it
  relaxes to the inflow's quality at the through-flow rate of the zone's inlet part,
  dx_in/dt = (x_target - x_in) max(m_v, 0) / (``INLET_SHARE`` m_e) (about 10 ms running, so
  the running mode is practically the tied one; frozen without inflow), x_target the valve
  flow's quality clipped to [0, min(x_out, 1)]: vapour entering a zone of lower quality (a
  stopped evaporator colder than the condenser, fed the drained condenser's vapour) condenses
  into it, and the profile flattens instead of rising above the outlet's. (Tied to the
  condenser outlet as in the superheated mode, x_in followed a drained condenser's vapour,
  1.12, and the zone could hold its mass only with an outlet quality below 0; running, the
  algebraic tie made the mode unstable after a flooding at 1600 rpm, an eigenvalue of +630 1/s
  where the run failed.) Tw_e2 is a pseudo-state relaxing to Tw_e1
  (time constant ``PSEUDO_TIME``), so the superheated zone's variables stay meaningful while it
  does not exist.

Guard (crosses 0 upward when the mode must be left), with hysteresis:

- superheated -> flooded when zeta_e2 = 1 - zeta_e1 falls through ``ZETA_OFF``;
- flooded -> superheated when the outlet is superheated (x_out > 1) and the superheated length
  that holds the same evaporator mass in the superheated mode (its two-phase zone fed at the
  valve's quality x_v), zeta_eq = (rho_tp(x_v->1) - rho_e) / (rho_tp(x_v->1) - rho_2), rises
  through ``ZETA_ON`` > ``ZETA_OFF`` (rho_tp: two-phase mean density, rho_e the evaporator's
  mean density, rho_2 the superheated-zone density at h_eo, or at h_g where the outlet is wet).
  That needs x_out slightly above 1 (a thin superheated fringe the flooded mode lumps into its
  two-phase zone): at fixed pressure a two-zone evaporator always holds less refrigerant than a
  saturated-outlet one, so no mass-preserving map could start it from x_out <= 1; the map
  starts the superheated zone at zeta_eq, so the mode it enters is inside its region even
  where x_in has not caught up with x_v. (The guard is zeta_eq - ZETA_ON times the
  denominator, which vanishes as the inlet dries after a stop.)
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from acstudy_vcc.cycle import _wall_rows
from acstudy_vcc.heat_exchangers import evaporator, zivi_mean_void_fraction
from acstudy_vcc.parameters import VccParams

EVAPORATOR_MODES = ("superheated", "flooded")
ZETA_OFF = 0.01   # superheated length below which the evaporator floods, -
ZETA_ON = 0.03    # equivalent superheated length above which it recovers, -
PSEUDO_TIME = 2.0  # time constant of the pseudo-states of absent zones, s
NEAR_UNIFORM = 1e-3  # quality change below which a two-phase zone's void fraction is a series
INLET_SHARE = 0.003  # share of the flooded zone's mass whose through-flow sets x_in, -


@dataclass
class EvaporatorPart:
    """One evaporator mode's expressions (heat into the refrigerant positive).

    ``rows`` and ``rhs(m_v, m_c, h_v)``: the rows of slots 0-4 (row 1 is d/dt of ``mass``),
    h_v the enthalpy the valve flow m_v carries; ``enthalpy`` H (J) and ``wall_energy``
    C_w sum zeta_k Tw_k (J); ``valve_side`` {rho, h}: the mean state of the two-phase zone at
    the valve, which a reverse valve flow (pe > pc) carries; ``suction``: compressor suction
    state {rho, s, T}; ``heat_from_air``, W; ``lengths`` (zeta_e1, zeta_e2); ``guard``;
    ``quality`` x_eo; ``equivalent_length`` zeta_e2 (its mass equivalent in the flooded mode).
    """

    rows: list
    rhs: object
    mass: ca.MX
    enthalpy: ca.MX
    wall_energy: ca.MX
    valve_side: dict
    suction: dict
    heat_from_air: ca.MX
    lengths: tuple
    guard: ca.MX
    quality: ca.MX
    equivalent_length: ca.MX


def two_phase_density(sat, x_in, x_out):
    """Mean density (kg/m3) and void fraction of a two-phase zone with quality x_in -> x_out
    (Zivi). Where |x_out - x_in| < ``NEAR_UNIFORM`` (a stopped system can reach any profile)
    the divided difference of ``zivi_mean_void_fraction`` is replaced by its Taylor series
    gamma(m) + gamma''(m) dx^2 / 24 about the mean quality m, gamma(x) = x / (c + (1-c) x) the
    local void fraction (c = (rho_g/rho_f)^(2/3)); the two agree to about 1e-11 there."""
    ratio = sat["rho_g"] / sat["rho_f"]
    c = ratio ** (2.0 / 3.0)
    m, dx = (x_in + x_out) / 2, x_out - x_in
    q = c + (1 - c) * m
    taylor = m / q - 2 * c * (1 - c) / q ** 3 * dx ** 2 / 24
    near = ca.fabs(dx) < NEAR_UNIFORM
    gamma = ca.if_else(near, taylor, zivi_mean_void_fraction(
        x_in, ca.if_else(near, x_in + 1.0, x_out), ratio))
    return sat["rho_f"] * (1 - gamma) + sat["rho_g"] * gamma, gamma


def mixture_state(sat, gamma) -> dict:
    """Mean density (kg/m3) and enthalpy (J/kg) of a two-phase zone of mean void fraction
    gamma."""
    liquid, vapour = sat["rho_f"] * (1 - gamma), sat["rho_g"] * gamma
    rho = liquid + vapour
    return {"rho": rho, "h": (liquid * sat["h_f"] + vapour * sat["h_g"]) / rho}


def _wet_suction(props, sat, pe, h_out, x_out):
    """Compressor suction state (rho, s, T) of a possibly wet evaporator outlet."""
    vap = props.vapour(pe, h_out, sat)
    wet_rho = 1 / (x_out / sat["rho_g"] + (1 - x_out) / sat["rho_f"])
    wet_s = sat["s_g"] - (1 - x_out) * (sat["h_g"] - sat["h_f"]) / sat["T"]
    dry = x_out >= 1
    return {"rho": ca.if_else(dry, vap["rho"], wet_rho), "s": ca.if_else(dry, vap["s"], wet_s),
            "T": ca.if_else(dry, vap["T"], sat["T"])}


def evaporator_part(mode: str, props, params: VccParams, x: ca.MX, sat: dict, inlet_enthalpy,
                    air_flow, air_temperature) -> EvaporatorPart:
    """The evaporator in ``mode`` at state x (12 slots), ``sat`` = saturation at pe;
    ``inlet_enthalpy`` the valve's (the condenser outlet's)."""
    ze1, pe, h_eo, Tw1, Tw2 = ca.vertsplit(x[:5])
    par = params.evaporator
    h_fg = sat["h_g"] - sat["h_f"]
    x_valve, x_out = (inlet_enthalpy - sat["h_f"]) / h_fg, (h_eo - sat["h_f"]) / h_fg
    x_in = x_valve if mode == "superheated" else ze1
    if mode == "superheated":
        hx = evaporator(props, par, length_two_phase=ze1, pressure=pe, sat=sat,
                        outlet_enthalpy=h_eo, wall_temperatures=(Tw1, Tw2),
                        inlet_enthalpy=inlet_enthalpy, air_flow=air_flow,
                        air_temperature=air_temperature, air_cp=params.air_cp)
        e1, e2 = hx.zones
        he12 = sat["h_g"]
        walls, wall_rhs = _wall_rows(hx)
        rows = [[(1.0, e1.enthalpy), (-e1.volume, pe), (-he12, e1.mass)],
                [(1.0, e1.mass), (1.0, e2.mass)],
                [(1.0, e2.enthalpy), (-e2.volume, pe), (-he12, e2.mass)],
                *walls]

        def rhs(m_v, m_c, h_v):
            return [m_v * (h_v - he12) + e1.heat_to_refrigerant, m_v - m_c,
                    m_c * (he12 - h_eo) + e2.heat_to_refrigerant, *wall_rhs]
        gamma1 = zivi_mean_void_fraction(x_in, 1.0, sat["rho_g"] / sat["rho_f"])
        wall = par.wall_heat_capacity * (ze1 * Tw1 + (1 - ze1) * Tw2)
        return EvaporatorPart(rows, rhs, e1.mass + e2.mass, e1.enthalpy + e2.enthalpy, wall,
                              mixture_state(sat, gamma1), props.vapour(pe, h_eo, sat),
                              e1.heat_from_air + e2.heat_from_air, (ze1, 1 - ze1),
                              ZETA_OFF - (1 - ze1), x_out, 1 - ze1)
    if mode != "flooded":
        raise ValueError(f"unknown evaporator mode {mode!r}")
    rho_mean, gamma = two_phase_density(sat, x_in, x_out)
    V = par.volume
    m_e = V * rho_mean
    H_e = V * (sat["rho_f"] * (1 - gamma) * sat["h_f"] + sat["rho_g"] * gamma * sat["h_g"])
    eps = 1 - ca.exp(-par.ua_air / (air_flow * params.air_cp))
    Q = par.alpha_two_phase * par.inner_area * (Tw1 - sat["T"])
    Qa = eps * air_flow * params.air_cp * (air_temperature - Tw1)
    rows = [[(1.0, ze1)], [(1.0, m_e)], [(1.0, H_e), (-V, pe), (-sat["h_g"], m_e)],
            [(par.wall_heat_capacity, Tw1)], [(1.0, Tw2)]]

    def rhs(m_v, m_c, h_v):
        target = ca.fmin(ca.fmax((h_v - sat["h_f"]) / h_fg, 0.0),
                         ca.fmax(ca.fmin(x_out, 1.0), 0.0))
        return [(target - x_in) * ca.fmax(m_v, 0.0) / (INLET_SHARE * m_e), m_v - m_c,
                m_v * (h_v - sat["h_g"]) - m_c * (h_eo - sat["h_g"]) + Q,
                Qa - Q, (Tw1 - Tw2) / PSEUDO_TIME]
    saturated, _ = two_phase_density(sat, x_valve, 1.0)
    rho2 = props.vapour(pe, (sat["h_g"] + ca.fmax(h_eo, sat["h_g"])) / 2, sat)["rho"]
    zeta_eq = (saturated - rho_mean) / (saturated - rho2)
    # zeta_eq - ZETA_ON times its positive denominator, which vanishes as the inlet dries
    guard = ca.fmin((saturated - rho_mean - ZETA_ON * (saturated - rho2)) / sat["rho_f"],
                    x_out - 1)
    return EvaporatorPart(rows, rhs, m_e, H_e, par.wall_heat_capacity * Tw1,
                          mixture_state(sat, gamma), _wet_suction(props, sat, pe, h_eo, x_out), Qa,
                          (1.0, 0.0), guard, x_out, zeta_eq)
