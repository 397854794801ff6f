"""Cycle assembly: evaporator + compressor + condenser + valve as ``Z(x) xdot = f(x, u, d)``.

States x (12): evaporator [zeta_e1, pe, h_eo, Tw_e1, Tw_e2], condenser [zeta_c1, zeta_c2, pc,
h_co, Tw_c1, Tw_c2, Tw_c3]. Inputs u = [Nc (rpm), alpha (%)]; disturbances d = [m_ea (kg/s),
T_ea_in (K), m_ca (kg/s), T_ca_in (K)]. A parametric cycle (``build_cycle(params, names)``)
takes the named varying parameters (``varying``) as the symbolic vector theta after the
disturbances: every function's argument d is then [d; theta] (``Cycle.bound`` fixes theta).

Every row of Z is the AD gradient of a symbolic storage (zone mass m_k(x), zone enthalpy H_k(x),
wall energy C_w zeta_k Tw_k, boundary positions), so d/dt sum_k m_k = 0 holds exactly:

- per zone (descriptor form): mass  dm_k/dx . xdot = w_in - w_out,
  energy (dH_k/dx - V_k dp/dx) . xdot = w_in h_in - w_out h_out + Q_k, with the internal
  boundary flows w as algebraic variables (``descriptor_*``);
- ODE form: the internal flows eliminated by combining the zone rows (energy rows minus boundary
  enthalpy times mass rows, and one total-mass row per heat exchanger);
- walls: C_w [d(zeta_k Tw_k)/dx - Tb_k db_k/dx + Tb_(k-1) db_(k-1)/dx] . xdot = Qa_k - Q_k, with
  b_k the boundary positions and Tb = (zeta_a Tw_b + zeta_b Tw_a) / (zeta_a + zeta_b) between
  zones a and b (wall energy exact). This smooth boundary temperature leans towards the shorter
  zone's wall, so a shrinking zone keeps its wall temperature bounded; the plain mean
  (Tw_a + Tw_b)/2 amplifies it by dzeta/zeta and runs away as a zone nearly vanishes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

from acstudy import Signal
from acstudy_vcc import varying
from acstudy_vcc.flow_devices import compressor, valve_mass_flow
from acstudy_vcc.heat_exchangers import HeatExchanger, condenser, evaporator
from acstudy_vcc.parameters import VccParams
from acstudy_vcc.properties import refrigerant

STATES = (
    Signal("zeta_e1", "-", "evaporator two-phase zone length fraction", 0.0, 1.0, 0.9),
    Signal("pe", "Pa", "evaporator pressure", 0.5e5, 30e5, 2.0e5),
    Signal("h_eo", "J/kg", "evaporator outlet enthalpy", nominal=4.0e5),
    Signal("Tw_e1", "K", "evaporator two-phase zone wall temperature", nominal=285.0),
    Signal("Tw_e2", "K", "evaporator superheated zone wall temperature", nominal=295.0),
    Signal("zeta_c1", "-", "condenser superheated zone length fraction", 0.0, 1.0, 0.15),
    Signal("zeta_c2", "-", "condenser two-phase zone length fraction", 0.0, 1.0, 0.7),
    Signal("pc", "Pa", "condenser pressure", 0.5e5, 34e5, 14e5),
    Signal("h_co", "J/kg", "condenser outlet enthalpy", nominal=2.6e5),
    Signal("Tw_c1", "K", "condenser superheated zone wall temperature", nominal=330.0),
    Signal("Tw_c2", "K", "condenser two-phase zone wall temperature", nominal=320.0),
    Signal("Tw_c3", "K", "condenser subcooled zone wall temperature", nominal=315.0),
)
STATE_SCALES = (1.0, 1e5, 1e4, 10.0, 10.0, 1.0, 1.0, 1e5, 1e4, 10.0, 10.0, 10.0)

INPUTS = (
    Signal("Nc", "rpm", "compressor speed", 800.0, 4000.0, 1500.0),
    Signal("alpha", "%", "expansion valve opening", 5.0, 100.0, 40.0),
)
INPUT_SCALES = (1000.0, 10.0)

DISTURBANCE_NAMES = ("m_ea", "T_ea_in", "m_ca", "T_ca_in")
DISTURBANCE_UNITS = ("kg/s", "K", "kg/s", "K")
DISTURBANCE_TEXT = ("evaporator air mass flow", "evaporator air inlet temperature",
                    "condenser air mass flow", "condenser air inlet temperature")

OUTPUTS = (
    Signal("pe", "Pa", "evaporator pressure", nominal=2.0e5),
    Signal("pc", "Pa", "condenser pressure", nominal=14e5),
    Signal("T_eo", "K", "evaporator outlet (compressor suction) temperature", nominal=273.0),
    Signal("SH", "K", "evaporator outlet superheat T_eo - Tsat(pe)", nominal=5.0),
    Signal("SC", "K", "condenser outlet subcooling Tsat(pc) - T_co", nominal=5.0),
    Signal("Q_e", "W", "evaporator capacity (heat from the air)", nominal=3600.0),
    Signal("Q_c", "W", "condenser heat rejection (heat to the air)", nominal=5400.0),
    Signal("W_c", "W", "compressor power m_comp (h_dis - h_eo)", nominal=1800.0),
    Signal("COP", "-", "coefficient of performance Q_e / W_c", nominal=2.0),
    Signal("charge", "kg", "refrigerant mass in the two heat exchangers", nominal=0.133),
    Signal("m_comp", "kg/s", "compressor mass flow", nominal=0.028),
    Signal("m_valve", "kg/s", "expansion valve mass flow", nominal=0.028),
    Signal("zeta_e1", "-", "evaporator two-phase length fraction", nominal=0.9),
    Signal("zeta_e2", "-", "evaporator superheated length fraction", nominal=0.1),
    Signal("zeta_c1", "-", "condenser superheated length fraction", nominal=0.15),
    Signal("zeta_c2", "-", "condenser two-phase length fraction", nominal=0.7),
    Signal("zeta_c3", "-", "condenser subcooled length fraction", nominal=0.15),
    Signal("T_dis", "K", "compressor discharge temperature", nominal=358.0),
    Signal("T_co", "K", "condenser outlet (valve inlet) temperature", nominal=315.0),
    Signal("Tsat_e", "K", "evaporator saturation temperature", nominal=265.0),
    Signal("Tsat_c", "K", "condenser saturation temperature", nominal=325.0),
)
OUTPUT_SCALES = {"pe": 1e4, "pc": 1e5, "T_eo": 1.0, "SH": 1.0, "SC": 1.0, "Q_e": 1e3,
                 "Q_c": 1e3, "W_c": 1e3, "COP": 0.1, "charge": 1e-2, "m_comp": 1e-2,
                 "m_valve": 1e-2, "T_dis": 1.0, "T_co": 1.0, "Tsat_e": 1.0, "Tsat_c": 1.0}

ALGEBRAIC = (
    Signal("m_valve", "kg/s", "valve mass flow (evaporator inlet)"),
    Signal("m_e12", "kg/s", "evaporator two-phase -> superheated boundary flow"),
    Signal("m_comp", "kg/s", "compressor mass flow (evaporator outlet, condenser inlet)"),
    Signal("m_c12", "kg/s", "condenser superheated -> two-phase boundary flow"),
    Signal("m_c23", "kg/s", "condenser two-phase -> subcooled boundary flow"),
)


Row = list[tuple[ca.MX, ca.MX]]
"""A row of Z as a combination sum_j c_j(x) d g_j/dx of storage gradients: [(c_j, g_j), ...]."""


def _wall_rows(hx: HeatExchanger) -> tuple[list[Row], list[ca.MX]]:
    """Wall energy rows and right-hand sides of one heat exchanger."""
    zones = hx.zones
    boundary = [None]
    for zone in zones[:-1]:
        boundary.append(zone.length if boundary[-1] is None else boundary[-1] + zone.length)
    boundary.append(None)
    Tb = [None] + [(a.length * b.wall_temperature + b.length * a.wall_temperature)
                   / (a.length + b.length) for a, b in zip(zones[:-1], zones[1:])] + [None]
    rows, rhs = [], []
    for k, zone in enumerate(zones):
        C = hx.wall_heat_capacity
        row = [(C, zone.length * zone.wall_temperature)]
        if boundary[k + 1] is not None:
            row.append((-C * Tb[k + 1], boundary[k + 1]))
        if boundary[k] is not None:
            row.append((C * Tb[k], boundary[k]))
        rows.append(row)
        rhs.append(zone.heat_from_air - zone.heat_to_refrigerant)
    return rows, rhs


def _matrix(rows: list[Row], x: ca.MX) -> ca.MX:
    """Z = [sum_j c_j dg_j/dx] by AD."""
    return ca.vertcat(*[sum((c * ca.jacobian(g, x) for c, g in row), ca.MX(1, x.shape[0]))
                        for row in rows])


def _product(rows: list[Row], x: ca.MX, v: ca.MX) -> ca.MX:
    """Z v by forward directional derivatives of the storages (no full Jacobian)."""
    return ca.vertcat(*[sum((c * ca.jtimes(g, x, v) for c, g in row), ca.MX(0.0))
                        for row in rows])


@dataclass
class Cycle:
    """Symbolic model (MX) with its CasADi Functions.

    Functions: ``ode(x, u, d) -> (Z, f)``; ``implicit(x, z, u, d) -> (Z, f)`` (the same with
    an empty z, the integrator's form); ``xdot(x, u, d)``; ``outputs(x, u, d)``;
    ``charge(x)``; ``descriptor(x, z, u, d) -> (E_x, F)`` with E_x the 17 x 12 coefficient of
    xdot (the algebraic z have zero columns in E); implicit residuals for integrators, with
    E v computed by directional derivatives: ``residual(x, v, z, u, d) = Z(x) v - f`` (z empty)
    and ``descriptor_residual(x, v, z, u, d) = E_x(x) v - F``.

    ``parameters``: the varying parameters in theta (``varying.GRAPH`` names), empty for a
    cycle with every parameter a constant. With parameters, d is [d; theta] and the storages
    ``charge``, ``mass_storage``, ``descriptor_mass_storage`` take (x, theta) (the isentropic
    efficiency moves the condenser's superheated-zone mass); ``bound`` fixes theta.
    ``params``: the values the graph was built with (the varying ones theta's entries).
    """

    params: VccParams
    ode: ca.Function
    implicit: ca.Function
    xdot: ca.Function
    outputs: ca.Function
    charge: ca.Function
    descriptor: ca.Function
    residual: ca.Function
    descriptor_residual: ca.Function
    mass_storage: ca.Function
    descriptor_mass_storage: ca.Function
    parameters: tuple[str, ...] = ()

    def bound(self, values: np.ndarray) -> "Cycle":
        """The same cycle with theta at ``values`` (one per ``parameters``): every function
        takes the four disturbances alone as d (a call of this cycle's function)."""
        if not self.parameters:
            return self
        values = ca.DM(np.asarray(values, dtype=float))
        functions = {f.name: _bound(getattr(self, f.name), values) for f in fields(self)
                     if isinstance(getattr(self, f.name), ca.Function)}
        return Cycle(params=self.params, **functions)


def _bound(fn: ca.Function, theta: ca.DM, d_index: int | None = None) -> ca.Function:
    """``fn`` with theta fixed: the tail of its argument d (number ``d_index``, by default the
    one named "d"), or its argument named "theta"."""
    names = fn.name_in()
    if d_index is None and "d" in names:
        d_index = names.index("d")
    if d_index is None and "theta" not in names:
        return fn
    args = {i: ca.MX.sym(n, fn.size1_in(i) - (theta.numel() if i == d_index else 0),
                         fn.size2_in(i)) for i, n in enumerate(names) if n != "theta"}
    inner = [theta if n == "theta" else ca.vertcat(args[i], theta) if i == d_index
             else args[i] for i, n in enumerate(names)]
    return ca.Function(fn.name(), list(args.values()), fn.call(inner),
                       [names[i] for i in args], fn.name_out())


MASS_ROWS = (1, 7)
"""Rows of the ODE form that are exact time derivatives of ``mass_storage`` (heat exchangers)."""
DESCRIPTOR_MASS_ROWS = (0, 2, 6, 8, 10)
"""Rows of the descriptor form that are time derivatives of ``descriptor_mass_storage`` (zones)."""


def _storage_function(x: ca.MX, d: ca.MX, nd: int, n_theta: int, x_name: str = "x"):
    """name, expression, output name -> the storage function of x, or of (x, theta) in a
    parametric model (theta = d[nd:]; a storage never depends on the disturbances d[:nd])."""
    theta = ca.MX.sym("theta", n_theta)

    def storage(name: str, expr: ca.MX, out: str) -> ca.Function:
        if not n_theta:
            return ca.Function(name, [x], [expr], [x_name], [out])
        if ca.jacobian(expr, d)[:, :nd].nnz():
            raise ValueError(f"{name} depends on the disturbances")
        expr = ca.substitute(expr, d, ca.vertcat(ca.MX(nd, 1), theta))
        return ca.Function(name, [x, theta], [expr], [x_name, "theta"], [out])
    return storage


def build_cycle(params: VccParams, parameters: Sequence[str] = ()) -> Cycle:
    """Build the symbolic cycle model for ``params``.

    ``parameters``: varying parameters (``varying.GRAPH`` names) that become the symbolic
    vector theta, appended to the disturbances (d = [d; theta] in every function); the
    others, and all of them by default, are constants of the graph. The same equations either
    way: the fields named are replaced by theta's entries before the model is assembled.
    """
    unknown = [n for n in parameters if n not in varying.GRAPH]
    if unknown:
        raise ValueError(f"not parameters of the equations: {unknown} (those are "
                         f"{', '.join(varying.GRAPH)})")
    nd = len(DISTURBANCE_NAMES)
    props = refrigerant(params.refrigerant)
    x = ca.MX.sym("x", len(STATES))
    u = ca.MX.sym("u", len(INPUTS))
    d = ca.MX.sym("d", nd + len(parameters))
    z = ca.MX.sym("z", len(ALGEBRAIC))
    params = varying.replaced(params, {n: d[nd + k] for k, n in enumerate(parameters)})
    (ze1, pe, h_eo, Twe1, Twe2, zc1, zc2, pc, h_co, Twc1, Twc2, Twc3) = ca.vertsplit(x)
    Nc, alpha = ca.vertsplit(u)
    m_ea, T_ea, m_ca, T_ca = ca.vertsplit(d[:nd])

    esat, csat = props.saturation(pe), props.saturation(pc)
    suction = props.vapour(pe, h_eo, esat)
    valve_inlet = props.liquid(pc, h_co, csat)
    evap = evaporator(props, params.evaporator, length_two_phase=ze1, pressure=pe, sat=esat,
                      outlet_enthalpy=h_eo, wall_temperatures=(Twe1, Twe2), inlet_enthalpy=h_co,
                      air_flow=m_ea, air_temperature=T_ea, air_cp=params.air_cp)
    comp = compressor(props, params.compressor, suction_pressure=pe, suction_enthalpy=h_eo,
                      suction_state=suction, discharge_pressure=pc, discharge_sat=csat,
                      speed_rpm=Nc)
    cond = condenser(props, params.condenser, lengths=(zc1, zc2), pressure=pc, sat=csat,
                     outlet_enthalpy=h_co, wall_temperatures=(Twc1, Twc2, Twc3),
                     inlet_enthalpy=comp.discharge_enthalpy, air_flow=m_ca, air_temperature=T_ca,
                     air_cp=params.air_cp)
    m_v = valve_mass_flow(params.valve, inlet_density=valve_inlet["rho"], inlet_pressure=pc,
                          outlet_pressure=pe, opening_percent=alpha)
    m_c = comp.mass_flow

    e1, e2 = evap.zones
    c1, c2, c3 = cond.zones
    h_dis = comp.discharge_enthalpy
    he12, hc12, hc23 = esat["h_g"], csat["h_g"], csat["h_f"]  # phase-boundary enthalpies

    def mass(zone) -> Row:
        return [(1.0, zone.mass)]

    def energy(zone, hx) -> Row:
        return [(1.0, zone.enthalpy), (-zone.volume, hx.pressure)]

    def scaled(c, row: Row) -> Row:
        return [(c * a, g) for a, g in row]

    e_walls, e_wall_rhs = _wall_rows(evap)
    c_walls, c_wall_rhs = _wall_rows(cond)

    # ODE form: internal boundary flows eliminated.
    rows = [
        energy(e1, evap) + scaled(-he12, mass(e1)),
        mass(e1) + mass(e2),
        energy(e2, evap) + scaled(-he12, mass(e2)),
        *e_walls,
        energy(c1, cond) + scaled(-hc12, mass(c1)),
        energy(c2, cond) + scaled(hc12, mass(c1)) + scaled(hc23, mass(c3)),
        mass(c1) + mass(c2) + mass(c3),
        energy(c3, cond) + scaled(-hc23, mass(c3)),
        *c_walls,
    ]
    f = ca.vertcat(
        m_v * (h_co - he12) + e1.heat_to_refrigerant,
        m_v - m_c,
        m_c * (he12 - h_eo) + e2.heat_to_refrigerant,
        *e_wall_rhs,
        m_c * (h_dis - hc12) + c1.heat_to_refrigerant,
        m_c * hc12 - m_v * hc23 + c2.heat_to_refrigerant,
        m_c - m_v,
        m_v * (hc23 - h_co) + c3.heat_to_refrigerant,
        *c_wall_rhs,
    )

    # Descriptor form: one mass and one energy row per zone, internal flows algebraic.
    w_v, w_e12, w_c, w_c12, w_c23 = ca.vertsplit(z)
    d_rows = [mass(e1), energy(e1, evap), mass(e2), energy(e2, evap), *e_walls,
              mass(c1), energy(c1, cond), mass(c2), energy(c2, cond),
              mass(c3), energy(c3, cond), *c_walls, [], []]
    F = ca.vertcat(
        w_v - w_e12, w_v * h_co - w_e12 * he12 + e1.heat_to_refrigerant,
        w_e12 - w_c, w_e12 * he12 - w_c * h_eo + e2.heat_to_refrigerant,
        *e_wall_rhs,
        w_c - w_c12, w_c * h_dis - w_c12 * hc12 + c1.heat_to_refrigerant,
        w_c12 - w_c23, w_c12 * hc12 - w_c23 * hc23 + c2.heat_to_refrigerant,
        w_c23 - w_v, w_c23 * hc23 - w_v * h_co + c3.heat_to_refrigerant,
        *c_wall_rhs,
        w_v - m_v,
        w_c - m_c,
    )
    Z = _matrix(rows, x)
    E = _matrix(d_rows, x)
    storage = _storage_function(x, d, nd, len(parameters))
    v = ca.MX.sym("v", len(STATES))
    no_z = ca.MX.sym("no_z", 0)

    charge = e1.mass + e2.mass + c1.mass + c2.mass + c3.mass
    Q_e = e1.heat_from_air + e2.heat_from_air
    Q_c = -(c1.heat_from_air + c2.heat_from_air + c3.heat_from_air)
    T_eo, T_co = suction["T"], valve_inlet["T"]
    y = ca.vertcat(pe, pc, T_eo, T_eo - esat["T"], csat["T"] - T_co, Q_e, Q_c, comp.power,
                   Q_e / comp.power, charge, m_c, m_v, ze1, 1 - ze1, zc1, zc2, 1 - zc1 - zc2,
                   comp.discharge_temperature, T_co, esat["T"], csat["T"])
    assert y.shape[0] == len(OUTPUTS)

    return Cycle(
        params=params,
        ode=ca.Function("ode", [x, u, d], [Z, f], ["x", "u", "d"], ["Z", "f"]),
        implicit=ca.Function("implicit", [x, no_z, u, d], [Z, f], ["x", "z", "u", "d"],
                             ["E", "F"]),
        xdot=ca.Function("xdot", [x, u, d], [ca.solve(Z, f)], ["x", "u", "d"], ["xdot"]),
        outputs=ca.Function("outputs", [x, u, d], [y], ["x", "u", "d"], ["y"]),
        charge=storage("charge", charge, "charge"),
        descriptor=ca.Function("descriptor", [x, z, u, d], [E, F], ["x", "z", "u", "d"],
                               ["E", "F"]),
        residual=ca.Function("residual", [x, v, no_z, u, d], [_product(rows, x, v) - f],
                             ["x", "v", "z", "u", "d"], ["r"]),
        descriptor_residual=ca.Function(
            "descriptor_residual", [x, v, z, u, d], [_product(d_rows, x, v) - F],
            ["x", "v", "z", "u", "d"], ["r"]),
        mass_storage=storage("mass_storage", ca.vertcat(
            e1.mass + e2.mass, c1.mass + c2.mass + c3.mass), "m"),
        descriptor_mass_storage=storage("descriptor_mass_storage", ca.vertcat(
            e1.mass, e2.mass, c1.mass, c2.mass, c3.mass), "m"),
        parameters=tuple(parameters),
    )
