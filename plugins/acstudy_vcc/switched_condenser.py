"""Condenser modes of "vcc-switched": which of its superheated and subcooled zones exist.

Slots (``cycle.STATES``): zeta_c1, zeta_c2, pc, h_co, Tw_c1, Tw_c2, Tw_c3. The ``h_co`` slot is
the condenser outlet (valve inlet) enthalpy in every mode.

- "subcooled": superheated + two-phase + subcooled zones, the rows of ``cycle.build_cycle``.
- "two-phase-outlet": superheated + two-phase (quality 1 -> x_co over 1 - zeta_c1; x_co =
  (h_co - h_f) / h_fg a state, the valve takes the homogeneous mixture); zeta_c2 is frozen and
  Tw_c3 a pseudo-state relaxing to Tw_c2.
- "saturated-inlet": two-phase (1 -> 0) + subcooled; zeta_c1 frozen at 0, the compressor
  discharge enters the two-phase zone (a small discharge superheat is lumped into it), Tw_c1 a
  pseudo-state relaxing to Tw_c2. The condenser of a stopped compressor, or of a wet suction.
- "two-phase": one two-phase zone (1 -> x_co) over the whole condenser, both pseudo walls
  relaxing to Tw_c2: the condenser of an equalized (stopped) system.
- "vapour": one well-mixed vapour zone (enthalpy h_co, wall Tw_c2): the condenser a stopped
  compressor's valve has drained of liquid. zeta_c1 and zeta_c2 frozen at 0 and 1.

Guards (crossing 0 upward = the zone must appear or vanish), with hysteresis:

- superheated zone: vanishes when zeta_c1 falls through ``ZETA_OFF``, when the discharge
  enthalpy h_dis falls through h_g (a wet compression saturates the discharge: a superheated
  zone fed below saturation has no meaning, and its vapour properties would leave their table)
  or when the desuperheating load m_comp (h_dis - h_g) falls through ``DESUPERHEAT_OFF`` (W):
  the compressor stops. The zone's mean enthalpy (h_dis + h_g) / 2 is that of a zone fed by
  the discharge; without inflow its vapour desuperheats on the wall within its time constant
  m_1 c_p / (alpha_1 A_i zeta_c1), about 0.1 s, and the zone is lumped into the two-phase
  zone (its energy kept by the reset map), which carries its own enthalpy state (pc and
  h_co); appears when the desuperheating load rises through ``DESUPERHEAT_ON`` (W), zero with
  the compressor stopped;
- subcooled zone: vanishes when zeta_c3 falls through ``ZETA_OFF``; appears when the subcooled
  length holding the same mass, zeta_c3_eq = L_tp (rho_tp(1->x_co) - rho_tp(1->0)) /
  (rho_3 - rho_tp(1->0)), rises through ``ZETA_ON`` (L_tp the two-phase length, rho_3 the
  liquid density at (h_f + h_co)/2). As in the evaporator, x_co is then slightly below 0: the
  two-phase-outlet modes lump a thin subcooled fringe, since a subcooled zone always holds more
  refrigerant than the two-phase one it replaces at the same pressure;
- vapour only: from "two-phase" when x_co rises through 1 + ``VAPOUR_BAND``, back when it falls
  through 1 - ``VAPOUR_BAND`` (a saturated-vapour two-phase zone and a vapour zone at h_g hold
  the same mass, so the map only polishes h_co).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from acstudy_vcc.cycle import _wall_rows
from acstudy_vcc.heat_exchangers import HeatExchanger, Zone
from acstudy_vcc.parameters import VccParams
from acstudy_vcc.switched_evaporator import PSEUDO_TIME, ZETA_OFF, ZETA_ON, two_phase_density

CONDENSER_MODES = ("subcooled", "two-phase-outlet", "saturated-inlet", "two-phase", "vapour")
HAS_SUPERHEATED = {"subcooled": True, "two-phase-outlet": True, "saturated-inlet": False,
                   "two-phase": False, "vapour": False}
HAS_SUBCOOLED = {"subcooled": True, "two-phase-outlet": False, "saturated-inlet": True,
                 "two-phase": False, "vapour": False}
VAPOUR_BAND = 0.002    # half-width of the hysteresis in x_co about 1 (two-phase <-> vapour), -
DESUPERHEAT_ON = 300.0  # W: desuperheating load above which the superheated zone appears
DESUPERHEAT_OFF = 100.0  # W: desuperheating load below which it vanishes (compressor stopped)
NEW_ZONE = 0.03        # length of a superheated zone when it appears, -
DISCHARGE_SCALE = 1e3  # J/kg: the superheated zone's guard on a saturated discharge, per unit


def condenser_mode(superheated: bool, subcooled: bool) -> str:
    """The mode name with the given zones and a two-phase zone."""
    return next(m for m in CONDENSER_MODES[:4]
                if HAS_SUPERHEATED[m] == superheated and HAS_SUBCOOLED[m] == subcooled)


def lengths(mode: str, zc1, zc2):
    """The lengths (zeta_c1, zeta_c2, zeta_c3) of the zones whose walls are Tw_c1, Tw_c2,
    Tw_c3 in ``mode``, from the two length slots (the vapour mode's zone has the wall Tw_c2)."""
    if mode == "vapour":
        return 0.0, 1.0, 0.0
    if mode == "subcooled":
        return zc1, zc2, 1 - zc1 - zc2
    if mode == "two-phase-outlet":
        return zc1, 1 - zc1, 0.0
    if mode == "saturated-inlet":
        return 0.0, zc2, 1 - zc2
    if mode == "two-phase":
        return 0.0, 1.0, 0.0
    raise ValueError(f"unknown condenser mode {mode!r}")


@dataclass
class CondenserPart:
    """One condenser mode's expressions (heat into the refrigerant positive).

    ``rows`` and ``rhs(m_c, m_v, h_v)``: the rows of slots 5-11 (row 7 - 5 = 2 is d/dt of
    ``mass``), h_v the enthalpy the valve flow m_v carries (h_co forward); ``enthalpy`` H (J),
    ``wall_energy`` C_w sum zeta_k Tw_k (J);
    ``valve_inlet`` {rho, T}; ``heat_from_air`` (W, negative: heat to the air); ``lengths``;
    ``guards(m_c)`` [superheated zone, subcooled zone]; ``quality`` x_co;
    ``subcooled_length`` zeta_c3 (its mass equivalent where the zone is absent).
    """

    rows: list
    rhs: object
    mass: ca.MX
    enthalpy: ca.MX
    wall_energy: ca.MX
    valve_inlet: dict
    heat_from_air: ca.MX
    lengths: tuple
    guards: object
    quality: ca.MX
    subcooled_length: ca.MX


def condenser_part(mode: str, props, params: VccParams, x: ca.MX, sat: dict, inlet_enthalpy,
                   air_flow, air_temperature) -> CondenserPart:
    """The condenser in ``mode`` at state x (12 slots), ``sat`` = saturation at pc; the inlet
    enthalpy is the compressor discharge's."""
    zc1, zc2, pc, h_co, Tw1, Tw2, Tw3 = ca.vertsplit(x[5:])
    par = params.condenser
    V, a = par.volume, par.inner_area
    hg, hf = sat["h_g"], sat["h_f"]
    x_co = (h_co - hf) / (hg - hf)
    z1, z2, z3 = lengths(mode, zc1, zc2)
    eps = 1 - ca.exp(-par.ua_air / (air_flow * params.air_cp))

    def air(z, Tw):
        return z * eps * air_flow * params.air_cp * (air_temperature - Tw)

    def two_phase_zone(z, x_out):
        rho, gamma = two_phase_density(sat, 1.0, x_out)
        liquid, vapour = sat["rho_f"] * (1 - gamma), sat["rho_g"] * gamma
        m, H = V * z * (liquid + vapour), V * z * (liquid * hf + vapour * hg)
        return Zone(z, m, H, V * z, Tw2, par.alpha_two_phase * a * z * (Tw2 - sat["T"]),
                    air(z, Tw2))

    if mode == "vapour":
        return _vapour_part(props, par, x, sat, inlet_enthalpy, air)
    zones = []
    if HAS_SUPERHEATED[mode]:
        h1 = (inlet_enthalpy + hg) / 2
        vap = props.vapour(pc, h1, sat)
        m1 = V * z1 * vap["rho"]
        zones.append(Zone(z1, m1, m1 * h1, V * z1, Tw1,
                          par.alpha_superheated * a * z1 * (Tw1 - vap["T"]), air(z1, Tw1)))
    tp = two_phase_zone(z2, 0.0 if HAS_SUBCOOLED[mode] else x_co)
    zones.append(tp)
    liq = props.liquid(pc, ca.fmin((hf + h_co) / 2, hf), sat)
    if HAS_SUBCOOLED[mode]:
        # the zone's own mean state, also above h_f: a held liquid whose pressure falls under
        # it (a stopped condenser behind a closed valve) gives its heat to the wall and cools
        # to saturation instead of keeping its running enthalpy
        h3 = (hf + h_co) / 2
        liq = props.liquid(pc, h3, sat)
        m3 = V * z3 * liq["rho"]
        zones.append(Zone(z3, m3, m3 * h3, V * z3, Tw3,
                          par.alpha_subcooled * a * z3 * (Tw3 - liq["T"]), air(z3, Tw3)))
        valve_inlet = props.liquid(pc, h_co, sat)
        subcooled_length = z3
    else:
        mixture = 1 / (x_co / sat["rho_g"] + (1 - x_co) / sat["rho_f"])
        outlet = props.liquid(pc, ca.fmin(h_co, hf), sat)
        wet = x_co > 0
        valve_inlet = {"rho": ca.if_else(wet, mixture, outlet["rho"]),
                       "T": ca.if_else(wet, sat["T"], outlet["T"])}
        saturated, _ = two_phase_density(sat, 1.0, 0.0)
        mean, _ = two_phase_density(sat, 1.0, x_co)
        subcooled_length = z2 * (mean - saturated) / (liq["rho"] - saturated)
    hx = HeatExchanger(zones, pc, sat, par.wall_heat_capacity)
    walls, wall_rhs = _wall_rows(hx)
    mass = sum((z.mass for z in zones), ca.MX(0.0))

    def energy(zone):
        return [(1.0, zone.enthalpy), (-zone.volume, pc)]

    def scaled(c, zone):
        return [(c, zone.mass)]

    def pseudo(T):
        return [(1.0, T)], (Tw2 - T) / PSEUDO_TIME

    rows: list = [None] * 7
    rhs_fixed: list = [None] * 7
    rows[2] = [(1.0, z.mass) for z in zones]
    if mode == "subcooled":
        c1, c2, c3 = zones
        rows[0] = energy(c1) + scaled(-hg, c1)
        rows[1] = energy(c2) + scaled(hg, c1) + scaled(hf, c3)
        rows[3] = energy(c3) + scaled(-hf, c3)
        rows[4:] = walls
    elif mode == "two-phase-outlet":
        c1, c2 = zones
        rows[0] = energy(c1) + scaled(-hg, c1)
        rows[1] = [(1.0, zc2)]
        rows[3] = energy(c2) + scaled(hg, c1)
        rows[4:6] = walls
        rows[6], rhs_fixed[6] = pseudo(Tw3)
    elif mode == "saturated-inlet":
        c2, c3 = zones
        rows[0] = [(1.0, zc1)]
        rows[1] = energy(c2) + scaled(hf, c3)
        rows[3] = energy(c3) + scaled(-hf, c3)
        rows[4], rhs_fixed[4] = pseudo(Tw1)
        rows[5:] = walls
    else:
        (c2,) = zones
        rows[0], rows[1] = [(1.0, zc1)], [(1.0, zc2)]
        rows[3] = energy(c2) + scaled(-hg, c2)
        rows[4], rhs_fixed[4] = pseudo(Tw1)
        rows[5] = walls[0]
        rows[6], rhs_fixed[6] = pseudo(Tw3)

    def rhs(m_c, m_v, h_v):
        h_dis = inlet_enthalpy
        f = list(rhs_fixed)
        f[2] = m_c - m_v
        if mode == "subcooled":
            f[0] = m_c * (h_dis - hg) + zones[0].heat_to_refrigerant
            f[1] = m_c * hg - m_v * hf + zones[1].heat_to_refrigerant
            f[3] = m_v * (hf - h_v) + zones[2].heat_to_refrigerant
            f[4:] = wall_rhs
        elif mode == "two-phase-outlet":
            f[0] = m_c * (h_dis - hg) + zones[0].heat_to_refrigerant
            f[1] = 0.0
            f[3] = m_c * hg - m_v * h_v + zones[1].heat_to_refrigerant
            f[4:6] = wall_rhs
        elif mode == "saturated-inlet":
            f[0] = 0.0
            f[1] = m_c * h_dis - m_v * hf + zones[0].heat_to_refrigerant
            f[3] = m_v * (hf - h_v) + zones[1].heat_to_refrigerant
            f[5:] = wall_rhs
        else:
            f[0] = f[1] = 0.0
            f[3] = m_c * (h_dis - hg) - m_v * (h_v - hg) + zones[0].heat_to_refrigerant
            f[5] = wall_rhs[0]
        return f

    def guards(m_c):
        load = m_c * (inlet_enthalpy - hg)
        sh = ca.fmax(ca.fmax(ZETA_OFF - z1, (hg - inlet_enthalpy) / DISCHARGE_SCALE),
                     1 - load / DESUPERHEAT_OFF) \
            if HAS_SUPERHEATED[mode] else load / DESUPERHEAT_ON - 1
        sc = ZETA_OFF - z3 if HAS_SUBCOOLED[mode] else subcooled_length - ZETA_ON
        vapour = x_co - 1 - VAPOUR_BAND if mode == "two-phase" else ca.MX(-1.0)
        return [sh, sc, vapour]

    heat_from_air = sum((z.heat_from_air for z in zones), ca.MX(0.0))
    enthalpy = sum((z.enthalpy for z in zones), ca.MX(0.0))
    wall = par.wall_heat_capacity * (z1 * Tw1 + z2 * Tw2 + z3 * Tw3)
    return CondenserPart(rows, rhs, mass, enthalpy, wall, valve_inlet, heat_from_air,
                         (z1, z2, z3), guards, x_co, subcooled_length)


def _vapour_part(props, par, x, sat, inlet_enthalpy, air) -> CondenserPart:
    """The "vapour" mode (module docstring)."""
    zc1, zc2, pc, h_co, Tw1, Tw2, Tw3 = ca.vertsplit(x[5:])
    V = par.volume
    vap = props.vapour(pc, h_co, sat)
    m = V * vap["rho"]
    Q = par.alpha_superheated * par.inner_area * (Tw2 - vap["T"])
    Qa = air(1.0, Tw2)
    hg = sat["h_g"]
    x_co = (h_co - sat["h_f"]) / (hg - sat["h_f"])
    rows = [[(1.0, zc1)], [(1.0, zc2)], [(1.0, m)], [(1.0, m * h_co), (-V, pc), (-hg, m)],
            [(1.0, Tw1)], [(par.wall_heat_capacity, Tw2)], [(1.0, Tw3)]]

    def rhs(m_c, m_v, h_v):
        return [0.0, 0.0, m_c - m_v, m_c * (inlet_enthalpy - hg) - m_v * (h_v - hg) + Q,
                (Tw2 - Tw1) / PSEUDO_TIME, Qa - Q, (Tw2 - Tw3) / PSEUDO_TIME]

    def guards(m_c):
        return [ca.MX(-1.0), ca.MX(-1.0), 1 - VAPOUR_BAND - x_co]
    return CondenserPart(rows, rhs, m, m * h_co, par.wall_heat_capacity * Tw2,
                         {"rho": vap["rho"], "T": vap["T"]}, Qa, (1.0, 0.0, 0.0), guards, x_co,
                         ca.MX(0.0))
