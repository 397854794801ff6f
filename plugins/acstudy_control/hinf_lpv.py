"""Controller "hinf-lpv": self-scheduled H-inf LPV control on a TP polytope or a grid LPV model.

Design (once, cached): the tracked outputs' rows of every design system are scaled and augmented
with the weights of :mod:`acstudy_control.weights`. Two syntheses:

- ``synthesis = "polytopic"`` (model: tp-polytope): quadratic polytopic H-inf (Apkarian &
  Gahinet 1995, :func:`acstudy.synthesis.hinf_polytopic`) over the TP vertex systems, one
  controller K_i per vertex (where the plant's B2 or C2 vary: actuator/sensor filters, or
  controller unknowns common to the vertices with ``vertex_io = "common"``); the weights
  w_i(p) are the TP weighting functions.
- ``synthesis = "grid"`` (model: a grid LPV model, e.g. jacobian-grid): gridded LPV H-inf
  (:func:`acstudy.synthesis.hinf_rate_bounded`) at the points of a rectangular design grid over
  the model's box, with a constant Lyapunov matrix or one affine in p with declared rate bounds;
  B2 and C2 may vary, so no filters; w_i(p) are multilinear interpolation weights
  (:class:`acstudy_control.scheduling.GridSchedule`). Frozen closed loops at the design points
  and at the cell centres (interpolated plant, blended controller) are checked a posteriori.

The design is sampled-data: every design system is the ZOH discretization at the scenario's
sample time, mapped to the w-plane (:func:`acstudy_control.weights.sampled_generalized_plant`),
so gamma is the discrete-time closed-loop level.

Run: p = measured scheduling signals (clipped to the model's box; optionally low-pass filtered,
``schedule_filter``), K(p) = sum_i w_i(p) K_i with
K_i the Tustin discretization (the exact inverse of the w-plane map) of design controller i;
they share one state coordinate system, so at a design point or vertex K(p) is exactly the
designed discrete controller and in between its matrices are interpolated (no matrix solve per
step; the grid design's check at the cell centres blends the same discrete matrices). u = u0 + K(p) e in physical units, u0 the input at the starting
operating point (bumpless start). With integral action (default) K(p) gives the input rate v and
u_{k+1} = u_k + h v_k, held while an input saturates against v (anti-windup).
``HinfLpv.to_statespace(p)`` gives the controller frozen at a scheduling point p as a named
discrete python-control StateSpace in physical units.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from threadpoolctl import threadpool_limits

from acstudy import ControllerContext, LpvGridModel, PolytopicModel, Signal
from acstudy_control.bank import ControllerBank, ScheduledController, bank_digest
from acstudy_control.bank_step import ScheduledBank
from acstudy_control.hinf_lpv_params import HinfLpvParams, OutputWeight
from acstudy_control.scheduling import GridSchedule, weight_tables
from acstudy_control.weights import DesignWeights, sampled_generalized_plant, w_plane

#: default signal scales (physical unit per design unit)
DEFAULT_SCALES = {"pe": 1e3, "pc": 1e4, "SH": 1.0, "Nc": 1e3, "alpha": 10.0, "m_ea": 0.01,
                  "m_ca": 0.1, "T_ea_in": 1.0, "T_ca_in": 1.0}

#: the paper's weights (as printed: W_e low-pass of DC gain 0.5 and 0.125), a named variant
PAPER = {"error_gain": [200.0, 100.0], "error_pole": [400.0, 800.0],
         "output_weight": {"gain": 1.0, "eps": 0.1, "omega": 1.0}}


def _scale(name: str, params: HinfLpvParams) -> float:
    return params.scales.get(name, DEFAULT_SCALES.get(name, 1.0))


class HinfLpvDesign:
    """The design of hinf-lpv: the model checks, the design grid or polytope, the weights and
    the synthesis (``design()``, run once per design key through the runner's cache)."""

    def __init__(self, params: HinfLpvParams, context: ControllerContext):
        self.params = params
        self.ts = context.sample_time
        signals = context.signals
        model = context.models[params.model]
        polytope = isinstance(model, PolytopicModel)
        if params.synthesis == "polytopic" and not polytope:
            raise ValueError(f"model {params.model!r} is not a polytope model (tp-polytope), "
                             "which synthesis 'polytopic' needs")
        if params.synthesis == "grid" and (polytope or not isinstance(model, LpvGridModel)):
            raise ValueError(f"model {params.model!r} is not a grid LPV model (e.g. "
                             "jacobian-grid), which synthesis 'grid' needs")
        grid = model.source if polytope else model
        if grid.E is not None:
            raise ValueError(f"model {params.model!r} is a descriptor model (E(p)); hinf-lpv "
                             "designs on explicit state-space vertices: build the grid from "
                             "vcc-mbm")
        self._grid = grid
        self.polytope = polytope
        self.schedule = model if polytope else self._design_grid(grid)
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
        self._y_rows = [grid.output_names.index(name) for name in self.tracked]
        self._d_cols = [grid.disturbance_names.index(name) for name in params.disturbances]
        self._su = np.array([_scale(name, params) for name in signals.names("inputs")])
        self._sy = np.array([_scale(name, params) for name in self.tracked])
        self.input_scale, self.output_scale = self._su, self._sy
        self.integral = self._weights().integral_action
        self._full = None
        if params.full_order_model is not None:
            full = context.models[params.full_order_model]
            if not isinstance(full, LpvGridModel) or full.E is not None:
                raise ValueError(f"full_order_model {params.full_order_model!r} is not an "
                                 "explicit grid LPV model (e.g. jacobian-grid from vcc-mbm)")
            if tuple(full.names) != self.scheduling or any(
                    name not in full.output_names for name in self.tracked):
                raise ValueError(f"full_order_model {params.full_order_model!r} must schedule "
                                 f"on {self.scheduling} and have the tracked outputs "
                                 f"{self.tracked}")
            self._full = full

    def weight_signals(self) -> tuple[Signal, ...]:
        """One internal signal per design point (grid) or TP vertex (polytopic)."""
        grid = self._grid
        return tuple(
            Signal(f"w{r}", "-", f"TP vertex weight {tuple(int(i) for i in point)}"
                   if self.polytope else "design point weight (" + ", ".join(
                       f"{name} {value:g}" for name, value in zip(grid.names, point)) + ")")
            for r, point in enumerate(self._points()))

    def _design_grid(self, grid) -> GridSchedule:
        p = self.params
        unknown = set(p.design_points) - set(grid.names)
        if unknown:
            raise ValueError(f"design_points names {sorted(unknown)} are not scheduling "
                             f"signals of model {p.model!r} ({', '.join(grid.names)})")
        counts = {name: p.design_points.get(name, 3) for name in grid.names}
        if min(counts.values()) < 2:
            raise ValueError(f"design_points needs at least 2 points per signal, got {counts}")
        if p.lyapunov == "affine" and set(p.rate_bounds) != set(grid.names):
            raise ValueError(f"lyapunov 'affine' needs rate_bounds for exactly the scheduling "
                             f"signals {list(grid.names)}, got {sorted(p.rate_bounds)}")
        return GridSchedule(grid.bounds, counts)

    def _points(self) -> np.ndarray:
        """Design points (grid synthesis) or vertex indices (polytopic), one row each."""
        if isinstance(self.schedule, GridSchedule):
            return self.schedule.points
        return np.array([self.schedule.vertex_index(r)
                         for r in range(self.schedule.n_vertices)])

    def _weights(self) -> DesignWeights:
        p = self.params
        base = PAPER if p.weights == "paper" else {
            "error_gain": [0.3, 0.1], "error_pole": [1e-3, 1e-3], "output_weight": None}
        q, m = len(self.tracked), len(self._su)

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
                         for n, s in zip(self.tracked, self._sy)]
        noise = per(p.noise or noise_default, q, "noise") / self._sy
        output = p.output_weight or (OutputWeight(**base["output_weight"])
                                     if base["output_weight"] else None)
        integral = p.integral_action if p.integral_action is not None else \
            p.weights == "default"
        return DesignWeights(gain, pole, per(p.control_weight or [2.0], m, "control_weight"),
                             noise, None if output is None else output.gain,
                             output.eps if output else 0.1, output.omega if output else 1.0,
                             integral)

    @threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
    def design(self) -> dict[str, np.ndarray]:
        """gamma, gamma_opt, worst_norm and the stacked w-plane controllers AK, BK, CK, DK."""
        weights = self._weights()
        sd = np.array([_scale(name, self.params) for name in self.params.disturbances])
        if isinstance(self.schedule, GridSchedule):
            plants = [self._generalized(self._grid.evaluate(point), weights, sd)
                      for point in self.schedule.points]
            gamma, gamma_opt, controllers, worst = self._grid_synthesis(plants, weights, sd)
        else:
            plants = [self._generalized(vertex, weights, sd) for vertex in self.schedule.vertices]
            gamma, gamma_opt, controllers, worst = self._polytopic_synthesis(plants)
        full_norm = (self._check_full_order(controllers, weights, sd)
                      if self._full is not None else float("nan"))
        return {"gamma": np.array(gamma), "gamma_opt": np.array(gamma_opt),
                "worst_norm": np.array(worst), "full_order_norm": np.array(full_norm),
                "AK": np.stack([np.asarray(K.A) for K in controllers]),
                "BK": np.stack([np.asarray(K.B) for K in controllers]),
                "CK": np.stack([np.asarray(K.C) for K in controllers]),
                "DK": np.stack([np.asarray(K.D) for K in controllers])}

    def _generalized(self, system, weights: DesignWeights, sd: np.ndarray, rows=None,
                     cols=None):
        """The scaled, weighted generalized plant of one design system (SystemMatrices);
        rows/cols: the tracked outputs' rows and the disturbances' columns in ``system``
        (default: the design model's)."""
        rows = self._y_rows if rows is None else rows
        cols = self._d_cols if cols is None else cols
        A = system.A
        B = system.B * self._su
        Bd = (system.Bd[:, cols] if system.Bd is not None else
              np.zeros((A.shape[0], 0))) * sd
        C = system.C[rows] / self._sy[:, None]
        D = system.D[rows] * self._su / self._sy[:, None]
        Dd = (system.Dd[np.ix_(rows, cols)] if system.Dd is not None
              else np.zeros((len(rows), 0))) * sd / self._sy[:, None]
        return sampled_generalized_plant(A, B, Bd, C, D, Dd, weights, self.ts)

    def _region(self):
        from acstudy.synthesis import pole_region
        return pole_region(rmax=self.params.pole_limit) if self.params.pole_limit > 0 else None

    def _polytopic_synthesis(self, plants):
        from acstudy.synthesis import hinf_polytopic  # cvxpy: import when designing
        result = hinf_polytopic(plants, nmeas=len(self.tracked), ncon=len(self._su),
                                backoff=self.params.backoff, pole_region=self._region(),
                                filter_bandwidth=self.params.actuator_bandwidth,
                                vertex_io=self.params.vertex_io)
        check = result.verification
        if check is not None and not check.passed:
            raise ValueError(f"a posteriori check failed: worst closed-loop H-inf norm "
                             f"{check.worst_norm:.4g} vs gamma {result.gamma:.4g}, max pole "
                             f"real part {check.max_pole_real:.3g} 1/s")
        worst = check.worst_norm if check is not None else float("nan")
        return result.gamma, result.gamma_opt, result.controllers, worst

    def _grid_synthesis(self, plants, weights: DesignWeights, sd: np.ndarray):
        from acstudy.synthesis import BasisFunction, hinf_rate_bounded
        schedule, p = self.schedule, self.params
        centre = np.array([(a[0] + a[-1]) / 2 for a in schedule.axes])
        half = np.array([(a[-1] - a[0]) / 2 for a in schedule.axes])
        basis, rates = [], [0.0] * len(schedule.names)
        if p.lyapunov == "affine":  # f_k = (p_k - centre_k) / half-range_k
            basis = [BasisFunction(value=lambda q, k=k: float((q[k] - centre[k]) / half[k]),
                                   gradient=lambda q, k=k: np.eye(len(half))[k] / half[k])
                     for k in range(len(half))]
            rates = [p.rate_bounds[name] for name in schedule.names]
        result = hinf_rate_bounded(list(zip(schedule.points, plants)), nmeas=len(self.tracked),
                                   ncon=len(self._su), basis=basis, rate_bounds=rates,
                                   backoff=p.backoff, pole_region=self._region())
        self._check_grid(result, weights, sd)
        return (result.gamma, result.gamma_opt, result.controllers,
                float(np.max(result.frozen_norms)))

    def _check_full_order(self, controllers, weights: DesignWeights, sd: np.ndarray) -> float:
        """The implemented K(p) around the full-order frozen systems at the full model's grid
        points and cell centres: every loop stable; returns the worst closed-loop H-inf norm."""
        import control
        from acstudy.synthesis import hinf_norm
        from acstudy.synthesis.plant import Partition, closed_loop
        full = self._full
        axes = [np.asarray(axis) for axis in full.axes.values()]
        mids = np.meshgrid(*[(a[1:] + a[:-1]) / 2 for a in axes], indexing="ij")
        points = np.vstack([full.grid_points(), np.stack([m.ravel() for m in mids], axis=1)])
        bank = ControllerBank([(K.A, K.B, K.C, K.D) for K in controllers], self.ts)
        rows = [full.output_names.index(name) for name in self.tracked]
        cols = [full.disturbance_names.index(name) for name in self.params.disturbances]
        worst = 0.0
        for point in points:
            P = self._generalized(full.evaluate(point), weights, sd, rows, cols)
            K = control.StateSpace(*w_plane(*bank.blend(self.schedule.weights(point)),
                                            self.ts))
            norm = hinf_norm(closed_loop(Partition.from_statespace(
                P, len(self.tracked), len(self._su)), K))
            if not np.isfinite(norm):
                raise ValueError(f"a posteriori check failed: the scheduled controller does "
                                 f"not stabilize the full-order model "
                                 f"{self.params.full_order_model!r} at " + ", ".join(
                                     f"{n} = {v:g}" for n, v in zip(full.names, point)))
            worst = max(worst, float(norm))
        return worst

    def _check_grid(self, result, weights: DesignWeights, sd: np.ndarray) -> None:
        """Frozen loops: norm <= gamma at the design points; stable at the cell centres."""
        import control
        from acstudy.synthesis import hinf_norm
        from acstudy.synthesis.plant import Partition, closed_loop
        bound = result.gamma * (1 + 1e-3)
        if not np.all(result.frozen_norms <= bound):
            worst = int(np.argmax(result.frozen_norms))
            raise ValueError(f"a posteriori check failed: closed-loop H-inf norm "
                             f"{result.frozen_norms[worst]:.4g} > gamma {result.gamma:.4g} at "
                             f"design point {result.points[worst]}")
        axes = self.schedule.axes
        mids = np.meshgrid(*[(a[1:] + a[:-1]) / 2 for a in axes], indexing="ij")
        bank = ControllerBank([(K.A, K.B, K.C, K.D) for K in result.controllers], self.ts)
        for point in np.stack([m.ravel() for m in mids], axis=1):
            P = self._generalized(self._grid.evaluate(point), weights, sd)
            blended = bank.blend(self.schedule.weights(point))  # the implemented K(p)
            K = control.StateSpace(*w_plane(*blended, self.ts))
            part = Partition.from_statespace(P, len(self.tracked), len(self._su))
            if not np.isfinite(hinf_norm(closed_loop(part, K))):
                raise ValueError(f"a posteriori check failed: the scheduled controller does "
                                 f"not stabilize the frozen model at {point}")

@dataclass(frozen=True)
class _FrozenLayout:
    """What ``HinfLpv.to_statespace`` needs besides the bank: the scheduling signals and
    their box, the tracked outputs and the inputs, the scales (physical unit per design unit),
    integral action and the sample time (s)."""

    scheduling: tuple[str, ...]
    bounds: dict[str, tuple[float, float]]
    tracked: tuple[str, ...]
    inputs: tuple[str, ...]
    output_scale: np.ndarray
    input_scale: np.ndarray
    integral: bool
    sample_time: float


class HinfLpv(ScheduledController):
    """The run-time hinf-lpv controller: the designed bank, scheduled on the measured (or the
    estimator's) scheduling signals. ``controllers``: the w-plane design controllers (python-control
    StateSpace, error -> input rate or input, design units); ``schedule``: the weights' source."""

    def __init__(self, design: HinfLpvDesign, matrices: dict[str, np.ndarray],
                 context: ControllerContext):
        import control  # python-control: the design's controllers as StateSpace objects
        params = design.params
        self.gamma = float(matrices["gamma"])
        self._summary = {"gamma": self.gamma, "gamma_opt": float(matrices["gamma_opt"]),
                         "worst checked norm": float(matrices["worst_norm"]),
                         **({"worst full-order norm": float(matrices["full_order_norm"])}
                            if np.isfinite(matrices.get("full_order_norm", np.nan)) else {}),
                         "design points": float(len(matrices["AK"])),
                         "controller states": float(matrices["AK"].shape[1])}
        stacked = list(zip(*(matrices[k] for k in ("AK", "BK", "CK", "DK"))))
        self._digest = bank_digest(stacked)
        self.controllers = [control.StateSpace(*K) for K in stacked]
        self.schedule = design.schedule
        outputs = context.signals.names("outputs")
        scheduling = None
        if params.estimator is not None:
            estimator = context.estimators[params.estimator]
            names = [s.name for s in estimator.estimates]
            missing = [n for n in design.scheduling if n not in names]
            if missing:
                raise ValueError(f"estimator {params.estimator!r} does not estimate the "
                                 f"scheduling signals {missing} (it estimates "
                                 f"{', '.join(names)})")
            index = [names.index(n) for n in design.scheduling]
            scheduling = lambda estimates, e=params.estimator: estimates[e][index]  # noqa: E731
        unmeasured = [n for n in design.tracked + (design.scheduling if scheduling is None
                                                   else ()) if n not in context.measured]
        if unmeasured:
            raise ValueError(f"outputs {unmeasured} are not measured (measured: "
                             f"{', '.join(context.measured)}); name an estimator for the "
                             "scheduling signals")
        super().__init__(
            ScheduledBank(ControllerBank(stacked, context.sample_time),
                          weight_tables(design.schedule)),
            n_measured=len(context.measured),
            tracked_index=[context.measured.index(n) for n in design.tracked],
            schedule_index=[] if scheduling else
            [context.measured.index(n) for n in design.scheduling],
            point_tracked=[outputs.index(n) for n in design.tracked],
            point_schedule=[outputs.index(n) for n in design.scheduling],
            lower=np.array([design.bounds[n][0] for n in design.scheduling]),
            upper=np.array([design.bounds[n][1] for n in design.scheduling]),
            output_scale=design.output_scale, input_scale=design.input_scale,
            integral=design.integral, sample_time=context.sample_time,
            reference_tau=0.0 if params.reference_filter is None else params.reference_filter,
            schedule_tau=params.schedule_filter, internal_signals=design.weight_signals(),
            scheduling=scheduling)
        self._frozen = _FrozenLayout(design.scheduling, dict(design.bounds), design.tracked,
                                     context.signals.names("inputs"), design.output_scale,
                                     design.input_scale, design.integral, context.sample_time)

    def to_statespace(self, p: Mapping[str, float]):
        """The controller frozen at the scheduling point ``p`` (scheduling signal -> value in
        its unit, inside the design box) as a discrete python-control ``StateSpace`` (dt the
        sample time, s), in physical units: inputs ``e_NAME`` = reference - measurement of
        each tracked output, outputs the deviations of the plant inputs (named as the inputs)
        from the inputs held at the start. It is the run-time controller while p stays put:
        K(p) = sum_i w_i(p) K_i of the bank, with integral action followed by the input
        integrators z_{k+1} = z_k + h v_k, du_k = s_u z_k (states ``k0``... then ``z_INPUT``);
        the reference and scheduling prefilters are not part of it."""
        import control
        f = self._frozen
        if set(p) != set(f.scheduling):
            raise ValueError(f"to_statespace: p names {sorted(p)}; the scheduling signals "
                             f"are {list(f.scheduling)}")
        for name in f.scheduling:
            lower, upper = f.bounds[name]
            if not lower <= float(p[name]) <= upper:
                raise ValueError(f"to_statespace: {name} = {p[name]:g} is outside the design "
                                 f"box [{lower:g}, {upper:g}] (the run-time controller "
                                 "schedules at the box's edge there)")
        bank = self.bank
        Ad, Bd, Cd, Dd = bank.bank.blend(bank.weights_at([float(p[n]) for n in f.scheduling]))
        Bd, Dd = Bd / f.output_scale, Dd / f.output_scale  # errors in physical units
        n, m = len(Ad), len(f.inputs)
        states = [f"k{i}" for i in range(n)]
        if f.integral:
            A = np.block([[Ad, np.zeros((n, m))], [f.sample_time * Cd, np.eye(m)]])
            B = np.vstack([Bd, f.sample_time * Dd])
            C = np.hstack([np.zeros((m, n)), np.diag(f.input_scale)])
            D = np.zeros((m, len(f.tracked)))
            states += [f"z_{name}" for name in f.inputs]
        else:
            A, B, C, D = Ad, Bd, f.input_scale[:, None] * Cd, f.input_scale[:, None] * Dd
        return control.StateSpace(A, B, C, D, f.sample_time,
                                  inputs=[f"e_{name}" for name in f.tracked],
                                  outputs=list(f.inputs), states=states)

    def design_summary(self) -> dict[str, float]:
        """gamma (discrete-time level certified), gamma_opt, the worst closed-loop H-inf norm of
        the a posteriori check (design points or vertices and interior points), the number of
        design points (vertices) and the controller order."""
        return dict(self._summary)

    def design_digest(self) -> str:
        """The designed bank's digest (:func:`acstudy_control.bank.bank_digest`)."""
        return self._digest


def make_hinf_lpv(params: HinfLpvParams, context: ControllerContext) -> HinfLpv:
    design = HinfLpvDesign(params, context)
    return HinfLpv(design, context.design_cache(design.design), context)
