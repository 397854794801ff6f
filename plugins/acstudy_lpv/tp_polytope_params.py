"""The params of model builder "tp-polytope" (apart from its build code, so that validating a
study does not import the LPV toolkit)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, PositiveInt

from acstudy import ModelRef


class TPPolytopeParams(BaseModel):
    """Params of the "tp-polytope" model builder."""

    model_config = ConfigDict(extra="forbid")

    source: ModelRef = Field(
        description="the grid LPV design model to transform (a [models.NAME] section, e.g. "
                    "a jacobian-grid model)")
    ranks: list[PositiveInt] | None = Field(
        default_factory=lambda: [3, 3],
        description="singular values (weighting functions) kept per scheduling parameter, in "
                    "the source's scheduling order; null keeps those above tol")
    hull: Literal["hosvd", "snnn", "ino", "rno", "cno", "mvs"] = Field(
        default="cno",
        description="weighting-function type: hosvd (orthonormal, not convex), snnn, ino, rno, "
                    "cno (close to normal) or mvs (minimal-volume simplex)")
    tol: float = Field(
        default=1e-10, gt=0.0, lt=1.0,
        description="relative singular-value threshold when ranks is null")
    keep_ranks: bool = Field(
        default=False,
        description="convex hulls: keep exactly `ranks` weighting functions by using the best "
                    "basis that contains the constant function; otherwise one is added along "
                    "a parameter whose kept span lacks it (one more vertex there)")
    scaling: Literal["none", "trim"] | dict[str, PositiveFloat] = Field(
        default="none",
        description="signal magnitudes the decomposition is scaled by so that entries of "
                    "different units weigh alike: 'none'; 'trim' (each signal's range over "
                    "the source's trim points; needs a jacobian-grid source); or a table "
                    "signal name -> typical magnitude (others 1). Vertices stay in plant units")
