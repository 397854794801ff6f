"""Controller "hinf-descriptor": gridded LPV H-inf designed on the descriptor form
E(p) dx/dt = A(p) x + B(p) u of a descriptor-grid model, scheduled like hinf-lpv.

Design (once, cached): at the points of the design grid the scaled, weighted generalized plant
of hinf-lpv (same weights, :func:`acstudy_control.weights.generalized_plant`) is kept in
descriptor form, E_P = diag(E(p), I) over [plant states, weight states], and designed by
:func:`acstudy.synthesis.descriptor.hinf_descriptor` (descriptor bounded real lemma, constant or
affine P). The descriptor form is a continuous-time object (its ZOH discretization is the
explicit form), so the design is continuous-time, and gamma its continuous-time level; the
controllers are run as hinf-lpv's w-plane controllers, i.e. Tustin-discretized at the sample
time. The a posteriori checks: every frozen descriptor closed loop regular, impulse-free,
stable, norm <= gamma (by the synthesis); the implemented discrete controller on hinf-lpv's
sampled-data (ZOH, w-plane) plants at the design points, whose worst norm ("sampled-data norm")
is the level comparable with hinf-lpv's gamma, and at the cell centres (stable).

Run: as hinf-lpv (:class:`acstudy_control.hinf_lpv.HinfLpv`): multilinear weights on the
measured (or estimated) scheduling signals, bumpless start, integral action and anti-windup.
"""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits

from acstudy import ControllerContext, LpvGridModel
from acstudy.lpv import SystemMatrices
from acstudy_control.bank import ControllerBank
from acstudy_control.hinf_descriptor_params import HinfDescriptorParams
from acstudy_control.hinf_lpv import HinfLpv, HinfLpvDesign
from acstudy_control.lpv_design import design_weights, grid_counts, signal_scale
from acstudy_control.scheduling import GridSchedule
from acstudy_control.weights import (DesignWeights, generalized_plant,
                                     sampled_generalized_plant, w_plane)


def _explicit(system: SystemMatrices) -> SystemMatrices:
    """The explicit form of a frozen descriptor system (analysis only: the checks)."""
    m = system.B.shape[1]
    ss = system.statespace(disturbances=system.Bd is not None)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (ss.A, ss.B, ss.C, ss.D))
    return SystemMatrices(A, B[:, :m], C, D[:, :m], Bd=B[:, m:] if B.shape[1] > m else None,
                          Dd=D[:, m:] if B.shape[1] > m else None)


class HinfDescriptorDesign(HinfLpvDesign):
    """hinf-lpv's grid design (weights, design grid, scaling) on a descriptor model."""

    def __init__(self, params: HinfDescriptorParams, context: ControllerContext):
        self.params, self.ts = params, context.sample_time
        model = context.models[params.model]
        if not isinstance(model, LpvGridModel) or model.E is None:
            raise ValueError(f"model {params.model!r} is not a grid LPV model in descriptor "
                             "form (E(p)), which hinf-descriptor needs: use descriptor-grid")
        self._grid, self.polytope, self._full = model, False, None
        self.schedule = GridSchedule(model.bounds, grid_counts(params, model))
        self.tracked = context.tracked
        missing = [name for name in self.tracked if name not in model.output_names]
        if missing:
            raise ValueError(f"tracked outputs {missing} are not outputs of model "
                             f"{params.model!r} (it has {', '.join(model.output_names)})")
        inputs = context.signals.names("inputs")
        if tuple(model.input_names) != inputs:
            raise ValueError(f"model inputs {model.input_names} differ from the plant inputs "
                             f"{inputs}")
        self.scheduling, self.bounds = tuple(model.names), model.bounds
        self._y_rows = [model.output_names.index(name) for name in self.tracked]
        self._d_cols = [model.disturbance_names.index(name) for name in params.disturbances]
        self._su = np.array([signal_scale(name, params) for name in inputs])
        self._sy = np.array([signal_scale(name, params) for name in self.tracked])
        self.input_scale, self.output_scale = self._su, self._sy
        self.integral = self._weights().integral_action

    def _weights(self) -> DesignWeights:
        return design_weights(self.params, self.tracked, self._su, self._sy)

    def _scaled(self, system: SystemMatrices, sd: np.ndarray) -> tuple[np.ndarray, ...]:
        """(A, B, Bd, C, D, Dd) of one frozen system in design units: the tracked outputs'
        rows, the disturbances' columns, inputs x su, outputs / sy, disturbances x sd."""
        rows, cols = self._y_rows, self._d_cols
        n, sy = system.A.shape[0], self._sy[:, None]
        Bd = (system.Bd[:, cols] if system.Bd is not None else np.zeros((n, 0))) * sd
        Dd = (system.Dd[np.ix_(rows, cols)] if system.Dd is not None
              else np.zeros((len(rows), 0))) * sd / sy
        return (system.A, system.B * self._su, Bd, system.C[rows] / sy,
                system.D[rows] * self._su / sy, Dd)

    def _generalized(self, system: SystemMatrices, weights: DesignWeights, sd: np.ndarray):
        """The scaled, weighted, sampled generalized plant of one explicit design system."""
        return sampled_generalized_plant(*self._scaled(system, sd), weights, self.ts)

    def _descriptor(self, system: SystemMatrices, weights: DesignWeights, sd: np.ndarray):
        """The scaled, weighted descriptor generalized plant of one frozen system."""
        from acstudy.synthesis.descriptor import DescriptorPlant
        n = system.A.shape[0]
        P = generalized_plant(*self._scaled(system, sd), weights)
        E = np.eye(P.nstates)
        E[:n, :n] = system.E
        return DescriptorPlant.from_statespace(E, P, nmeas=len(self.tracked), ncon=len(self._su))

    @threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
    def design(self) -> dict[str, np.ndarray]:
        """gamma, gamma_opt (continuous time), worst_norm (frozen descriptor loops),
        sampled_norm (implemented controller on the sampled-data plants), solve_seconds and the
        stacked controllers AK, BK, CK, DK."""
        from acstudy.synthesis.descriptor import hinf_descriptor
        weights = self._weights()
        sd = np.array([signal_scale(name, self.params) for name in self.params.disturbances])
        schedule, p = self.schedule, self.params
        plants = [self._descriptor(self._grid.evaluate(point), weights, sd)
                  for point in schedule.points]
        F, rates = None, None
        if p.lyapunov == "affine":  # f_k = (p_k - centre_k) / half-range_k
            centre = np.array([(a[0] + a[-1]) / 2 for a in schedule.axes])
            half = np.array([(a[-1] - a[0]) / 2 for a in schedule.axes])
            F = (schedule.points - centre) / half
            nu = np.array([p.rate_bounds[name] for name in schedule.names]) / half
            corners = np.array(np.meshgrid(*[(-v, v) for v in nu], indexing="ij")).reshape(
                len(nu), -1).T
            rates = [corners] * len(plants)
        result = hinf_descriptor(plants, F=F, rates=rates, backoff=p.backoff,
                                 what="hinf-descriptor synthesis")
        sampled = self._check_sampled(result.controllers, weights, sd)
        Ks = result.controllers
        return {"gamma": np.array(result.gamma), "gamma_opt": np.array(result.gamma_opt),
                "worst_norm": np.array(max(c.norm for c in result.checks)),
                "sampled_norm": np.array(sampled),
                "solve_seconds": np.array(result.solve_seconds),
                "AK": np.stack([np.asarray(K.A) for K in Ks]),
                "BK": np.stack([np.asarray(K.B) for K in Ks]),
                "CK": np.stack([np.asarray(K.C) for K in Ks]),
                "DK": np.stack([np.asarray(K.D) for K in Ks])}

    def _check_sampled(self, controllers, weights: DesignWeights, sd: np.ndarray) -> float:
        """The Tustin-implemented controllers on hinf-lpv's sampled-data (w-plane) plants of
        the explicit forms: the worst closed-loop norm at the design points (the discrete-time
        level); every loop at the cell centres (blended controller) must be stable."""
        import control
        from acstudy.synthesis import hinf_norm
        from acstudy.synthesis.plant import Partition, closed_loop
        schedule = self.schedule
        bank = ControllerBank([(K.A, K.B, K.C, K.D) for K in controllers], self.ts)
        mids = np.meshgrid(*[(a[1:] + a[:-1]) / 2 for a in schedule.axes], indexing="ij")
        points = np.vstack([schedule.points, np.stack([m.ravel() for m in mids], axis=1)])
        norms = []
        for point in points:
            P = self._generalized(_explicit(self._grid.evaluate(point)), weights, sd)
            K = control.StateSpace(*w_plane(*bank.blend(schedule.weights(point)), self.ts))
            part = Partition.from_statespace(P, len(self.tracked), len(self._su))
            norms.append(hinf_norm(closed_loop(part, K)))
            if not np.isfinite(norms[-1]):
                raise ValueError(f"a posteriori check failed: the Tustin-implemented scheduled "
                                 f"controller does not stabilize the sampled-data model at "
                                 f"{point}")
        return float(max(norms[:schedule.n_points]))


class HinfDescriptor(HinfLpv):
    """The run-time controller: hinf-lpv's, with the descriptor design's summary."""

    def __init__(self, design: HinfDescriptorDesign, matrices: dict[str, np.ndarray],
                 context: ControllerContext):
        super().__init__(design, matrices, context)
        self._summary = {"gamma": float(matrices["gamma"]),
                         "gamma_opt": float(matrices["gamma_opt"]),
                         "worst checked norm": float(matrices["worst_norm"]),
                         "sampled-data norm": float(matrices["sampled_norm"]),
                         "LMI seconds": float(matrices["solve_seconds"]),
                         "design points": float(len(matrices["AK"])),
                         "controller states": float(matrices["AK"].shape[1])}

    def design_summary(self) -> dict[str, float]:
        """gamma and gamma_opt (continuous-time descriptor design), the worst frozen descriptor
        loop norm, the sampled-data norm (the implemented discrete controller's level, as
        hinf-lpv's gamma), the LMI solve time (s), design points and controller order."""
        return dict(self._summary)


def make_hinf_descriptor(params: HinfDescriptorParams,
                         context: ControllerContext) -> HinfDescriptor:
    design = HinfDescriptorDesign(params, context)
    return HinfDescriptor(design, context.design_cache(design.design), context)
