"""Multilinear interpolation weights on a rectangular design grid (the gridded LPV schedule).

Design points: every combination of ``counts[k]`` evenly spaced values of scheduling parameter k
over its range, in C order (last parameter fastest). The weights of a point p are products of 1-D
hat functions: nonnegative, summing to 1, nonzero only at the corners of p's grid cell; at a
design point they select that point. K(p) = sum_i w_i(p) K_i is then the multilinear
interpolation of the design-point controllers.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Mapping, Sequence

import casadi as ca
import numpy as np

from acstudy.lpv import TPModel, product_weights


class GridSchedule:
    """Design grid over ``bounds`` (name -> (lower, upper)) with ``counts`` (name -> points >= 2)."""

    def __init__(self, bounds: Mapping[str, tuple[float, float]], counts: Mapping[str, int]):
        self.names = tuple(bounds)
        self.axes = [np.linspace(*bounds[name], int(counts[name])) for name in self.names]
        mesh = np.meshgrid(*self.axes, indexing="ij")
        self.points = np.stack([axis.ravel() for axis in mesh], axis=1)
        #: the weight tables of :func:`acstudy.lpv.product_weights` (W = I along each axis)
        self.tables = [(axis.tolist(), np.eye(len(axis)).tolist()) for axis in self.axes]

    @property
    def n_points(self) -> int:
        return len(self.points)

    def cell_centres(self) -> np.ndarray:
        """The centres of the grid's cells, one row each (C order)."""
        return cell_centres(self.axes)

    def weights(self, p: Sequence[float]) -> np.ndarray:
        """Convex weights of the design points at ``p`` (clipped to the grid's box)."""
        return product_weights(self.tables, [min(max(float(v), axis[0]), axis[-1])
                                             for v, (axis, _) in zip(p, self.tables)])


def cell_centres(axes: Sequence[Sequence[float]]) -> np.ndarray:
    """The centres of the cells of the rectangular grid on ``axes``, one row each (C order)."""
    mids = np.meshgrid(*[(np.asarray(a)[1:] + np.asarray(a)[:-1]) / 2 for a in axes],
                       indexing="ij")
    return np.stack([m.ravel() for m in mids], axis=1)


def weight_tables(schedule: GridSchedule | TPModel
                  ) -> list[tuple[list[float], list[list[float]]]]:
    """The (axis, W) tables of :func:`acstudy.lpv.product_weights` giving ``schedule.weights``:
    a design grid's (W = I) or a TP model's weighting functions on its grid."""
    if isinstance(schedule, GridSchedule):
        return schedule.tables
    if isinstance(schedule, TPModel):
        return [(schedule.source.axes[name].tolist(), W.tolist())
                for name, W in schedule.weight_matrices.items()]
    raise ValueError(f"no weight tables for a {type(schedule).__name__} schedule: a scheduled "
                     "bank runs on a design grid or a TP model (tp-polytope)")


def cell_weights(axes: Sequence[Sequence[float]], p: Sequence[float]
                 ) -> tuple[list[int], np.ndarray, np.ndarray]:
    """Multilinear interpolation on a grid (axes: lists of grid values) at ``p``, clipped to the
    box: the flat indices (C order, last axis fastest) of the 2^k corners of p's cell, their
    weights w and the weights' derivatives dw/dp (k x 2^k, 1/unit of p; zero where p is
    clipped)."""
    index, weights, slopes = [0], [1.0], [[] for _ in axes]
    for k, (axis, value) in enumerate(zip(axes, np.asarray(p, dtype=float).tolist())):
        i = min(max(bisect_right(axis, value) - 1, 0), len(axis) - 2)
        width = axis[i + 1] - axis[i]
        inside = axis[0] <= value <= axis[-1]
        f = min(max((value - axis[i]) / width, 0.0), 1.0)
        dot = 1.0 / width if inside else 0.0
        index = [j * len(axis) + i + c for j in index for c in (0, 1)]
        pair, dpair = (1.0 - f, f), (-dot, dot)
        for row in slopes[:k]:
            row[:] = [r * a for r in row for a in pair]
        slopes[k] = [w * a for w in weights for a in dpair]
        weights = [w * a for w in weights for a in pair]
    return index, np.array(weights), np.array(slopes)


def grid_weights(axes: Sequence[ca.SX], p: ca.SX) -> ca.SX:
    """The weights of every grid point (C order, last axis fastest) at ``p`` as a CasADi
    expression: :func:`cell_weights` spread over the whole grid (zero outside p's cell), so
    that compiled code needs no index look-up. axes: column vectors of grid values (symbols or
    numbers); p clipped to the box, so the weights' slopes vanish outside it."""
    weights = ca.SX.ones(1, 1)
    for k, axis in enumerate(axes):
        count = axis.numel()
        v = ca.fmin(ca.fmax(p[k], axis[0]), axis[count - 1])
        hats = []
        for j in range(count):
            hat = ca.SX(0.0)
            if j > 0:      # p in the cell on the left: the fraction f of that cell
                upper = v <= axis[j] if j == count - 1 else v < axis[j]
                hat += ca.if_else((axis[j - 1] <= v) * upper,
                                  (v - axis[j - 1]) / (axis[j] - axis[j - 1]), 0.0)
            if j < count - 1:  # p in the cell on the right: 1 - f
                hat += ca.if_else((axis[j] <= v) * (v < axis[j + 1]),
                                  1.0 - (v - axis[j]) / (axis[j + 1] - axis[j]), 0.0)
            hats.append(hat)
        weights = ca.vertcat(*[w * h for w in ca.vertsplit(weights) for h in hats])
    return weights


def cell_function(counts: tuple[int, ...]) -> ca.Function:
    """At p (axes: the grid values, concatenated): the flat indices of the 2^k corners of p's
    grid cell, their weights and the weights' slopes in p (2^k x k), as
    :func:`cell_weights` (the indices as numbers), as a CasADi function for compiled code."""
    p, axes = ca.SX.sym("p", len(counts)), ca.SX.sym("axes", sum(counts))
    bounds = np.cumsum((0,) + counts)
    index, weights, slopes = [ca.SX(0.0)], [ca.SX(1.0)], [[] for _ in counts]
    for k, (lo, hi) in enumerate(zip(bounds[:-1], bounds[1:])):
        axis, value, count = axes[int(lo):int(hi)], p[k], int(hi - lo)
        i = sum((axis[j] <= value for j in range(1, count - 1)), ca.SX(0.0))
        pick = lambda j0: sum((ca.if_else(i == j - j0, axis[j], 0.0)  # noqa: E731
                               for j in range(count)), ca.SX(0.0))
        left, right = pick(0), pick(1)
        width = right - left
        f = ca.fmin(ca.fmax((value - left) / width, 0.0), 1.0)
        dot = (axis[0] <= value) * (value <= axis[count - 1]) / width
        index = [j * count + i + c for j in index for c in (0, 1)]
        pair, dpair = (1.0 - f, f), (-dot, dot)
        for row in slopes[:k]:
            row[:] = [r * a for r in row for a in pair]
        slopes[k] = [w * a for w in weights for a in dpair]
        weights = [w * a for w in weights for a in pair]
    return ca.Function("acstudy_cell", [p, axes],
                       [ca.vertcat(*index), ca.vertcat(*weights),
                        ca.horzcat(*[ca.vertcat(*row) for row in slopes])])
