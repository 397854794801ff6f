"""Modes of the switched cycle ("vcc-switched"): one mode = (evaporator mode, condenser mode).

One state vector in every mode (the 12 states of ``cycle.STATES``); the evaporator mode
(``switched_evaporator``) selects the rows of slots 0-4, the condenser mode
(``switched_condenser``) those of slots 5-11. The mode "superheated/subcooled" has the rows of
``cycle.build_cycle`` (so between switches the plant is "vcc-mbm"; its valve is the smooth one of
``switched_valve``, identical to vcc-mbm's above 0.1 bar).

Every row is the AD gradient of a storage (``cycle`` module docstring) and rows 1 and 7 are the
time derivatives of the two heat exchangers' masses, so the charge is the integrator's invariant
in every mode; the reset maps (``switched_maps``) keep it across the switches.

Energy: the refrigerant's internal energy U = H_e + H_c - pe V_e - pc V_c and the walls'
C_w sum zeta_k Tw_k (J, both exchangers) change by the heat from the air (both exchangers,
the condenser's negative) and the compressor work m_c (h_dis - h_eo) alone: the sum of each
exchanger's energy rows is d(H - p V)/dt = inflow h_in - outflow h_out + Q, the valve is
isenthalpic and carries the same enthalpy h_v out of one exchanger and into the other (h_co
forward; the evaporator's valve-side mean enthalpy in a reverse flow), and the wall rows sum to
C_w d(sum zeta_k Tw_k)/dt = Q_air - Q. ``audit`` gives these terms for the first-law check.

Compressor clutch: the disturbance vector carries ``clutch`` (1 engaged, 0 released) after the
four air-side disturbances; the compressor turns at clutch * Nc (Nc = 0 is allowed too).
Every residual is time-scaled by ``sigma`` (after the clutch): the integrator's fixed step h then
covers sigma h of time, which is how a partial sample (event location) is integrated with the
same compiled step. At sigma = 1 the residual is the unscaled one.

Varying parameters (``varying``): a parametric mode model takes theta after sigma, d_s =
[d; clutch; sigma; theta], and its storage takes (x, theta), as in ``cycle.build_cycle``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from acstudy_vcc import varying
from acstudy_vcc.cycle import (DISTURBANCE_NAMES, INPUTS, OUTPUTS, STATES, _bound, _matrix,
                               _product, _storage_function)
from acstudy_vcc.flow_devices import compressor
from acstudy_vcc.parameters import VccParams
from acstudy_vcc.properties import refrigerant
from acstudy_vcc.switched_condenser import CONDENSER_MODES, condenser_part
from acstudy_vcc.switched_evaporator import EVAPORATOR_MODES, evaporator_part
from acstudy_vcc.switched_valve import valve_mass_flow

MODES = tuple(f"{e}/{c}" for e in EVAPORATOR_MODES for c in CONDENSER_MODES)
RUNNING = "superheated/subcooled"  # the mode of vcc-mbm
GUARDS = ("evaporator", "condenser superheated zone", "condenser subcooled zone",
          "condenser vapour only")
MODE_INTERNALS = ("x_eo", "zeta_eq", "x_co", "zeta_c3_eq", "T_ea_out")
AUDIT = ("E_refrigerant", "E_wall", "Q_e_air", "Q_c_air", "W_c")  # J, J, W, W, W
CLUTCH, SIGMA = len(DISTURBANCE_NAMES), len(DISTURBANCE_NAMES) + 1  # entries of d_s
SWITCHED_DISTURBANCES = SIGMA + 1  # [d; clutch; sigma]: the simulator's d_s, theta after it


def split(mode: str) -> tuple[str, str]:
    """(evaporator mode, condenser mode) of a mode name."""
    evaporator, condenser = mode.split("/")
    return evaporator, condenser


@dataclass
class ModeModel:
    """One mode's CasADi functions. Arguments (x, u, d_s) with d_s = [d; clutch; sigma] (and
    theta after it in a parametric model, ``parameters``; storage then takes (x, theta)).

    residual(x, v, z, u, d_s): time-scaled implicit residual Z(x) v - sigma f; system(x, z, u,
    d_s) -> (Z, sigma f), the same residual's coefficient of v and its right-hand side (the
    integrator's cheap rates); storage(x): the two heat
    exchangers' masses (rows 1 and 7 are their time derivatives); outputs(x, u, d_s): the
    plant outputs; guard(x, u, d_s): ``GUARDS`` (each crosses 0 upward when its zone must
    appear or vanish) and the evaporator air outlet temperature (K, for a thermostat);
    internals(x, u, d_s): ``MODE_INTERNALS``; audit(x, u, d_s): ``AUDIT`` (module docstring);
    energy(x): the refrigerant's internal energy U, J.
    """

    name: str
    residual: ca.Function
    system: ca.Function
    storage: ca.Function
    outputs: ca.Function
    guard: ca.Function
    internals: ca.Function
    audit: ca.Function
    energy: ca.Function
    parameters: tuple[str, ...] = ()


def build_mode(params: VccParams, mode: str, parameters: Sequence[str] = (),
               leakage_speed: float | None = None) -> ModeModel:
    """The model of ``mode`` ("evaporator/condenser", see ``MODES``); ``parameters``: the
    varying parameters in theta (``cycle.build_cycle``); ``leakage_speed``: the compressor's
    low-speed option (``flow_devices.compressor``)."""
    if mode not in MODES:
        raise ValueError(f"unknown vcc-switched mode {mode!r}; the modes are {', '.join(MODES)}")
    evaporator_mode, condenser_mode = split(mode)
    props = refrigerant(params.refrigerant)
    x, v = ca.MX.sym("x", len(STATES)), ca.MX.sym("v", len(STATES))
    z, u = ca.MX.sym("z", 0), ca.MX.sym("u", len(INPUTS))
    nds = SWITCHED_DISTURBANCES
    ds = ca.MX.sym("d", nds + len(parameters))
    params = varying.replaced(params, {n: ds[nds + k] for k, n in enumerate(parameters)})
    m_ea, T_ea, m_ca, T_ca = ca.vertsplit(ds[:CLUTCH])
    clutch, sigma = ds[CLUTCH], ds[SIGMA]
    Nc, alpha = ca.vertsplit(u)
    pe, h_eo, pc, h_co = x[1], x[2], x[7], x[8]
    esat, csat = props.saturation(pe), props.saturation(pc)

    evap = evaporator_part(evaporator_mode, props, params, x, esat, h_co, m_ea, T_ea)
    comp = compressor(props, params.compressor, suction_pressure=pe, suction_enthalpy=h_eo,
                      suction_state=evap.suction, discharge_pressure=pc, discharge_sat=csat,
                      speed_rpm=clutch * Nc, leakage_speed=leakage_speed)
    cond = condenser_part(condenser_mode, props, params, x, csat, comp.discharge_enthalpy,
                          m_ca, T_ca)
    m_v = valve_mass_flow(params.valve, inlet_density=cond.valve_inlet["rho"],
                          reverse_density=evap.valve_side["rho"], inlet_pressure=pc,
                          outlet_pressure=pe, opening_percent=alpha)
    h_v = ca.if_else(pc >= pe, h_co, evap.valve_side["h"])  # the upstream side's enthalpy
    m_c = comp.mass_flow
    rows = evap.rows + cond.rows
    f = ca.vertcat(*evap.rhs(m_v, m_c, h_v), *cond.rhs(m_c, m_v, h_v))
    residual = sigma * (_product(rows, x, v / sigma) - f)

    Q_e, Q_c = evap.heat_from_air, -cond.heat_from_air
    T_eo, T_co = evap.suction["T"], cond.valve_inlet["T"]
    cop = ca.if_else(comp.power > 1.0, Q_e / comp.power, 0.0)
    ze1, ze2 = evap.lengths
    zc1, zc2, zc3 = cond.lengths
    y = ca.vertcat(pe, pc, T_eo, T_eo - esat["T"], csat["T"] - T_co, Q_e, Q_c, comp.power,
                   cop, evap.mass + cond.mass, m_c, m_v, ze1, ze2, zc1, zc2, zc3,
                   comp.discharge_temperature, T_co, esat["T"], csat["T"])
    assert y.shape[0] == len(OUTPUTS)
    T_ea_out = T_ea - Q_e / (m_ea * params.air_cp)
    energy = evap.enthalpy + cond.enthalpy - pe * params.evaporator.volume \
        - pc * params.condenser.volume
    audit = ca.vertcat(energy, evap.wall_energy + cond.wall_energy, evap.heat_from_air,
                       cond.heat_from_air, comp.power)
    storage = _storage_function(x, ds, nds, len(parameters), "i0")
    args = [x, u, ds]
    return ModeModel(
        mode,
        ca.Function("residual", [x, v, z, u, ds], [residual]),
        ca.Function("system", [x, z, u, ds], [_matrix(rows, x), sigma * f], ["x", "z", "u", "d"],
                    ["E", "F"]),
        storage("storage", ca.vertcat(evap.mass, cond.mass), "o0"),
        ca.Function("outputs", args, [y]),
        ca.Function("guard", args, [ca.vertcat(evap.guard, *cond.guards(m_c), T_ea_out)]),
        ca.Function("internals", args, [ca.vertcat(evap.quality, evap.equivalent_length,
                                                   cond.quality, cond.subcooled_length,
                                                   T_ea_out)]),
        ca.Function("audit", args, [audit]),
        storage("energy", energy, "o0"),
        tuple(parameters))


def bound_mode(model: ModeModel, theta) -> ModeModel:
    """``model`` with theta fixed at ``theta``: its functions of (x, u, [d; clutch; sigma]) and
    a storage of x alone (a call of the parametric model's functions)."""
    if not model.parameters:
        return model
    theta = ca.DM(np.asarray(theta, dtype=float))
    return ModeModel(model.name, _bound(model.residual, theta, 4),
                     _bound(model.system, theta, 3), _bound(model.storage, theta),
                     *(_bound(getattr(model, f), theta, 2)
                       for f in ("outputs", "guard", "internals", "audit")),
                     _bound(model.energy, theta))


def charge_function(model: ModeModel) -> ca.Function:
    """x (, theta) -> (refrigerant charge of both heat exchangers, kg, and the refrigerant's
    internal energy, J; their gradients, 2 x 12) in ``model``'s mode (theta: a parametric
    model's)."""
    x = ca.MX.sym("x", len(STATES))
    theta = [ca.MX.sym("theta", len(model.parameters))] if model.parameters else []
    m = ca.vertcat(ca.sum1(model.storage(x, *theta)), model.energy(x, *theta))
    return ca.Function("charge", [x] + theta, [m, ca.jacobian(m, x)])
