"""Model builder "tp-polytope": TP model transformation of a grid LPV design model."""

from __future__ import annotations

from threadpoolctl import threadpool_limits

from pathlib import Path
from acstudy import BuildContext, TrimScaledModel
from acstudy.lpv import GridLPV, tp_transform
from acstudy_lpv.polytope_model import TPPolytopeModel
from acstudy_lpv.tp_polytope_params import TPPolytopeParams


class TPPolytopeBuilder:
    """Builds the TP polytope of ``context.models[params.source]``."""

    def __init__(self, params: TPPolytopeParams):
        self.params = params

    @threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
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
