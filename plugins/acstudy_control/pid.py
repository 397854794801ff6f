"""Multi-loop PID: one loop per declared (output, input) pair.

Per loop, with the measurement y (optionally low-passed: y_f,k = a y_f,k-1 + (1 - a) y_k,
a = exp(-Ts/T_f), the exact pole of 1/(T_f s + 1) sampled at Ts), error e = r - y, the
proportional argument e_p = b (r - y*) - (y - y*) (setpoint weight b, y* the operating point's
output; e_p = e for b = 1) and sample time Ts (s):
    v = Kc e_p + I + D,
    D filtered derivative on the measurement (filter time Td / N),
    I += Kc Ts / Ti e + Ts / Tt (v_applied - v)   (back-calculation anti-windup),
and u = u0 + v, or u = u0 + D_s v with a static decoupler D_s (v_applied = D_s^-1 (u_applied -
u0)); started bumplessly at the operating point (u0 = its input, I = D = 0). Gains are given,
or SIMC-tuned (:mod:`acstudy_control.pid_design`) at the tuning point, or scheduled: Kc, Ti and
Tt interpolated linearly in a measured signal between the trim points of a grid model. A gain
change is bumpless: I absorbs (Kc_old - Kc_new) e_p,k-1, so that
u_k - u_k-1 = Kc_k (e_p,k - e_p,k-1) + Kc_k-1 Ts / Ti_k-1 e_k-1 (+ derivative, anti-windup).
"""

from __future__ import annotations

import math
from bisect import bisect_right

import numpy as np

from acstudy import ControllerContext, OperatingPoint, Signal
from acstudy_control.pid_design import channel_moments, pid_design, simc_gains
from acstudy_control.pid_params import LoopParams, PidParams, ScheduleParams

__all__ = ["LoopParams", "Pid", "PidParams", "ScheduleParams", "channel_moments", "make_pid",
           "pid_design", "simc_gains"]


class _Schedule:
    """Gains per loop at a scheduling value: kc, ti and tt linear between the grid values
    (clamped at its ends), returned as (kc, Kc Ts / Ti, Ts / Tt)."""

    def __init__(self, axis, kc, ti, tt, ts: float):
        self.axis = [float(v) for v in axis]
        self.ts = ts
        self.kc = np.asarray(kc)
        #: per grid point, per loop (kc, ti, tt)
        self.rows = [list(zip(*columns)) for columns in zip(np.asarray(kc).T.tolist(),
                                                             np.asarray(ti).T.tolist(),
                                                             np.asarray(tt).T.tolist())]

    def gains(self, value: float) -> list[tuple[float, float, float]]:
        axis = self.axis
        if value <= axis[0]:
            rows = self.rows[0]
        elif value >= axis[-1]:
            rows = self.rows[-1]
        else:
            k = bisect_right(axis, value) - 1
            w = (value - axis[k]) / (axis[k + 1] - axis[k])
            rows = [tuple((1 - w) * a + w * b for a, b in zip(lo, hi))
                    for lo, hi in zip(self.rows[k], self.rows[k + 1])]
        return [(kc, kc * self.ts / ti, self.ts / tt) for kc, ti, tt in rows]


class Pid:
    """Multi-loop PID controller (see module docstring); designed once (``pid_design``, through
    the runner's design cache), the run itself only updates its state."""

    def __init__(self, params: PidParams, context: ControllerContext):
        signals = context.signals
        self.ts = context.sample_time
        self._inputs = [signals.index("inputs", loop.input) for loop in params.loops]
        self._outputs = [signals.index("outputs", loop.output) for loop in params.loops]
        for loop in params.loops:
            if loop.output not in context.tracked:
                raise ValueError(f"loop on {loop.output!r} has no reference in this scenario "
                                 f"(tracked: {', '.join(context.tracked) or 'none'})")
            if loop.output not in context.measured:
                raise ValueError(f"loop on {loop.output!r}: the output is not measured "
                                 f"(measured: {', '.join(context.measured)})")
        self._measured = [context.measured.index(loop.output) for loop in params.loops]
        self._refs = [context.tracked.index(loop.output) for loop in params.loops]
        if len(set(self._inputs)) != len(self._inputs):
            raise ValueError("two loops drive the same input")
        schedule = params.schedule
        if schedule is not None and schedule.signal not in context.measured:
            raise ValueError(f"params.schedule.signal: {schedule.signal!r} is not measured "
                             f"(measured: {', '.join(context.measured)})")
        design = context.design_cache(lambda: pid_design(params, context))
        self.kc, self.ti, self.td, self.tt = (design[k] for k in ("kc", "ti", "td", "tt"))
        #: the static decoupler D_s (loop inputs x loops), or None
        self.decoupler = design.get("decoupler")
        self._decoupler = None if self.decoupler is None else (
            self.decoupler.tolist(), np.linalg.inv(self.decoupler).tolist())
        self.schedule = None if schedule is None else _Schedule(
            design["schedule_axis"], design["kc_table"], design["ti_table"],
            design["tt_table"], self.ts)
        self._schedule_signal = None if schedule is None else schedule.signal
        self._schedule_measured = None if schedule is None else \
            context.measured.index(schedule.signal)
        internal = [Signal(f"I_{loop.input}", signals.inputs[i].unit, "integral term")
                    for loop, i in zip(params.loops, self._inputs)]
        if schedule is not None:
            internal += [Signal(f"kc_{loop.input}", self._unit(loop, signals),
                                "scheduled proportional gain") for loop in params.loops]
        self.internal_signals = tuple(internal)
        n = np.array([loop.derivative_filter for loop in params.loops])
        d_pole = self.td / (self.td + n * self.ts)
        self._d_factor = (self.td * n / (self.td + n * self.ts)).tolist()
        d_gain = self.kc * self.td * n / (self.td + n * self.ts)
        # per loop, in Python floats (scalar code: it runs at every sample and the loops are few):
        # (input, measurement, reference, Kc, Kc Ts / Ti, Ts / Tt, derivative pole and gain)
        self._loops = list(zip(self._inputs, self._measured, self._refs, self.kc.tolist(),
                               (self.kc * self.ts / self.ti).tolist(),
                               (self.ts / self.tt).tolist(), d_pole.tolist(), d_gain.tolist()))
        # measurement filter poles a (None: no filter) and setpoint weights b - 1
        self._filter = [math.exp(-self.ts / loop.measurement_filter)
                        if loop.measurement_filter > 0 else None for loop in params.loops]
        self._weight = [loop.setpoint_weight - 1.0 for loop in params.loops]
        self._summary = {}
        for loop, kc, ti, td, tt in zip(params.loops, self.kc, self.ti, self.td, self.tt):
            name = f"{loop.output} -> {loop.input}"
            self._summary |= {f"{name}: kc [{self._unit(loop, signals)}]": float(kc),
                              f"{name}: ti [s]": float(ti), f"{name}: td [s]": float(td),
                              f"{name}: tt [s]": float(tt)}
        if self.schedule is not None:
            for loop, row in zip(params.loops, self.schedule.kc):
                name = f"{loop.output} -> {loop.input}"
                unit = self._unit(loop, signals)
                self._summary |= {f"{name}: kc min [{unit}]": float(row.min()),
                                  f"{name}: kc max [{unit}]": float(row.max())}

    @staticmethod
    def _unit(loop: LoopParams, signals) -> str:
        return f"{signals.inputs[signals.index('inputs', loop.input)].unit}/" \
               f"{signals.outputs[signals.index('outputs', loop.output)].unit}"

    def design_summary(self) -> dict[str, float]:
        """Per loop the gains at the tuning point: kc (input unit per output unit), ti, td, tt
        (s); with a schedule also kc's least and largest value over the grid."""
        return dict(self._summary)

    def reset(self, point: OperatingPoint) -> None:
        self._u0 = point.inputs[self._inputs].astype(float).tolist()
        self._integral = [0.0] * len(self._inputs)
        self._derivative = [0.0] * len(self._inputs)
        self._y_prev = point.outputs[self._outputs].astype(float).tolist()
        self._y_star = list(self._y_prev)
        self._filtered = list(self._y_prev)
        self._u = np.array(point.inputs, dtype=float).tolist()
        self._proportional = [0.0] * len(self._inputs)
        if self.schedule is not None:
            self._gains = self.schedule.gains(float(point[self._schedule_signal]))

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray) -> np.ndarray:
        y_all, r_all = measurements.tolist(), references.tolist()
        u = list(self._u)
        self._error, self._command = [], []
        gains = None
        if self.schedule is not None:
            gains = self.schedule.gains(y_all[self._schedule_measured])
        for j, (i, m, r, kc, _, _, pole, gain) in enumerate(self._loops):
            y = y_all[m]
            a = self._filter[j]
            if a is not None:
                y = self._filtered[j] = a * self._filtered[j] + (1.0 - a) * y
            reference = r_all[r]
            error = reference - y
            proportional = error
            if self._weight[j]:
                proportional = error + self._weight[j] * (reference - self._y_star[j])
            if gains is not None:
                kc = gains[j][0]
                gain = kc * self._d_factor[j]
                self._integral[j] += (self._gains[j][0] - kc) * self._proportional[j]
            self._proportional[j] = proportional
            self._derivative[j] = pole * self._derivative[j] - gain * (y - self._y_prev[j])
            self._y_prev[j] = y
            if self._decoupler is None:
                u[i] = self._u0[j] + kc * proportional + self._integral[j] + \
                    self._derivative[j]
                self._command.append(u[i])
            else:
                self._command.append(kc * proportional + self._integral[j] +
                                     self._derivative[j])
            self._error.append(error)
        if gains is not None:
            self._gains = gains
        if self._decoupler is not None:
            decoupler = self._decoupler[0]
            for j, i in enumerate(self._inputs):
                u[i] = self._u0[j] + sum(d * v for d, v in zip(decoupler[j], self._command))
        return np.array(u)

    def applied(self, inputs: np.ndarray) -> None:
        self._u = np.array(inputs, dtype=float).tolist()
        if self._decoupler is None:
            applied = [self._u[i] for i in self._inputs]
        else:
            deviation = [self._u[i] - u0 for i, u0 in zip(self._inputs, self._u0)]
            applied = [sum(d * x for d, x in zip(row, deviation)) for row in self._decoupler[1]]
        for j, (_, _, _, _, ki, kt, _, _) in enumerate(self._loops):
            if self.schedule is not None:
                _, ki, kt = self._gains[j]
            self._integral[j] += ki * self._error[j] + kt * (applied[j] - self._command[j])

    def internals(self) -> np.ndarray:
        if self.schedule is None:
            return np.array(self._integral)
        return np.array(self._integral + [g[0] for g in self._gains])


def make_pid(params: PidParams, context: ControllerContext) -> Pid:
    return Pid(params, context)
