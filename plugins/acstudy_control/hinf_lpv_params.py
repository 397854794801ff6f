"""The params of controller "hinf-lpv" and those every LPV H-inf design shares (apart from the
design code, so that validating a study does not import the synthesis)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat

from acstudy import (DisturbanceRef, EstimatorRef, InputRef, LpvGridModel, ModelRef, OutputRef,
                     PolytopicModel)


class OutputWeight(BaseModel):
    model_config = ConfigDict(extra="forbid")
    gain: float = Field(description="K_y of W_y = K_y s / (eps_y s + w_y).")
    eps: PositiveFloat = Field(description="eps_y.")
    omega: PositiveFloat = Field(description="w_y, rad/s.")


class LpvDesignParams(BaseModel):
    """What the LPV H-inf designs share (hinf-lpv, switched-lpv, hinf-descriptor): the design
    grid and Lyapunov matrix, the weights and scales, the back-off and the run-time filters."""

    model_config = ConfigDict(extra="forbid")
    design_points: dict[OutputRef, int] = Field(
        default_factory=dict, description="grid synthesis: points per scheduling signal of the "
                                          "design grid over the model's box (default 3 each).")
    lyapunov: Literal["constant", "affine"] = Field(
        "constant", description="grid synthesis: X constant (any parameter rate) or affine in "
                                "p (rates bounded by rate_bounds).")
    rate_bounds: dict[OutputRef, PositiveFloat] = Field(
        default_factory=dict, description="grid synthesis with an affine X: |dp/dt| bound per "
                                          "scheduling signal, its unit per second.")
    weights: Literal["default", "paper"] = Field(
        "default", description='"paper": the seed paper\'s printed weights (low-pass error '
                               'weights; kept for comparison, they do not give zero '
                               'steady-state error); explicit fields below override.')
    error_gain: list[float] | None = Field(None, description="K_e per tracked output "
                                                             "(design units).")
    error_pole: list[float] | None = Field(None, description="eps_e per tracked output, 1/s.")
    control_weight: list[float] | None = Field(None, description="W_u per input (on the "
                                               "input rate with integral_action).")
    integral_action: bool | None = Field(None, description="Integrator at each plant input "
                                         "(default true; false for the paper variant).")
    output_weight: OutputWeight | None = Field(None, description="Optional W_y (high-pass).")
    noise: list[float] | None = Field(None, description="Noise level per tracked output, "
                                                        "physical units (default 500 Pa, "
                                                        "0.2 K or 1 % of the scale).")
    disturbances: list[DisturbanceRef] = Field(default_factory=lambda: ["m_ea", "m_ca"],
                                    description="Disturbance channels in the design.")
    scales: dict[OutputRef | InputRef | DisturbanceRef,
                 PositiveFloat] = Field(default_factory=dict,
                                             description="Physical unit per design unit, by "
                                                         "signal name (defaults: kPa, K, 1000 "
                                                         "rpm, 10 %, 0.01 kg/s ...).")
    backoff: float = Field(1.03, gt=1.0, description="gamma = backoff x gamma_opt.")
    schedule_filter: float = Field(
        0.0, ge=0, description="Time constant of a first-order filter on the measured "
                               "scheduling signals, s (0: none). It keeps measurement noise out "
                               "of the scheduling weights and the parameter rate.")
    reference_filter: list[float] | None = Field(
        None, description="Time constant per tracked output of a first-order reference "
                          "prefilter, s (0: none).")


class HinfLpvParams(LpvDesignParams):
    """The shared params plus the design model, the synthesis and its checks, and the
    scheduling source."""

    model: ModelRef[PolytopicModel | LpvGridModel] = Field(
        description="The design model: a tp-polytope model (synthesis polytopic) or a grid LPV "
                    "model (synthesis grid).")
    synthesis: Literal["polytopic", "grid"] = Field(
        "polytopic", description='"polytopic": quadratic design on the TP vertices; "grid": '
                                 'gridded LPV design on design points of a grid model.')
    actuator_bandwidth: PositiveFloat = Field(10.0, description="Input filter bandwidth, rad/s, "
                                                                "where B2 varies.")
    vertex_io: Literal["filter", "common"] = Field(
        "filter", description='polytopic synthesis, where B2, C2 or the D blocks differ between '
                              'vertices: "filter" adds first-order filters there (bandwidth '
                              'actuator_bandwidth, one state each); "common" adds no states and '
                              'shares the controller unknowns that multiply them between the '
                              'vertices (Dhat = 0 where both sides vary: a strictly proper '
                              'controller), which makes the LMIs smaller and the design faster.')
    pole_limit: float = Field(150.0, ge=0, description="Closed-loop poles of the w-plane "
                                                       "design kept at Re(s) > -pole_limit, 1/s "
                                                       "(0: no pole region; a region makes the "
                                                       "design much slower).")
    estimator: EstimatorRef | None = Field(
        None, description="Schedule on this estimator's estimates of the scheduling signals "
                          "instead of the measurements (schedule_filter still applies).")
    full_order_model: ModelRef[LpvGridModel] | None = Field(
        None, description="A grid LPV model of the plant at full order (e.g. the jacobian-grid "
                          "a reduced-grid design model came from): the a posteriori check also "
                          "closes the implemented controller around its frozen systems at its "
                          "grid points and cell centres (each must be stable; the worst "
                          "closed-loop norm is reported as 'worst full-order norm').")
