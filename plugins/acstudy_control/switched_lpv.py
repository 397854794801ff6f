"""Controller "switched-lpv": switched LPV H-inf control with hysteresis over overlapping
subsets of a grid LPV model's box (Lu & Wu 2004; :func:`acstudy.synthesis.hinf_switched`).

Design (once, cached): the scaled, weighted, sampled-data generalized plants of hinf-lpv
(:class:`acstudy_control.lpv_design.WeightedPlants`) at a rectangular design grid over each subset
(``design_points`` per signal and subset), one X_i(p) per subset (affine in p, normalized over
the whole box, for the declared rate bounds), a common Y, and the switching conditions at the
hysteresis surfaces of :class:`acstudy_control.switching.SubsetChain`; X, Y are centred by the
margin maximization (``centring="margin"`` of :func:`acstudy.synthesis.design.design`), with
Clarabel only and every solver attempt capped at 10 min. Checked afterwards: the
frozen loops at every subset's design points (norm <= gamma, by the synthesis), the switching
condition at sampled surface points, and the implemented discrete controller (Tustin bank
blend) at every subset's cell centres (stable).

Run: one :class:`acstudy_control.bank.ControllerBank` per subset, all in one controller-state
basis, each stepped by its compiled :class:`acstudy_control.bank_step.ScheduledBank`. The
:class:`acstudy_control.switching.HysteresisSelector` picks the active subset from the
filtered, box-clipped scheduling point (hysteresis and dwell time); the active bank is
scheduled at that point clipped to its subset. At a switch the reset map keeps the w-plane
controller state continuous (``ControllerBank.continuous_state`` of the old bank is set in the
new one), which is what the design's Lyapunov argument needs; the output is then continuous
where the two subsets' controllers agree at the switching point (e.g. identical subsets). The
active subset (internal signal ``mode``, 1-based), the switch events (``switch``: +1 up, -1
down) and the value the selector switches on (``schedule_SIGNAL``) are internal signals; the
subsets and thresholds are the controller's ``switching_partition()`` (the report draws the
switching sequence on it).
"""

from __future__ import annotations

import numpy as np
from threadpoolctl import threadpool_limits

from acstudy import ControllerContext, Signal, SwitchingPartition, SwitchingThreshold
from acstudy_control.bank import ControllerBank, ScheduledController, bank_digest
from acstudy_control.bank_step import ScheduledBank
from acstudy_control.lpv_design import (WeightedPlants, grid_counts, lyapunov_basis,
                                        require_explicit, verify_schedule)
from acstudy_control.scheduling import GridSchedule
from acstudy_control.switched_lpv_params import SwitchedLpvParams
from acstudy_control.switching import HysteresisSelector, SubsetChain

_SURFACE_TOL = 1e-6  # relative eigenvalue tolerance of the switching condition check
_TIME_LIMIT = 600.0  # s per LMI solver attempt: a stuck solve fails instead of running on
_SOLVERS = ("CLARABEL",)  # SCS at its default accuracy took tens of minutes per failing solve


class SwitchedLpvDesign:
    """The design of switched-lpv: the steps of :mod:`acstudy_control.lpv_design` on the
    subsets' design grids, with the switched synthesis."""

    def __init__(self, params: SwitchedLpvParams, context: ControllerContext):
        self.params, self.ts = params, context.sample_time
        self._grid = grid = context.models[params.model]
        require_explicit(grid, params.model)
        self.plants = plants = WeightedPlants(params, context, grid)
        self.tracked, self.scheduling, self.bounds = (plants.tracked, plants.scheduling,
                                                      plants.bounds)
        self.input_scale, self.output_scale = plants.input_scale, plants.output_scale
        self.integral = plants.integral
        counts = grid_counts(params, grid)
        self.chain = SubsetChain(self.bounds, params.subsets, params.hysteresis)
        self._units = {s.name: s.unit for s in context.signals.outputs}
        self.schedules = [GridSchedule(box, counts) for box in self.chain.boxes]

    def weight_signals(self) -> tuple[Signal, ...]:
        signal = self.chain.signal
        unit = self._units.get(signal, "")
        return (Signal("mode", "-", f"active subset (1-based, along {signal})"),
                Signal("switch", "-", "switch at this sample: +1 up, -1 down, 0 none"),
                Signal(f"schedule_{signal}", unit, f"{signal} as the switching logic sees it "
                       "(filtered, clipped to the box)"))

    def partition(self) -> SwitchingPartition:
        """The subsets (modes 1..S) and the hysteresis thresholds, for the report."""
        chain, signal = self.chain, self.chain.signal
        thresholds = []
        for i in range(len(chain.boxes) - 1):
            thresholds += [SwitchingThreshold(i + 1, i + 2, signal, float(chain.up[i])),
                           SwitchingThreshold(i + 2, i + 1, signal, float(chain.down[i + 1]))]
        return SwitchingPartition(modes=tuple(chain.boxes), thresholds=tuple(thresholds),
                                  schedule={signal: f"internal/schedule_{signal}"})

    @threadpool_limits.wrap(limits=1, user_api="blas")  # the same rounding on any thread count
    def design(self) -> dict[str, np.ndarray]:
        """gamma, gamma_opt, worst_norm, surface_margin, sizes (points per subset) and the
        stacked w-plane controllers of every subset, subset after subset."""
        from acstudy.synthesis import SwitchingSurface, hinf_switched
        grid, plants = self._grid, self.plants
        subsets = [[(point, plants.at(grid.evaluate(point))) for point in schedule.points]
                   for schedule in self.schedules]
        basis, rates = lyapunov_basis(self.params, self.scheduling, self.bounds)
        surfaces = [SwitchingSurface(s, t, lo, hi) for s, t, lo, hi in self.chain.surfaces()]
        # centring "margin": on the A/C model the trace minimization failed numerically at
        # every back-off (about 45 min); the margin maximization takes about a minute there
        result = hinf_switched(subsets, *plants.sizes, basis=basis, rate_bounds=rates,
                               surfaces=surfaces, backoff=self.params.backoff,
                               centring="margin", solvers=_SOLVERS, time_limit=_TIME_LIMIT)
        for i, (schedule, ks) in enumerate(zip(self.schedules, result.controllers)):
            verify_schedule(ks, schedule.weights, lambda p: plants.at(grid.evaluate(p)),
                            schedule.cell_centres(), plants.sizes, self.ts,
                            f"the frozen model (subset {i + 1})")
        if not result.surface_margin >= -_SURFACE_TOL:
            raise ValueError(f"a posteriori check failed: the Lyapunov function increases at a "
                             f"switch (relative margin {result.surface_margin:.3g})")
        controllers = [K for ks in result.controllers for K in ks]
        return {"gamma": np.array(result.gamma), "gamma_opt": np.array(result.gamma_opt),
                "worst_norm": np.array(max(float(np.max(f)) for f in result.frozen_norms)),
                "subset_norms": np.array([float(np.max(f)) for f in result.frozen_norms]),
                "surface_margin": np.array(result.surface_margin),
                "sizes": np.array([len(ks) for ks in result.controllers]),
                "AK": np.stack([np.asarray(K.A) for K in controllers]),
                "BK": np.stack([np.asarray(K.B) for K in controllers]),
                "CK": np.stack([np.asarray(K.C) for K in controllers]),
                "DK": np.stack([np.asarray(K.D) for K in controllers])}


class SwitchedLpv(ScheduledController):
    """The run-time switched-lpv controller (see the module doc)."""

    def __init__(self, design: SwitchedLpvDesign, matrices: dict[str, np.ndarray],
                 context: ControllerContext):
        params = design.params
        sizes = [int(n) for n in matrices["sizes"]]
        stacked = list(zip(*(matrices[k] for k in ("AK", "BK", "CK", "DK"))))
        self._digest = bank_digest(stacked)
        starts = np.concatenate([[0], np.cumsum(sizes)])
        self.banks = [ScheduledBank(ControllerBank(stacked[a:b], context.sample_time),
                                    schedule.tables)
                      for a, b, schedule in zip(starts[:-1], starts[1:], design.schedules)]
        self.chain = design.chain
        self.selector = HysteresisSelector(
            design.chain, int(round(params.dwell_time / context.sample_time)))
        self._partition = design.partition()
        self._summary = {"gamma": float(matrices["gamma"]),
                         "gamma_opt": float(matrices["gamma_opt"]),
                         "worst checked norm": float(matrices["worst_norm"]),
                         **{f"worst norm subset {i + 1}": float(v)
                            for i, v in enumerate(matrices["subset_norms"])},
                         "switching margin": float(matrices["surface_margin"]),
                         "subsets": float(len(sizes)),
                         "design points": float(sum(sizes)),
                         "controller states": float(matrices["AK"].shape[1])}
        outputs = context.signals.names("outputs")
        unmeasured = [n for n in design.tracked + design.scheduling if n not in context.measured]
        if unmeasured:
            raise ValueError(f"outputs {unmeasured} are not measured (measured: "
                             f"{', '.join(context.measured)})")
        super().__init__(
            self.banks[0], n_measured=len(context.measured),
            tracked_index=[context.measured.index(n) for n in design.tracked],
            schedule_index=[context.measured.index(n) for n in design.scheduling],
            point_tracked=[outputs.index(n) for n in design.tracked],
            point_schedule=[outputs.index(n) for n in design.scheduling],
            lower=np.array([design.bounds[n][0] for n in design.scheduling]),
            upper=np.array([design.bounds[n][1] for n in design.scheduling]),
            output_scale=design.output_scale, input_scale=design.input_scale,
            integral=design.integral, sample_time=context.sample_time,
            reference_tau=0.0 if params.reference_filter is None else params.reference_filter,
            schedule_tau=params.schedule_filter, internal_signals=design.weight_signals())
        # every subset's bank shares the compiled step's controller state (one state basis)
        for bank in self.banks:
            bank.bank.state = self._sampled.x

    def _start(self, p: list[float]) -> None:
        self.active = self.selector.reset(p)
        self.bank = self.banks[self.active]
        self._sampled.load(self.bank)
        self._sampled.weights[:] = self.bank.weights_at(p)
        self._internal = np.array([self.active + 1.0, 0.0, p[self.chain.index]])

    def _switch(self) -> None:
        """The selector on the sample's filtered scheduling point p; at a switch the reset
        map (the w-plane controller state continuous) and the sample again with the new bank
        (at p clipped to its subset), from the same filter and integrator states."""
        sampled, old, internal = self._sampled, self.active, self._internal
        p = sampled.schedule_point.tolist()
        internal[2] = p[self.chain.index]
        new = self.selector.update(p)
        internal[1] = self.selector.switch
        if new != old:
            e, source, target = sampled.error.copy(), self.banks[old], self.banks[new]
            xc = source.bank.continuous_state(source.weights_at(p), e)
            target.bank.set_continuous_state(target.weights_at(p), e, xc)
            self.active, self.bank = new, target
            internal[0] = new + 1.0
            sampled.load(target)
            sampled()

    def internals(self) -> np.ndarray:
        """mode, switch, schedule_SIGNAL (a buffer, valid until the next step)."""
        return self._internal

    def switching_partition(self) -> SwitchingPartition:
        """The partition the selector works on (``acstudy.SwitchingController``)."""
        return self._partition

    def design_summary(self) -> dict[str, float]:
        """gamma (certified for the switched loop, every subset), gamma_opt, the worst frozen
        norm overall and per subset, the switching-condition margin, subsets, design points,
        controller order."""
        return dict(self._summary)

    def design_digest(self) -> str:
        """The digest of every subset's bank, subset after subset
        (:func:`acstudy_control.bank.bank_digest`)."""
        return self._digest


def make_switched_lpv(params: SwitchedLpvParams, context: ControllerContext) -> SwitchedLpv:
    design = SwitchedLpvDesign(params, context)
    return SwitchedLpv(design, context.design_cache(design.design), context)
