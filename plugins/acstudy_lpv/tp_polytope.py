"""Model builder "tp-polytope": TP model transformation of a grid LPV design model."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, PositiveInt

from acstudy import BuildContext, ModelRef, TrimScaledModel
from acstudy.lpv import GridLPV, tp_transform
from acstudy_lpv.polytope_model import TPPolytopeModel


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


class TPPolytopeBuilder:
    """Builds the TP polytope of ``context.models[params.source]``."""

    def __init__(self, params: TPPolytopeParams):
        self.params = params

    def build(self, context: BuildContext) -> TPPolytopeModel:
        params = self.params
        source = context.models[params.source]
        if not isinstance(source, GridLPV):
            raise TypeError(f"tp-polytope: model {params.source!r} is a "
                            f"{type(source).__name__}, not a grid LPV model")
        if params.scaling == "trim":
            if not isinstance(source, TrimScaledModel):
                raise TypeError(f"tp-polytope: scaling = 'trim' needs a source built from trim "
                                f"points (e.g. jacobian-grid); {params.source!r} is a "
                                f"{type(source).__name__}")
            scaling = source.typical_variation()
            model_signals = set(source.state_names + source.input_names + source.output_names
                                + source.disturbance_names)
            scaling = {name: value for name, value in scaling.items() if name in model_signals}
        else:
            scaling = None if params.scaling == "none" else params.scaling
        return TPPolytopeModel(tp_transform(source, params.ranks, params.tol, params.hull,
                                            keep_ranks=params.keep_ranks, scaling=scaling))

    def load(self, directory: Path) -> TPPolytopeModel:
        return TPPolytopeModel.load(directory)


def make_tp_polytope(params: TPPolytopeParams) -> TPPolytopeBuilder:
    return TPPolytopeBuilder(params)
