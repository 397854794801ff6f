"""A bank of scheduled discrete controllers and one sample of a scheduled controller over it,
compiled to C (:mod:`acstudy.codegen`).

``ControllerBank``: controllers K_i = (A_i, B_i, C_i, D_i) in continuous time (the w-plane of a
sampled-data design) sharing one state basis, each Tustin-discretized at the sample time h (the
exact inverse of the w-plane map). K(w) = sum_i w_i K_i is blended from the stacked matrices: one
matrix product per step, no solve. ``step(w, e)`` returns y_k = Cd(w) x_k + Dd(w) e_k and
advances x_{k+1} = Ad(w) x_k + Bd(w) e_k (numpy: the reference of the compiled step);
``continuous_state`` / ``set_continuous_state`` map the state to and from the w-plane (a switched
controller's reset map).

``ScheduledBank(bank, tables)``: a ``ControllerBank`` with its weight
tables (one (axis, W) pair per scheduling signal, as :func:`acstudy.lpv.product_weights`). A
grid schedule's tables have W = I (multilinear weights of the design points), a TP model's its
weighting functions.

``ScheduledStep(bank, ...)``: the whole sample of :class:`acstudy_control.bank.ScheduledController`
in one C call through preallocated buffers, from the measurements, references and the inputs
applied at the last sample:

1. anti-windup of the last sample (conditional integration, decided from the inputs the runner
   applied after the last step): z_i += h v_i unless input i was applied above its command by
   more than 1e-12 while v_i < 0, or below it while v_i > 0;
2. the reference low-pass rf = a rf + (1 - a) r and the error e = (rf - y_tracked) / scale;
3. the scheduling point p: the measured (or given) scheduling signals clipped to the box, then
   low-passed;
4. the weights w(p) from the tables (p clipped to the axes' ends; the same floating-point
   operations as ``product_weights``), the blend K(w) = sum_i w_i K_i and
   [x_{k+1}; v_k] = K(w) [x_k; e_k];
5. the command: u = u0 + s z (integral action; z before this sample's v) or u = u0 + s v.

Every operation is the one the same formula takes in Python floats, in the same order (no fused
multiply-add on x86-64), so the step reproduces the scalar code it replaced to the bit; the blend's
sums run in another order than the bank's numpy ``step``, so the two agree to round-off. The
design (axes, tables, stacked discrete controllers, filter gains, box, scales, u0) is an input of
the compiled function: a new design of the same size reuses the cached library, and a switched
controller loads another subset's bank into the same step (``load``).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import casadi as ca
import numpy as np

from acstudy.codegen import bind, compile_library
from acstudy.lpv import product_weights
from acstudy_control.weights import tustin

Tables = Sequence[tuple[Sequence[float], Sequence[Sequence[float]]]]

_INPUTS = ("y", "r", "source", "applied", "state", "axes", "W", "K", "gains", "box", "scales",
           "u0", "h")
_TOLERANCE = 1e-12  # an input counts as limited when applied beyond its command by more


def _weights(counts: tuple[int, ...], ranks: tuple[int, ...]) -> ca.Function:
    """w(p) of :func:`acstudy.lpv.product_weights` as an SX function of (p, axes, W); axes:
    the grid values, axis after axis; W: each axis' table row after row (grid point j's
    row is W_k[j, :]). p is clipped to each axis' ends first."""
    p, axes, W = (ca.SX.sym("p", len(counts)), ca.SX.sym("axes", sum(counts)),
                  ca.SX.sym("W", sum(c * r for c, r in zip(counts, ranks))))
    w, a0, w0 = None, 0, 0
    for k, (count, rank) in enumerate(zip(counts, ranks)):
        axis = [axes[a0 + j] for j in range(count)]
        table = [[W[w0 + j * rank + r] for r in range(rank)] for j in range(count)]
        a0, w0 = a0 + count, w0 + count * rank
        value = ca.fmin(ca.fmax(p[k], axis[0]), axis[-1])
        # the cell index of bisect_right(axis, value) - 1, kept in 0..count-2
        i = sum((axis[j] <= value for j in range(1, count - 1)), ca.SX(0.0))

        def pick(values):
            """values[i] (exact: one term is the value, the others are 0)."""
            return sum((ca.if_else(i == j, v, 0.0) for j, v in enumerate(values)), ca.SX(0.0))
        left, right = pick(axis[:-1]), pick(axis[1:])
        f = (value - left) / (right - left)
        lower = [pick([row[r] for row in table[:-1]]) for r in range(rank)]
        upper = [pick([row[r] for row in table[1:]]) for r in range(rank)]
        row = [a + f * (b - a) for a, b in zip(lower, upper)]
        w = row if w is None else [a * b for a in w for b in row]
    return ca.Function("acstudy_bank_weights", [p, axes, W], [ca.vertcat(*w)])


def _front(n_measured: int, tracked: tuple[int, ...], schedule: tuple[int, ...] | None,
           n_schedule: int, m: int, integral: bool) -> ca.Function:
    """Steps 1-3 and 5's z of the module doc as an SX function of (y, r, source, applied,
    filters [rf, pf], integrator [z, command, v], gains [a_r, b_r, a_p, b_p], box [lower,
    upper], scales [output, input], h) to (e, [rf, pf], z). schedule: p's positions in y, or
    None (p is ``source``)."""
    q, sym = len(tracked), ca.SX.sym
    y, r, applied, h = sym("y", n_measured), sym("r", q), sym("applied", m), sym("h")
    source = sym("source", 0 if schedule is not None else n_schedule)
    filters, integrator = sym("filters", q + n_schedule), sym("integrator", 3 * m)
    gains, box = sym("gains", 2 * q + 2 * n_schedule), sym("box", 2 * n_schedule)
    scales = sym("scales", q + m)
    z, command, v = (integrator[k * m:(k + 1) * m] for k in range(3))
    if integral:
        held = [ca.logic_or(ca.logic_and(applied[i] > command[i] + _TOLERANCE, v[i] < 0),
                            ca.logic_and(applied[i] < command[i] - _TOLERANCE, v[i] > 0))
                for i in range(m)]
        z = ca.vertcat(*[ca.if_else(held[i], z[i], z[i] + h * v[i]) for i in range(m)])
    rf = [gains[j] * filters[j] + gains[q + j] * r[j] for j in range(q)]
    e = [(rf[j] - y[i]) / scales[j] for j, i in enumerate(tracked)]
    raw = [y[i] for i in schedule] if schedule is not None else \
        [source[k] for k in range(n_schedule)]
    a, b = 2 * q, 2 * q + n_schedule
    pf = [gains[a + k] * filters[q + k]
          + gains[b + k] * ca.fmin(ca.fmax(raw[k], box[k]), box[n_schedule + k])
          for k in range(n_schedule)]
    return ca.Function("acstudy_step_front",
                       [y, r, source, applied, filters, integrator, gains, box, scales, h],
                       [ca.vertcat(*e), ca.vertcat(*rf, *pf), z])


@lru_cache(maxsize=16)
def _step_function(counts: tuple[int, ...], ranks: tuple[int, ...], n: int, n_measured: int,
                   tracked: tuple[int, ...], schedule: tuple[int, ...] | None, m: int,
                   integral: bool) -> ca.Function:
    """(u, state_next, w, e) of one sample (module doc) for a bank of prod(ranks) controllers
    of n states from len(tracked) errors to m outputs (one per plant input). state: [x (n),
    rf (tracked), pf (scheduling), z, command, v (m each)]; K: each controller's block
    [Ad Bd; Cd Dd] flattened column-major, one column per controller."""
    size, q, s = int(np.prod(ranks)), len(tracked), len(counts)
    sym = ca.MX.sym
    y, r, applied = sym("y", n_measured), sym("r", q), sym("applied", m)
    source = sym("source", 0 if schedule is not None else s)
    state = sym("state", n + q + s + 3 * m)
    axes, W = sym("axes", sum(counts)), sym("W", sum(c * r for c, r in zip(counts, ranks)))
    K = sym("K", (n + m) * (n + q), size)
    gains, box, scales, u0, h = (sym("gains", 2 * q + 2 * s), sym("box", 2 * s),
                                 sym("scales", q + m), sym("u0", m), sym("h"))
    x, filters, integrator = state[:n], state[n:n + q + s], state[n + q + s:]
    e, filters_next, z = _front(n_measured, tracked, schedule, s, m, integral)(
        y, r, source, applied, filters, integrator, gains, box, scales, h)
    w = _weights(counts, ranks)(filters_next[q:], axes, W)
    out = ca.reshape(K @ w, n + m, n + q) @ ca.vertcat(x, e)
    v, scale = out[n:], scales[q:]
    u = u0 + z * scale if integral else u0 + v * scale
    symbols = dict(y=y, r=r, source=source, applied=applied, state=state, axes=axes, W=W, K=K,
                   gains=gains, box=box, scales=scales, u0=u0, h=h)
    # expanded to scalar operations: straight-line C, about a third cheaper per call than the
    # matrix routines' loops, with the products' sums in the same order
    return ca.Function("acstudy_scheduled_step", [symbols[k] for k in _INPUTS],
                       [u, ca.vertcat(out[:n], filters_next, z, u, v), w, e],
                       list(_INPUTS), ["u", "state_next", "w", "e"]).expand()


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
        the compiled run-time step, :class:`ScheduledStep`)."""
        Ad, Bd, Cd, Dd = self.blend(w)
        e, x = np.array(e, dtype=float), self.state
        y = Cd.dot(x) + Dd.dot(e)
        self.state[:] = Ad.dot(x) + Bd.dot(e)
        return y


class ScheduledBank:
    """A ``ControllerBank`` and its weight tables (see module doc); ``weights_at(p)`` gives
    w(p) in numpy (the values the compiled step uses)."""

    def __init__(self, bank: ControllerBank, tables: Tables):
        self.bank = bank
        self.tables = [(np.asarray(axis, dtype=float).tolist(),
                        np.asarray(W, dtype=float).tolist()) for axis, W in tables]
        self.counts = tuple(len(axis) for axis, _ in self.tables)
        self.ranks = tuple(len(W[0]) for _, W in self.tables)
        if int(np.prod(self.ranks)) != bank.size:
            raise ValueError(f"the weight tables give {int(np.prod(self.ranks))} weights for "
                             f"a bank of {bank.size} controllers")
        #: the compiled step's design inputs
        self.design = dict(axes=np.concatenate([axis for axis, _ in self.tables]),
                           W=np.concatenate([np.ravel(W) for _, W in self.tables]),
                           K=bank.blocks.transpose(0, 2, 1).ravel())  # each block column-major

    def weights_at(self, p: Sequence[float]) -> np.ndarray:
        """w(p) in numpy (p clipped to the tables' axes), the values the compiled step uses."""
        return product_weights(self.tables, [min(max(float(v), axis[0]), axis[-1])
                                             for v, (axis, _) in zip(p, self.tables)])


class ScheduledStep:
    """The compiled sample of a scheduled controller over ``bank`` (see module doc).

    n_measured: length of the measurement vector; tracked / schedule: positions of the tracked
    and scheduling outputs in it (schedule None: p is written to ``source`` instead, one value
    per scheduling signal); lower, upper: the scheduling box; output_scale, input_scale:
    physical unit per design unit; reference_pole, schedule_pole: the low-passes' a per channel
    (0: none); integral: the bank gives input rates.

    Per sample: write ``measurements``, ``references`` (and ``source``), call, read ``command``
    (u), ``weights`` (w), ``error`` (e), ``schedule_point`` (the sample's filtered, clipped p)
    and ``pending`` (the next state; ``commit`` makes it the state). The inputs the runner
    applied go to ``applied``. ``state`` holds x (its first ``bank.n_states`` entries, ``x``),
    the filters' outputs (``filters``: the references', then the scheduling point's), then z,
    the command and v.
    """

    def __init__(self, bank: ScheduledBank, *, n_measured: int, tracked: Sequence[int],
                 schedule: Sequence[int] | None, lower: Sequence[float],
                 upper: Sequence[float], output_scale: Sequence[float],
                 input_scale: Sequence[float], reference_pole: Sequence[float],
                 schedule_pole: Sequence[float], integral: bool, sample_time: float):
        inner = bank.bank
        q, m, s = len(tracked), len(input_scale), len(lower)
        if (inner.n_inputs, inner.n_outputs, len(bank.counts)) != (q, m, s):
            raise ValueError(f"the bank maps {inner.n_inputs} errors to {inner.n_outputs} "
                             f"outputs on {len(bank.counts)} scheduling signals; the "
                             f"controller has {q} tracked outputs, {m} inputs and {s} "
                             "scheduling signals")
        fn = _step_function(bank.counts, bank.ranks, inner.n_states, int(n_measured),
                            tuple(int(i) for i in tracked),
                            None if schedule is None else tuple(int(i) for i in schedule),
                            m, bool(integral))
        self._fn = f = bind([fn], compile_library([fn], "acstudy_scheduled"))[fn.name()]
        self._shape = (bank.counts, bank.ranks, inner.n_states)
        ra, sa = np.asarray(reference_pole, dtype=float), np.asarray(schedule_pole, dtype=float)
        design = dict(gains=np.concatenate([ra, 1 - ra, sa, 1 - sa]),
                      box=np.concatenate([lower, upper]),
                      scales=np.concatenate([output_scale, input_scale]), h=sample_time)
        for name, value in design.items():
            f.inputs[_INPUTS.index(name)][:] = value
        (self.measurements, self.references, self.source, self.applied, self.state,
         self._u0) = (f.inputs[_INPUTS.index(k)]
                      for k in ("y", "r", "source", "applied", "state", "u0"))
        self.command, self.pending, self.weights, self.error = f.outputs
        n = inner.n_states
        self.x, self.filters = self.state[:n], self.state[n:n + q + s]
        self.schedule_point = self.pending[n + q:n + q + s]
        self._rest = slice(n + q + s, None)
        self.load(bank)

    def load(self, bank: ScheduledBank) -> None:
        """Step ``bank`` from now on (another subset's bank of the same size; the state stays)."""
        if (bank.counts, bank.ranks, bank.bank.n_states) != self._shape:
            raise ValueError("a scheduled step loads banks of one size only")
        for name, value in bank.design.items():
            self._fn.inputs[_INPUTS.index(name)][:] = value

    def reset(self, u0: Sequence[float], reference: Sequence[float],
              schedule: Sequence[float]) -> None:
        """x = 0, z = 0, the filters at ``reference`` and ``schedule`` (the clipped scheduling
        point), the command u0 and u0 applied."""
        self._u0[:] = u0
        self.x[:] = 0.0
        self.filters[:] = np.concatenate([reference, schedule])
        rest = self.state[self._rest]
        m = len(self._u0)
        rest[:m], rest[m:2 * m], rest[2 * m:] = 0.0, u0, 0.0
        self.applied[:] = u0

    def __call__(self) -> None:
        self._fn()

    def commit(self) -> None:
        self.state[:] = self.pending
