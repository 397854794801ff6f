"""The params of controller "pid" (apart from its run-time code)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy import (DrivenInputRef, InputRef, LpvGridModel, ModelRef, OutputRef,
                     TrimScaledModel)


class LoopParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    output: OutputRef = Field(description="Controlled output (must have a reference).")
    input: DrivenInputRef = Field(description="Manipulated input (one loop per input).")
    kp: float | None = Field(None, description="Proportional gain, input unit / output unit. "
                                               "Omit to tune by SIMC.")
    ti: float | None = Field(None, gt=0, description="Integral time, s (with kp).")
    td: float = Field(0.0, ge=0, description="Derivative time, s.")
    derivative_filter: float = Field(10.0, gt=0, description="N: derivative filter time Td/N.")
    tt: float | None = Field(None, gt=0, description="Anti-windup tracking time, s "
                                                     "(default sqrt(Ti Td), or Ti if Td = 0).")
    tau_c: float | None = Field(None, gt=0, description="SIMC closed-loop time constant, s "
                                                        "(default: the channel's tau).")
    measurement_filter: float = Field(
        0.0, ge=0, description="Time constant T_f of a first-order low-pass on the measured "
                               "output, s (0: none); every term acts on the filtered "
                               "measurement, and SIMC counts its lag by the half rule.")
    setpoint_weight: float = Field(
        1.0, ge=0, le=1, description="Setpoint weight b, -: the proportional term acts on "
                                     "b r - y (about the operating point), the integral on "
                                     "r - y.")

    @model_validator(mode="after")
    def _gains(self):
        if (self.kp is None) != (self.ti is None):
            raise ValueError("give both kp and ti, or neither (SIMC tuning)")
        return self


class ScheduleParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    model: ModelRef[LpvGridModel, TrimScaledModel] = Field(
        description="A trimmed grid model (jacobian-grid): SIMC gains at each point of its "
                    "trim grid along the scheduling signal.")
    signal: OutputRef = Field(description="The measured output the gains are scheduled on "
                                          "(one of the model's scheduling signals, e.g. pe).")


class PidParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    loops: list[LoopParams] = Field(min_length=1, description="One loop per pairing.")
    tuning_point: dict[OutputRef | InputRef, float] | None = Field(
        None, description="Trim targets of the SIMC tuning point (default: each run's "
                          "initial operating point, tuned once per point).")
    decoupler: Literal["none", "static"] = Field(
        "none", description='"static": u = u0 + D v with D = G0^-1 diag(G0), G0 the DC gain '
                            'matrix of the loops\' channels at the tuning point, so that at '
                            'steady state loop k moves only its output; SIMC then tunes the '
                            'decoupled channels.')
    decoupler_model: ModelRef[LpvGridModel] | None = Field(
        None, description="Take G0 from this grid model at the tuning point (its scheduling "
                          "signals clipped to its box) instead of the plant's linearization.")
    schedule: ScheduleParams | None = Field(
        None, description="Gain scheduling: kc and ti of every SIMC-tuned loop at each trim "
                          "point, interpolated linearly in the measured signal (clamped at "
                          "the grid's ends), with bumpless gain changes.")

    @model_validator(mode="after")
    def _decoupler(self):
        if self.decoupler_model is not None and self.decoupler == "none":
            raise ValueError('decoupler_model needs decoupler = "static"')
        return self
