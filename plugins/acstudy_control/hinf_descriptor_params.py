"""The params of controller "hinf-descriptor" (apart from its design code)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat

from acstudy import DisturbanceRef, EstimatorRef, InputRef, LpvGridModel, ModelRef, OutputRef
from acstudy_control.hinf_lpv_params import HinfLpvParams, OutputWeight

_SAME = HinfLpvParams.model_fields


class HinfDescriptorParams(BaseModel):
    """hinf-lpv's grid-synthesis params (same meaning and defaults), on a descriptor model."""

    model_config = ConfigDict(extra="forbid")
    model: ModelRef[LpvGridModel] = Field(
        description="A grid LPV model in descriptor form (descriptor-grid).")
    design_points: dict[OutputRef, int] = _SAME["design_points"]
    lyapunov: Literal["constant", "affine"] = Field(
        "constant", description="P of X = P E + U Q constant, or affine in p (its rate bounded "
                                "by rate_bounds). Either way the certificate is for frozen "
                                "parameters: the rate of E(p) is not in the LMIs.")
    rate_bounds: dict[OutputRef, PositiveFloat] = _SAME["rate_bounds"]
    weights: Literal["default", "paper"] = _SAME["weights"]
    error_gain: list[float] | None = _SAME["error_gain"]
    error_pole: list[float] | None = _SAME["error_pole"]
    control_weight: list[float] | None = _SAME["control_weight"]
    integral_action: bool | None = _SAME["integral_action"]
    output_weight: OutputWeight | None = _SAME["output_weight"]
    noise: list[float] | None = _SAME["noise"]
    disturbances: list[DisturbanceRef] = _SAME["disturbances"]
    scales: dict[OutputRef | InputRef | DisturbanceRef, PositiveFloat] = _SAME["scales"]
    backoff: float = _SAME["backoff"]
    schedule_filter: float = _SAME["schedule_filter"]
    reference_filter: list[float] | None = _SAME["reference_filter"]
    estimator: EstimatorRef | None = _SAME["estimator"]
