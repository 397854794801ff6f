"""The per-sample step of a scheduled controller bank, compiled to C (:mod:`acstudy.codegen`).

``ScheduledBank(bank, tables)`` runs a :class:`~acstudy_control.bank.ControllerBank` at a
scheduling point p: the weights w(p) from tensor-product tables (one (axis, W) pair per
scheduling signal, as :func:`acstudy.lpv.product_weights`, with the same floating-point
operations, p clipped to the axes' ends), the blend K(w) = sum_i w_i K_i and
[x_{k+1}; y_k] = K(w) [x_k; e_k], in one C call through preallocated buffers. A grid schedule's
tables have W = I (multilinear weights of the design points), a TP model's its weighting
functions. The sums run in another order than the bank's numpy ``step`` (``w.dot`` and four
BLAS products), so the two agree to round-off.

The design (axes, tables, the stacked discrete controllers) is an input of the compiled
function, so a new design of the same size reuses the cached library.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import lru_cache

import casadi as ca
import numpy as np

from acstudy.codegen import bind, compile_library
from acstudy.lpv import product_weights
from acstudy_control.bank import ControllerBank

Tables = Sequence[tuple[Sequence[float], Sequence[Sequence[float]]]]

_INPUTS = ("p", "e", "x", "axes", "W", "K")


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


@lru_cache(maxsize=16)
def _step_function(counts: tuple[int, ...], ranks: tuple[int, ...], n: int, m: int,
                   q: int) -> ca.Function:
    """(y, x_next, w) at (p, e, x) for a bank of prod(ranks) controllers of n states, m inputs
    (the error), q outputs; K: each controller's block [Ad Bd; Cd Dd] flattened column-major,
    one column per controller."""
    size = int(np.prod(ranks))
    sym = ca.MX.sym
    p, e, x = sym("p", len(counts)), sym("e", m), sym("x", n)
    axes, W = sym("axes", sum(counts)), sym("W", sum(c * r for c, r in zip(counts, ranks)))
    K = sym("K", (n + q) * (n + m), size)
    w = _weights(counts, ranks)(p, axes, W)
    z = ca.reshape(K @ w, n + q, n + m) @ ca.vertcat(x, e)
    return ca.Function("acstudy_bank_step", [p, e, x, axes, W, K], [z[n:], z[:n], w],
                       list(_INPUTS), ["y", "x_next", "w"])


class ScheduledBank:
    """A ``ControllerBank`` scheduled by weight tables, its step compiled (see module doc).

    ``step(p, e)`` returns y (the output buffer: read it before the next step) and advances
    the bank's state; ``weights`` are the last step's w (a buffer too); ``weights_at(p)``
    gives them in numpy (the same values). The bank's ``state`` is the compiled function's
    state buffer, so ``bank.reset``, ``continuous_state`` and ``set_continuous_state`` act on
    the compiled step's state."""

    def __init__(self, bank: ControllerBank, tables: Tables):
        self.bank = bank
        self.tables = [(np.asarray(axis, dtype=float).tolist(),
                        np.asarray(W, dtype=float).tolist()) for axis, W in tables]
        counts = tuple(len(axis) for axis, _ in self.tables)
        ranks = tuple(len(W[0]) for _, W in self.tables)
        if int(np.prod(ranks)) != bank.size:
            raise ValueError(f"the weight tables give {int(np.prod(ranks))} weights for a "
                             f"bank of {bank.size} controllers")
        fn = _step_function(counts, ranks, bank.n_states, bank.n_inputs, bank.n_outputs)
        self._fn = f = bind([fn], compile_library([fn], "acstudy_bank"))[fn.name()]
        design = dict(axes=np.concatenate([axis for axis, _ in self.tables]),
                      W=np.concatenate([np.ravel(W) for _, W in self.tables]),
                      K=bank.blocks.transpose(0, 2, 1).ravel())  # each block column-major
        for name, value in design.items():
            f.inputs[_INPUTS.index(name)][:] = value
        self._p, self._e, x = (f.inputs[_INPUTS.index(k)] for k in ("p", "e", "x"))
        x[:] = bank.state
        bank.state = x
        self._y, self._x_next, self.weights = f.outputs

    def weights_at(self, p: Sequence[float]) -> np.ndarray:
        """w(p) in numpy (p clipped to the tables' axes), the values the compiled step uses."""
        return product_weights(self.tables, [min(max(float(v), axis[0]), axis[-1])
                                             for v, (axis, _) in zip(p, self.tables)])

    def step(self, p: Sequence[float], e: Sequence[float]) -> np.ndarray:
        self._p[:] = p
        self._e[:] = e
        self._fn()
        self.bank.state[:] = self._x_next
        return self._y
