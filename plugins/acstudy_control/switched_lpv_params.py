"""The params of controller "switched-lpv" (apart from its design code, so that validating a
study does not import the synthesis)."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, NonNegativeFloat

from acstudy import LpvGridModel, ModelRef, OutputRef
from acstudy_control.hinf_lpv_params import LpvDesignParams


class SwitchedLpvParams(LpvDesignParams):
    """The LPV designs' shared params (weights, scales, design_points per subset, rate bounds,
    filters) plus the design model, the partition and the switching logic."""

    model: ModelRef[LpvGridModel] = Field(description="The grid LPV design model whose box the "
                                                     "subsets partition.")
    lyapunov: Literal["constant", "affine"] = Field(
        "affine", description="Per subset X_i(p) affine in p (rates bounded by rate_bounds), or "
                              "constant (then switching both ways forces one common X: the "
                              "single quadratic design).")
    backoff: float = Field(
        1.1, gt=1.0, description="gamma = backoff x gamma_opt (default 1.1: at 1.03 the feasible "
                                 "set is too thin for the solver on the A/C model, measured).")
    subsets: list[dict[OutputRef, tuple[float, float]]] = Field(
        min_length=1,
        description="The overlapping subsets of the model's box, in order along one scheduling "
                    "signal: per subset {signal = [lower, upper]}, each overlapping the next, "
                    "together covering the box (other signals: the whole range).")
    hysteresis: float = Field(
        1.0, ge=0.0, le=1.0,
        description="Fraction of each overlap between the two switching surfaces (1: switch up "
                    "at the lower subset's upper bound and down at the upper subset's lower "
                    "bound; 0: both at the middle of the overlap).")
    dwell_time: NonNegativeFloat = Field(
        1.0, description="Minimum time between two switches, s (the selector holds the "
                         "active subset, scheduled at the point clipped to it, meanwhile).")
