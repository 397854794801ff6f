"""The params of model builder "reduced-grid" (apart from its build code, so that validating a
study does not import the LPV toolkit)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat

from acstudy import ModelRef


class ReducedGridParams(BaseModel):
    """Params of the "reduced-grid" model builder."""

    model_config = ConfigDict(extra="forbid")

    source: ModelRef = Field(description="the grid LPV model to reduce (e.g. a jacobian-grid "
                                         "model); it must be stable at every grid point")
    outputs: list[str] | None = Field(
        default=None, min_length=1,
        description="outputs kept, in order; they become the states (output coordinates), so "
                    "the reduced order is their number. Default: the source's scheduling "
                    "signals (e.g. pe, SH)")
    disturbances: list[str] | None = Field(
        default=None, description="disturbance channels kept (default: all of the source's)")
    method: Literal["residualization", "truncation"] = Field(
        default="residualization",
        description="balanced residualization (singular perturbation: the DC gain is kept "
                    "exactly) or balanced truncation")
    scaling: Literal["none", "trim"] | dict[str, PositiveFloat] = Field(
        default="trim",
        description="typical magnitude of each input, disturbance and output for the "
                    "balancing: 'trim' (each signal's range over the source's trim points; "
                    "needs a source with a trim record, e.g. jacobian-grid), 'none', or a "
                    "table signal name -> magnitude (others 1)")
