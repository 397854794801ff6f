"""Time-domain comparison of a TP model with the grid model it approximates.

Both are simulated (:func:`acstudy.lpv.simulate.simulate`) along one deterministic trajectory
that sweeps the scheduling box while every input is stepped up and back down in turn; the
outputs named like scheduling parameters (the tracked ones, e.g. pe and SH), or else the first
outputs, are compared. Two references: the grid interpolated linearly between its grid points,
as the TP weighting functions are (the difference is the truncation error alone), and, when it
differs, the grid in its own interpolation method (as the study evaluates it).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from types import SimpleNamespace

import numpy as np

from acstudy.lpv import TPModel
from acstudy.lpv.simulate import simulate
from acstudy_lpv.figures import new_figure, number

DURATION = 120.0
"""Length of the comparison run [s]: every input pulse lasts DURATION / (2 m)."""
SAMPLE_TIME = 0.2
"""Sample time of the comparison [s] (exact per sample for frozen matrices)."""
STEP_FRACTION = 0.1
"""Input step amplitude, as a fraction of the input's magnitude in the TP scaling (1 without)."""


@dataclass(frozen=True, eq=False)
class TimeComparison:
    """time (N,) [s]; p (N, N_p) scheduling trajectory; u (N, m) input deviations (model
    units); outputs: names of the compared outputs; tp (N, k) their responses on the TP model;
    references: label -> (N, k) responses of the grid model (first: linear interpolation)."""

    time: np.ndarray
    p: np.ndarray
    u: np.ndarray
    outputs: tuple[str, ...]
    tp: np.ndarray
    references: dict[str, np.ndarray]

    def error_rows(self) -> list[list[str]]:
        """Table rows: output, reference, peak |y_grid|, max and RMS |y_TP - y_grid|, both also
        relative to the peak."""
        rows = []
        for label, reference in self.references.items():
            for j, name in enumerate(self.outputs):
                error = self.tp[:, j] - reference[:, j]
                peak = float(np.abs(reference[:, j]).max())
                largest, rms = float(np.abs(error).max()), float(np.sqrt(np.mean(error ** 2)))
                rows.append([name, label, number(peak), number(largest), number(rms),
                             number(largest / peak), number(rms / peak)])
        return rows


def sweep(bounds: dict[str, tuple[float, float]], time: np.ndarray) -> np.ndarray:
    """Scheduling trajectory (len(time), N_p): parameter k runs across its range k + 1 times
    (a triangle wave from its lower bound), so the first ramps once and the others zigzag."""
    phase = (time - time[0]) / (time[-1] - time[0])
    columns = []
    for k, (lower, upper) in enumerate(bounds.values()):
        triangle = 1.0 - np.abs(1.0 - np.mod((k + 1) * phase, 2.0))
        columns.append(lower + (upper - lower) * triangle)
    return np.stack(columns, axis=1)


def input_pulses(time: np.ndarray, amplitudes: np.ndarray) -> np.ndarray:
    """Inputs (len(time), m): input j is ``amplitudes[j]`` on the j-th of m equal slots of the
    run, from 20 % into the slot until 70 % of it, and zero elsewhere."""
    phase = (time - time[0]) / (time[-1] - time[0]) * len(amplitudes)
    u = np.zeros((time.size, len(amplitudes)))
    for j, amplitude in enumerate(amplitudes):
        u[:, j] = np.where((phase >= j + 0.2) & (phase < j + 0.7), amplitude, 0.0)
    return u


def compared_outputs(tp: TPModel) -> list[int]:
    """Indices of the outputs named like scheduling parameters, else of the first m."""
    names = tp.source.output_names
    tracked = [names.index(name) for name in tp.names if name in names]
    return tracked or list(range(min(tp.dims.n_inputs, len(names))))


def compare(tp: TPModel, duration: float = DURATION,
            sample_time: float = SAMPLE_TIME) -> TimeComparison:
    """Simulates ``tp`` and its source grid model along :func:`sweep` with
    :func:`input_pulses` of STEP_FRACTION of each input's scaling magnitude."""
    source, n = tp.source, tp.dims.n_states
    time = np.linspace(0.0, duration, int(round(duration / sample_time)) + 1)
    p = sweep(source.bounds, time)
    u = input_pulses(time, STEP_FRACTION * tp.col_scale[n:n + tp.dims.n_inputs])
    columns = compared_outputs(tp)
    models = {"grid, linear": SimpleNamespace(evaluate=partial(source.evaluate,
                                                                method="linear"))}
    if source.method != "linear":
        models[f"grid, {source.method}"] = source
    references = {label: simulate(model, time, p, u).outputs[:, columns]
                  for label, model in models.items()}
    return TimeComparison(time, p, u, tuple(source.output_names[j] for j in columns),
                          simulate(tp, time, p, u).outputs[:, columns], references)


def comparison_figure(comparison: TimeComparison, tp: TPModel):
    """Three rows: scheduling trajectory and inputs; outputs of TP and grid overlaid; error."""
    count = len(comparison.outputs)
    figure = new_figure(4.2 * max(count, 2), 8.4)
    axes = figure.subplots(3, max(count, 2), squeeze=False, sharex=True)
    t = comparison.time
    trajectory, inputs = axes[0][0], axes[0][1]
    for k, (name, (lower, upper)) in enumerate(tp.source.bounds.items()):
        trajectory.plot(t, (comparison.p[:, k] - lower) / (upper - lower),
                        label=f"{name} in [{number(lower)}, {number(upper)}]")
    trajectory.set_ylabel("fraction of range")
    trajectory.set_title("scheduling trajectory")
    for j, name in enumerate(tp.source.input_names):
        amplitude = float(np.abs(comparison.u[:, j]).max())
        inputs.plot(t, comparison.u[:, j] / amplitude, label=f"Δ{name} / {number(amplitude)}")
    inputs.set_ylabel("fraction of step")
    inputs.set_title("input steps")
    for ax in axes[0][2:]:
        ax.set_visible(False)
    label = f"TP {' x '.join(str(r) for r in tp.ranks)}"
    styles = [dict(color="k", lw=1.2), dict(color="0.55", lw=2.4, ls=":")]
    for j, name in enumerate(comparison.outputs):
        response, error = axes[1][j], axes[2][j]
        for (ref_label, reference), style in zip(comparison.references.items(), styles):
            response.plot(t, reference[:, j], label=ref_label, **style)
            error.plot(t, comparison.tp[:, j] - reference[:, j],
                       label=f"{label} − {ref_label}", **style)
        response.plot(t, comparison.tp[:, j], color="C3", lw=1.0, ls="--", label=label)
        response.set_ylabel(f"Δ{name}")
        response.set_title(f"output {name}")
        error.set_ylabel(f"error in {name}")
        error.set_xlabel("time [s]")
    for ax in axes[1:, count:].ravel():
        ax.set_visible(False)
    for ax in axes.ravel():
        if ax.get_visible():
            ax.grid(True, lw=0.3)
            ax.legend(fontsize="x-small")
    return figure
