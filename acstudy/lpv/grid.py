"""Grid LPV model: system matrices sampled on a rectangular grid of scheduling parameters."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import control
import numpy as np

from acstudy.lpv.storage import read_checked, write_json, write_npz
from acstudy.lpv.interpolation import GridInterpolant, as_points, check_axes, check_method
from acstudy.lpv.matrices import Dimensions, SystemMatrices, split, stack

_FORMAT = 1


def _names(given: Sequence[str] | None, count: int, prefix: str, kind: str) -> tuple[str, ...]:
    names = tuple(f"{prefix}{i}" for i in range(count)) if given is None else tuple(given)
    if len(names) != count:
        raise ValueError(f"{kind}: {len(names)} names for {count} signals")
    if len(set(names)) != len(names):
        raise ValueError(f"{kind} must be unique: {names}")
    return names


class GridLPV:
    """``E(p) dx/dt = A(p) x + B(p) u + Bd(p) d``, ``y = C(p) x + D(p) u + Dd(p) d``.

    axes: scheduling name -> strictly increasing 1-D grid (order matters: it is the order of
    points given as sequences and of every grid dimension). A, B, C, D (and Bd, Dd, E) have
    shape ``grid_shape + matrix_shape`` with ``grid_shape = tuple(len(axis) for axis in axes)``.
    Bd/Dd are optional disturbance channels (Dd defaults to zeros when Bd is given); E is an
    optional descriptor matrix. method: default interpolation between grid points, "linear"
    (multilinear) or "cubic" (tensor-product spline). State coordinates must be the same at
    every grid point, or interpolating them is meaningless.
    """

    def __init__(self, axes: Mapping[str, Sequence[float]], A, B, C, D, *, Bd=None, Dd=None,
                 E=None, state_names: Sequence[str] | None = None,
                 input_names: Sequence[str] | None = None,
                 output_names: Sequence[str] | None = None,
                 disturbance_names: Sequence[str] | None = None, method: str = "linear"):
        self._axes = check_axes(axes)
        self.method = check_method(method)
        shape = self.grid_shape
        A, B, C, D = (np.asarray(M, dtype=float) for M in (A, B, C, D))
        if A.shape[:len(shape)] != shape or A.ndim != len(shape) + 2:
            raise ValueError(f"A must have shape grid_shape + (n, n) = {shape} + (n, n), "
                             f"got {A.shape}")
        n, m, q = A.shape[-1], B.shape[-1], C.shape[-2]
        if Bd is None and Dd is not None:
            raise ValueError("Dd given without Bd")
        md = 0 if Bd is None else np.shape(Bd)[-1]
        if Bd is not None and Dd is None:
            Dd = np.zeros(shape + (q, md))
        self.dims = Dimensions(n, m, q, md, E is not None)
        expected = {"A": (n, n), "B": (n, m), "C": (q, n), "D": (q, m)}
        if md:
            expected |= {"Bd": (n, md), "Dd": (q, md)}
        if E is not None:
            expected["E"] = (n, n)
        given = {"A": A, "B": B, "C": C, "D": D, "Bd": Bd, "Dd": Dd, "E": E}
        for key, block in expected.items():
            if np.shape(given[key]) != shape + block:
                raise ValueError(f"{key} must have shape {shape + block} "
                                 f"(grid {shape}, n={n}, m={m}, q={q}, md={md}), "
                                 f"got {np.shape(given[key])}")
        self._system = stack(self.dims, A, B, C, D, Bd, Dd, E)
        if not np.all(np.isfinite(self._system)):
            raise ValueError("system matrices contain non-finite values")
        self._system.setflags(write=False)
        self.state_names = _names(state_names, n, "x", "state_names")
        self.input_names = _names(input_names, m, "u", "input_names")
        self.output_names = _names(output_names, q, "y", "output_names")
        self.disturbance_names = _names(disturbance_names, md, "d", "disturbance_names")
        self._interpolants: dict[str, GridInterpolant] = {}

    # -- structure -------------------------------------------------------------------------
    @property
    def axes(self) -> dict[str, np.ndarray]:
        """Scheduling name -> grid (read-only arrays), in axes order."""
        return dict(self._axes)

    @property
    def names(self) -> tuple[str, ...]:
        """Scheduling parameter names in axes order."""
        return tuple(self._axes)

    @property
    def grid_shape(self) -> tuple[int, ...]:
        return tuple(axis.size for axis in self._axes.values())

    @property
    def bounds(self) -> dict[str, tuple[float, float]]:
        """Scheduling name -> (lower, upper) of the box."""
        return {name: (float(axis[0]), float(axis[-1])) for name, axis in self._axes.items()}

    @property
    def system_tensor(self) -> np.ndarray:
        """Stacked system matrices on the grid, ``grid_shape + (rows, cols)``.

        Layout in :mod:`acstudy.lpv.matrices`: ``[[A, B, Bd], [C, D, Dd], [E, 0, 0]]``.
        """
        return self._system

    @property
    def matrices(self) -> SystemMatrices:
        """The sampled blocks, each ``grid_shape + matrix_shape`` (read-only views)."""
        return split(self.dims, self._system)

    @property
    def A(self) -> np.ndarray:
        return self.matrices.A

    @property
    def B(self) -> np.ndarray:
        return self.matrices.B

    @property
    def C(self) -> np.ndarray:
        return self.matrices.C

    @property
    def D(self) -> np.ndarray:
        return self.matrices.D

    @property
    def Bd(self) -> np.ndarray | None:
        return self.matrices.Bd

    @property
    def Dd(self) -> np.ndarray | None:
        return self.matrices.Dd

    @property
    def E(self) -> np.ndarray | None:
        return self.matrices.E

    def grid_points(self) -> np.ndarray:
        """Every grid point, (prod(grid_shape), N), in C order over the grid indices."""
        mesh = np.meshgrid(*self._axes.values(), indexing="ij")
        return np.stack([axis.ravel() for axis in mesh], axis=1)

    # -- interpolation ---------------------------------------------------------------------
    def _interpolant(self, method: str) -> GridInterpolant:
        check_method(method)
        if method not in self._interpolants:
            values = self._system.reshape(self.grid_shape + (-1,))
            self._interpolants[method] = GridInterpolant(tuple(self._axes.values()), values,
                                                         method)
        return self._interpolants[method]

    def system_at(self, points, method: str | None = None) -> np.ndarray:
        """Stacked system matrices at points, (k, rows, cols).

        points: one point (mapping name -> value, or sequence in axes order) or a (k, N) array.
        """
        array = as_points(self._axes, points)
        values = self._interpolant(method or self.method)(array)
        return values.reshape(len(array), self.dims.rows, self.dims.cols)

    def evaluate(self, p, method: str | None = None) -> SystemMatrices:
        """Interpolated matrices at one point ``p`` (mapping name -> value, or sequence in axes
        order). ValueError outside the box, naming the parameter and the range."""
        return split(self.dims, self.system_at(p, method)[0])

    def frozen(self, p, *, disturbances: bool = False,
               method: str | None = None) -> control.StateSpace:
        """Frozen LTI system at ``p`` as a python-control StateSpace with the signal names.

        Inputs are [u, d] when ``disturbances``; a descriptor model is returned in standard
        form (:func:`acstudy.lpv.matrices.standard_form`: E^-1 A, E^-1 B for nonsingular E;
        an index-1 DAE on its differential states, the algebraic ones eliminated).
        """
        inputs = self.input_names + (self.disturbance_names if disturbances else ())
        return self.evaluate(p, method).statespace(
            disturbances=disturbances, states=self.state_names, inputs=inputs,
            outputs=self.output_names)

    def resample(self, new_axes: Mapping[str, int | Sequence[float]],
                 method: str | None = None) -> GridLPV:
        """The model interpolated onto a new grid inside the box.

        new_axes: name -> number of evenly spaced points over the box, or the grid itself;
        names not given keep their grid. method: interpolation used (default ``self.method``),
        also the new model's default.
        """
        unknown = set(new_axes) - set(self._axes)
        if unknown:
            raise ValueError(f"resample: unknown scheduling names {sorted(unknown)}; "
                             f"the model has {list(self._axes)}")
        axes = {}
        for name, axis in self._axes.items():
            given = new_axes.get(name, axis)
            if np.ndim(given) == 0:
                if int(given) != given or int(given) < 2:
                    raise ValueError(f"resample: {name!r} needs an integer >= 2 points, "
                                     f"got {given}")
                given = np.linspace(axis[0], axis[-1], int(given))
            axes[name] = given
        axes = check_axes(axes)
        method = method or self.method
        mesh = np.meshgrid(*axes.values(), indexing="ij")
        points = np.stack([a.ravel() for a in mesh], axis=1)
        shape = tuple(a.size for a in axes.values())
        S = self.system_at(points, method).reshape(shape + (self.dims.rows, self.dims.cols))
        blocks = split(self.dims, S)
        return GridLPV(axes, blocks.A, blocks.B, blocks.C, blocks.D, Bd=blocks.Bd,
                       Dd=blocks.Dd, E=blocks.E, method=method, **self.signal_names())

    def signal_names(self) -> dict[str, tuple[str, ...]]:
        """The constructor's name arguments: state_names, input_names, output_names,
        disturbance_names."""
        return {"state_names": self.state_names, "input_names": self.input_names,
                "output_names": self.output_names,
                "disturbance_names": self.disturbance_names}

    # -- storage ---------------------------------------------------------------------------
    def save(self, directory: Path) -> None:
        """Write ``grid_lpv.npz`` (axes, stacked system tensor) and ``grid_lpv.json``."""
        directory = Path(directory)
        arrays = {f"axis_{i}": axis for i, axis in enumerate(self._axes.values())}
        write_npz(directory / "grid_lpv.npz", arrays | {"system": self._system})
        write_json(directory / "grid_lpv.json", {
            "kind": "GridLPV", "format": _FORMAT, "axes": list(self._axes),
            "method": self.method, "dims": self.dims.to_json(),
            **{key: list(value) for key, value in self.signal_names().items()}})

    @classmethod
    def load(cls, directory: Path) -> GridLPV:
        """Read a model written by :meth:`save`."""
        directory = Path(directory)
        meta, arrays = read_checked(directory, "grid_lpv", "GridLPV", _FORMAT)
        axes = {name: arrays[f"axis_{i}"] for i, name in enumerate(meta["axes"])}
        dims = Dimensions(**meta["dims"])
        blocks = split(dims, arrays["system"])
        return GridLPV(axes, blocks.A, blocks.B, blocks.C, blocks.D, Bd=blocks.Bd,
                       Dd=blocks.Dd, E=blocks.E, method=meta["method"],
                       state_names=meta["state_names"], input_names=meta["input_names"],
                       output_names=meta["output_names"],
                       disturbance_names=meta["disturbance_names"])

    def __repr__(self) -> str:
        grid = " x ".join(f"{name}[{axis.size}]" for name, axis in self._axes.items())
        d = self.dims
        return (f"GridLPV({grid}; n={d.n_states}, m={d.n_inputs}, q={d.n_outputs}, "
                f"md={d.n_disturbances}{', descriptor' if d.descriptor else ''}, {self.method})")
