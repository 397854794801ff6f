"""Multi-loop PID: one loop per declared (output, input) pair.

Per loop, with error e = r - y, sample time Ts (s):
    u = u0 + Kc e + I + D,
    D filtered derivative on the measurement (filter time Td / N),
    I += Kc Ts / Ti e + Ts / Tt (u_applied - u)   (back-calculation anti-windup),
started bumplessly at the operating point (u0 = its input, I = D = 0).
Gains are given, or tuned by the SIMC rules (Skogestad 2003) from the plant's linearization: each
paired channel is approximated as first order plus delay by its moments (gain g = G(0), mean
residence time T = -G'(0)/G(0)), with delay theta = Ts/2 (zero-order hold):
    Kc = tau / (g (tau_c + theta)),  Ti = min(tau, 4 (tau_c + theta)),  tau = T - theta.
"""

from __future__ import annotations


import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

from acstudy import (ControllerContext, DrivenInputRef, InputRef, OperatingPoint, OutputRef,
                     Signal)


class LoopParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    output: OutputRef = Field(description="Controlled output (must have a reference).")
    input: DrivenInputRef = Field(description="Manipulated input (one loop per input).")
    kp: float | None = Field(None, description="Proportional gain, input unit / output unit. "
                                               "Omit to tune by SIMC.")
    ti: float | None = Field(None, gt=0, description="Integral time, s (with kp).")
    td: float = Field(0.0, ge=0, description="Derivative time, s.")
    derivative_filter: float = Field(10.0, gt=0, description="N: derivative filter time Td/N.")
    tt: float | None = Field(None, gt=0, description="Anti-windup tracking time, s "
                                                     "(default sqrt(Ti Td), or Ti if Td = 0).")
    tau_c: float | None = Field(None, gt=0, description="SIMC closed-loop time constant, s "
                                                        "(default: the channel's tau).")

    @model_validator(mode="after")
    def _gains(self):
        if (self.kp is None) != (self.ti is None):
            raise ValueError("give both kp and ti, or neither (SIMC tuning)")
        return self


class PidParams(BaseModel):
    model_config = ConfigDict(extra="forbid")
    loops: list[LoopParams] = Field(min_length=1, description="One loop per pairing.")
    tuning_point: dict[OutputRef | InputRef, float] | None = Field(
        None, description="Trim targets of the SIMC tuning point (default: each run's "
                          "initial operating point, tuned once per point).")


def simc_gains(G0: float, dG0: float, sample_time: float,
               tau_c: float | None) -> tuple[float, float]:
    """SIMC PI gains (Kc, Ti s) from G(0) and dG/ds(0) of one channel."""
    if G0 == 0:
        raise ValueError("the paired channel has zero steady-state gain")
    theta = sample_time / 2
    tau = max(-dG0 / G0 - theta, theta)
    tau_c = tau if tau_c is None else tau_c
    return tau / (G0 * (tau_c + theta)), min(tau, 4 * (tau_c + theta))


def channel_moments(A, B, C, D, output: int, input: int) -> tuple[float, float]:
    """G(0) and dG/ds(0) of the (output, input) channel of (A, B, C, D)."""
    b = np.linalg.solve(A, B[:, input])
    G0 = -C[output] @ b + D[output, input]
    dG0 = -C[output] @ np.linalg.solve(A, b)
    return float(G0), float(dG0)


def pid_design(params: PidParams, context: ControllerContext) -> dict[str, np.ndarray]:
    """Per-loop gains kc, ti (s), td (s), tt (s): given, or SIMC-tuned at the tuning point (its
    trim) or else at the run's operating point ``context.point``."""
    signals = context.signals
    lin = None
    if any(loop.kp is None for loop in params.loops):
        if params.tuning_point is not None:
            point = context.plant.trim(params.tuning_point)
        elif context.point is not None:
            point = context.point
        else:
            raise ValueError("SIMC tuning at the operating point needs ControllerContext.point "
                             "(or params.tuning_point)")
        lin = context.plant.linearize(point)
    kc, ti, td, tt = [], [], [], []
    for loop in params.loops:
        if loop.kp is None:
            k, t = simc_gains(*channel_moments(
                lin.A, lin.B, lin.C, lin.D, signals.index("outputs", loop.output),
                signals.index("inputs", loop.input)), context.sample_time, loop.tau_c)
        else:
            k, t = loop.kp, loop.ti
        kc.append(k)
        ti.append(t)
        td.append(loop.td)
        tt.append(loop.tt or (np.sqrt(t * loop.td) if loop.td > 0 else t))
    return {"kc": np.array(kc), "ti": np.array(ti), "td": np.array(td), "tt": np.array(tt)}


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
        self.internal_signals = tuple(
            Signal(f"I_{loop.input}", signals.inputs[i].unit, "integral term")
            for loop, i in zip(params.loops, self._inputs))
        design = context.design_cache(lambda: pid_design(params, context))
        self.kc, self.ti, self.td, self.tt = (design[k] for k in ("kc", "ti", "td", "tt"))
        n = np.array([loop.derivative_filter for loop in params.loops])
        d_pole = self.td / (self.td + n * self.ts)
        d_gain = self.kc * self.td * n / (self.td + n * self.ts)
        # per loop, in Python floats (scalar code: it runs at every sample and the loops are few):
        # (input, measurement, reference, Kc, Kc Ts / Ti, Ts / Tt, derivative pole and gain)
        self._loops = list(zip(self._inputs, self._measured, self._refs, self.kc.tolist(),
                               (self.kc * self.ts / self.ti).tolist(),
                               (self.ts / self.tt).tolist(), d_pole.tolist(), d_gain.tolist()))
        self._summary = {}
        for loop, kc, ti, td, tt in zip(params.loops, self.kc, self.ti, self.td, self.tt):
            unit = f"{signals.inputs[signals.index('inputs', loop.input)].unit}/" \
                   f"{signals.outputs[signals.index('outputs', loop.output)].unit}"
            name = f"{loop.output} -> {loop.input}"
            self._summary |= {f"{name}: kc [{unit}]": float(kc), f"{name}: ti [s]": float(ti),
                              f"{name}: td [s]": float(td), f"{name}: tt [s]": float(tt)}

    def design_summary(self) -> dict[str, float]:
        """Per loop the gains the run uses: kc (input unit per output unit), ti, td, tt (s)."""
        return dict(self._summary)

    def reset(self, point: OperatingPoint) -> None:
        self._u0 = point.inputs[self._inputs].astype(float).tolist()
        self._integral = [0.0] * len(self._inputs)
        self._derivative = [0.0] * len(self._inputs)
        self._y_prev = point.outputs[self._outputs].astype(float).tolist()
        self._u = np.array(point.inputs, dtype=float).tolist()

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray) -> np.ndarray:
        y_all, r_all = measurements.tolist(), references.tolist()
        u = list(self._u)
        self._error, self._command = [], []
        for j, (i, m, r, kc, _, _, pole, gain) in enumerate(self._loops):
            y = y_all[m]
            error = r_all[r] - y
            self._derivative[j] = pole * self._derivative[j] - gain * (y - self._y_prev[j])
            self._y_prev[j] = y
            u[i] = self._u0[j] + kc * error + self._integral[j] + self._derivative[j]
            self._error.append(error)
            self._command.append(u[i])
        return np.array(u)

    def applied(self, inputs: np.ndarray) -> None:
        self._u = np.array(inputs, dtype=float).tolist()
        for j, (i, _, _, _, ki, kt, _, _) in enumerate(self._loops):
            self._integral[j] += ki * self._error[j] + kt * (self._u[i] - self._command[j])

    def internals(self) -> np.ndarray:
        return np.array(self._integral)


def make_pid(params: PidParams, context: ControllerContext) -> Pid:
    return Pid(params, context)
