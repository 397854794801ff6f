"""Static compressor and expansion valve (docs/model.md) as CasADi expressions."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca

from acstudy_vcc.parameters import CompressorParams, ValveParams
from acstudy_vcc.properties import Refrigerant


@dataclass
class CompressorFlow:
    mass_flow: ca.MX            # kg/s
    discharge_enthalpy: ca.MX   # J/kg
    discharge_temperature: ca.MX  # K
    power: ca.MX                # W, m (h2 - h1)


def volumetric_efficiency(par: CompressorParams, pressure_ratio, speed_rpm):
    """eta_v = f_v (a - b PR^(1/n)) (1 - c (Nc - N_ref)), -."""
    return par.volumetric_efficiency_factor * \
        (par.eta_v_a - par.eta_v_b * pressure_ratio ** (1 / par.eta_v_n)) * \
        (1 - par.eta_v_speed * (speed_rpm - par.eta_v_speed_ref))


def leakage_factor(par: CompressorParams, speed_rpm, leakage_speed: float):
    """Nc (1 - N_l / Nc) / (1 - N_l / N_ref) = max(Nc - N_l, 0) / (1 - N_l / N_ref), rpm: the
    speed times the low-speed factor of the volumetric efficiency. Internal leakage through an
    equivalent orifice of fixed area (Winandy, Saavedra & Lebrun 2002) returns a mass flow that
    does not scale with the speed, so the fraction of the swept flow it costs grows as 1 / Nc; N_l
    (``leakage_speed``) is the speed at which it would take the whole swept flow. Normalized at
    N_ref, so the map keeps its value there; zero below N_l (no flow back through a stopped
    compressor)."""
    return ca.fmax(speed_rpm - leakage_speed, 0.0) / (1 - leakage_speed / par.eta_v_speed_ref)


def isentropic_efficiency_map(par: CompressorParams, pressure_ratio):
    """The map s0 + s1 (PR - PR_ref), -: eta_s = f_s times it."""
    return par.eta_s + par.eta_s_slope * (pressure_ratio - par.pressure_ratio_ref)


def compressor(props: Refrigerant, par: CompressorParams, *, suction_pressure, suction_enthalpy,
               suction_state: dict, discharge_pressure, discharge_sat: dict,
               speed_rpm, leakage_speed: float | None = None) -> CompressorFlow:
    """m = eta_v V_d rho_1 Nc/60 (V_d per revolution), discharge state and shaft power.

    ``leakage_speed`` N_l (rpm, "vcc-switched"'s option): eta_v also times the low-speed factor
    (1 - N_l / Nc) / (1 - N_l / N_ref) (``leakage_factor``); None: the map alone.

    ``suction_state``: props.vapour at the suction (rho, s); h2 = h1 + (h2s - h1)/eta_s with
    h2s = h(pc, s1) depends on the state only. The paper writes eta_v V_d rho_1 omega with omega
    in rad/s; with V_d per revolution that is 2 pi too large (0.18 kg/s instead of the 28 g/s
    of the nominal point in docs/parameters.md), so V_d omega is read as the swept volume flow
    V_d Nc / 60.
    """
    pressure_ratio = discharge_pressure / suction_pressure
    swept_volume_flow = par.displacement * speed_rpm / 60
    if leakage_speed is not None:
        swept_volume_flow = par.displacement * leakage_factor(par, speed_rpm, leakage_speed) / 60
    m = volumetric_efficiency(par, pressure_ratio, speed_rpm) * swept_volume_flow * \
        suction_state["rho"]
    h2s = props.vapour_enthalpy_ps(discharge_pressure, suction_state["s"], discharge_sat)
    # (h2s - h1) / eta_s as ((h2s - h1) / f_s) / map: at f_s = 1 the same operations, and
    # derivatives, whether f_s is a constant of the graph (dividing by 1 drops out) or a
    # runtime parameter (dividing by it last, CasADi would fold the map's reciprocal into the
    # properties' coefficients in one graph and not in the other)
    h2 = suction_enthalpy + (h2s - suction_enthalpy) / par.isentropic_efficiency_factor / \
        isentropic_efficiency_map(par, pressure_ratio)
    T2 = props.vapour(discharge_pressure, h2, discharge_sat)["T"]
    return CompressorFlow(m, h2, T2, m * (h2 - suction_enthalpy))


def valve_mass_flow(par: ValveParams, *, inlet_density, inlet_pressure, outlet_pressure,
                    opening_percent):
    """Orifice flow m = C_d (alpha/100) A_max sqrt(2 rho_3 (p_3 - p_4)), kg/s (h_4 = h_3).

    Evaluated as (C_d A_max) (alpha/100) sqrt(...): the same operations whether C_d is a
    constant of the graph (CasADi folds C_d A_max) or a runtime parameter."""
    return par.discharge_coefficient * par.max_area * (opening_percent / 100) * \
        ca.sqrt(2 * inlet_density * (inlet_pressure - outlet_pressure))
