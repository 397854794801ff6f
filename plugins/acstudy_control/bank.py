"""The run-time controller of a gain-scheduled (LPV) design, over a bank of scheduled discrete
controllers (:class:`acstudy_control.bank_step.ControllerBank`, exported here too).

- ``ScheduledController``: the acstudy Controller over a bank: error
  e = (low-passed reference - measurement) / output scale, scheduling weights from the
  box-clipped, low-passed (first order, a = exp(-h / tau) per channel, ``low_pass_pole``)
  measured scheduling signals, u = u0 + s z with z integrating the bank's input rate v
  (conditional-integration anti-windup: z_i is held while input i is saturated against the
  sign of v_i) when the design has integral action, u = u0 + s v otherwise; bumpless start at
  the operating point. The whole sample is one compiled call
  (:class:`acstudy_control.bank_step.ScheduledStep`).
- ``bank_digest``: a short hash of a bank's design, the same on any machine that reproduces it.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence

import numpy as np

from acstudy import OperatingPoint, Signal
from acstudy_control.bank_step import ControllerBank, ScheduledBank, ScheduledStep

__all__ = ["ControllerBank", "ScheduledController", "bank_digest", "low_pass_pole"]

#: w-plane frequencies of the digest, rad/s; and its rounding (decimal places of the
#: responses relative to each channel's largest magnitude)
DIGEST_FREQUENCIES = (1e-1, 1.0, 1e1, 1e2)
DIGEST_DECIMALS = 3


def low_pass_pole(tau: Sequence[float] | float, sample_time: float, size: int) -> np.ndarray:
    """a = exp(-h / tau) per channel of the first-order low-pass z_{k+1} = a z_k + (1 - a) x_k
    (tau in s; tau = 0: a = 0, a pass-through)."""
    tau = np.broadcast_to(np.asarray(tau, dtype=float), (size,))
    return np.where(tau > 0, np.exp(-sample_time / np.maximum(tau, 1e-300)), 0.0)


def bank_digest(controllers: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]
                ) -> str:
    """12 hex digits of the SHA-256 of the bank's frequency responses, rounded.

    controllers: (A, B, C, D) per bank member in one state basis (w-plane, design units). The
    responses ``C (j w I - A)^-1 B + D`` at ``DIGEST_FREQUENCIES`` of every member and of the
    mean of each consecutive pair (the blended controller between them, which depends on the
    shared state basis) are divided by each channel's largest magnitude over the bank and
    rounded to ``DIGEST_DECIMALS`` decimal places. Unlike the matrices (their state basis is a
    factorization's choice), the responses are fixed by the design. The same BLAS kernel
    reproduces a design to the bit at any thread count; another kernel moved the paper
    designs' responses by 1e-7 (hinf-lpv) to 1e-4 (hinf-tp) of the peak, and a digest flips
    when one of its ~500 rounded numbers lies that close to a rounding boundary."""
    members = [tuple(np.asarray(M, dtype=float) for M in K) for K in controllers]
    pairs = [tuple((a + b) / 2 for a, b in zip(K, L)) for K, L in zip(members, members[1:])]
    responses = np.array([[C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D
                           for w in DIGEST_FREQUENCIES] for A, B, C, D in members + pairs])
    scale = np.abs(responses).max(axis=(0, 1))
    relative = responses / np.where(scale > 0, scale, 1.0)
    rounded = np.round(np.concatenate([relative.real.ravel(), relative.imag.ravel()])
                       * 10 ** DIGEST_DECIMALS).astype(np.int64)
    return hashlib.sha256(rounded.tobytes()).hexdigest()[:12]


class ScheduledController:
    """A gain-scheduled controller over a ``ControllerBank`` (acstudy Controller protocol).

    bank: a :class:`~acstudy_control.bank_step.ScheduledBank` (the bank and its weight tables)
    of controllers from the tracking error (design units) to the input rate (integral) or the
    input deviation, in design units; n_measured: length of the measurement vector;
    tracked_index / schedule_index: positions of the tracked and scheduling outputs in it;
    point_tracked / point_schedule: the same outputs' positions in the plant's outputs (for the
    bumpless start); lower, upper: the scheduling box (p is clipped to it); output_scale,
    input_scale: physical unit per design unit; reference_tau, schedule_tau: prefilter time
    constants, s (0: none); internal_signals: names of the weights, logged each sample.
    ``scheduling`` may instead give p from the estimates: ``scheduling(estimates) -> p``.
    The whole sample is one compiled call (:class:`acstudy_control.bank_step.ScheduledStep`).
    """

    def __init__(self, bank: ScheduledBank, *, n_measured: int, tracked_index: Sequence[int],
                 schedule_index: Sequence[int], point_tracked: Sequence[int],
                 point_schedule: Sequence[int],
                 lower: np.ndarray, upper: np.ndarray, output_scale: np.ndarray,
                 input_scale: np.ndarray, integral: bool, sample_time: float,
                 reference_tau: Sequence[float] | float = 0.0, schedule_tau: float = 0.0,
                 internal_signals: tuple[Signal, ...] = (),
                 scheduling: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None):
        self.bank = bank
        self._point_y, self._point_sched = list(point_tracked), list(point_schedule)
        self._box_lo = np.asarray(lower, dtype=float).tolist()
        self._box_hi = np.asarray(upper, dtype=float).tolist()
        size = len(self._box_lo)
        self._sampled = ScheduledStep(
            bank, n_measured=n_measured, tracked=tracked_index,
            schedule=None if scheduling is not None else schedule_index,
            lower=self._box_lo, upper=self._box_hi, output_scale=output_scale,
            input_scale=input_scale,
            reference_pole=low_pass_pole(reference_tau, sample_time, len(tracked_index)),
            schedule_pole=low_pass_pole(schedule_tau, sample_time, size),
            integral=integral, sample_time=sample_time)
        self._applied = self._sampled.applied
        self._scheduling = scheduling
        self.internal_signals = internal_signals

    def _clip(self, p: Sequence[float]) -> list[float]:
        return [min(max(v, lo), hi) for v, lo, hi in zip(p, self._box_lo, self._box_hi)]

    def reset(self, point: OperatingPoint) -> None:
        p = self._clip(point.outputs[self._point_sched].tolist())
        self._sampled.reset(np.array(point.inputs, dtype=float),
                            point.outputs[self._point_y].astype(float), p)
        self._start(p)

    def _start(self, p: list[float]) -> None:
        """At reset, with the (clipped) scheduling point p: the weights logged before the
        first step."""
        self._sampled.weights[:] = self.bank.weights_at(p)

    def _switch(self) -> None:
        """After the compiled sample, before its state is committed (switched-lpv: the
        selector and the reset map)."""

    def step(self, t: float, measurements: np.ndarray, references: np.ndarray,
             estimates: dict[str, np.ndarray] | None = None) -> np.ndarray:
        sampled = self._sampled
        sampled.measurements[:] = measurements
        sampled.references[:] = references
        if self._scheduling is not None:
            sampled.source[:] = self._scheduling(estimates)
        sampled()
        self._switch()
        sampled.commit()
        return sampled.command.copy()

    def applied(self, inputs: np.ndarray) -> None:
        """Kept for the next sample's anti-windup (conditional integration)."""
        self._applied[:] = inputs

    def internals(self) -> np.ndarray:
        """The weights (a buffer, valid until the next step)."""
        return self._sampled.weights
