"""The params of controller "hinf-descriptor" (apart from its design code)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from acstudy import EstimatorRef, LpvGridModel, ModelRef
from acstudy_control.hinf_lpv_params import LpvDesignParams


class HinfDescriptorParams(LpvDesignParams):
    """The LPV designs' shared params (those of hinf-lpv's grid synthesis, same meaning and
    defaults) on a descriptor model, and hinf-lpv's scheduling source."""

    model: ModelRef[LpvGridModel] = Field(
        description="A grid LPV model in descriptor form (descriptor-grid).")
    lyapunov: Literal["constant", "affine"] = Field(
        "constant", description="P of X = P E + U Q constant, or affine in p (its rate bounded "
                                "by rate_bounds). Either way the certificate is for frozen "
                                "parameters: the rate of E(p) is not in the LMIs.")
    estimator: EstimatorRef | None = Field(
        None, description="Schedule on this estimator's estimates of the scheduling signals "
                          "instead of the measurements (schedule_filter still applies).")
