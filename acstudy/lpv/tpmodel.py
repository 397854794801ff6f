"""Tensor-product (TP) polytopic model of a grid LPV model, and the TP model transformation.

``S(p) = sum_r w_r(p) S_r`` with vertex systems S_r and weights that are products of 1-D
weighting functions, ``w_r(p) = prod_n w_{n, i_n}(p_n)``. Vertex r is the rank index tuple
``(i_1, ..., i_N)`` in C (row-major) order: ``r = numpy.ravel_multi_index((i_1, ..., i_N),
ranks)``, the last parameter varying fastest.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import control
import numpy as np

from acstudy.lpv.storage import read_checked, write_json, write_npz
from acstudy.lpv.grid import GridLPV
from acstudy.lpv.hosvd import mode_product, mode_svd, ones_constrained_basis, truncation_rank
from acstudy.lpv.hulls import HULLS, weighting_matrix
from acstudy.lpv.interpolation import as_points, product_weights
from acstudy.lpv.matrices import Dimensions, SystemMatrices, split

_FORMAT = 1


@dataclass(frozen=True)
class TPError:
    """Spectral-norm errors ``||S_tp(p) - S_grid(p)||_2`` of the stacked system matrix
    ([A B; C D], plus the Bd/Dd/E blocks when present), in the coordinates of the
    transformation (scaled when a scaling was given).

    grid_*: over every grid point; random_*: over ``n_random`` uniform random points of the
    box; scale: the largest ``||S_grid||_2`` over the grid (divide by it for relative errors).
    """

    grid_max: float
    grid_mean: float
    random_max: float
    random_mean: float
    scale: float
    n_random: int

    def relative(self) -> dict[str, float]:
        """The four errors divided by ``scale``."""
        return {key: getattr(self, key) / self.scale
                for key in ("grid_max", "grid_mean", "random_max", "random_mean")}


class TPModel:
    """TP polytopic model: vertex systems and 1-D weighting functions sampled on the grid.

    source: the grid model it approximates; core: vertex tensor, ``ranks + (rows, cols)``
    in the stacked layout of :mod:`acstudy.lpv.matrices` (physical units);
    weight_matrices: name -> (grid size, rank) weighting functions at the grid points;
    singular_values: name -> raw singular values of the mode-n unfolding; hull: the hull type;
    added_vertex: name -> whether a weighting function was added along it to reach the
    constant function (convex hulls only); row_scale, col_scale: the diagonal scaling the
    transformation worked in (``S_scaled = diag(row_scale) S diag(col_scale)``).
    Off the grid each weighting function is interpolated linearly (keeps SN and NN).
    """

    def __init__(self, source: GridLPV, core: np.ndarray,
                 weight_matrices: Mapping[str, np.ndarray],
                 singular_values: Mapping[str, np.ndarray], hull: str,
                 added_vertex: Mapping[str, bool], row_scale: np.ndarray | None = None,
                 col_scale: np.ndarray | None = None):
        if hull not in HULLS:
            raise ValueError(f"hull must be one of {HULLS}, got {hull!r}")
        if list(weight_matrices) != list(source.names):
            raise ValueError(f"weight matrices {list(weight_matrices)} do not match the "
                             f"scheduling parameters {list(source.names)}")
        self.source = source
        self._axes = source.axes
        self._box = [(float(a[0]), float(a[-1])) for a in self._axes.values()]
        self.hull = hull
        self.weight_matrices = {name: np.asarray(W, dtype=float)
                                for name, W in weight_matrices.items()}
        self.ranks = tuple(W.shape[1] for W in self.weight_matrices.values())
        self._axis_tables = [(self._axes[name].tolist(), W.tolist())
                             for name, W in self.weight_matrices.items()]
        dims = source.dims
        core = np.asarray(core, dtype=float)
        if core.shape != self.ranks + (dims.rows, dims.cols):
            raise ValueError(f"core shape {core.shape} != ranks {self.ranks} + "
                             f"{(dims.rows, dims.cols)}")
        for (name, W), size in zip(self.weight_matrices.items(), source.grid_shape):
            if W.shape[0] != size:
                raise ValueError(f"weights along {name!r} have {W.shape[0]} rows for "
                                 f"{size} grid points")
        self.core = core
        self.core.setflags(write=False)
        self.singular_values = {name: np.asarray(singular_values[name], dtype=float)
                                for name in source.names}
        self.added_vertex = {name: bool(added_vertex[name]) for name in source.names}
        self.row_scale = np.ones(dims.rows) if row_scale is None else np.asarray(row_scale)
        self.col_scale = np.ones(dims.cols) if col_scale is None else np.asarray(col_scale)

    # -- structure -------------------------------------------------------------------------
    @property
    def axes(self) -> dict[str, np.ndarray]:
        return self.source.axes

    @property
    def names(self) -> tuple[str, ...]:
        return self.source.names

    @property
    def dims(self) -> Dimensions:
        return self.source.dims

    @property
    def n_vertices(self) -> int:
        return int(np.prod(self.ranks))

    @property
    def convex(self) -> bool:
        """True for the convex hull types: weights are NN and SN everywhere in the box."""
        return self.hull != "hosvd"

    def vertex_index(self, r: int) -> tuple[int, ...]:
        """Rank index tuple (i_1, ..., i_N) of vertex r (C order)."""
        return tuple(int(i) for i in np.unravel_index(r, self.ranks))

    @property
    def vertices(self) -> list[SystemMatrices]:
        """Vertex systems in C order over the rank index tuple; each unpacks as (A, B, C, D)."""
        flat = self.core.reshape(self.n_vertices, self.dims.rows, self.dims.cols)
        return [split(self.dims, S) for S in flat]

    def vertex_systems(self, *, disturbances: bool = False) -> list[control.StateSpace]:
        """Vertex systems as python-control StateSpace (inputs [u, d] when ``disturbances``)."""
        g = self.source
        inputs = g.input_names + (g.disturbance_names if disturbances else ())
        return [vertex.statespace(disturbances=disturbances, states=g.state_names,
                                  inputs=inputs, outputs=g.output_names)
                for vertex in self.vertices]

    # -- weights and evaluation ------------------------------------------------------------
    def axis_weights(self, name: str, values) -> np.ndarray:
        """Weighting functions along ``name`` at ``values``: (len(values), rank)."""
        if name not in self.weight_matrices:
            raise KeyError(f"no scheduling parameter {name!r}; the model has {self.names}")
        axis = self._axes[name]
        points = as_points({name: axis}, np.reshape(np.asarray(values, dtype=float), (-1, 1)))
        return _interpolate_rows(axis, self.weight_matrices[name], points[:, 0])

    def weights(self, p) -> np.ndarray:
        """Vertex weights at one point p (mapping or sequence in axes order): (n_vertices,).

        Called at every controller sample: a point inside the box takes a scalar fast path."""
        values = [float(v) for v in p] if not isinstance(p, Mapping) else None
        if values is None or len(values) != len(self._axes) or not all(
                lo <= v <= hi for v, (lo, hi) in zip(values, self._box)):
            values = as_points(self._axes, p)[0].tolist()
        return product_weights(self._axis_tables, values)

    def system_at(self, p) -> np.ndarray:
        """Stacked ``sum_r w_r(p) S_r`` at one point, (rows, cols)."""
        flat = self.core.reshape(self.n_vertices, -1)
        return (self.weights(p) @ flat).reshape(self.dims.rows, self.dims.cols)

    def evaluate(self, p) -> SystemMatrices:
        """``sum_r w_r(p) S_r`` at one point; unpacks as (A, B, C, D)."""
        return split(self.dims, self.system_at(p))

    def _reconstruct_grid(self) -> np.ndarray:
        tensor = self.core
        for mode, W in enumerate(self.weight_matrices.values()):
            tensor = mode_product(tensor, W, mode)
        return tensor

    def error(self, n_random: int = 200, seed: int = 0) -> TPError:
        """Max and mean 2-norm error against the grid model (see :class:`TPError`)."""
        scale = np.multiply.outer(self.row_scale, self.col_scale)
        grid = self.source.system_tensor.reshape(-1, self.dims.rows, self.dims.cols) * scale
        tp = self._reconstruct_grid().reshape(grid.shape) * scale
        grid_errors = np.linalg.norm(tp - grid, ord=2, axis=(1, 2))
        rng = np.random.default_rng(seed)
        lows, highs = zip(*self.source.bounds.values())
        points = rng.uniform(lows, highs, size=(n_random, len(lows)))
        random_errors = np.array([
            np.linalg.norm(scale * (self.system_at(point) - self.source.system_at(point)[0]), 2)
            for point in points])
        return TPError(grid_max=float(grid_errors.max()), grid_mean=float(grid_errors.mean()),
                       random_max=float(random_errors.max(initial=0.0)),
                       random_mean=float(random_errors.mean()) if n_random else 0.0,
                       scale=float(np.linalg.norm(grid, ord=2, axis=(1, 2)).max()),
                       n_random=n_random)

    # -- storage ---------------------------------------------------------------------------
    def save(self, directory: Path) -> None:
        """Write ``tp_model.npz`` + ``tp_model.json``, and the source grid into ``source/``."""
        directory = Path(directory)
        self.source.save(directory / "source")
        arrays = {"core": self.core, "row_scale": self.row_scale, "col_scale": self.col_scale}
        for i, name in enumerate(self.names):
            arrays[f"weights_{i}"] = self.weight_matrices[name]
            arrays[f"singular_values_{i}"] = self.singular_values[name]
        write_npz(directory / "tp_model.npz", arrays)
        write_json(directory / "tp_model.json", {
            "kind": "TPModel", "format": _FORMAT, "hull": self.hull, "axes": list(self.names),
            "ranks": list(self.ranks), "added_vertex": self.added_vertex})

    @classmethod
    def load(cls, directory: Path) -> TPModel:
        """Read a model written by :meth:`save`."""
        directory = Path(directory)
        meta, arrays = read_checked(directory, "tp_model", "TPModel", _FORMAT)
        names = meta["axes"]
        return TPModel(GridLPV.load(directory / "source"), arrays["core"],
                       {name: arrays[f"weights_{i}"] for i, name in enumerate(names)},
                       {name: arrays[f"singular_values_{i}"] for i, name in enumerate(names)},
                       meta["hull"], meta["added_vertex"], arrays["row_scale"],
                       arrays["col_scale"])

    def __repr__(self) -> str:
        ranks = " x ".join(f"{name}[{r}]" for name, r in zip(self.names, self.ranks))
        return f"TPModel({ranks} = {self.n_vertices} vertices, hull={self.hull!r})"


def _interpolate_rows(axis: np.ndarray, W: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Rows of W (one per grid point of ``axis``) linearly interpolated at ``values`` (in the
    box): (len(values), W.shape[1])."""
    i = np.clip(np.searchsorted(axis, values, side="right") - 1, 0, len(axis) - 2)
    f = ((values - axis[i]) / (axis[i + 1] - axis[i]))[:, None]
    return (1.0 - f) * W[i] + f * W[i + 1]


def _scales(grid: GridLPV, scaling: Mapping[str, float] | None) -> tuple[np.ndarray, np.ndarray]:
    """Row and column scale vectors of the stacked matrix from typical signal magnitudes."""
    scaling = dict(scaling or {})
    known = set(grid.state_names + grid.input_names + grid.output_names
                + grid.disturbance_names)
    unknown = set(scaling) - known
    if unknown:
        raise ValueError(f"scaling names {sorted(unknown)} are not signals of the model "
                         f"(states, inputs, outputs, disturbances: {sorted(known)})")
    for name, value in scaling.items():
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"scaling for {name!r} must be a positive magnitude, got {value}")

    def magnitudes(names):
        return np.array([float(scaling.get(name, 1.0)) for name in names])

    states = magnitudes(grid.state_names)
    rows = [1.0 / states, 1.0 / magnitudes(grid.output_names)]
    if grid.dims.descriptor:
        rows.append(1.0 / states)
    cols = [states, magnitudes(grid.input_names), magnitudes(grid.disturbance_names)]
    return np.concatenate(rows), np.concatenate(cols)


def _check_ranks(grid: GridLPV, ranks) -> list[int] | None:
    if ranks is None:
        return None
    if isinstance(ranks, Mapping):
        missing = [name for name in grid.names if name not in ranks]
        if missing or set(ranks) - set(grid.names):
            raise ValueError(f"ranks must name exactly {list(grid.names)}, got {list(ranks)}")
        ranks = [ranks[name] for name in grid.names]
    ranks = list(ranks)
    if len(ranks) != len(grid.names):
        raise ValueError(f"ranks needs one entry per scheduling parameter {list(grid.names)}, "
                         f"got {ranks}")
    for rank, name, size in zip(ranks, grid.names, grid.grid_shape):
        if int(rank) != rank or not 1 <= rank <= size:
            raise ValueError(f"rank along {name!r} must be an integer in [1, {size}] "
                             f"(its grid size), got {rank}")
    return [int(rank) for rank in ranks]


def tp_transform(grid: GridLPV, ranks: Sequence[int] | Mapping[str, int] | None = None,
                 tol: float = 1e-10, hull: str = "snnn", *, keep_ranks: bool = False,
                 scaling: Mapping[str, float] | None = None) -> TPModel:
    """TP model transformation of a grid LPV model (HOSVD per parameter + hull manipulation).

    grid: the model sampled on a (dense) grid: tensor ``I_1 x ... x I_N x rows x cols``.
    ranks: weighting functions kept per parameter (sequence in axes order or name -> rank);
    None keeps the singular values above ``tol`` times the largest of that unfolding.
    hull: "hosvd", "snnn", "ino", "rno", "cno" or "mvs" (see :mod:`acstudy.lpv.hulls`).
    keep_ranks: for the convex hulls, use along each parameter the best rank-r basis that
    contains the constant function (no vertex is added; truncation error may grow slightly);
    otherwise, when the constant function is not in the retained span, one weighting function
    is added along that parameter (warned, and recorded in ``added_vertex``).
    scaling: typical magnitude per signal name (states, inputs, outputs, disturbances;
    default 1): the decomposition works on ``S~ = diag(1/sx, 1/sy) S diag(sx, su, sd)`` so that
    entries of different units weigh alike; the vertices are returned in the original units.
    """
    if hull not in HULLS:
        raise ValueError(f"hull must be one of {HULLS}, got {hull!r}")
    ranks = _check_ranks(grid, ranks)
    row_scale, col_scale = _scales(grid, scaling)
    tensor = grid.system_tensor * np.multiply.outer(row_scale, col_scale)
    weights, singular_values, added = {}, {}, {}
    for mode, name in enumerate(grid.names):
        U, s = mode_svd(tensor, mode)
        rank = truncation_rank(s, tol) if ranks is None else ranks[mode]
        if keep_ranks and hull != "hosvd":
            basis = ones_constrained_basis(tensor, mode, rank)
        else:
            basis = U[:, :rank]
        weights[name], added[name] = weighting_matrix(basis, hull)
        singular_values[name] = s
        if added[name]:
            warnings.warn(f"tp_transform: the constant function is not in the span of the "
                          f"{rank} kept weighting functions along {name!r}; added one "
                          f"(now {rank + 1} along {name!r}; keep_ranks=True avoids this)",
                          stacklevel=2)
    core = tensor
    for mode, W in enumerate(weights.values()):
        core = mode_product(core, np.linalg.pinv(W), mode)
    core = core / np.multiply.outer(row_scale, col_scale)
    return TPModel(grid, core, weights, singular_values, hull, added, row_scale, col_scale)
