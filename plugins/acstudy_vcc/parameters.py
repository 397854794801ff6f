"""Plant parameters: named parameter sets with every physical value overridable from a study.

A study writes ``params = { system = "automotive-r134a", evaporator = { volume = 0.7e-3 } }``:
the named set supplies every value, the nested tables override single fields.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class EvaporatorParams(_Strict):
    """Evaporator: two-phase zone 1, superheated zone 2, one lumped wall per zone."""

    volume: float = Field(0.6e-3, gt=0, description="refrigerant-side internal volume, m3")
    inner_area: float = Field(1.0, gt=0, description="refrigerant-side heat transfer area, m2")
    wall_heat_capacity: float = Field(1350.0, gt=0, description="wall heat capacity C_w, J/K")
    alpha_two_phase: float = Field(2500.0, gt=0,
                                  description="two-phase heat transfer coefficient, W/m2/K")
    alpha_superheated: float = Field(150.0, gt=0,
                                    description="superheated heat transfer coefficient, W/m2/K")
    ua_air: float = Field(250.0, gt=0,
                         description="air-side conductance UA_a of the whole coil, W/K")


class CondenserParams(_Strict):
    """Condenser: superheated zone 1, two-phase zone 2, subcooled zone 3, one wall per zone."""

    volume: float = Field(0.35e-3, gt=0, description="refrigerant-side internal volume, m3")
    inner_area: float = Field(0.7, gt=0, description="refrigerant-side heat transfer area, m2")
    wall_heat_capacity: float = Field(1350.0, gt=0, description="wall heat capacity C_w, J/K")
    alpha_superheated: float = Field(400.0, gt=0,
                                    description="superheated heat transfer coefficient, W/m2/K")
    alpha_two_phase: float = Field(2500.0, gt=0,
                                  description="two-phase heat transfer coefficient, W/m2/K")
    alpha_subcooled: float = Field(500.0, gt=0,
                                  description="subcooled heat transfer coefficient, W/m2/K")
    ua_air: float = Field(700.0, gt=0,
                         description="air-side conductance UA_a of the whole coil, W/K")


class CompressorParams(_Strict):
    """Static compressor with efficiency maps.

    Volumetric: eta_v = f_v (a - b PR^(1/n)) (1 - c (Nc - N_ref)), PR = pc / pe.
    Isentropic: eta_s = f_s (s0 + s1 (PR - PR_ref)) (pressure ratio only: the discharge
    enthalpy, a condenser storage argument, then depends on the state alone).
    The factors f_v, f_s (1: the maps as given) scale a whole map, for "+-10 %" studies.
    """

    displacement: float = Field(155e-6, gt=0, description="displacement V_d, m3 per revolution")
    eta_v_a: float = Field(1.05, description="volumetric efficiency constant a, -")
    eta_v_b: float = Field(0.05,
                          description="volumetric efficiency pressure-ratio coefficient b, -")
    eta_v_n: float = Field(1.1, gt=0, description="volumetric efficiency polytropic exponent n, -")
    eta_v_speed: float = Field(6e-5, description="volumetric efficiency speed coefficient c, 1/rpm")
    eta_v_speed_ref: float = Field(1000.0, description="reference speed N_ref, rpm")
    eta_s: float = Field(0.65, gt=0, le=1, description="isentropic efficiency s0 at PR_ref, -")
    eta_s_slope: float = Field(0.0,
                              description="isentropic efficiency slope s1, 1/(pressure ratio)")
    pressure_ratio_ref: float = Field(7.0, gt=0, description="reference pressure ratio PR_ref, -")
    volumetric_efficiency_factor: float = Field(
        1.0, gt=0, description="factor f_v on the volumetric efficiency map, -")
    isentropic_efficiency_factor: float = Field(
        1.0, gt=0, description="factor f_s on the isentropic efficiency map, -")


class ValveParams(_Strict):
    """Orifice expansion valve: m = C_d (alpha/100) A_max sqrt(2 rho_in (pc - pe))."""

    discharge_coefficient: float = Field(0.8, gt=0, description="discharge coefficient C_d, -")
    max_area: float = Field(1.6e-6, gt=0, description="flow area at 100 % opening A_max, m2")


class DisturbanceParams(_Strict):
    """Nominal air-side boundary conditions (the studies' default nominal point)."""

    m_ea: float = Field(0.12, gt=0, description="evaporator air mass flow, kg/s")
    T_ea_in: float = Field(303.15, gt=0, description="evaporator air inlet temperature, K")
    m_ca: float = Field(0.5, gt=0, description="condenser air mass flow, kg/s")
    T_ca_in: float = Field(308.15, gt=0, description="condenser air inlet temperature, K")


class ActuatorParams(_Strict):
    """Actuator rate limits, which the runner enforces on every controller and forced input
    alike (docs/model.md, "Actuators and sensors"); none by default."""

    compressor_slew: float | None = Field(None, gt=0, description=(
        "largest rate of change of the compressor speed Nc, rpm/s (none: no limit)"))
    valve_slew: float | None = Field(None, gt=0, description=(
        "largest rate of change of the expansion valve opening alpha, %/s (none: no limit)"))


class SensorParams(_Strict):
    """Sensor dynamics (docs/model.md, "Actuators and sensors"); none by default."""

    T_eo_time_constant: float = Field(0.0, ge=0, description=(
        "time constant of the evaporator outlet temperature probe, a first-order lag of T_eo "
        "(and so of the SH computed from it), s (0: none)"))


class SimulationParams(_Strict):
    """Fixed-step stiff integrator used by ``plant.simulator`` (docs/model.md, Simulation)."""

    substeps: int = Field(1, ge=1, le=100, description="integration steps per sample interval, -")
    newton_iterations: int = Field(2, ge=1, le=20, description=(
        "simplified-Newton iterations per stage of the SDIRK3 scheme (the fast path of "
        "integrator.sdirk_functions; the vcc plants' exponential scheme needs none), -"))
    residual_tolerance: float = Field(1e-4, gt=0, description=(
        "largest accepted last Newton correction of a robust (SDIRK3) sample, relative to the "
        "state scales (1 for lengths, 1e5 Pa, 1e4 J/kg, 10 K); above it PlantError"))
    compile: bool = Field(True, description="code-generate the step to C and compile with the "
                          "system compiler (falls back to the CasADi virtual machine)")


SYSTEMS: dict[str, dict[str, Any]] = {
    "automotive-r134a": {"refrigerant": "R134a", "charge": 0.133},
    "automotive-r1234yf": {"refrigerant": "R1234yf", "charge": 0.125},
}
"""Named parameter sets: plausible small automotive systems (docs/parameters.md). Fields not
listed take the model defaults above."""


class VccParams(_Strict):
    """Vapour-compression-cycle plant ("vcc-mbm", "vcc-descriptor")."""

    system: Literal["automotive-r134a", "automotive-r1234yf"] = Field(
        "automotive-r134a", description="named parameter set; fields below override it")
    refrigerant: str = Field("R134a", description="CoolProp fluid name")
    charge: float = Field(0.133, gt=0,
                         description="refrigerant charge in the two heat exchangers, kg")
    air_cp: float = Field(1006.0, gt=0, description="specific heat of air, J/kg/K")
    evaporator: EvaporatorParams = EvaporatorParams()
    condenser: CondenserParams = CondenserParams()
    compressor: CompressorParams = CompressorParams()
    valve: ValveParams = ValveParams()
    nominal: DisturbanceParams = DisturbanceParams()
    actuators: ActuatorParams = ActuatorParams()
    sensors: SensorParams = SensorParams()
    simulation: SimulationParams = SimulationParams()

    @model_validator(mode="before")
    @classmethod
    def _apply_system(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        name = data.get("system", "automotive-r134a")
        if name not in SYSTEMS:
            return data  # the Literal check reports the valid names
        merged = dict(SYSTEMS[name])
        merged.update(data)
        return merged
