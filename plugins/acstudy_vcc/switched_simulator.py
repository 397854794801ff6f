"""Hybrid simulator of "vcc-switched": the compiled fixed-step integrator per mode, with switch
events located inside the sample and mass-preserving reset maps.

Each sample first takes the mode's ordinary step (``ExponentialSimulator``, the "vcc-mbm"
integrator with its projection onto the run's charge, compiled once for a step of
``step_time`` and time-scaled by sample_time / step_time): at sample_time = step_time a sample
without a switch is a "vcc-mbm" sample.
When a guard is crossed at the end (or the step fails), the sample is redone from its start:
the crossing instant tau of G = max_i g_i (the mode's guards, ``switched_modes.GUARDS``, and the
thermostat's) is found by the Illinois method on G(x(tau)) with x(tau) integrated by the same
compiled step, time-scaled by sigma = tau / step_time; there the guard that crossed switches its
heat exchanger's mode (state mapped by the plant's reset map: charge and wall energy kept) or the
clutch, and the rest of the sample is integrated in the new mode, which may switch again (in
halved steps where the new mode's first fast transient needs them).

Dwell: a zone that has vanished (flooded evaporator, condenser without its superheated or
subcooled zone) may reappear only ``DWELL`` seconds later. Where the two modes' dynamics point
across the boundary (a hard compressor start boils the evaporator up to its outlet while the
flooded outlet dries), hysteresis alone would switch back and forth at once; the reappearing
guard is therefore masked from the switch time to DWELL after it, measured at sample starts (a
switch it held back happens at the first sample start after the dwell, where the guard is then
already past zero).

Thermostat (optional): the clutch releases when the evaporator air outlet temperature falls
through ``off_below`` and engages when it rises through ``on_above`` (K).
"""

from __future__ import annotations

import math

import numpy as np

from acstudy import OperatingPoint, PlantError, PlantSignals
from acstudy.codegen import NumericFunction
from acstudy_vcc.simulator import ExponentialSimulator
from acstudy_vcc.switched_condenser import (CONDENSER_MODES, HAS_SUBCOOLED, HAS_SUPERHEATED,
                                            condenser_mode)
from acstudy_vcc.switched_evaporator import EVAPORATOR_MODES
from acstudy_vcc.switched_modes import MODES, split

EVENT_TIME_TOLERANCE = 1e-9   # relative to the sample time
MAX_SWITCHES_PER_SAMPLE = 8
MIN_FRACTION = 1e-9           # shortest partial step, relative to the sample time
MAX_HALVINGS = 12             # of a partial step that does not converge
THERMOSTAT = 4                # index of the thermostat guard (after switched_modes.GUARDS)
DWELL = 0.2                   # s: a vanished zone may not reappear sooner (no chattering)


class ModeRuntime:
    """A mode's compiled functions: a main and a probe integrator (separate buffers), its
    guards and internal signals."""

    def __init__(self, name: str, main: ExponentialSimulator, probe: ExponentialSimulator,
                 functions: dict[str, NumericFunction]):
        self.name, self.main, self.probe = name, main, probe
        self._guard, self._internals = functions["guard"], functions["internals"]

    def _eval(self, f: NumericFunction, x, u, ds) -> np.ndarray:
        f.inputs[0][:], f.inputs[1][:], f.inputs[2][:] = x, u, ds
        f()
        return f.outputs[0]

    def guard(self, x, u, ds) -> np.ndarray:
        """The mode's guards and the evaporator air outlet temperature (K)."""
        return self._eval(self._guard, x, u, ds).copy()

    def internals(self, x, u, ds) -> np.ndarray:
        return self._eval(self._internals, x, u, ds).copy()


def _advance(integrator: ExponentialSimulator, u, ds) -> None:
    """One step; a failed evaluation of the compiled functions (RuntimeError, e.g. a state far
    outside the property tables) is a failed step like a diverged one (PlantError)."""
    try:
        integrator.advance(u, ds)
    except RuntimeError as exc:
        raise PlantError(f"the step failed: {exc}", state=integrator.state) from exc


def _state_point(signals: PlantSignals, x: np.ndarray) -> OperatingPoint:
    return OperatingPoint(signals, np.array(x, float), np.zeros(len(signals.inputs)),
                          np.zeros(len(signals.disturbances)), np.zeros(len(signals.outputs)))


class SwitchedSimulator:
    """``advance``/``outputs``/``internals``/``state`` of the switched plant (module docstring).

    ``runtime(mode)`` gives a mode's ``ModeRuntime`` (built on first use); ``switch_map(from,
    to, x, u, d_s) -> x'`` is the plant's reset map; ``thermostat`` None or (off_below,
    on_above) in K. ``events`` lists every switch of the run as (time s, from, to), modes or
    "clutch engaged" / "clutch released".
    """

    def __init__(self, signals: PlantSignals, runtime, sample_time: float, step_time: float,
                 switch_map, thermostat: tuple[float, float] | None = None):
        self.signals = signals
        self.sample_time = float(sample_time)
        self._step_time = float(step_time)
        self._runtime = runtime
        self._map = switch_map
        self._thermostat = thermostat
        self.mode = MODES[0]
        self.clutch = 1.0
        self.time = 0.0
        self.events: list[tuple[float, str, str]] = []
        self._switches = 0
        self._last_switch = -1.0
        self._vanished = np.full(THERMOSTAT, -math.inf)  # last switch time by guard, s
        self._x = np.zeros(len(signals.states))
        self._u = np.zeros(len(signals.inputs))
        self._d = signals.nominal_disturbances()

    def reset(self, point: OperatingPoint) -> None:
        self.mode = point.mode or MODES[0]
        self.clutch = 1.0
        self._x = np.array(point.state, float)
        self._u, self._d = np.array(point.inputs, float), np.array(point.disturbances, float)
        self._runtime(self.mode).main.reset(point)
        self.time, self._switches, self._last_switch = 0.0, 0, -1.0
        self._vanished[:] = -math.inf
        self.events = []

    def _ds(self, d, sigma: float) -> np.ndarray:
        return np.r_[d, self.clutch, sigma]

    def _guards(self, runtime: ModeRuntime, x, u, d) -> np.ndarray:
        """The mode's guards (reappearing zones masked during the dwell) and the thermostat's
        (-1 without a thermostat)."""
        g = runtime.guard(x, u, self._ds(d, 1.0))
        evaporator, condenser = split(runtime.name)
        absent = (evaporator == "flooded", not HAS_SUPERHEATED[condenser],
                  not HAS_SUBCOOLED[condenser], False)
        for i in range(THERMOSTAT):
            if absent[i] and self.time < self._vanished[i] + DWELL:
                g[i] = -1.0
        if self._thermostat is None:
            g[THERMOSTAT] = -1.0
        else:
            off_below, on_above = self._thermostat
            T = g[THERMOSTAT]
            g[THERMOSTAT] = off_below - T if self.clutch else T - on_above
        return g

    def _partial(self, runtime: ModeRuntime, x, u, d, tau: float) -> np.ndarray:
        """x(tau) from x by one time-scaled step of the mode's integrator."""
        runtime.probe.reset(_state_point(self.signals, x))
        _advance(runtime.probe, u, self._ds(d, tau / self._step_time))
        return runtime.probe.state

    def _crossing(self, runtime: ModeRuntime, x, u, d, g0: float, left: float,
                  g_end: float) -> float:
        """The first tau in (0, left] past the zero crossing of G, to
        ``EVENT_TIME_TOLERANCE`` (Illinois regula falsi on G(x(tau)); bisection where the step
        fails, which counts as past the event)."""
        a, ga, b, gb = 0.0, g0, left, g_end
        side = 0
        while b - a > EVENT_TIME_TOLERANCE * self.sample_time:
            width = b - a
            t = b - gb * width / (gb - ga) if math.isfinite(gb) and gb != ga else a + width / 2
            t = min(max(t, a + 1e-3 * width), b - 1e-3 * width)
            try:
                gt = float(self._guards(runtime, self._partial(runtime, x, u, d, t), u, d).max())
            except PlantError:
                gt = math.inf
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

    def advance(self, inputs: np.ndarray, disturbances: np.ndarray) -> None:
        u, d = np.asarray(inputs, float), np.asarray(disturbances, float)
        self._u, self._d = u, d
        runtime = self._runtime(self.mode)
        x0 = self._x.copy()
        self._switches = 0
        try:
            _advance(runtime.main, u, self._ds(d, self.sample_time / self._step_time))
            x1 = runtime.main.state
            crossed = self._guards(runtime, x1, u, d).max() > 0
        except PlantError:
            x1, crossed = None, True
        if crossed:
            x1 = self._located(x0, u, d)
        self._x = x1
        self.time += self.sample_time

    def _integrable(self, runtime: ModeRuntime, x, u, d, left: float):
        """(chunk, x(chunk)): the longest of left, left/2, left/4, ... the mode's step takes
        from x (a fast transient right after a switch may need a shorter step)."""
        chunk = left
        for _ in range(MAX_HALVINGS):
            try:
                return chunk, self._partial(runtime, x, u, d, chunk)
            except PlantError:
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

    def _located(self, x: np.ndarray, u, d) -> np.ndarray:
        """The sample from x with its switches located (module docstring)."""
        left, elapsed = self.sample_time, 0.0
        while left > MIN_FRACTION * self.sample_time:
            runtime = self._runtime(self.mode)
            g = self._guards(runtime, x, u, d)
            if g.max() > 0:  # the new mode starts past one of its guards: switch at once
                tau, end_guards = 0.0, g
            else:
                chunk, end = self._integrable(runtime, x, u, d, left)
                end_guards = self._guards(runtime, end, u, d)
                if end_guards.max() <= 0:
                    x, left, elapsed = end, left - chunk, elapsed + chunk
                    continue
                tau = self._crossing(runtime, x, u, d, float(g.max()), chunk,
                                     float(end_guards.max()))
                x = self._partial(runtime, x, u, d, tau)
                end_guards = self._guards(runtime, x, u, d)
            self._last_switch = self.time + elapsed + tau
            x = self._switch(int(np.argmax(end_guards)), x, u, d)
            self._switches += 1
            left, elapsed = left - tau, elapsed + tau
            if self._switches > MAX_SWITCHES_PER_SAMPLE:
                raise PlantError(f"more than {MAX_SWITCHES_PER_SAMPLE} mode switches within the "
                                 f"sample at t = {self.time:g} s (chattering)", time=self.time,
                                 state=x.copy())
        self._runtime(self.mode).main.reset(_state_point(self.signals, x))
        return x

    def outputs(self, inputs: np.ndarray, disturbances: np.ndarray) -> np.ndarray:
        main = self._runtime(self.mode).main
        return main.outputs(inputs, self._ds(disturbances, 1.0))

    def internals(self) -> np.ndarray:
        """[evaporator mode (1 superheated, 2 flooded), condenser mode (1-4, ``CONDENSER_MODES``
        order), clutch (1 engaged), switches in the last sample, time of the last switch (s, -1
        before any), x_eo, zeta_eq, x_co, zeta_c3_eq, evaporator air outlet temperature (K)]."""
        runtime = self._runtime(self.mode)
        extra = runtime.internals(self._x, self._u, self._ds(self._d, 1.0))
        evaporator, condenser = split(self.mode)
        return np.r_[float(EVAPORATOR_MODES.index(evaporator) + 1),
                     float(CONDENSER_MODES.index(condenser) + 1), self.clutch,
                     float(self._switches), self._last_switch, extra]

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()
