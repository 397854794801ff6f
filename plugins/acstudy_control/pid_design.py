"""Design of controller "pid": SIMC gains, the static decoupler and the gain schedule.

SIMC (Skogestad 2003): each loop's channel is approximated as first order plus delay by its
moments (gain g = G(0), mean residence time T = -G'(0)/G(0)); the zero-order hold adds a delay
Ts/2 and a measurement filter's lag T_f is split by the half rule (half to the delay, half to
the lag; meant for T_f below the channel's lag):
    theta = Ts/2 + T_f/2,  tau = T + T_f - theta,
    Kc = tau / (g (tau_c + theta)),  Ti = min(tau, 4 (tau_c + theta)).
Static decoupler: D = G0^-1 diag(G0) over the loops' channels, G0 their DC gain matrix at the
tuning point; the loops are then tuned on the channels of G(s) D, whose DC gain is diag(G0).
Gain schedule: the SIMC gains at each trim point of a grid model along the scheduling signal
(its other scheduling signals at the tuning point's values, clipped to the grid).
"""

from __future__ import annotations

import numpy as np

from acstudy import ControllerContext, LpvGridModel
from acstudy_control.pid_params import PidParams

#: largest |relative gain| of G0 the static decoupler accepts (beyond it G0 is near singular)
MAX_RELATIVE_GAIN = 1e6


def simc_gains(G0: float, dG0: float, sample_time: float, tau_c: float | None,
               lag: float = 0.0) -> tuple[float, float]:
    """SIMC PI gains (Kc, Ti s) from G(0) and dG/ds(0) of one channel, with a measurement
    filter of time constant ``lag`` (s) in the loop."""
    if G0 == 0:
        raise ValueError("the paired channel has zero steady-state gain")
    theta = sample_time / 2 + lag / 2
    tau = max(-dG0 / G0 + lag - theta, theta)
    tau_c = tau if tau_c is None else tau_c
    return tau / (G0 * (tau_c + theta)), min(tau, 4 * (tau_c + theta))


def _moments(A, b_column, c_row, d, E=None) -> tuple[float, float]:
    b = np.linalg.solve(A, b_column)
    G0 = -c_row @ b + d
    dG0 = -c_row @ np.linalg.solve(A, b if E is None else E @ b)
    return float(G0), float(dG0)


def channel_moments(A, B, C, D, output: int, input: int, E=None) -> tuple[float, float]:
    """G(0) and dG/ds(0) of the (output, input) channel of (A, B, C, D) (E: descriptor)."""
    return _moments(A, B[:, input], C[output], D[output, input], E)


def dc_gain(A, B, C, D, rows, cols) -> np.ndarray:
    """G(0) = D - C A^-1 B of the channels from inputs ``cols`` to outputs ``rows``."""
    return D[np.ix_(rows, cols)] - C[rows] @ np.linalg.solve(A, B[:, cols])


def static_decoupler(G0: np.ndarray) -> np.ndarray:
    """D = G0^-1 diag(G0); ValueError (naming params.decoupler) when G0 is near singular:
    a relative gain (G0 * G0^-T, independent of the signals' units) above 1e6."""
    try:
        inverse = np.linalg.inv(G0)
    except np.linalg.LinAlgError:
        inverse = np.full_like(G0, np.inf)
    relative_gains = G0 * inverse.T
    if not np.all(np.isfinite(relative_gains)) or \
            np.abs(relative_gains).max() > MAX_RELATIVE_GAIN:
        raise ValueError("params.decoupler: the DC gain matrix G0 of the loops' channels at the "
                         f"tuning point is near singular (G0 = {np.array2string(G0, precision=4)}"
                         f"; largest |relative gain| above {MAX_RELATIVE_GAIN:g}): pair the "
                         'loops otherwise or use decoupler = "none"')
    return inverse @ np.diag(np.diag(G0))


def _indices(names, wanted, what: str, key: str) -> list[int]:
    missing = [name for name in wanted if name not in names]
    if missing:
        raise ValueError(f"{key}: the model has no {what} {', '.join(map(repr, missing))} "
                         f"(it has {', '.join(names)})")
    return [list(names).index(name) for name in wanted]


def _clipped(model, point, fixed: dict[str, float] | None = None) -> dict[str, float]:
    """The point's values of the model's scheduling signals, clipped to its box."""
    values = {}
    for name, (lower, upper) in model.bounds.items():
        value = point[name] if fixed is None or name not in fixed else fixed[name]
        values[name] = min(max(float(value), lower), upper)
    return values


def _tuning_point(params: PidParams, context: ControllerContext):
    if params.tuning_point is not None:
        return context.plant.trim(params.tuning_point)
    if context.point is not None:
        return context.point
    raise ValueError("SIMC tuning at the operating point needs ControllerContext.point "
                     "(or params.tuning_point)")


def _loop_gains(params: PidParams, A, B, C, D, E, rows, cols, decoupler, sample_time):
    """(kc, ti) per loop, SIMC on (A, B, C, D) (loop j: output rows[j], inputs cols through
    the decoupler's column j) for loops without kp, else the given gains."""
    gains = []
    for j, loop in enumerate(params.loops):
        if loop.kp is not None:
            gains.append((loop.kp, loop.ti))
            continue
        if decoupler is None:
            moments = _moments(A, B[:, cols[j]], C[rows[j]], D[rows[j], cols[j]], E)
        else:
            moments = _moments(A, B[:, cols] @ decoupler[:, j], C[rows[j]],
                               D[rows[j], cols] @ decoupler[:, j], E)
        gains.append(simc_gains(*moments, sample_time, loop.tau_c, loop.measurement_filter))
    return gains


def _tracking_times(params: PidParams, ti) -> list[float]:
    return [loop.tt or (np.sqrt(t * loop.td) if loop.td > 0 else t)
            for loop, t in zip(params.loops, ti)]


def trim_grid(params: PidParams, context: ControllerContext):
    """The trim record of the schedule's model (a jacobian-grid model's ``trim``)."""
    name = params.schedule.model
    model = context.models[name]
    trim = getattr(model, "trim", None)
    if not isinstance(model, LpvGridModel) or trim is None:
        raise ValueError(f"params.schedule.model: model {name!r} carries no trim points (use "
                         "a jacobian-grid model)")
    if params.schedule.signal not in trim.model.names:
        raise ValueError(f"params.schedule.signal: {params.schedule.signal!r} is not a "
                         f"scheduling signal of model {name!r} (it has "
                         f"{', '.join(trim.model.names)})")
    return trim


def pid_design(params: PidParams, context: ControllerContext) -> dict[str, np.ndarray]:
    """Per-loop gains kc, ti (s), td (s), tt (s) at the tuning point (given, or SIMC-tuned at
    the trim of ``tuning_point`` or else at ``context.point``); with the static decoupler its
    matrix ``decoupler`` (loop inputs x loops); with a schedule ``schedule_axis`` (the trim
    grid along the signal) and ``kc_table``, ``ti_table``, ``tt_table`` (loops x grid)."""
    signals = context.signals
    rows = [signals.index("outputs", loop.output) for loop in params.loops]
    cols = [signals.index("inputs", loop.input) for loop in params.loops]
    scheduled = params.schedule is not None
    plant_tuned = any(loop.kp is None for loop in params.loops) and not scheduled
    plant_decoupler = params.decoupler == "static" and params.decoupler_model is None
    point = lin = decoupler = None
    if plant_tuned or params.decoupler == "static" or scheduled:
        point = _tuning_point(params, context)
    if plant_tuned or plant_decoupler:
        lin = context.plant.linearize(point)
    if plant_decoupler:
        decoupler = static_decoupler(dc_gain(lin.A, lin.B, lin.C, lin.D, rows, cols))
    elif params.decoupler == "static":
        model = context.models[params.decoupler_model]
        s = model.evaluate(_clipped(model, point))
        key = "params.decoupler_model"
        decoupler = static_decoupler(dc_gain(
            s.A, s.B, s.C, s.D, _indices(model.output_names, [l.output for l in params.loops],
                                         "output", key),
            _indices(model.input_names, [l.input for l in params.loops], "input", key)))
    design = {}
    if scheduled:
        trim = trim_grid(params, context)
        grid, signal = trim.model, params.schedule.signal
        key = "params.schedule.model"
        m_rows = _indices(grid.output_names, [l.output for l in params.loops], "output", key)
        m_cols = _indices(grid.input_names, [l.input for l in params.loops], "input", key)
        axis = np.asarray(grid.axes[signal], dtype=float)
        tables = []
        for value in axis:
            s = grid.evaluate(_clipped(grid, point, {signal: value}))
            tables.append(_loop_gains(params, s.A, s.B, s.C, s.D, s.E, m_rows, m_cols,
                                      decoupler, context.sample_time))
        kc_table = np.array([[k for k, _ in row] for row in tables]).T
        ti_table = np.array([[t for _, t in row] for row in tables]).T
        tt_table = np.array([_tracking_times(params, ti) for ti in ti_table.T]).T
        at = min(max(float(point[signal]), axis[0]), axis[-1])
        kc = [float(np.interp(at, axis, row)) for row in kc_table]
        ti = [float(np.interp(at, axis, row)) for row in ti_table]
        design |= {"schedule_axis": axis, "kc_table": kc_table, "ti_table": ti_table,
                   "tt_table": tt_table}
    else:
        system = (None,) * 5 if lin is None else (lin.A, lin.B, lin.C, lin.D, lin.E)
        gains = _loop_gains(params, *system, rows, cols, decoupler, context.sample_time)
        kc, ti = [k for k, _ in gains], [t for _, t in gains]
    if decoupler is not None:
        design["decoupler"] = decoupler
    return {"kc": np.array(kc), "ti": np.array(ti),
            "td": np.array([loop.td for loop in params.loops]),
            "tt": np.array(_tracking_times(params, ti))} | design
