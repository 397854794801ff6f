"""Control off while a clutch is released, and the bumpless restart (docs/protocols.md, "Clutch:
control off and restart").

A plant with a ``Clutch`` role (``SignalRoles.clutch``) is engaged at sample t_k when the
scenario's ``clutch`` schedule (if any) is at least 0.5 at t_k and the plant's own clutch signal
(if it reports one) reads at least 0.5 over the sample that ends at t_k. While released, the loop
neither updates the estimators nor steps the controller (their states, integrators included,
stay as they were) and holds the inputs at their last applied values (forced inputs, limits and
slews as ever). A release by the plant's own clutch leaves the clutch's input held (the plant
multiplies it by its clutch; at the engagement the compressor turns at that speed at once, as a
clutch engages); a release by the schedule is applied as 0 to the clutch's input at once (a
stop, no slew), so the restart after it is a start-up from standstill. At the first engaged
sample after a release the estimators and the controller are ``reset`` at the restart point
(``restart_point``), then run as at t = 0: the protocol's bumpless start is a bumpless restart
from the inputs applied while released. The trace logs the engagement as
``internal/clutch.engaged`` (1 engaged, 0 released) and the command as NaN while released.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from acstudy.protocols import OperatingPoint, PlantSignals, Signal
from acstudy.signals import SignalSource

#: the trace's internal signal of the engagement (``internal/clutch.engaged``)
ENGAGED = Signal("clutch.engaged", "-", "1 while the controller controls, 0 while the clutch "
                 "is released")


class ClutchError(ValueError):
    """A clutch declaration or schedule the loop cannot follow."""


class Engagement:
    """The engagement of one run, sample by sample (module docstring).

    signals: the plant's; schedule: the scenario's ``clutch`` signal or None; times: the
    run's sample times (s). ClutchError when the scenario schedules a clutch the plant does
    not declare, or the declared input or signal is not the plant's.
    """

    def __init__(self, signals: PlantSignals, schedule: SignalSource | None,
                 times: np.ndarray):
        role = signals.roles.clutch
        if role is None:
            raise ClutchError("the scenario schedules a clutch, but the plant declares none "
                              "(SignalRoles.clutch)")
        inputs = signals.names("inputs")
        if role.input not in inputs:
            raise ClutchError(f"the plant's clutch drives {role.input!r}, which is not one of "
                              f"its inputs ({', '.join(inputs)})")
        self.input = inputs.index(role.input)
        limits = signals.inputs[self.input]
        if schedule is not None and not limits.lower <= 0.0 <= limits.upper:
            raise ClutchError(f"the clutch's input {role.input!r} must admit 0 (released), its "
                              f"range is {limits.lower:g}-{limits.upper:g} {limits.unit}")
        internal = [s.name for s in signals.internal]
        if role.signal is not None and role.signal not in internal:
            raise ClutchError(f"the plant's clutch signal {role.signal!r} is not one of its "
                              f"internal signals ({', '.join(internal) or 'none'})")
        self._signal = None if role.signal is None else internal.index(role.signal)
        self._schedule = [True] * len(times) if schedule is None else \
            (np.asarray(schedule(times), dtype=float) >= 0.5).tolist()
        self._signals = signals
        self.engaged = True  # the initial reset counts as the first start
        self.stopped = False  # released by the schedule: the clutch's input at 0

    def update(self, k: int, plant_values: Sequence[float]) -> bool:
        """Whether sample k is engaged (``plant_values``: the plant's internals over the
        sample that ends at t_k); sets ``engaged`` and ``stopped``, and returns True at a
        restart (the first engaged sample after a release)."""
        self.stopped = not self._schedule[k]
        engaged = not self.stopped and (self._signal is None
                                        or plant_values[self._signal] >= 0.5)
        restart = engaged and not self.engaged
        self.engaged = engaged
        return restart

    def restart_point(self, state: np.ndarray, inputs: np.ndarray, disturbances: np.ndarray,
                      outputs: np.ndarray, measured: Sequence[str],
                      measurements: np.ndarray) -> OperatingPoint:
        """The point the controller and the estimators restart at: the plant's state and
        disturbances at t_k, the inputs applied over the last sample (held while released),
        the outputs at t_k with each measured one replaced by its measurement (what the
        controller reads through its sensors)."""
        outputs = np.array(outputs, dtype=float)
        names = self._signals.names("outputs")
        for name, value in zip(measured, measurements):
            if name in names:
                outputs[names.index(name)] = value
        return OperatingPoint(self._signals, np.array(state, dtype=float),
                              np.array(inputs, dtype=float),
                              np.array(disturbances, dtype=float), outputs)
