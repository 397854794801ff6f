"""Model builders "jacobian-grid" (trimmed Jacobian linearizations on a scheduling grid) and
"tp-polytope" (TP model transformation into a convex polytope) and "reduced-grid" (pointwise
balanced reduction into output coordinates)."""

from acstudy import hookimpl
from acstudy_lpv.jacobian_grid import JacobianGridParams, make_jacobian_grid
from acstudy_lpv.reduced_grid import ReducedGridParams, make_reduced_grid
from acstudy_lpv.tp_polytope import TPPolytopeParams, make_tp_polytope


@hookimpl
def acstudy_register_model_builders(register):
    register("jacobian-grid", make_jacobian_grid, params=JacobianGridParams,
             summary="trim + Jacobian linearization on a scheduling grid, resampled dense")
    register("tp-polytope", make_tp_polytope, params=TPPolytopeParams,
             summary="TP model transformation of a grid LPV model into a convex polytope")
    register("reduced-grid", make_reduced_grid, params=ReducedGridParams,
             summary="balanced reduction of a grid LPV model, states = the tracked outputs")
