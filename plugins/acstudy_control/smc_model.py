"""The control-oriented model of controller "smc": a first-order model in the tracked outputs,
identified from the plant's linearizations at trim points and scheduled over their grid.

At trim point i (outputs y_i, inputs u_i, disturbances d_i) the full linearization's channels
from [u, d] to the tracked outputs y (square: output k paired with input k) are replaced by

    dy/dt = A_i (y - y_i) + B_i (u - u_i) + E_i (d - d_i),   B_i = -A_i G(0),  E_i = -A_i Gd(0)

with G(0), Gd(0) the DC gains of the full model from u and d: exact in steady state, so the
equivalent control of a constant reference at a trim point is that point's trim input. A_i:

- ``fit = "residence"`` (default): A_i = -diag(1 / T_k), T_k = -G'_kk(0) / G_kk(0) the mean
  residence time of the paired channel of output k (as SIMC models each PI loop); the paired
  channels' first moments are exact. B_i^-1 = G(0)^-1 diag(T) is as well conditioned as the DC
  gain (relative gain about 1.3 on the A/C).
- ``fit = "moments"``: A_i = G(0) G'(0)^-1, which matches the first moment G'(0) of every
  channel. On the A/C the cross channels' residence times differ by 50x (alpha -> pe below
  0.08 s, Nc -> SH 3-5 s), and this B_i has a relative gain of 6-9 against about 1.3 for the
  DC gain, so its inverse couples the loops more strongly.

Why this model: it is exact in steady state, keeps the dominant dynamics the sliding surfaces
act on, is strictly proper of relative degree one in y (what first-order sliding surfaces on
the tracking errors need), depends only on the transfer functions (not on the linearization's
state coordinates), and is computed in closed form. A balanced truncation to the same order is
closer at high frequency but not exact in steady state.

Between trim points the model is the multilinear interpolation of (y_i, u_i, d_i, A_i, B_i,
E_i) in the scheduling signals, clipped to the grid's box.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from acstudy_control.scheduling import cell_weights


def first_order_model(A, B, Bd, C, D, Dd, fit: str = "residence"
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_m, B_m, E_m) of the first-order model of the square system (A, B, C, D) with
    disturbance channels (Bd, Dd) (see the module docstring for ``fit``)."""
    b = np.linalg.solve(A, B)
    G0 = D - C @ b
    G1 = -C @ np.linalg.solve(A, b)
    Gd0 = Dd - C @ np.linalg.solve(A, Bd)
    if fit == "moments":
        Am = np.linalg.solve(G1.T, G0.T).T          # G0 G1^-1
    else:
        T = -np.diag(G1) / np.diag(G0)
        if not np.all(T > 0):
            raise np.linalg.LinAlgError("a paired channel has no positive residence time")
        Am = -np.diag(1.0 / T)
    return Am, -Am @ G0, -Am @ Gd0


class ScheduledModel:
    """The first-order models on the trim grid (axes: scheduling name -> grid values).

    arrays (``design_arrays`` / ``from_arrays``, for the design cache): ``y``, ``u``, ``d``
    (trim outputs / inputs / disturbances per point, C order over the grid), ``A``, ``B``,
    ``E`` (stacked model matrices), ``axis_k`` the grid values of scheduling signal k.
    """

    def __init__(self, axes: Sequence[np.ndarray], y, u, d, A, B, E):
        self.axes = [np.asarray(axis, dtype=float) for axis in axes]
        self.y, self.u, self.d = (np.asarray(v, dtype=float) for v in (y, u, d))
        self.A, self.B, self.E = (np.asarray(v, dtype=float) for v in (A, B, E))
        self._axes = [axis.tolist() for axis in self.axes]
        q, m, nd = self.y.shape[1], self.u.shape[1], self.d.shape[1]
        self._sizes = (q, m, nd, q * q, q * m, q * nd)
        self._flat = np.hstack([self.y, self.u, self.d, self.A.reshape(len(self.A), -1),
                                self.B.reshape(len(self.B), -1),
                                self.E.reshape(len(self.E), -1)])

    @property
    def lower(self) -> np.ndarray:
        return np.array([axis[0] for axis in self.axes])

    @property
    def upper(self) -> np.ndarray:
        return np.array([axis[-1] for axis in self.axes])

    def evaluate(self, p: Sequence[float]) -> tuple[np.ndarray, ...]:
        """(y*, u*, d*, A, B, E) at the scheduling point ``p`` (clipped to the box)."""
        index, w, _ = cell_weights(self._axes, p)
        row = w @ self._flat[index]
        parts, start = [], 0
        for size in self._sizes:
            parts.append(row[start:start + size])
            start += size
        q, m, nd = self._sizes[:3]
        y, u, d, A, B, E = parts
        return y, u, d, A.reshape(q, q), B.reshape(q, m), E.reshape(q, nd)

    def table(self) -> np.ndarray:
        """Per grid point (columns, C order) [y*; u*; vec(A); vec(B)], the matrices column by
        column: the scheduled model of the compiled law."""
        return np.hstack([self.y, self.u, self.A.transpose(0, 2, 1).reshape(len(self.A), -1),
                          self.B.transpose(0, 2, 1).reshape(len(self.B), -1)]).T

    def design_arrays(self) -> dict[str, np.ndarray]:
        arrays = {"y": self.y, "u": self.u, "d": self.d, "A": self.A, "B": self.B, "E": self.E}
        arrays.update({f"axis_{k}": axis for k, axis in enumerate(self.axes)})
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> ScheduledModel:
        axes = [arrays[f"axis_{k}"] for k in range(sum(key.startswith("axis_")
                                                        for key in arrays))]
        return cls(axes, *(arrays[k] for k in ("y", "u", "d", "A", "B", "E")))


def scheduled_model(trim, tracked: Sequence[str], inputs: Sequence[str],
                    disturbances: Sequence[str], fit: str = "residence") -> ScheduledModel:
    """The first-order models of ``tracked`` at every point of a trim record (a jacobian-grid
    model's ``trim``: the grid of trim-point Jacobians and the operating values there)."""
    grid = trim.model
    missing = [name for name in tracked if name not in grid.output_names]
    if missing:
        raise ValueError(f"tracked outputs {missing} are not outputs of the model (it has "
                         f"{', '.join(grid.output_names)})")
    if tuple(grid.input_names) != tuple(inputs):
        raise ValueError(f"model inputs {grid.input_names} differ from the plant inputs "
                         f"{tuple(inputs)}")
    rows = [grid.output_names.index(name) for name in tracked]
    cols = [grid.disturbance_names.index(name) for name in disturbances]
    A_, B_, E_ = [], [], []
    for k, p in enumerate(grid.grid_points()):
        s = grid.evaluate(p)
        Bd = s.Bd[:, cols] if s.Bd is not None else np.zeros((s.A.shape[0], len(cols)))
        Dd = s.Dd[np.ix_(rows, cols)] if s.Dd is not None else np.zeros((len(rows), len(cols)))
        try:
            Am, Bm, Em = first_order_model(s.A, s.B, Bd, s.C[rows], s.D[rows], Dd, fit)
        except np.linalg.LinAlgError:
            raise ValueError(f"the linearization at trim point " + ", ".join(
                f"{n} = {v:g}" for n, v in zip(grid.names, p)) + " has no first-order model "
                f"(fit {fit!r}: a singular A or DC gain, or a paired channel without a positive "
                "residence time)") from None
        A_.append(Am)
        B_.append(Bm)
        E_.append(Em)
    flat = {kind: trim.values[kind].reshape(-1, trim.values[kind].shape[-1])
            for kind in ("outputs", "inputs", "disturbances")}
    y = flat["outputs"][:, [trim.names["outputs"].index(n) for n in tracked]]
    u = flat["inputs"][:, [trim.names["inputs"].index(n) for n in inputs]]
    d = flat["disturbances"][:, [trim.names["disturbances"].index(n) for n in disturbances]]
    return ScheduledModel([np.asarray(a) for a in grid.axes.values()], y, u, d,
                          np.stack(A_), np.stack(B_), np.stack(E_))
