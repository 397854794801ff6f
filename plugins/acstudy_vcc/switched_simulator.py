"""Hybrid simulator of "vcc-switched": the compiled fixed-step integrator per mode, with switch
events located inside the sample and mass-preserving reset maps.

Each sample first takes the mode's ordinary step (``ExponentialSimulator``, the "vcc-mbm"
integrator with its projection onto the run's charge, compiled once for a step of
``step_time`` and time-scaled by sample_time / step_time): at sample_time = step_time a sample
without a switch is a "vcc-mbm" sample.
When a guard is crossed at the end of that step (or the step fails), the crossing instant tau
of G = max_i g_i (the mode's guards, ``switched_modes.GUARDS``, and the thermostat's) is found
on the step's dense output: the cubic Hermite interpolant of the state between the step's ends
(values and derivatives), on which G costs one guard evaluation per probe (Illinois method).
One step of the same compiled integrator, time-scaled by sigma = tau / step_time, then goes to
tau; where the crossing guard there is not within ``DENSE_TOLERANCE`` of zero, tau is refined by
the Illinois method on G(x(tau)) with such steps. At tau the guard that crossed switches its
heat exchanger's mode (state mapped by the plant's reset map: charge and wall energy kept) or the
clutch, and the rest of the sample is integrated in the new mode, which may switch again (in
halved steps where the new mode's first fast transient needs them).

Dwell: a zone that has vanished (flooded evaporator, condenser without its superheated or
subcooled zone) may reappear only ``DWELL`` seconds later. Where the two modes' dynamics point
across the boundary (a hard compressor start boils the evaporator up to its outlet while the
flooded outlet dries), hysteresis alone would switch back and forth at once; the reappearing
guard is therefore masked from the switch time to DWELL after it. A sample in which a dwell ends
is split there, so a switch the dwell held back happens at the later of the guard's crossing and
the dwell's end, inside the sample. A flooded evaporator is held only while its mass-equivalent
superheated length stays below ``DWELL_RELEASE``: in the hard starts the pressure falls by tens
of bar/s and, held for 0.2 s, the flooded zone dried to an outlet quality of 1.9 (its
superheated fringe 77 % of the evaporator) and the recovered cycle failed.

Thermostat (optional): the clutch releases when the evaporator air outlet temperature falls
through ``off_below`` and engages when it rises through ``on_above`` (K).

Valve at a stop: while the compressor is stopped (clutch released or Nc = 0) the valve takes
``stopped_opening(commanded)`` (the plant's ``valve_at_stop``), from the instant of the stop.

First law: every integrated piece of the run (a sample, a partial step up to an event) adds the
trapezoidal integral of the heat from the air and the compressor work (the mode's ``audit`` at
its two ends); the first-law residual is the change of the stored energy (refrigerant and
walls) minus those integrals. A reset map that did not keep the energy would leave its jump.

Error control: a piece's own first-law defect (the change of its stored energy minus its
integrated flows: the integrator's and the quadrature's local error, in J) is its error
estimate. A piece is accepted where the defect is within ``DEFECT_TOLERANCE`` of the energy
that flowed through the cycle in it plus ``DEFECT_FLOOR`` times its duration; otherwise it is
redone in halved exponential steps, each with its own L, down to 2^-``MAX_HALVINGS`` of the
sample (the first seconds of a start or a stop, where W_c and Q_c_air change within 0.3 s).
Summed over a run, the residual is then bounded by DEFECT_TOLERANCE times the throughput plus
DEFECT_FLOOR times the duration (and the maps' jumps, 1e-13 of the stored energy).

Varying parameters: the compiled functions take d_s = [d; clutch; sigma; theta]; the
integrators, partial steps and mode runtimes are given theta once (``parameters``) and written
[d; clutch; sigma] per call, as ``simulator.ExponentialSimulator``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from acstudy import OperatingPoint, PlantError, PlantSignals
from acstudy.codegen import NumericFunction
from acstudy_vcc.integrator import ScaledPhi, phi_products
from acstudy_vcc.simulator import ExponentialSimulator, accepted, disturbance_views
from acstudy_vcc.switched_condenser import (CONDENSER_MODES, HAS_SUBCOOLED, HAS_SUPERHEATED,
                                            condenser_mode)
from acstudy_vcc.switched_evaporator import EVAPORATOR_MODES
from acstudy_vcc.switched_modes import MODES, split

EVENT_TIME_TOLERANCE = 1e-9   # relative to the sample time
DENSE_TOLERANCE = 1e-4        # |crossing guard| at a located switch, relative to its change
MAX_SWITCHES_PER_SAMPLE = 8
MIN_FRACTION = 1e-9           # shortest partial step, relative to the sample time
MAX_HALVINGS = 12             # of a partial step that does not converge
THERMOSTAT = 4                # index of the thermostat guard (after switched_modes.GUARDS)
DWELL = 0.2                   # s: a vanished zone may not reappear sooner (no chattering)
DWELL_RELEASE = 0.1           # ... unless the flooded evaporator's zeta_eq exceeds this, -
STALE_RATE = 0.01             # refresh L when the step's rate exceeds this (simulator's: 0.2)
DEFECT_TOLERANCE = 2e-7       # a piece's first-law defect, relative to its energy throughput
DEFECT_FLOOR = 5e-3           # W: ... plus this times its duration (the slow stopped transients)


def mode_integrator(functions: dict[str, NumericFunction], sample_time: float, settings,
                    initial_algebraic, *, parameters: Sequence[float] = ()
                    ) -> ExponentialSimulator:
    """The ``ExponentialSimulator`` of a mode: its refresh of L takes phi_1(h L), phi_2(h L)
    from one eigendecomposition of h L (``ScaledPhi``: ~0.1 ms against ~1 ms for the block
    exponential; the block exponential where the eigenvectors are ill-conditioned), and its
    compiled step also gives the mode's guards at its end state (``ModeRuntime.step_guards``:
    no further call per sample). L is refreshed when the step's rate exceeds ``STALE_RATE``
    (tighter than the simulator's: the stale L of a stopped system's slow transients left about
    1e-3 of the step's change in its pressures, and a first-law residual of tens of J per 100
    s). Its ``robust`` SDIRK3 fallback is turned off for a mode's main integrator, whose failed
    samples are split into exponential steps instead (the SDIRK3 step over a whole sample of a
    restart left ~500 J)."""
    return ExponentialSimulator(functions, sample_time, settings, initial_algebraic,
                                parameters=parameters, phi=_phi, stale_rate=STALE_RATE)


def _phi(hL: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(phi_1(h L), phi_2(h L)) from one eigendecomposition, else the block exponential."""
    return ScaledPhi(hL)(1.0) or phi_products(hL)


class PartialSteps:
    """Steps of any length tau from one state x0 (event location, the rest of a sample): the
    mode's compiled exponential step time-scaled by sigma = tau / step_time, with h L taken once
    at x0 and its phi products for each sigma from one eigendecomposition (``ScaledPhi``); the
    charge projected onto the given one (the run's). ``step`` returns None where the step fails (its rate above
    ``simulator.FAILED_RATE``, a non-finite state, or eigenvectors too ill-conditioned).
    ``parameters``: the plant's theta (module docstring)."""

    def __init__(self, functions: dict[str, NumericFunction], step_time: float,
                 parameters: Sequence[float] = ()):
        self._jacobian, self._step = functions["rate_jacobian"], functions["exponential_step"]
        self._d_jacobian, self._d_step = disturbance_views(
            parameters, ((self._jacobian, 2), (self._step, 2)))
        self._step_time = step_time
        self._start: tuple | None = None
        self._phi: ScaledPhi | None = None
        self._hL = np.zeros(0)

    def _started(self, x0, u, ds) -> bool:
        return self._start is not None and all(np.array_equal(a, b) for a, b in
                                               zip(self._start, (x0, u, ds[:-1])))

    def step(self, x0, u, ds, tau: float, charge: float) -> np.ndarray | None:
        """x(tau) from x0 (``ds`` = [d; clutch; sigma], its sigma replaced here), projected
        onto ``charge`` (kg)."""
        if not self._started(x0, u, ds):
            f = self._jacobian
            f.inputs[0][:], f.inputs[1][:], self._d_jacobian[:] = x0, u, ds
            self._d_jacobian[-1] = 1.0
            f()
            n = len(x0)
            self._hL = f.outputs[0].reshape(n, n, order="F").copy()
            self._phi = ScaledPhi(self._hL)
            self._start = (np.array(x0, float), np.array(u, float), np.array(ds[:-1], float))
        sigma = tau / self._step_time
        phi = self._phi(sigma)
        if phi is None:
            return None
        ins = self._step.inputs
        ins[0][:], ins[1][:], self._d_step[:] = x0, u, ds
        ins[6][0] = charge
        self._d_step[-1] = sigma
        ins[3][:] = (sigma * self._hL).ravel(order="F")
        ins[4][:], ins[5][:] = phi[0].ravel(order="F"), phi[1].ravel(order="F")
        self._step()
        out = self._step.outputs
        return out[0].copy() if accepted(out) else None


class ModeRuntime:
    """A mode's compiled functions: a main and a probe integrator and partial steps (separate
    buffers), its guards, state rate and internal signals (``parameters``: the plant's theta,
    module docstring)."""

    def __init__(self, name: str, main: ExponentialSimulator, probe: ExponentialSimulator,
                 partial: PartialSteps, functions: dict[str, NumericFunction],
                 parameters: Sequence[float] = ()):
        self.name, self.main, self.probe, self.partial = name, main, probe, partial
        main.robust = False  # a failed sample is split into exponential steps (``_located``)
        self._guard, self._internals = functions["guard"], functions["internals"]
        self._rate, self._audit = functions["state_rate"], functions["audit"]
        self._heads = dict(zip(
            ("guard", "internals", "state_rate", "audit"),
            disturbance_views(parameters, ((self._guard, 2), (self._internals, 2),
                                           (self._rate, 2), (self._audit, 2)))))

    def _eval(self, f: NumericFunction, x, u, ds) -> np.ndarray:
        f.inputs[0][:], f.inputs[1][:], self._heads[f.name][:] = x, u, ds
        f()
        return f.outputs[0]

    def rate(self, x, u, ds) -> np.ndarray:
        """The state derivative (per unit of sigma-scaled time)."""
        return self._eval(self._rate, x, u, ds).copy()

    def guard(self, x, u, ds) -> np.ndarray:
        """The mode's guards and the evaporator air outlet temperature (K)."""
        return self._eval(self._guard, x, u, ds).copy()

    def internals(self, x, u, ds) -> np.ndarray:
        return self._eval(self._internals, x, u, ds).copy()

    def audit(self, x, u, ds) -> np.ndarray:
        """[E_refrigerant J, E_wall J, Q_e_air W, Q_c_air W, W_c W] (``switched_modes.AUDIT``)."""
        return self._eval(self._audit, x, u, ds).copy()

    def step_guards(self) -> list[float] | None:
        """The mode's guards at the state where the main integrator's last sample ended with
        its exponential step (an output of that step), else None."""
        out = self.main.step_outputs()
        return None if out is None else out[3].tolist()


def _advance(integrator: ExponentialSimulator, u, ds) -> None:
    """One step; a failed evaluation of the compiled functions (RuntimeError, e.g. a state far
    outside the property tables, or a Jacobian that is not finite) is a failed step like a
    diverged one (PlantError)."""
    try:
        integrator.advance(u, ds)
    except (RuntimeError, np.linalg.LinAlgError) as exc:  # (a Jacobian that is not finite)
        raise PlantError(f"the step failed: {exc}", state=integrator.state) from exc


def _absent(mode: str) -> tuple[int, ...]:
    """The guards (``switched_modes.GUARDS``) that make a vanished zone of ``mode`` reappear."""
    evaporator, condenser = split(mode)
    return tuple(i for i, absent in enumerate((evaporator == "flooded",
                                               not HAS_SUPERHEATED[condenser],
                                               not HAS_SUBCOOLED[condenser])) if absent)


_ABSENT = {mode: _absent(mode) for mode in MODES}


def _illinois(G, a: float, ga: float, b: float, gb: float, tolerance: float) -> float:
    """The first t in (a, b] past the zero crossing of G (G(a) = ga <= 0 < G(b) = gb), to
    ``tolerance``: Illinois regula falsi, bisection where G is not finite; t itself where
    G(t) == 0 exactly."""
    side = 0
    while b - a > tolerance:
        width = b - a
        t = b - gb * width / (gb - ga) if math.isfinite(gb) and gb != ga else a + width / 2
        t = min(max(t, a + 1e-3 * width), b - 1e-3 * width)
        gt = G(t)
        if gt == 0.0:
            return t
        if gt > 0:
            b, gb = t, gt
            if side == 1:
                ga /= 2
            side = 1
        else:
            a, ga = t, gt
            if side == -1:
                gb /= 2
            side = -1
    return b


def _state_point(signals: PlantSignals, x: np.ndarray) -> OperatingPoint:
    return OperatingPoint(signals, np.array(x, float), np.zeros(len(signals.inputs)),
                          np.zeros(len(signals.disturbances)), np.zeros(len(signals.outputs)))


class SwitchedSimulator:
    """``advance``/``outputs``/``internals``/``state`` of the switched plant (module docstring).

    ``runtime(mode)`` gives a mode's ``ModeRuntime`` (built on first use); ``switch_map(from,
    to, x, u, d_s) -> x'`` is the plant's reset map; ``thermostat`` None or (off_below,
    on_above) in K; ``stopped_opening(alpha) -> %`` the valve while the compressor is stopped. ``events`` lists every switch of the run as (time s, from, to), modes or
    "clutch engaged" / "clutch released". ``dense_hits`` / ``dense_misses`` count the
    crossings located on the dense output alone / refined by further steps.
    """

    def __init__(self, signals: PlantSignals, runtime, sample_time: float, step_time: float,
                 switch_map, thermostat: tuple[float, float] | None = None,
                 stopped_opening=lambda alpha: alpha):
        self.signals = signals
        self.sample_time = float(sample_time)
        self._step_time = float(step_time)
        self._runtime = runtime
        self._map = switch_map
        self._thermostat = thermostat
        self._stopped_opening = stopped_opening
        self._stored0 = 0.0
        self._charge = 0.0
        self._flows = np.zeros(4)  # J: Q_e_air, Q_c_air, W_c, throughput
        self.mode = MODES[0]
        self.clutch = 1.0
        self.time = 0.0
        self.events: list[tuple[float, str, str]] = []
        self.dense_hits = self.dense_misses = 0
        self._switches = 0
        self._last_switch = -1.0
        self._vanished = np.full(THERMOSTAT, -math.inf)  # last switch time by guard, s
        self._x = np.zeros(len(signals.states))
        self._u = np.zeros(len(signals.inputs))
        self._d = signals.nominal_disturbances()
        nd = len(self._d)
        self._ds_buffer = np.zeros(nd + 2)
        self._eps = MIN_FRACTION * self.sample_time
        self._shortest = self.sample_time * 2.0 ** (1 - MAX_HALVINGS)  # the shortest chunk, s
        self._hint = self.sample_time  # s: the first chunk ``_integrable`` tries
        self._sigma = self.sample_time / self._step_time  # of a whole sample

    def reset(self, point: OperatingPoint) -> None:
        self.mode = point.mode or MODES[0]
        self.clutch = 1.0
        self._x = np.array(point.state, float)
        self._u, self._d = np.array(point.inputs, float), np.array(point.disturbances, float)
        main = self._runtime(self.mode).main
        main.reset(point)
        self._charge = main.charge  # kg: every step of the run is projected onto it
        self.time, self._switches, self._last_switch = 0.0, 0, -1.0
        self._vanished[:] = -math.inf
        self.events = []
        self.dense_hits = self.dense_misses = 0
        audit = self._runtime(self.mode).audit(self._x, self._applied(self._u),
                                               self._ds(self._d, 1.0))
        self._stored0 = float(audit[0] + audit[1])
        self._flows[:] = 0.0

    def _applied(self, u) -> np.ndarray:
        """The inputs the plant sees: the valve at ``stopped_opening`` while the compressor is
        stopped."""
        if self.clutch and u[0] > 0:
            return u
        applied = np.array(u, float)
        applied[1] = self._stopped_opening(float(u[1]))
        return applied

    def _piece(self, runtime: ModeRuntime, xa, xb, u, d, dt: float) -> tuple[np.ndarray, bool]:
        """The trapezoidal integrals (J) of Q_e_air, Q_c_air, W_c and the throughput over the
        piece x_a -> x_b (dt s), and whether its first-law defect is within the error control's
        tolerance (module docstring)."""
        ds = self._ds(d, 1.0)
        a, b = runtime.audit(xa, u, ds), runtime.audit(xb, u, ds)
        flows = np.empty(4)
        flows[:3] = 0.5 * dt * (a[2:] + b[2:])
        flows[3] = 0.5 * dt * float(np.abs(a[2:]).sum() + np.abs(b[2:]).sum())
        defect = float(b[0] + b[1] - a[0] - a[1] - flows[:3].sum())
        return flows, abs(defect) <= DEFECT_TOLERANCE * flows[3] + DEFECT_FLOOR * dt

    def _ds(self, d, sigma: float) -> np.ndarray:
        """[d; clutch; sigma] (a reused buffer: the compiled functions copy their inputs)."""
        buffer = self._ds_buffer
        buffer[:-2] = d
        buffer[-2], buffer[-1] = self.clutch, sigma
        return buffer

    def _dwell_end(self, start: float, end: float) -> float | None:
        """The first instant in (start, end) at which a dwell ends (a held-back zone may
        reappear), or None."""
        ends = [self._vanished[i] + DWELL for i in _ABSENT[self.mode]
                if start + self._eps < self._vanished[i] + DWELL < end - self._eps]
        return min(ends) if ends else None

    def _masked(self, g: list[float], t: float, runtime: ModeRuntime, x, u, d) -> list[float]:
        """``ModeRuntime.guard`` values g at state x, time t with the reappearing zones masked
        during their dwell (the flooded evaporator's only while its mass-equivalent superheated
        length is below ``DWELL_RELEASE``) and the thermostat's guard (-1 without a
        thermostat), in place."""
        for i in _ABSENT[self.mode]:
            if t < self._vanished[i] + DWELL - self._eps and not (
                    i == 0 and runtime.internals(x, u, self._ds(d, 1.0))[1] > DWELL_RELEASE):
                g[i] = -1.0
        if self._thermostat is None:
            g[THERMOSTAT] = -1.0
        else:
            off_below, on_above = self._thermostat
            T = g[THERMOSTAT]
            g[THERMOSTAT] = off_below - T if self.clutch else T - on_above
        return g

    def _guards(self, runtime: ModeRuntime, x, u, d, t: float) -> np.ndarray:
        """The mode's guards at x at time t (``_masked``)."""
        return np.array(self._masked(runtime.guard(x, u, self._ds(d, 1.0)).tolist(), t,
                                     runtime, x, u, d))

    def _partial(self, runtime: ModeRuntime, x, u, d, tau: float,
                 fallback: bool = True) -> np.ndarray:
        """x(tau) from x by one time-scaled step of the mode's integrator (``PartialSteps``;
        where that fails, the integrator's own fallbacks: fresh L, SDIRK3, PlantError; without
        ``fallback`` PlantError at once)."""
        try:
            y = runtime.partial.step(x, u, self._ds(d, 1.0), tau, self._charge)
        except (RuntimeError, np.linalg.LinAlgError):
            y = None
        if y is not None:
            return y
        if not fallback:
            raise PlantError("the exponential partial step failed", state=np.array(x, float))
        runtime.probe.reset(_state_point(self.signals, x), self._charge)
        _advance(runtime.probe, u, self._ds(d, tau / self._step_time))
        return runtime.probe.state

    def _crossing(self, runtime: ModeRuntime, x0, x1, u, d, chunk: float, g0, g1,
                  t: float) -> tuple[float, np.ndarray]:
        """(tau, x(tau)): the crossing of G = max guards in the step x0 -> x1 of length chunk
        (G(x0) <= 0 < G(x1); guards masked as at time t). First on the step's dense output (the
        cubic Hermite interpolant of the state from its end values and derivatives), checked by
        one step to that instant; where the step's guard is not within ``DENSE_TOLERANCE`` of
        zero (relative to the crossing guard's change over the step), refined by the Illinois
        method on G(x(tau)), x(tau) integrated by the same compiled step."""
        k = int(np.argmax(g1))
        scale = max(float(g1[k] - g0[k]), 1e-300)
        f0, f1 = (chunk * runtime.rate(x, u, self._ds(d, 1.0)) for x in (x0, x1))

        def dense(tau):
            s = tau / chunk
            return ((1 + 2 * s) * (1 - s) ** 2 * x0 + s * (1 - s) ** 2 * f0
                    + s * s * (3 - 2 * s) * x1 - s * s * (1 - s) * f1)
        tau = _illinois(lambda tau: float(self._guards(runtime, dense(tau), u, d, t).max()),
                        0.0, float(g0.max()), chunk, float(g1.max()),
                        EVENT_TIME_TOLERANCE * self.sample_time)
        try:
            x_tau = self._partial(runtime, x0, u, d, tau)
            g_tau = self._guards(runtime, x_tau, u, d, t)
        except PlantError:  # the step to tau fails: counts as past the event
            x_tau, g_tau = None, np.full(len(g1), math.inf)
        if x_tau is not None and abs(g_tau[k]) <= DENSE_TOLERANCE * scale and \
                g_tau.max() <= g_tau[k]:
            self.dense_hits += 1
            return tau, x_tau
        self.dense_misses += 1
        states = {} if x_tau is None else {tau: x_tau}

        def actual(tau):
            try:
                states[tau] = self._partial(runtime, x0, u, d, tau)
                g = self._guards(runtime, states[tau], u, d, t)
            except PlantError:
                return math.inf
            return 0.0 if abs(g[k]) <= DENSE_TOLERANCE * scale and g.max() <= g[k] \
                else float(g.max())
        G = float(g_tau.max())
        a, ga, b, gb = (0.0, float(g0.max()), tau, G) if G > 0 else (tau, G, chunk,
                                                                     float(g1.max()))
        tau = _illinois(actual, a, ga, b, gb, EVENT_TIME_TOLERANCE * self.sample_time)
        return tau, states[tau] if tau in states else self._partial(runtime, x0, u, d, tau)

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        given, d = np.asarray(inputs, float), np.asarray(disturbances, float)
        self._u, self._d = given, d
        u = self._applied(given)
        runtime = self._runtime(self.mode)
        x0 = self._x
        self._switches = 0
        first = None
        if not _ABSENT[self.mode] or self._dwell_end(self.time,
                                                     self.time + self.sample_time) is None:
            try:
                main = runtime.main
                _advance(main, u, self._ds(d, self._sigma))
                x1 = main.state
                g = runtime.step_guards()
                g1 = self._masked(runtime.guard(x1, u, self._ds(d, 1.0)).tolist() if g is None
                                  else g, self.time + 0.5 * self.sample_time, runtime, x1, u, d)
                if max(g1) <= 0 and not math.isnan(sum(g1)):  # Python floats: cheaper
                    flows, accurate = self._piece(runtime, x0, x1, u, d, self.sample_time)
                    if accurate:
                        self._flows += flows
                        self._x = x1
                        self.time += self.sample_time
                        return
                else:
                    first = (x1, np.array(g1))
            except PlantError:
                pass
        self._x = self._located(x0.copy(), given, d, first)
        self.time += self.sample_time

    def _integrable(self, runtime: ModeRuntime, x, u, d, left: float):
        """(chunk, x(chunk), its flows): the longest of left, left/2, left/4, ... that the mode's
        exponential step takes from x within the error control's tolerance (a fast transient
        right after a switch needs shorter steps; the rest of the sample follows in further
        chunks, each with its own L: more accurate than the SDIRK3 fallback over the whole
        chunk, which only the shortest chunk uses, accepted whatever its defect). The first try
        is at most twice the last accepted chunk of the sample."""
        chunk = min(left, self._hint)
        for k in range(MAX_HALVINGS):
            last = k == MAX_HALVINGS - 1 or chunk <= self._shortest
            try:  # exponential steps first (accurate), the fallbacks in the shortest only
                end = self._partial(runtime, x, u, d, chunk, fallback=last)
            except PlantError:
                if last:
                    break
                chunk /= 2
                continue
            flows, accurate = self._piece(runtime, x, end, u, d, chunk)
            if accurate or last:
                self._hint = 2 * chunk
                return chunk, end, flows
            chunk /= 2
        raise PlantError(f"integration failed at t = {self.time:g} s in mode {runtime.name!r} "
                         f"even with steps of {chunk:.3g} s (Newton did not converge)",
                         time=self.time, state=np.array(x, float))

    def _switch(self, index: int, x, u, d) -> np.ndarray:
        """Switch by guard ``index`` at state x: the new mode (or clutch) and mapped state."""
        if index == THERMOSTAT:
            source = "clutch engaged" if self.clutch else "clutch released"
            self.clutch = 1.0 - self.clutch
            target = "clutch engaged" if self.clutch else "clutch released"
        else:
            source = self.mode
            evaporator, condenser = split(source)
            if index == 0:
                evaporator = EVAPORATOR_MODES[1 - EVAPORATOR_MODES.index(evaporator)]
            elif index == 3:
                condenser = "vapour" if condenser == "two-phase" else "two-phase"
            else:
                sh, sc = HAS_SUPERHEATED[condenser], HAS_SUBCOOLED[condenser]
                condenser = condenser_mode(sh != (index == 1), sc != (index == 2))
            target = f"{evaporator}/{condenser}"
            x = self._map(source, target, x, u, self._ds(d, 1.0))
            self.mode = target
            self._vanished[index] = self._last_switch
        self.events.append((self._last_switch, source, target))
        return x

    def _located(self, x: np.ndarray, given_inputs, d, first) -> np.ndarray:
        """The sample from x with its switches located (module docstring); ``first``: None or
        (x, guards) at the end of the whole sample in the current mode, already integrated.
        Steps end where a dwell ends, so a held-back zone reappears at the later of its guard
        crossing and the dwell's end, inside the sample. ``given_inputs``: as commanded (the
        valve follows ``valve_at_stop`` from a clutch release inside the sample on)."""
        left, elapsed = self.sample_time, 0.0
        self._hint = self.sample_time
        while left > MIN_FRACTION * self.sample_time:
            runtime = self._runtime(self.mode)
            u = self._applied(given_inputs)
            now = self.time + elapsed
            given, first = first, None
            g = self._guards(runtime, x, u, d, now)
            if g.max() > 0:  # past one of the guards (a new mode, a dwell ended): switch at once
                tau, end_guards = 0.0, g
            else:
                dwell_end = self._dwell_end(now, now + left)
                limit = left if dwell_end is None else dwell_end - now
                if given is not None and limit == left:
                    chunk, (end, end_guards) = left, given
                else:
                    chunk, end, flows = self._integrable(runtime, x, u, d, limit)
                    end_guards = self._guards(runtime, end, u, d, now + 0.5 * chunk)
                    if end_guards.max() <= 0:
                        self._flows += flows
                        x, left, elapsed = end, left - chunk, elapsed + chunk
                        continue
                try:
                    tau, x_tau = self._crossing(runtime, x, end, u, d, chunk, g, end_guards,
                                                now + 0.5 * chunk)
                    flows, accurate = self._piece(runtime, x, x_tau, u, d, tau)
                    approach = not accurate and tau > self._shortest
                except PlantError:  # no step reaches the crossing: advance half the chunk
                    tau, approach = chunk, True
                if approach:  # (or towards the crossing in accurate pieces, then locate again)
                    half, end, flows = self._integrable(runtime, x, u, d, tau / 2)
                    self._flows += flows
                    x, left, elapsed = end, left - half, elapsed + half
                    continue
                self._flows += flows
                x = x_tau
                end_guards = self._guards(runtime, x, u, d, now + 0.5 * tau)
            self._last_switch = float(now + tau)
            x = self._switch(int(np.argmax(end_guards)), x, u, d)
            self._switches += 1
            left, elapsed = left - tau, elapsed + tau
            if self._switches > MAX_SWITCHES_PER_SAMPLE:
                raise PlantError(f"more than {MAX_SWITCHES_PER_SAMPLE} mode switches within the "
                                 f"sample at t = {self.time:g} s (chattering)", time=self.time,
                                 state=x.copy())
        self._runtime(self.mode).main.reset(_state_point(self.signals, x), self._charge)
        return x

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        main = self._runtime(self.mode).main
        return main.outputs(self._applied(np.asarray(inputs, float)),
                            self._ds(disturbances, 1.0))

    def internals(self) -> np.ndarray:
        """[evaporator mode (1 superheated, 2 flooded), condenser mode (1-5, ``CONDENSER_MODES``
        order), clutch (1 engaged), switches in the last sample, time of the last switch (s, -1
        before any), x_eo, zeta_eq, x_co, zeta_c3_eq, evaporator air outlet temperature (K),
        the valve opening applied (%), E_refrigerant, E_wall, the integrated Q_e_air, Q_c_air,
        W_c, the energy throughput and the first-law residual (J)]."""
        runtime = self._runtime(self.mode)
        u, ds = self._applied(self._u), self._ds(self._d, 1.0)
        extra = runtime.internals(self._x, u, ds)
        stored = runtime.audit(self._x, u, ds)[:2]
        residual = float(stored.sum()) - self._stored0 - float(self._flows[:3].sum())
        evaporator, condenser = split(self.mode)
        return np.r_[float(EVAPORATOR_MODES.index(evaporator) + 1),
                     float(CONDENSER_MODES.index(condenser) + 1), self.clutch,
                     float(self._switches), self._last_switch, extra, u[1], stored,
                     self._flows, residual]

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()
