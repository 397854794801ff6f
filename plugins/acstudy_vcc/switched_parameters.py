"""Parameters of "vcc-switched": those of "vcc-mbm" plus an optional clutch thermostat."""

from __future__ import annotations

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
    """"vcc-switched": the "vcc-mbm" parameters; ``thermostat`` (optional) cycles the clutch."""

    thermostat: ThermostatParams | None = Field(
        None, description="clutch thermostat on the evaporator air outlet temperature; none: "
                          "the clutch stays engaged (the compressor stops only with Nc = 0)")

    def base(self) -> VccParams:
        """The "vcc-mbm" parameters (without the thermostat)."""
        return VccParams.model_validate(self.model_dump(exclude={"thermostat"}))
