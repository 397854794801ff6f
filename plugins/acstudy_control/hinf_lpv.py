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
``schedule_filter``), K(p) = sum_i w_i(p) K_i with K_i the Tustin discretization (the exact
inverse of the w-plane map) of design controller i; they share one state coordinate system, so
at a design point or vertex K(p) is exactly the designed discrete controller and in between its
matrices are interpolated (no matrix solve per step; the grid design's check at the cell
centres blends the same discrete matrices). u = u0 + K(p) e in physical units, u0 the input at
the starting operating point (bumpless start). With integral action (default) K(p) gives the
input rate v and u_{k+1} = u_k + h v_k, held while an input saturates against v (anti-windup).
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
from acstudy_control.hinf_lpv_params import HinfLpvParams
from acstudy_control.lpv_design import (WeightedPlants, grid_counts, lyapunov_basis,
                                        require_explicit, verify_schedule)
from acstudy_control.scheduling import GridSchedule, cell_centres, weight_tables


def point_signals(schedule: GridSchedule | PolytopicModel) -> tuple[Signal, ...]:
    """One internal signal per design point (a grid schedule) or TP vertex (a polytope model):
    the weights w_i(p) of the scheduled controller."""
    if isinstance(schedule, GridSchedule):
        return tuple(Signal(f"w{r}", "-", "design point weight (" + ", ".join(
            f"{name} {value:g}" for name, value in zip(schedule.names, point)) + ")")
            for r, point in enumerate(schedule.points))
    return tuple(Signal(f"w{r}", "-", "TP vertex weight "
                        f"{tuple(int(i) for i in schedule.vertex_index(r))}")
                 for r in range(schedule.n_vertices))


class HinfLpvDesign:
    """The design of hinf-lpv: the model checks, the design grid or polytope, and the steps of
    :mod:`acstudy_control.lpv_design` (``design()``, run once per design key through the
    runner's cache)."""

    def __init__(self, params: HinfLpvParams, context: ControllerContext):
        self.params = params
        self.ts = context.sample_time
        model = context.models[params.model]
        polytope = isinstance(model, PolytopicModel)
        if params.synthesis == "polytopic" and not polytope:
            raise ValueError(f"model {params.model!r} is not a polytope model (tp-polytope), "
                             "which synthesis 'polytopic' needs")
        if params.synthesis == "grid" and (polytope or not isinstance(model, LpvGridModel)):
            raise ValueError(f"model {params.model!r} is not a grid LPV model (e.g. "
                             "jacobian-grid), which synthesis 'grid' needs")
        grid = model.source if polytope else model
        require_explicit(grid, params.model)
        self.plants = plants = WeightedPlants(params, context, grid)
        self._grid = grid
        self.schedule = model if polytope else GridSchedule(grid.bounds,
                                                            grid_counts(params, grid))
        self.tracked, self.scheduling, self.bounds = (plants.tracked, plants.scheduling,
                                                      plants.bounds)
        self.input_scale, self.output_scale = plants.input_scale, plants.output_scale
        self.integral = plants.integral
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
        return point_signals(self.schedule)

    @threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
    def design(self) -> dict[str, np.ndarray]:
        """gamma, gamma_opt, worst_norm and the stacked w-plane controllers AK, BK, CK, DK."""
        if isinstance(self.schedule, GridSchedule):
            gamma, gamma_opt, controllers, worst = self._grid_synthesis()
        else:
            gamma, gamma_opt, controllers, worst = self._polytopic_synthesis()
        full_norm = float("nan")
        if self._full is not None:
            full = self._full
            full_norm = verify_schedule(
                controllers, self.schedule.weights, lambda p: self.plants.at(full.evaluate(p),
                                                                             full),
                np.vstack([full.grid_points(), cell_centres(list(full.axes.values()))]),
                self.plants.sizes, self.ts,
                f"the full-order model {self.params.full_order_model!r}")
        return {"gamma": np.array(gamma), "gamma_opt": np.array(gamma_opt),
                "worst_norm": np.array(worst), "full_order_norm": np.array(full_norm),
                "AK": np.stack([np.asarray(K.A) for K in controllers]),
                "BK": np.stack([np.asarray(K.B) for K in controllers]),
                "CK": np.stack([np.asarray(K.C) for K in controllers]),
                "DK": np.stack([np.asarray(K.D) for K in controllers])}

    @staticmethod
    def summary(matrices: dict[str, np.ndarray]) -> dict[str, float]:
        """gamma (discrete-time level certified), gamma_opt, the worst closed-loop H-inf norm of
        the a posteriori check (design points or vertices and interior points), the worst norm
        on the full-order model (when checked), the number of design points (vertices) and the
        controller order."""
        return {"gamma": float(matrices["gamma"]), "gamma_opt": float(matrices["gamma_opt"]),
                "worst checked norm": float(matrices["worst_norm"]),
                **({"worst full-order norm": float(matrices["full_order_norm"])}
                   if np.isfinite(matrices.get("full_order_norm", np.nan)) else {}),
                "design points": float(len(matrices["AK"])),
                "controller states": float(matrices["AK"].shape[1])}

    def _region(self):
        from acstudy.synthesis import pole_region
        return pole_region(rmax=self.params.pole_limit) if self.params.pole_limit > 0 else None

    def _polytopic_synthesis(self):
        from acstudy.synthesis import hinf_polytopic  # cvxpy: import when designing
        result = hinf_polytopic([self.plants.at(v) for v in self.schedule.vertices],
                                *self.plants.sizes, backoff=self.params.backoff,
                                pole_region=self._region(),
                                filter_bandwidth=self.params.actuator_bandwidth,
                                vertex_io=self.params.vertex_io)
        check = result.verification
        if check is not None and not check.passed:
            raise ValueError(f"a posteriori check failed: worst closed-loop H-inf norm "
                             f"{check.worst_norm:.4g} vs gamma {result.gamma:.4g}, max pole "
                             f"real part {check.max_pole_real:.3g} 1/s")
        worst = check.worst_norm if check is not None else float("nan")
        return result.gamma, result.gamma_opt, result.controllers, worst

    def _grid_synthesis(self):
        """Gridded synthesis, the design points' norms and the cell centres checked."""
        from acstudy.synthesis import hinf_rate_bounded
        schedule, grid = self.schedule, self._grid
        basis, rates = lyapunov_basis(self.params, schedule.names, grid.bounds)
        result = hinf_rate_bounded(
            [(point, self.plants.at(grid.evaluate(point))) for point in schedule.points],
            *self.plants.sizes, basis=basis, rate_bounds=rates, backoff=self.params.backoff,
            pole_region=self._region())
        verify_schedule(result.controllers, schedule.weights,
                        lambda p: self.plants.at(grid.evaluate(p)), schedule.cell_centres(),
                        self.plants.sizes, self.ts, "the frozen model")
        return (result.gamma, result.gamma_opt, result.controllers,
                float(np.max(result.frozen_norms)))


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
    """The run-time hinf-lpv (and hinf-descriptor) controller: the designed bank, scheduled on
    the measured (or the estimator's) scheduling signals. ``design``: a ``HinfLpvDesign`` or
    any design with its attributes (params, schedule, scheduling, bounds, tracked, scales,
    integral, ``weight_signals()``, ``summary(matrices)``); ``controllers``: the w-plane design
    controllers (python-control StateSpace, error -> input rate or input, design units);
    ``schedule``: the weights' source."""

    def __init__(self, design: HinfLpvDesign, matrices: dict[str, np.ndarray],
                 context: ControllerContext):
        import control  # python-control: the design's controllers as StateSpace objects
        params = design.params
        self.gamma = float(matrices["gamma"])
        self._summary = design.summary(matrices)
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
        """The design's ``summary`` of its matrices (:meth:`HinfLpvDesign.summary`, or the
        descriptor design's)."""
        return dict(self._summary)

    def design_digest(self) -> str:
        """The designed bank's digest (:func:`acstudy_control.bank.bank_digest`)."""
        return self._digest


def make_hinf_lpv(params: HinfLpvParams, context: ControllerContext) -> HinfLpv:
    design = HinfLpvDesign(params, context)
    return HinfLpv(design, context.design_cache(design.design), context)
