"""Parameters of "vcc-switched": those of "vcc-mbm" plus the clutch, valve, soak and
low-speed compressor options."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy_vcc.parameters import VccParams


class ThermostatParams(BaseModel):
    """Clutch cycling on the evaporator air outlet temperature, with hysteresis."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    off_below: float = Field(gt=0, description="the clutch releases when the evaporator air "
                             "outlet temperature falls through this, K")
    on_above: float = Field(gt=0, description="the clutch engages again when it rises "
                            "through this, K (above off_below)")

    @model_validator(mode="after")
    def _band(self) -> "ThermostatParams":
        if not self.on_above > self.off_below:
            raise ValueError(f"thermostat: on_above ({self.on_above} K) must be above "
                             f"off_below ({self.off_below} K)")
        return self


class SwitchedParams(VccParams):
    """"vcc-switched": the "vcc-mbm" parameters; ``thermostat`` (optional) cycles the clutch,
    ``valve_at_stop`` is the valve while the compressor is stopped, ``soak_evaporator_charge``
    the liquid split of the equalized soak, ``compressor_leakage_speed`` (optional) a
    volumetric efficiency that falls at low speed."""

    thermostat: ThermostatParams | None = Field(
        None, description="clutch thermostat on the evaporator air outlet temperature; none: "
                          "the clutch stays engaged (the compressor stops only with Nc = 0)")
    valve_at_stop: Literal["hold", "close"] | Annotated[float, Field(ge=0, le=100)] = Field(
        "hold", description="expansion valve while the compressor is stopped (clutch released "
                            "or Nc = 0): 'hold' its commanded opening (an orifice or a "
                            "thermostatic valve), 'close' shut (an electronic valve closing at "
                            "shut-down), or a declared opening, %")
    soak_evaporator_charge: float | None = Field(
        None, gt=0, lt=1, description="fraction of the charge in the evaporator at the "
                                      "equalized soak (trim at Nc = 0); none: the level "
                                      "equilibrium, both heat exchangers at the same mean "
                                      "density (the evaporator holds V_e / (V_e + V_c))")

    compressor_leakage_speed: float | None = Field(
        None, gt=0, lt=800, description="speed N_l at which the compressor's internal leakage "
        "would take its whole swept flow, rpm: the volumetric efficiency is multiplied by (1 - "
        "N_l / Nc) / (1 - N_l / N_ref) and falls at low speed (docs/model.md); none: vcc-mbm's "
        "map, whose efficiency rises as the speed falls")

    def base(self) -> VccParams:
        """The "vcc-mbm" parameters (without the switched plant's own)."""
        return VccParams.model_validate(self.model_dump(
            exclude={"thermostat", "valve_at_stop", "soak_evaporator_charge",
                     "compressor_leakage_speed"}))

    def stopped_opening(self, commanded: float) -> float:
        """The valve opening (%) while the compressor is stopped, given the commanded one."""
        if self.valve_at_stop == "hold":
            return commanded
        return 0.0 if self.valve_at_stop == "close" else float(self.valve_at_stop)
