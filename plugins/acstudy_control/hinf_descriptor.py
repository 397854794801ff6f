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

from acstudy import ControllerContext, LpvGridModel, Signal
from acstudy.lpv import SystemMatrices
from acstudy_control.hinf_descriptor_params import HinfDescriptorParams
from acstudy_control.hinf_lpv import HinfLpv, point_signals
from acstudy_control.lpv_design import WeightedPlants, grid_counts, verify_schedule
from acstudy_control.scheduling import GridSchedule
from acstudy_control.weights import generalized_plant


def _explicit(system: SystemMatrices) -> SystemMatrices:
    """The explicit form of a frozen descriptor system (analysis only: the checks)."""
    m = system.B.shape[1]
    ss = system.statespace(disturbances=system.Bd is not None)
    A, B, C, D = (np.asarray(M, dtype=float) for M in (ss.A, ss.B, ss.C, ss.D))
    return SystemMatrices(A, B[:, :m], C, D[:, :m], Bd=B[:, m:] if B.shape[1] > m else None,
                          Dd=D[:, m:] if B.shape[1] > m else None)


class HinfDescriptorDesign:
    """hinf-lpv's design steps (:class:`acstudy_control.lpv_design.WeightedPlants`, design
    grid, checks) on a descriptor model, with the descriptor synthesis."""

    def __init__(self, params: HinfDescriptorParams, context: ControllerContext):
        self.params, self.ts = params, context.sample_time
        model = context.models[params.model]
        if not isinstance(model, LpvGridModel) or model.E is None:
            raise ValueError(f"model {params.model!r} is not a grid LPV model in descriptor "
                             "form (E(p)), which hinf-descriptor needs: use descriptor-grid")
        self._grid = model
        self.plants = plants = WeightedPlants(params, context, model)
        self.schedule = GridSchedule(model.bounds, grid_counts(params, model))
        self.tracked, self.scheduling, self.bounds = (plants.tracked, plants.scheduling,
                                                      plants.bounds)
        self.input_scale, self.output_scale = plants.input_scale, plants.output_scale
        self.integral = plants.integral

    def weight_signals(self) -> tuple[Signal, ...]:
        """One internal signal per design point."""
        return point_signals(self.schedule)

    def descriptor_plant(self, system: SystemMatrices):
        """The scaled, weighted descriptor generalized plant of one frozen system:
        E_P = diag(E(p), I) over [plant states, weight states]."""
        from acstudy.synthesis.descriptor import DescriptorPlant
        n = system.A.shape[0]
        P = generalized_plant(*self.plants.scaled(system), self.plants.weights)
        E = np.eye(P.nstates)
        E[:n, :n] = system.E
        return DescriptorPlant.from_statespace(E, P, *self.plants.sizes)

    @threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
    def design(self) -> dict[str, np.ndarray]:
        """gamma, gamma_opt (continuous time), worst_norm (frozen descriptor loops),
        sampled_norm (implemented controller on the sampled-data plants), solve_seconds and the
        stacked controllers AK, BK, CK, DK."""
        from acstudy.synthesis.descriptor import hinf_descriptor
        schedule, p, grid = self.schedule, self.params, self._grid
        plants = [self.descriptor_plant(grid.evaluate(point)) for point in schedule.points]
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
        Ks = result.controllers
        # the Tustin-implemented controllers on hinf-lpv's sampled-data (w-plane) plants of the
        # explicit forms: the worst norm at the design points (the discrete-time level), stable
        # at the cell centres
        def sampled(q):
            return self.plants.at(_explicit(grid.evaluate(q)))
        sampled_norm = verify_schedule(Ks, schedule.weights, sampled, schedule.points,
                                       self.plants.sizes, self.ts, "the sampled-data model")
        verify_schedule(Ks, schedule.weights, sampled, schedule.cell_centres(),
                        self.plants.sizes, self.ts, "the sampled-data model")
        return {"gamma": np.array(result.gamma), "gamma_opt": np.array(result.gamma_opt),
                "worst_norm": np.array(max(c.norm for c in result.checks)),
                "sampled_norm": np.array(sampled_norm),
                "solve_seconds": np.array(result.solve_seconds),
                "AK": np.stack([np.asarray(K.A) for K in Ks]),
                "BK": np.stack([np.asarray(K.B) for K in Ks]),
                "CK": np.stack([np.asarray(K.C) for K in Ks]),
                "DK": np.stack([np.asarray(K.D) for K in Ks])}

    @staticmethod
    def summary(matrices: dict[str, np.ndarray]) -> dict[str, float]:
        """gamma and gamma_opt (continuous-time descriptor design), the worst frozen descriptor
        loop norm, the sampled-data norm (the implemented discrete controller's level, as
        hinf-lpv's gamma), the LMI solve time (s), design points and controller order."""
        return {"gamma": float(matrices["gamma"]), "gamma_opt": float(matrices["gamma_opt"]),
                "worst checked norm": float(matrices["worst_norm"]),
                "sampled-data norm": float(matrices["sampled_norm"]),
                "LMI seconds": float(matrices["solve_seconds"]),
                "design points": float(len(matrices["AK"])),
                "controller states": float(matrices["AK"].shape[1])}


def make_hinf_descriptor(params: HinfDescriptorParams, context: ControllerContext) -> HinfLpv:
    design = HinfDescriptorDesign(params, context)
    return HinfLpv(design, context.design_cache(design.design), context)
