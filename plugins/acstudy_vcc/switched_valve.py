"""Expansion valve of "vcc-switched": the orifice of ``flow_devices`` made smooth at pc = pe.

m = C_d (alpha/100) A_max sqrt(2 rho_up |dp|) sign(dp) for |dp| >= ``DP_LINEAR`` (the same
floating-point operations as ``flow_devices.valve_mass_flow`` for dp >= DP_LINEAR, so a running
cycle is unchanged), and below it the odd cubic sqrt(DP_LINEAR) (5 s - s^3) / 4, s = dp /
DP_LINEAR, which matches the value and the slope at |dp| = DP_LINEAR and has a finite slope at
dp = 0 (sqrt's is infinite): the pressures equalize smoothly after the compressor stops.
rho_up is the upstream density: the condenser outlet's for dp = pc - pe >= 0, the evaporator's
valve-side two-phase zone's for a reverse flow (pe > pc: a stopped system whose evaporator air
is warmer than its condenser air), which also carries that zone's mean enthalpy
(``switched_modes``).
"""

from __future__ import annotations

import casadi as ca

from acstudy_vcc.parameters import ValveParams

DP_LINEAR = 1.0e4  # Pa: below this pressure difference the valve flow is a cubic in dp


def valve_mass_flow(par: ValveParams, *, inlet_density, reverse_density, inlet_pressure,
                    outlet_pressure, opening_percent):
    """Valve mass flow, kg/s (module docstring); positive from the condenser to the evaporator.
    ``inlet_density``: the condenser outlet's, ``reverse_density``: the evaporator side's."""
    area = par.discharge_coefficient * par.max_area * (opening_percent / 100)  # C_d A
    dp = inlet_pressure - outlet_pressure
    forward = area * ca.sqrt(2 * inlet_density * ca.fmax(dp, DP_LINEAR))
    reverse = -(area * ca.sqrt(2 * reverse_density * ca.fmax(-dp, DP_LINEAR)))
    s = dp / DP_LINEAR
    upstream = ca.if_else(dp >= 0, inlet_density, reverse_density)
    linear = area * ca.sqrt(2 * upstream * DP_LINEAR) * (5 * s - s ** 3) / 4
    return ca.if_else(dp >= DP_LINEAR, forward, ca.if_else(dp <= -DP_LINEAR, reverse, linear))
