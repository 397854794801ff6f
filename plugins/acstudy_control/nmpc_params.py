"""Params of the controller "nmpc" (:mod:`acstudy_control.nmpc`)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy import InputRef, OutputRef


class SoftBound(BaseModel):
    """A lower bound on a predicted output, soft: its violation eps >= 0 costs ``penalty`` eps
    per node (an exact penalty: above the bound's Lagrange multiplier the optimum keeps the
    bound whenever it can)."""

    model_config = ConfigDict(extra="forbid")
    lower: float = Field(description="Lower bound on the predicted output, output unit.",
                         json_schema_extra={"unit": "output unit"})
    penalty: float = Field(1000.0, gt=0, description=(
        "Cost of one output unit of violation at one node, relative to one tracking scale "
        "squared, -."))


class IpoptOptions(BaseModel):
    """IPOPT's options for ``solver = "ipopt"``."""

    model_config = ConfigDict(extra="forbid")
    max_iter: int = Field(30, ge=1, description="Largest number of IPOPT iterations, -.")
    tol: float = Field(1e-6, gt=0, description="IPOPT's convergence tolerance, -.")
    hessian: Literal["limited-memory", "exact"] = Field("limited-memory", description=(
        "Hessian of the Lagrangian: L-BFGS, or exact (second derivatives in CasADi's virtual "
        "machine: slow on the A/C cycle), -."))


class NmpcParams(BaseModel):
    """Nonlinear MPC on the plant's symbolic model (docs/controllers.md#nmpc)."""

    model_config = ConfigDict(extra="forbid")
    horizon: float = Field(20.0, gt=0, description="Prediction horizon, s.")
    interval: float = Field(1.0, gt=0, description=(
        "Shooting interval h (the plan's inputs are held over each), s; the horizon holds "
        "horizon / interval of them."))
    stages: int = Field(2, ge=1, le=4, description=(
        "Radau IIA collocation stages per interval (order 2 stages - 1), -."))
    tracking: dict[OutputRef, float] = Field(
        {"pe": 1000.0, "SH": 0.5}, description=(
            "Tracked outputs and their error scales: ((y - r) / scale)^2 per node, output "
            "unit."), json_schema_extra={"unit": "output unit"})
    moves: dict[InputRef, float] = Field(
        {"Nc": 50.0, "alpha": 1.0}, description=(
            "Input-move scales: ((u_k - u_(k-1)) / scale)^2 per interval, input unit."),
        json_schema_extra={"unit": "input unit"})
    rate_limits: dict[InputRef, float] = Field({}, description=(
        "Largest input rates in the plan, input unit per s (default: the plant's slews)."),
        json_schema_extra={"unit": "input unit/s"})
    soft_bounds: dict[OutputRef, SoftBound] = Field(
        {"SH": SoftBound(lower=2.0)}, description=(
            "Soft lower bounds on predicted outputs, at the nodes after the first and before "
            "the last."), json_schema_extra={"unit": "output unit"})
    preview: bool = Field(True, description=(
        "Use the references over the horizon (the scenario's schedule); false: the current "
        "reference held, -."))
    solve_every: int = Field(1, ge=1, description=(
        "Samples from one solve to the next (the controller's rate: sample time x this, at "
        "most one interval); in between the plan's first input is held, -."))
    solver: Literal["rti", "ipopt"] = Field("rti", description=(
        "rti: one Gauss-Newton QP per sample (real-time iteration) from the shifted plan; "
        "ipopt: the full NLP solved by IPOPT warm-started from the shifted plan, -."))
    qp_solver: Literal["qpoases", "osqp"] = Field("qpoases", description=(
        "QP solver of the real-time iteration (CasADi conic), -."))
    ipopt: IpoptOptions = Field(IpoptOptions(), description="IPOPT options, -.")
    disturbance_filter: dict[OutputRef, float] = Field(
        {"pe": 1.0, "SH": 2.0}, description=(
            "Time constants of the integrating output-disturbance estimates (measurement "
            "minus the model's output), s."))

    @model_validator(mode="after")
    def _consistent(self):
        if self.horizon < self.interval:
            raise ValueError(f"horizon ({self.horizon} s) must be at least one interval "
                             f"({self.interval} s)")
        unknown = set(self.disturbance_filter) - set(self.tracking) - set(self.soft_bounds)
        if unknown:
            raise ValueError(f"disturbance_filter names {sorted(unknown)}: neither tracked nor "
                             "bounded")
        return self
