"""Model builder "reduced-grid": a low-order grid LPV design model in output coordinates.

The seed paper's TP tensor has (n + q) x (n + m) = 4 x 5 blocks, i.e. a design model of about
two states, where the plant's linearizations have eleven. On the full order the 9-vertex TP
polytope admits no common Lyapunov matrix; on a 2-state model in output coordinates it does.
This builder reduces every grid point of a grid LPV source (:func:`acstudy.lpv.reduce_grid`) to
r states, r = the number of kept (tracked) outputs, and puts the result in the coordinates of
those outputs, which are the same at every grid point.
"""

from __future__ import annotations

from threadpoolctl import threadpool_limits

from pathlib import Path
import numpy as np

from acstudy import BuildContext, TrimScaledModel
from acstudy.lpv import GridLPV, reduce_grid
from acstudy.lpv.storage import read_checked, write_json, write_npz
from acstudy_lpv.figures import digest, number, save_png
from acstudy_lpv.reduced_grid_params import ReducedGridParams
from acstudy_lpv.reduction_error import ReductionErrors, reduction_errors

_FORMAT = 1


def _scales(params: ReducedGridParams, source: GridLPV) -> dict[str, float]:
    if params.scaling == "none":
        return {}
    if params.scaling == "trim":
        if not isinstance(source, TrimScaledModel):
            raise TypeError(f"reduced-grid: scaling = 'trim' needs a source built from trim "
                            f"points (e.g. jacobian-grid); {params.source!r} is a "
                            f"{type(source).__name__}: give a scaling table")
        return source.typical_variation()
    return dict(params.scaling)


class ReducedGridModel(GridLPV):
    """The reduced GridLPV plus its Hankel singular values and reduction errors.

    hankel: ``grid_shape + (n_full,)`` Hankel singular values of the full systems (scaled).
    errors: :class:`ReductionErrors` at the source's grid points.
    """

    def __init__(self, grid: GridLPV, hankel: np.ndarray, errors: ReductionErrors,
                 method: str):
        blocks = grid.matrices
        super().__init__(grid.axes, blocks.A, blocks.B, blocks.C, blocks.D, Bd=blocks.Bd,
                         Dd=blocks.Dd, method=grid.method, **grid.signal_names())
        self.hankel = np.asarray(hankel, dtype=float)
        self.errors = errors
        self.reduction = method

    def save(self, directory: Path) -> None:
        directory = Path(directory)
        super().save(directory)
        write_npz(directory / "reduction.npz", {"hankel": self.hankel,
                                                 **self.errors.arrays()})
        write_json(directory / "reduction.json", {"kind": "ReducedGrid", "format": _FORMAT,
                                                  "method": self.reduction,
                                                  **self.errors.meta()})

    @classmethod
    def load(cls, directory: Path) -> ReducedGridModel:
        directory = Path(directory)
        meta, arrays = read_checked(directory, "reduction", "ReducedGrid", _FORMAT)
        return cls(GridLPV.load(directory), arrays["hankel"],
                   ReductionErrors.from_stored(meta, arrays), meta["method"])

    def report(self, directory: Path) -> str:
        """Markdown: Hankel singular values and the reduction error per point (figure and
        table), and the step responses of the full and reduced models at the worst point."""
        directory = Path(directory)
        figure = save_png(self.errors.figure(self.hankel, self.names, self.grid_points()),
                          directory, f"reduced-grid-{digest(self.system_tensor)}.png")
        e = self.errors
        lines = [
            f"Reduced grid LPV model: balanced {self.reduction} of every grid point to "
            f"{self.dims.n_states} states in the coordinates of the outputs "
            f"{', '.join(self.output_names)} (inputs {', '.join(self.input_names)}; "
            f"disturbances {', '.join(self.disturbance_names) or 'none'}). Against the full "
            f"linearizations at {len(e.points)} points: relative H-inf error "
            f"{number(e.hinf.min())}-{number(e.hinf.max())}, step-response error "
            f"{number(e.step.min())}-{number(e.step.max())} (scaled channels), DC gain error "
            f"{number(e.dc.max())}.", "", f"![reduction]({figure})", "", e.table()]
        return "\n".join(lines) + "\n"


class ReducedGridBuilder:
    """Builds the reduced model of ``context.models[params.source]``."""

    def __init__(self, params: ReducedGridParams):
        self.params = params

    @threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
    def build(self, context: BuildContext) -> ReducedGridModel:
        params = self.params
        source = context.models[params.source]
        if not isinstance(source, GridLPV):
            raise TypeError(f"reduced-grid: model {params.source!r} is a "
                            f"{type(source).__name__}, not a grid LPV model")
        outputs = params.outputs or list(source.names)
        scales = _scales(params, source)
        reduced, hankel = reduce_grid(source, len(outputs), outputs=outputs,
                                      disturbances=params.disturbances, method=params.method,
                                      scales=scales)
        errors = reduction_errors(source, reduced, scales)
        return ReducedGridModel(reduced, hankel, errors, params.method)

    def load(self, directory: Path) -> ReducedGridModel:
        return ReducedGridModel.load(directory)


def make_reduced_grid(params: ReducedGridParams) -> ReducedGridBuilder:
    return ReducedGridBuilder(params)
