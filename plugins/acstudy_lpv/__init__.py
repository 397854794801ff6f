"""Model builders "jacobian-grid" (trimmed Jacobian linearizations on a scheduling grid),
"descriptor-grid" (the same in descriptor form E(p) dx/dt = A(p) x + ...), "tp-polytope" (TP
model transformation into a convex polytope) and "reduced-grid" (pointwise balanced reduction
into output coordinates)."""

from acstudy import hookimpl

# "module:attribute" references: each is imported when its component is first used


@hookimpl
def acstudy_register_model_builders(register):
    register("jacobian-grid", "acstudy_lpv.jacobian_grid:make_jacobian_grid",
             params="acstudy_lpv.jacobian_grid_params:JacobianGridParams",
             provides=("LpvGridModel", "TrimScaledModel", "ReportingModel"),
             summary="trim + Jacobian linearization on a scheduling grid, resampled dense")
    register("descriptor-grid", "acstudy_lpv.descriptor_grid:make_descriptor_grid",
             params="acstudy_lpv.descriptor_grid_params:DescriptorGridParams",
             provides=("LpvGridModel", "TrimScaledModel", "ReportingModel"),
             summary="jacobian-grid in descriptor form E(p), A(p), B(p), C(p) (E not inverted)")
    register("tp-polytope", "acstudy_lpv.tp_polytope:make_tp_polytope",
             params="acstudy_lpv.tp_polytope_params:TPPolytopeParams",
             provides=("PolytopicModel", "ReportingModel"),
             summary="TP model transformation of a grid LPV model into a convex polytope")
    register("reduced-grid", "acstudy_lpv.reduced_grid:make_reduced_grid",
             params="acstudy_lpv.reduced_grid_params:ReducedGridParams",
             provides=("LpvGridModel", "ReportingModel"),
             summary="balanced reduction of a grid LPV model, states = the tracked outputs")
