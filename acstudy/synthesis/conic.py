"""Affine matrix expressions in decision variables, and LMI problems built from them for Clarabel
(or SCS) directly, without cvxpy's canonicalization.

An :class:`Affine` is ``C + sum_b sum_k x_bk G_bk``: a constant matrix C and, per variable block
b (a symmetric n x n matrix, parametrized by its upper triangle as cvxpy does, or a scalar),
the coefficient matrices G_bk of its scalars. Sums, products with constant matrices,
transposes and block matrices act on C and every G_bk at once (numpy broadcasting), so the
coefficients of an LMI are its problem data: a PSD constraint ``M(x) >= 0`` is the rows
``svec(M(x)) = svec(C) + sum x_k svec(G_k)`` of a PSD-triangle cone (upper triangle, column by
column, off-diagonal entries times sqrt(2), Clarabel's convention). On the LMIs of the LPV
designs this takes a fraction of a second where cvxpy's compilation took tens of seconds, and
gives the solver the same problem up to the order of its variables and rows.

:class:`Problem` has the part of ``cvxpy.Problem``'s interface that
:func:`acstudy.synthesis.lmi.solve` uses (``solve(solver=..., **options)``, ``status`` with
cvxpy's status names, ``violation()``), and sets the values every expression reads.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from types import MappingProxyType

import cvxpy as cp
import numpy as np
import scipy.sparse as sparse

_SQRT2 = np.sqrt(2.0)


class Space:
    """The decision variables of one problem family and their values at the last solution."""

    def __init__(self) -> None:
        self.sizes: list[int] = []
        self.values: dict[int, np.ndarray] = {}

    def _block(self, size: int) -> int:
        self.sizes.append(size)
        return len(self.sizes) - 1

    def symmetric(self, n: int) -> Affine:
        """A symmetric n x n variable (n (n + 1) / 2 scalars)."""
        rows, cols = np.triu_indices(n)
        basis = np.zeros((len(rows), n, n))
        k = np.arange(len(rows))
        basis[k, rows, cols] = 1.0
        basis[k, cols, rows] = 1.0
        return Affine(self, np.zeros((n, n)), {self._block(len(rows)): basis})

    def scalar(self) -> Affine:
        return Affine(self, np.zeros(()), {self._block(1): np.ones(1)})

    @staticmethod
    def trace(M: Affine) -> Affine:
        return M.trace()


class Affine:
    """``const + sum_b tensordot(x_b, terms[b], 1)`` over the blocks b of ``space``."""

    __array_ufunc__ = None  # numpy defers to the reflected operators below

    def __init__(self, space: Space, const: np.ndarray, terms: dict[int, np.ndarray]) -> None:
        self.space, self.const, self.terms = space, np.asarray(const, dtype=float), terms

    @property
    def shape(self) -> tuple[int, ...]:
        return self.const.shape

    def _map(self, f) -> Affine:
        return Affine(self.space, f(self.const), {b: f(G) for b, G in self.terms.items()})

    def __add__(self, other) -> Affine:
        if isinstance(other, Affine):
            terms = dict(self.terms)
            for b, G in other.terms.items():
                terms[b] = terms[b] + G if b in terms else G
            return Affine(self.space, self.const + other.const, terms)
        return Affine(self.space, self.const + np.asarray(other, dtype=float), self.terms)

    __radd__ = __add__

    def __neg__(self) -> Affine:
        return self._map(np.negative)

    def __sub__(self, other) -> Affine:
        return self + (-other)

    def __rsub__(self, other) -> Affine:
        return (-self) + other

    def __mul__(self, other) -> Affine:
        if isinstance(other, Affine):
            raise TypeError("a product of two affine expressions is not affine")
        other = np.asarray(other, dtype=float)
        if self.shape == () and other.shape != ():  # scalar expression times a matrix
            return Affine(self.space, self.const * other,
                          {b: G.reshape(G.shape + (1,) * other.ndim) * other
                           for b, G in self.terms.items()})
        return self._map(lambda M: M * other)

    __rmul__ = __mul__

    def __truediv__(self, other: float) -> Affine:
        return self._map(lambda M: M / float(other))

    def __matmul__(self, other: np.ndarray) -> Affine:
        return self._map(lambda M: M @ other)

    def __rmatmul__(self, other: np.ndarray) -> Affine:
        return self._map(lambda M: other @ M)

    @property
    def T(self) -> Affine:
        return self._map(lambda M: np.swapaxes(M, -1, -2))

    def trace(self) -> Affine:
        return self._map(lambda M: np.trace(M, axis1=-2, axis2=-1))

    def __le__(self, other) -> NonNegative:
        return NonNegative(other - self)

    def __ge__(self, other) -> NonNegative:
        return NonNegative(self - other)

    @property
    def value(self) -> np.ndarray:
        """The expression at the space's last solution."""
        out = self.const.copy()
        for b, G in self.terms.items():
            out = out + np.tensordot(self.space.values[b], G, axes=1)
        return out


def bmat(blocks: Sequence[Sequence[Affine | np.ndarray]]) -> Affine:
    """The block matrix of affine expressions and constant matrices."""
    space = next(b.space for row in blocks for b in row if isinstance(b, Affine))
    items = [[b if isinstance(b, Affine) else Affine(space, np.asarray(b, float), {})
              for b in row] for row in blocks]
    heights = [row[0].shape[0] for row in items]
    widths = [b.shape[1] for b in items[0]]
    rows, cols = np.cumsum([0, *heights]), np.cumsum([0, *widths])
    const = np.zeros((rows[-1], cols[-1]))
    terms: dict[int, np.ndarray] = {}
    for i, j in itertools.product(range(len(heights)), range(len(widths))):
        block = items[i][j]
        const[rows[i]:rows[i + 1], cols[j]:cols[j + 1]] = block.const
        for b, G in block.terms.items():
            if b not in terms:
                terms[b] = np.zeros((G.shape[0], rows[-1], cols[-1]))
            terms[b][:, rows[i]:rows[i + 1], cols[j]:cols[j + 1]] += G
    return Affine(space, const, terms)


class PSD:
    """``matrix >= 0`` (positive semidefinite; the matrix is symmetrized)."""

    def __init__(self, matrix: Affine) -> None:
        self.expr = (matrix + matrix.T) / 2

    @property
    def size(self) -> int:
        n = self.expr.shape[0]
        return n * (n + 1) // 2

    def rows(self) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        """svec of the constant and of every coefficient matrix."""
        n = self.expr.shape[0]
        rows, cols = np.triu_indices(n)
        order = np.lexsort((rows, cols))  # column by column
        rows, cols = rows[order], cols[order]
        scale = np.where(rows == cols, 1.0, _SQRT2)
        return (self.expr.const[rows, cols] * scale,
                {b: G[:, rows, cols] * scale for b, G in self.expr.terms.items()})

    def violation(self) -> float:
        """max(0, -lambda_min) relative to the size of the matrix."""
        M = self.expr.value
        return max(0.0, -float(np.linalg.eigvalsh(M)[0])) / max(1.0, float(np.abs(M).max()))


class NonNegative:
    """``expr >= 0`` elementwise (a scalar or an array)."""

    def __init__(self, expr: Affine) -> None:
        self.expr = expr

    @property
    def size(self) -> int:
        return int(np.prod(self.expr.shape, dtype=int))

    def rows(self) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        k = self.size
        return (self.expr.const.reshape(k),
                {b: G.reshape(G.shape[0], k) for b, G in self.expr.terms.items()})

    def violation(self) -> float:
        v = np.atleast_1d(self.expr.value)
        return float(np.max(np.maximum(0.0, -v) / np.maximum(1.0, np.abs(v))))


class Problem:
    """Minimize (or, ``maximize``, maximize) a scalar affine objective subject to PSD and
    nonnegativity constraints; see the module doc."""

    def __init__(self, objective: Affine, constraints: Sequence[PSD | NonNegative],
                 maximize: bool = False) -> None:
        self.objective, self.maximize = objective, maximize
        self.constraints = list(constraints)
        self.space = objective.space
        self.status: str | None = None
        self.solve_seconds = 0.0
        self.iterations = 0

    def _data(self):
        """(c, A, b, column of each block, cone sizes): A x + s = b, s in the cones, PSD
        constraints after the nonnegative ones."""
        blocks = sorted({b for c in [self.objective, *(k.expr for k in self.constraints)]
                         for b in c.terms})
        start, columns = 0, {}
        for b in blocks:
            columns[b] = start
            start += self.space.sizes[b]
        sign = -1.0 if self.maximize else 1.0
        c = np.zeros(start)
        for b, G in self.objective.terms.items():
            c[columns[b]:columns[b] + G.shape[0]] = sign * G
        order = ([k for k in self.constraints if isinstance(k, NonNegative)]
                 + [k for k in self.constraints if isinstance(k, PSD)])
        pieces, b_parts, offset = [], [], 0
        for k in order:
            const, coefficients = k.rows()
            b_parts.append(const)
            for blk, G in coefficients.items():  # rows of -G^T: s = b - A x = svec(M(x))
                block = -G.T
                r, q = np.nonzero(block)
                pieces.append((r + offset, q + columns[blk], block[r, q]))
            offset += k.size
        rows, cols, vals = (np.concatenate(parts) for parts in zip(*pieces)) if pieces else \
            (np.zeros(0, dtype=int), np.zeros(0, dtype=int), np.zeros(0))
        A = sparse.csc_matrix((vals, (rows, cols)), shape=(offset, start))
        cones = ([k.size for k in order if isinstance(k, NonNegative)],
                 [k.expr.shape[0] for k in order if isinstance(k, PSD)])
        return c, A, np.concatenate(b_parts), columns, cones, order

    def solve(self, solver: str = "CLARABEL", **options) -> None:
        """Solve; sets ``status`` (cvxpy's names) and, with a solution, the space's values."""
        c, A, b, columns, (nonneg, psd), order = self._data()
        if solver == "CLARABEL":
            x, status, seconds, iterations = _clarabel(c, A, b, nonneg, psd, options)
        elif solver == "SCS":
            x, status, seconds, iterations = _scs(c, A, b, nonneg, psd, order, options)
        else:
            raise cp.error.SolverError(f"solver {solver} is not supported for LMI problems")
        self.status, self.solve_seconds, self.iterations = status, seconds, iterations
        if x is not None:
            for blk, col in columns.items():
                self.space.values[blk] = x[col:col + self.space.sizes[blk]]

    def violation(self) -> float:
        """Largest relative constraint violation at the space's values."""
        return max((k.violation() for k in self.constraints), default=0.0)


_CLARABEL_STATUS = MappingProxyType({
    "Solved": cp.OPTIMAL, "AlmostSolved": cp.OPTIMAL_INACCURATE,
    "PrimalInfeasible": cp.INFEASIBLE, "AlmostPrimalInfeasible": cp.INFEASIBLE_INACCURATE,
    "DualInfeasible": cp.UNBOUNDED, "AlmostDualInfeasible": cp.UNBOUNDED_INACCURATE,
    "MaxIterations": cp.USER_LIMIT, "MaxTime": cp.USER_LIMIT})


def _clarabel(c, A, b, nonneg, psd, options):
    import clarabel
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    for key, value in options.items():
        setattr(settings, key, value)
    cones = ([clarabel.NonnegativeConeT(sum(nonneg))] if nonneg else []) + \
        [clarabel.PSDTriangleConeT(n) for n in psd]
    P = sparse.csc_matrix((A.shape[1], A.shape[1]))
    solution = clarabel.DefaultSolver(P, c, A, b, cones, settings).solve()
    status = _CLARABEL_STATUS.get(str(solution.status), cp.SOLVER_ERROR)
    solved = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
    return (np.asarray(solution.x) if solved else None, status, solution.solve_time,
            solution.iterations)


def _scs(c, A, b, nonneg, psd, order, options):
    """SCS takes the lower triangle column by column: the rows of each PSD cone permuted."""
    import scs
    perm, offset = [], 0
    for k in order:
        if isinstance(k, PSD):
            n = k.expr.shape[0]
            upper = {(i, j): offset + idx for idx, (i, j) in enumerate(
                sorted(zip(*np.triu_indices(n)), key=lambda ij: (ij[1], ij[0])))}
            perm += [upper[(j, i)] for j in range(n) for i in range(j, n)]  # (i >= j) as (j, i)
        else:
            perm += list(range(offset, offset + k.size))
        offset += k.size
    perm = np.array(perm, dtype=int)
    settings = {"verbose": False}
    if "eps" in options:
        settings["eps_abs"] = settings["eps_rel"] = options["eps"]
    if "max_iters" in options:
        settings["max_iters"] = options["max_iters"]
    if "time_limit_secs" in options:
        settings["time_limit_secs"] = options["time_limit_secs"]
    solver = scs.SCS({"A": A[perm].tocsc(), "b": b[perm], "c": c},
                     {"l": sum(nonneg), "s": list(psd)}, **settings)
    result = solver.solve()
    info = result["info"]
    status = {"solved": cp.OPTIMAL, "solved (inaccurate - reached max_iters)":
              cp.OPTIMAL_INACCURATE, "infeasible": cp.INFEASIBLE}.get(info["status"],
                                                                       cp.SOLVER_ERROR)
    solved = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
    return (result["x"] if solved else None, status, info["solve_time"] / 1e3, info["iter"])
