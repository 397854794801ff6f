"""The design steps the LPV H-inf controllers (hinf-lpv, switched-lpv, hinf-descriptor) share.

1. :class:`WeightedPlants`: the model checks and the generalized plant of a design system: the
   tracked outputs' rows and the disturbances' columns, scaled (physical unit per design unit,
   ``scales`` over :data:`DEFAULT_SCALES`), augmented with the weights of
   :mod:`acstudy_control.weights` and mapped to the w-plane at the sample time (sampled-data
   design).
2. The synthesis (:mod:`acstudy.synthesis`), called by each controller.
3. The a posteriori checks, the same for every LPV controller: the frozen loops at the design
   points within gamma (verified by the synthesis, :mod:`acstudy.synthesis.design`), and
   :func:`verify_schedule`: the implemented discrete controller (the Tustin bank's blend at
   the schedule's weights) around the sampled-data plants at other points (cell centres, a
   full-order model's points, the descriptor design's points), stable, and its worst norm.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from acstudy import ControllerContext
from acstudy_control.bank import ControllerBank
from acstudy_control.hinf_lpv_params import LpvDesignParams, OutputWeight
from acstudy_control.weights import DesignWeights, sampled_generalized_plant, w_plane

#: default signal scales (physical unit per design unit)
DEFAULT_SCALES = {"pe": 1e3, "pc": 1e4, "SH": 1.0, "Nc": 1e3, "alpha": 10.0, "m_ea": 0.01,
                  "m_ca": 0.1, "T_ea_in": 1.0, "T_ca_in": 1.0}


def signal_scale(name: str, params) -> float:
    """Physical unit per design unit of signal ``name``: ``params.scales`` over
    :data:`DEFAULT_SCALES`, else 1."""
    return params.scales.get(name, DEFAULT_SCALES.get(name, 1.0))


#: the paper's weights (as printed: W_e low-pass of DC gain 0.5 and 0.125), a named variant
PAPER = {"error_gain": [200.0, 100.0], "error_pole": [400.0, 800.0],
         "output_weight": {"gain": 1.0, "eps": 0.1, "omega": 1.0}}


class WeightedPlants:
    """Step 1 for the design model ``grid`` (a grid LPV model, or a polytope's source): its
    checks against the context, the scales, the weights, ``scaled(system)`` and
    ``at(system)``."""

    def __init__(self, params: LpvDesignParams, context: ControllerContext, grid) -> None:
        signals = context.signals
        self.params, self.grid, self.ts = params, grid, context.sample_time
        self.tracked = context.tracked
        missing = [name for name in self.tracked if name not in grid.output_names]
        if missing:
            raise ValueError(f"tracked outputs {missing} are not outputs of model "
                             f"{params.model!r} (it has {', '.join(grid.output_names)})")
        if tuple(grid.input_names) != signals.names("inputs"):
            raise ValueError(f"model inputs {grid.input_names} differ from the plant inputs "
                             f"{signals.names('inputs')}")
        self.scheduling = tuple(grid.names)
        self.bounds = grid.bounds
        self.input_scale = np.array([self.scale(name) for name in signals.names("inputs")])
        self.output_scale = np.array([self.scale(name) for name in self.tracked])
        self.disturbance_scale = np.array([self.scale(name) for name in params.disturbances])
        self.weights = design_weights(params, self.tracked, self.input_scale, self.output_scale)
        self.integral = self.weights.integral_action

    def scale(self, name: str) -> float:
        """Physical unit per design unit of signal ``name``."""
        return signal_scale(name, self.params)

    @property
    def sizes(self) -> tuple[int, int]:
        """(measurements, controls) of the generalized plants: (nmeas, ncon)."""
        return len(self.tracked), len(self.input_scale)

    def scaled(self, system, model=None) -> tuple[np.ndarray, ...]:
        """(A, B, Bd, C, D, Dd) of one frozen system of ``model`` (default: the design model;
        another one, e.g. a full-order grid, must have the tracked outputs and the
        disturbances) in design units: the tracked outputs' rows, the disturbances' columns,
        inputs x input_scale, outputs / output_scale, disturbances x disturbance_scale."""
        model = self.grid if model is None else model
        rows = [model.output_names.index(name) for name in self.tracked]
        cols = [model.disturbance_names.index(name) for name in self.params.disturbances]
        su, sy, sd = self.input_scale, self.output_scale, self.disturbance_scale
        A = system.A
        B = system.B * su
        Bd = (system.Bd[:, cols] if system.Bd is not None else
              np.zeros((A.shape[0], 0))) * sd
        C = system.C[rows] / sy[:, None]
        D = system.D[rows] * su / sy[:, None]
        Dd = (system.Dd[np.ix_(rows, cols)] if system.Dd is not None
              else np.zeros((len(rows), 0))) * sd / sy[:, None]
        return A, B, Bd, C, D, Dd

    def at(self, system, model=None):
        """The scaled, weighted, sampled generalized plant (python-control StateSpace) of one
        explicit frozen system of ``model`` (as :meth:`scaled`)."""
        return sampled_generalized_plant(*self.scaled(system, model), self.weights, self.ts)


def require_explicit(model, name: str) -> None:
    """Raise ValueError when ``model`` (named ``name``) is a descriptor model: hinf-lpv and
    switched-lpv design on explicit state-space systems."""
    if model.E is not None:
        raise ValueError(f"model {name!r} is a descriptor model (E(p)); the LPV designs work on "
                         "explicit state-space systems: build the grid from vcc-mbm")


def design_weights(params: LpvDesignParams, tracked: Sequence[str], input_scale: np.ndarray,
                   output_scale: np.ndarray) -> DesignWeights:
    """The weights ``params`` declare for the ``tracked`` outputs, in design units (the
    noise weights divided by ``output_scale``)."""
    p = params
    base = PAPER if p.weights == "paper" else {
        "error_gain": [0.3, 0.1], "error_pole": [1e-3, 1e-3], "output_weight": None}
    q, m = len(tracked), len(input_scale)

    def per(values, count, what):
        values = list(values)
        if len(values) == 1:
            values *= count
        if len(values) != count:
            raise ValueError(f"{what} needs {count} values, got {len(values)}")
        return np.asarray(values, dtype=float)
    gain = per(p.error_gain or base["error_gain"][:q], q, "error_gain")
    pole = per(p.error_pole or base["error_pole"][:q], q, "error_pole")
    noise_default = [{"pe": 500.0, "SH": 0.2}.get(n, 0.01 * s)
                     for n, s in zip(tracked, output_scale)]
    noise = per(p.noise or noise_default, q, "noise") / output_scale
    output = p.output_weight or (OutputWeight(**base["output_weight"])
                                 if base["output_weight"] else None)
    integral = p.integral_action if p.integral_action is not None else \
        p.weights == "default"
    return DesignWeights(gain, pole, per(p.control_weight or [2.0], m, "control_weight"),
                         noise, None if output is None else output.gain,
                         output.eps if output else 0.1, output.omega if output else 1.0,
                         integral)


def grid_counts(params: LpvDesignParams, grid) -> dict[str, int]:
    """Design points per scheduling signal of ``grid`` (``design_points``, default 3), checked
    with the rate bounds an affine Lyapunov matrix needs."""
    unknown = set(params.design_points) - set(grid.names)
    if unknown:
        raise ValueError(f"design_points names {sorted(unknown)} are not scheduling "
                         f"signals of model {params.model!r} ({', '.join(grid.names)})")
    counts = {name: params.design_points.get(name, 3) for name in grid.names}
    if min(counts.values()) < 2:
        raise ValueError(f"design_points needs at least 2 points per signal, got {counts}")
    if params.lyapunov == "affine" and set(params.rate_bounds) != set(grid.names):
        raise ValueError(f"lyapunov 'affine' needs rate_bounds for exactly the scheduling "
                         f"signals {list(grid.names)}, got {sorted(params.rate_bounds)}")
    return counts


def lyapunov_basis(params: LpvDesignParams, names: Sequence[str],
                   bounds: dict[str, tuple[float, float]]):
    """With ``lyapunov = "affine"``: the basis f_k = (p_k - centre_k) / half-range_k over
    ``bounds`` of the scheduling signals ``names`` and their rate bounds; else no basis (a
    constant X) and zero rates."""
    from acstudy.synthesis import BasisFunction
    if params.lyapunov != "affine":
        return [], [0.0] * len(names)
    lower = np.array([bounds[n][0] for n in names], dtype=float)
    upper = np.array([bounds[n][1] for n in names], dtype=float)
    centre, half = (lower + upper) / 2, (upper - lower) / 2
    basis = [BasisFunction(value=lambda q, k=k: float((q[k] - centre[k]) / half[k]),
                           gradient=lambda q, k=k: np.eye(len(half))[k] / half[k])
             for k in range(len(half))]
    return basis, [params.rate_bounds[n] for n in names]


def verify_schedule(controllers: Sequence, weights_at: Callable[[np.ndarray], np.ndarray],
                    plant_at: Callable[[np.ndarray], object], points: np.ndarray,
                    sizes: tuple[int, int], ts: float, what: str) -> float:
    """The implemented K(p): the Tustin bank of the w-plane ``controllers`` blended at
    ``weights_at(p)``, mapped back to the w-plane, around ``plant_at(p)`` (a generalized
    plant) at every row p of ``points``; raises ValueError (``what`` names the plants) when a
    loop is unstable, else returns the worst closed-loop H-inf norm."""
    import control
    from acstudy.synthesis import hinf_norm
    from acstudy.synthesis.plant import Partition, closed_loop
    bank = ControllerBank([(K.A, K.B, K.C, K.D) for K in controllers], ts)
    worst = 0.0
    for point in points:
        K = control.StateSpace(*w_plane(*bank.blend(weights_at(point)), ts))
        norm = hinf_norm(closed_loop(Partition.from_statespace(plant_at(point), *sizes), K))
        if not np.isfinite(norm):
            raise ValueError(f"a posteriori check failed: the scheduled controller does not "
                             f"stabilize {what} at {point}")
        worst = max(worst, float(norm))
    return worst
