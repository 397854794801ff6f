"""A bank of scheduled discrete controllers: the runtime of a gain-scheduled (LPV) design.

Parts, each usable alone (the switched-LPV controller keeps one bank per subset, picks one with
its selector and maps the state across a switch with ``continuous_state`` /
``set_continuous_state``):

- ``ControllerBank``: controllers K_i = (A_i, B_i, C_i, D_i) in continuous time (the w-plane of a
  sampled-data design) sharing one state basis, each Tustin-discretized at the sample time h
  (the exact inverse of the w-plane map). K(w) = sum_i w_i K_i is blended from the stacked
  matrices: one matrix product per step, no solve. ``step(w, e)`` returns
  y_k = Cd(w) x_k + Dd(w) e_k and advances x_{k+1} = Ad(w) x_k + Bd(w) e_k (numpy; at run time
  :class:`acstudy_control.bank_step.ScheduledBank` does the weights and this step in compiled
  code).
- ``LowPass``: first-order discrete low-pass z_{k+1} = a z_k + (1 - a) x_k, a = exp(-h / tau)
  per channel (tau = 0: pass-through), for reference prefilters and scheduling signals.
- ``InputIntegrators``: u_k = u0 + s z_k with z_{k+1} = z_k + h v_k, the integral action at each
  plant input; conditional integration (anti-windup): z_i is held while input i is saturated
  against the sign of v_i.
- ``ScheduledController``: the acstudy Controller built from them: error
  e = (filtered reference - measurement) / output scale, scheduling weights from the (filtered,
  box-clipped) measured scheduling signals, u from the bank (through the input integrators when
  the design has integral action), u = u0 + v s otherwise; bumpless start at the operating point.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from acstudy import OperatingPoint, Signal
from acstudy_control.weights import tustin

if TYPE_CHECKING:
    from acstudy_control.bank_step import ScheduledBank


class ControllerBank:
    """Convex blend of Tustin-discretized controllers with a common state (see module doc)."""

    def __init__(self, controllers: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   np.ndarray]], sample_time: float):
        blocks = [np.block([[Ad, Bd], [Cd, Dd]]) for Ad, Bd, Cd, Dd in
                  (tustin(np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C),
                          np.atleast_2d(D), sample_time) for A, B, C, D in controllers)]
        shapes = {block.shape for block in blocks}
        if len(shapes) != 1:
            raise ValueError(f"the bank's controllers differ in size: {sorted(shapes)}")
        self.n_states = np.atleast_2d(controllers[0][0]).shape[0]
        self._shape = blocks[0].shape
        self.n_outputs = self._shape[0] - self.n_states
        self.n_inputs = self._shape[1] - self.n_states
        self.size = len(blocks)
        self.blocks = np.stack(blocks)
        self._flat = self.blocks.reshape(len(blocks), -1)
        self.state = np.zeros(self.n_states)

    def blend(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Ad, Bd, Cd, Dd) of sum_i w_i K_i."""
        K, n = w.dot(self._flat).reshape(self._shape), self.n_states
        return K[:n, :n], K[:n, n:], K[n:, :n], K[n:, n:]

    def reset(self, state: np.ndarray | None = None) -> None:
        """Zero state, or ``state`` (a switched controller's reset map); in place."""
        self.state[:] = 0.0 if state is None else state

    def continuous_state(self, w: np.ndarray, e: np.ndarray) -> np.ndarray:
        """The state x_c of the continuous (w-plane) controller whose Tustin image is the blend
        at ``w``, before the step with input ``e``: x_c = ((I + Ad) x + Bd e) / 2 (then the
        output Cd x + Dd e equals C x_c + D e of that w-plane controller)."""
        Ad, Bd, _, _ = self.blend(w)
        return ((self.state + Ad @ self.state) + Bd @ e) / 2

    def set_continuous_state(self, w: np.ndarray, e: np.ndarray, xc: np.ndarray) -> None:
        """Set the state so that ``continuous_state(w, e)`` is ``xc`` (a switched controller's
        reset map in the w-plane state coordinates)."""
        Ad, Bd, _, _ = self.blend(w)
        self.state[:] = np.linalg.solve(np.eye(self.n_states) + Ad, 2 * xc - Bd @ e)

    def step(self, w: np.ndarray, e: Sequence[float]) -> np.ndarray:
        """y_k at weights ``w`` and error ``e``; advances the state (numpy: the reference of
        the compiled run-time step, :class:`acstudy_control.bank_step.ScheduledBank`)."""
        Ad, Bd, Cd, Dd = self.blend(w)
        e, x = np.array(e, dtype=float), self.state
        y = Cd.dot(x) + Dd.dot(e)
        self.state[:] = Ad.dot(x) + Bd.dot(e)
        return y


class LowPass:
    """First-order discrete low-pass per channel; time constants ``tau`` (s, 0: none).
    ``value``: the output, a list of floats (scalar code: it runs at every sample)."""

    def __init__(self, tau: Sequence[float] | float, sample_time: float, size: int):
        tau = np.broadcast_to(np.asarray(tau, dtype=float), (size,))
        self.pole = np.where(tau > 0, np.exp(-sample_time / np.maximum(tau, 1e-300)), 0.0)
        self._gains = list(zip(self.pole.tolist(), (1 - self.pole).tolist()))
        self.value = [0.0] * size

    def reset(self, value: Sequence[float]) -> None:
        self.value = np.asarray(value, dtype=float).tolist()

    def __call__(self, x: Sequence[float]) -> list[float]:
        self.value = [a * v + b * xi for (a, b), v, xi in zip(self._gains, self.value, x)]
        return self.value


class InputIntegrators:
    """u = u0 + scale z, z integrating the rate v with conditional-integration anti-windup
    (scalar code: it runs at every sample and the vectors are short)."""

    def __init__(self, scale: np.ndarray, sample_time: float):
        self.scale = np.asarray(scale, dtype=float)
        self.h = sample_time
        self._scale = self.scale.tolist()
        self.z = [0.0] * len(self.scale)

    def reset(self, u0: np.ndarray) -> None:
        self.u0 = np.array(u0, dtype=float).tolist()
        self.z = [0.0] * len(self.scale)

    def command(self, v: Sequence[float]) -> np.ndarray:
        self._v = list(v)
        self._command = [u0 + z * s for u0, z, s in zip(self.u0, self.z, self._scale)]
        return np.array(self._command)

    def applied(self, inputs: np.ndarray) -> None:
        for i, (u, command, rate) in enumerate(zip(inputs.tolist(), self._command, self._v)):
            if not ((u > command + 1e-12 and rate < 0) or (u < command - 1e-12 and rate > 0)):
                self.z[i] += self.h * rate


class ScheduledController:
    """A gain-scheduled controller over a ``ControllerBank`` (acstudy Controller protocol).

    bank: a :class:`~acstudy_control.bank_step.ScheduledBank` (the bank and its weight tables,
    compiled step) of controllers from the tracking error (design units) to the input rate
    (integral) or the input deviation, in design units; tracked_index / schedule_index:
    positions of the tracked and scheduling outputs in the measurement vector; point_tracked /
    point_schedule: the same outputs' positions in the plant's outputs (for the bumpless
    start); lower, upper: the scheduling box (p is clipped to it); output_scale, input_scale:
    physical unit per design unit; reference_tau, schedule_tau: prefilter time constants, s
    (0: none); internal_signals: names of the weights, logged each sample. ``scheduling`` may
    instead give p from the estimates: ``scheduling(estimates) -> p``.
    """

    def __init__(self, bank: ScheduledBank, *, tracked_index: Sequence[int],
                 schedule_index: Sequence[int], point_tracked: Sequence[int],
                 point_schedule: Sequence[int],
                 lower: np.ndarray, upper: np.ndarray, output_scale: np.ndarray,
                 input_scale: np.ndarray, integral: bool, sample_time: float,
                 reference_tau: Sequence[float] | float = 0.0, schedule_tau: float = 0.0,
                 internal_signals: tuple[Signal, ...] = (),
                 scheduling: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None):
        self.bank = bank
        self._y, self._sched = list(tracked_index), list(schedule_index)
        self._point_y, self._point_sched = list(point_tracked), list(point_schedule)
        self._lo, self._hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self._box_lo, self._box_hi = self._lo.tolist(), self._hi.tolist()
        self._sy, self._su = np.asarray(output_scale), np.asarray(input_scale)
        self._sy_list = np.asarray(self._sy, dtype=float).tolist()
        self._integrators = InputIntegrators(self._su, sample_time) if integral else None
        self._reference = LowPass(reference_tau, sample_time, len(self._y))
        self._schedule = LowPass(schedule_tau, sample_time, len(self._lo))
        self._scheduling = scheduling
        self.internal_signals = internal_signals

    def _clip(self, p: Sequence[float]) -> list[float]:
        return [min(max(v, lo), hi) for v, lo, hi in zip(p, self._box_lo, self._box_hi)]

    def reset(self, point: OperatingPoint) -> None:
        self._u0 = np.array(point.inputs, dtype=float)
        self.bank.bank.reset()
        if self._integrators is not None:
            self._integrators.reset(self._u0)
        self._reference.reset(point.outputs[self._point_y])
        self._schedule.reset(self._clip(point.outputs[self._point_sched].tolist()))
        self._start(self._schedule.value)

    def _start(self, p: list[float]) -> None:
        """At reset, with the (clipped) scheduling point p."""
        self._w = self.bank.weights_at(p)

    def _control(self, p: list[float], error: list[float]) -> np.ndarray:
        """The bank's output at the (filtered, clipped) scheduling point p: input rate or
        deviation, design units (a buffer, valid until the next step)."""
        y = self.bank.step(p, error)
        self._w = self.bank.weights
        return y

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray,
             estimates: dict[str, np.ndarray] | None = None) -> np.ndarray:
        # scalar code where the vectors are short (errors, scheduling point, filters)
        y = measurements.tolist()
        error = [(r - y[i]) / s for r, i, s in zip(self._reference(references.tolist()),
                                                   self._y, self._sy_list)]
        p = [y[i] for i in self._sched] if self._scheduling is None \
            else np.asarray(self._scheduling(estimates), dtype=float).tolist()
        v = self._control(self._schedule(self._clip(p)), error)
        if self._integrators is not None:
            return self._integrators.command(v.tolist())
        return self._u0 + v * self._su

    def applied(self, inputs: np.ndarray) -> None:
        if self._integrators is not None:
            self._integrators.applied(inputs)

    def internals(self) -> np.ndarray:
        return self._w.copy()
