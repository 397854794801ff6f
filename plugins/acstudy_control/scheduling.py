"""Multilinear interpolation weights on a rectangular design grid (the gridded LPV schedule).

Design points: every combination of ``counts[k]`` evenly spaced values of scheduling parameter k
over its range, in C order (last parameter fastest). The weights of a point p are products of 1-D
hat functions: nonnegative, summing to 1, nonzero only at the corners of p's grid cell; at a
design point they select that point. K(p) = sum_i w_i(p) K_i is then the multilinear
interpolation of the design-point controllers.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence

import numpy as np


class GridSchedule:
    """Design grid over ``bounds`` (name -> (lower, upper)) with ``counts`` (name -> points >= 2)."""

    def __init__(self, bounds: Mapping[str, tuple[float, float]], counts: Mapping[str, int]):
        self.names = tuple(bounds)
        self.axes = [np.linspace(*bounds[name], int(counts[name])) for name in self.names]
        mesh = np.meshgrid(*self.axes, indexing="ij")
        self.points = np.stack([axis.ravel() for axis in mesh], axis=1)
        self.shape = tuple(len(axis) for axis in self.axes)
        self._axes = [axis.tolist() for axis in self.axes]
        self._strides = [int(np.prod(self.shape[k + 1:])) for k in range(len(self.shape))]

    @property
    def n_points(self) -> int:
        return len(self.points)

    def weights(self, p: Sequence[float]) -> np.ndarray:
        """Convex weights of the design points at ``p`` (clipped to the grid's box).

        Scalar code on purpose: it runs at every controller sample.
        """
        corners, values = [0], [1.0]
        for axis, stride, value in zip(self._axes, self._strides, p):
            v = min(max(float(value), axis[0]), axis[-1])
            k = min(bisect.bisect_right(axis, v) - 1, len(axis) - 2)
            s = (v - axis[k]) / (axis[k + 1] - axis[k])
            corners = [c + (k + j) * stride for c in corners for j in (0, 1)]
            values = [a * b for a in values for b in (1.0 - s, s)]
        w = np.zeros(self.n_points)
        w[corners] = values  # the corners of one cell are distinct
        return w
