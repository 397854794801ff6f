"""Scheduling boxes and interpolation of values sampled on rectangular grids."""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Mapping, Sequence

import numpy as np
from scipy.interpolate import NdBSpline, RegularGridInterpolator, make_interp_spline

METHODS: tuple[str, ...] = ("linear", "cubic")

_EDGE = 1e-9
"""Points this far outside the box (relative to the axis span) are taken as on its edge."""


def check_axes(axes: Mapping[str, Sequence[float]]) -> dict[str, np.ndarray]:
    """Validated copy of ``axes``: each a finite, strictly increasing 1-D grid of >= 2 points."""
    if not isinstance(axes, Mapping) or not axes:
        raise ValueError("axes must be a non-empty mapping: scheduling name -> 1-D grid")
    checked = {}
    for name, values in axes.items():
        grid = np.asarray(values, dtype=float)
        if grid.ndim != 1 or grid.size < 2:
            raise ValueError(f"axis {name!r} must be a 1-D grid of at least 2 points, "
                             f"got shape {grid.shape}")
        if not np.all(np.isfinite(grid)) or not np.all(np.diff(grid) > 0):
            raise ValueError(f"axis {name!r} must be finite and strictly increasing: {grid}")
        grid.setflags(write=False)
        checked[str(name)] = grid
    return checked


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"interpolation method must be one of {METHODS}, got {method!r}")
    return method


def as_points(axes: Mapping[str, np.ndarray], points) -> np.ndarray:
    """Points as an (k, N) array in axes order, checked against the box.

    ``points``: one point (mapping name -> value, or sequence in axes order) or an (k, N)
    array. Raises ValueError naming the parameter and its range for a point outside the box.
    """
    names = list(axes)
    if isinstance(points, Mapping):
        unknown = set(points) - set(names)
        missing = [name for name in names if name not in points]
        if unknown or missing:
            raise ValueError(f"scheduling point must name exactly {names}; "
                             f"missing {missing}, unknown {sorted(unknown)}")
        array = np.array([[float(points[name]) for name in names]])
    else:
        array = np.atleast_2d(np.asarray(points, dtype=float))
    if array.ndim != 2 or array.shape[1] != len(names):
        raise ValueError(f"scheduling points need {len(names)} values each ({names}), "
                         f"got shape {np.shape(points)}")
    for column, name in enumerate(names):
        lo, hi = axes[name][0], axes[name][-1]
        slack = _EDGE * (hi - lo)
        values = array[:, column]
        bad = ~((values >= lo - slack) & (values <= hi + slack))
        if np.any(bad):
            raise ValueError(f"scheduling parameter {name!r} = {values[bad][0]:g} is outside "
                             f"the grid range [{lo:g}, {hi:g}]")
        array[:, column] = np.clip(values, lo, hi)
    return array


class GridInterpolant:
    """Interpolates values of shape ``grid_shape + (k,)`` at points of an (npts, N) array.

    "linear": multilinear. "cubic": tensor-product not-a-knot interpolating spline; an axis with
    fewer than 4 points gets degree (points - 1) along it.
    """

    def __init__(self, axes: Sequence[np.ndarray], values: np.ndarray, method: str):
        self.method = check_method(method)
        if method == "linear":
            self._linear = RegularGridInterpolator(tuple(axes), values, method="linear",
                                                   bounds_error=False, fill_value=None)
            return
        degrees = tuple(min(3, len(axis) - 1) for axis in axes)
        coefficients, knots = np.asarray(values, dtype=float), []
        for dimension, (axis, degree) in enumerate(zip(axes, degrees)):
            spline = make_interp_spline(axis, coefficients, k=degree, axis=dimension)
            coefficients = np.moveaxis(spline.c, 0, dimension)  # BSpline keeps its axis first
            knots.append(spline.t)
        self._spline = NdBSpline(tuple(knots), coefficients, degrees)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        if self.method == "linear":
            return self._linear(points)
        return self._spline(points)


def product_weights(tables: Sequence[tuple[Sequence[float], Sequence[Sequence[float]]]],
                    values: Sequence[float]) -> np.ndarray:
    """Tensor-product weights at one point inside the box: per axis the rows of its weight
    matrix W (one row per grid point of ``axis``, a list; W an array or, faster, nested lists)
    linearly interpolated at the value, then their outer product, flattened in C order (last
    axis fastest).

    Scalar code on purpose: controllers call it at every sample (the same floating-point
    operations as the vector form W[i] + f (W[i+1] - W[i]) and the outer product). With W = I
    the weights are the multilinear (hat-function) interpolation weights of the grid points.
    """
    w = None
    for value, (axis, W) in zip(values, tables):
        i = min(max(bisect_right(axis, value) - 1, 0), len(axis) - 2)
        f = (value - axis[i]) / (axis[i + 1] - axis[i])
        lower, upper = W[i], W[i + 1]
        if isinstance(lower, np.ndarray):
            lower, upper = lower.tolist(), upper.tolist()
        row = [a + f * (b - a) for a, b in zip(lower, upper)]
        w = row if w is None else [a * b for a in w for b in row]
    return np.array(w, dtype=float)
