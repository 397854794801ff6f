"""The params of controller "smc" (apart from its code, so that validating a study does not
import it)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, NonNegativeFloat, PositiveFloat

from acstudy import (DisturbanceRef, EstimatorRef, InputRef, LpvGridModel, ModelRef, OutputRef,
                     TrimScaledModel)


class SurfaceParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    pole: PositiveFloat = Field(description="lambda of the integral sliding surface "
                                            "s = e + lambda int(e): on s = 0 the error decays "
                                            "as exp(-lambda t), 1/s.")
    model_error: NonNegativeFloat = Field(
        description="Stated bound on |ds/dt| the model does not predict, besides the "
                    "disturbances of disturbance_range (unmodelled dynamics, input-gain and "
                    "estimation error), output unit / s.")
    margin: PositiveFloat = Field(description="Reaching-condition margin eta: outside the "
                                              "boundary layer s ds/dt <= -eta |s|, output unit "
                                              "/ s.")
    layer_time: PositiveFloat = Field(
        description="boundary-layer: time constant tau, s: the layer is |s| <= phi = K tau and "
                    "inside it ds/dt = -s / tau (at least 2 sample times).")
    model_error_rate: PositiveFloat | None = Field(
        None, description="super-twisting: stated bound L on the rate of change of the whole "
                          "perturbation of ds/dt, output unit / s^2.")


class SmcParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    model: ModelRef[LpvGridModel, TrimScaledModel] = Field(
        description="A trimmed grid model (jacobian-grid): the first-order control-oriented "
                    "model is identified at its trim points and scheduled over their grid.")
    fit: Literal["residence", "moments"] = Field(
        "residence", description='First-order model at each trim point, exact DC gain B = -A '
                                 'G(0): "residence" A = -diag(1 / T) with the paired '
                                 'channels\' mean residence times; "moments" A = G(0) '
                                 'G\'(0)^-1 (every channel\'s first moment).')
    surfaces: dict[OutputRef, SurfaceParams] = Field(
        description="One sliding surface per tracked output (as many as the plant has inputs), "
                    "by output name.")
    switching: Literal["boundary-layer", "super-twisting"] = Field(
        "boundary-layer", description='"boundary-layer": v = -K sat(s / phi), K = bound + '
                                      'margin; "super-twisting": v = -k1 |s|^1/2 sign(s) + nu, '
                                      'dnu/dt = -k2 sign(s), gains from model_error_rate.')
    disturbance_range: dict[DisturbanceRef, NonNegativeFloat] = Field(
        default_factory=dict, description="Largest |d - d_trim| of each plant disturbance the "
                                          "gains must reject, its unit (e.g. m_ea = 0.03 "
                                          "kg/s); its effect on ds/dt through the model is "
                                          "added to the bound.")
    rate_limits: dict[InputRef, PositiveFloat] = Field(
        default_factory=dict, description="Largest |du/dt| per input, its unit / s (the "
                                          "actuator limits come from the plant).")
    disturbance_filter: NonNegativeFloat = Field(
        0.0, description="Time constant of a first-order low-pass on the estimator's input-"
                         "disturbance estimates in the equivalent control, s (0: none): keeps "
                         "their sample-to-sample noise out of the inputs.")
    start: Literal["bumpless", "on-surface"] = Field(
        "bumpless", description='"bumpless": the integral starts so that the first command is '
                                'the input held when the references equal the outputs, a '
                                'tracking error entering s as a step (a reaching phase); '
                                '"on-surface": the first sample\'s integral also takes up the '
                                'error, so s starts inside the layer (integral sliding mode '
                                'without reaching phase; start-ups, restarts).')
    estimator: EstimatorRef | None = Field(
        None, description="Estimator whose estimates of the tracked outputs the law uses "
                          "instead of the measurements, and whose input-disturbance estimates "
                          "d_<input> (disturbance_model = \"input\") enter the equivalent "
                          "control (the air-flow disturbance no car measures acts through "
                          "them).")
