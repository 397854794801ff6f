"""Convex hull manipulation of TP weighting matrices.

A weighting matrix W (I x r) holds r weighting functions sampled at I grid points (rows).
W is sum-normalized (SN) when every row sums to 1 and non-negative (NN) when every entry is
>= 0; then row i holds the barycentric coordinates of a point v_i with respect to a simplex
of r vertices, and each hull type below is one choice of that enclosing simplex. Every
transformation keeps the column space (W -> W T with T invertible), so the TP model stays exact
on the retained subspace.

"hosvd": the orthonormal HOSVD basis itself (no convexity).
"snnn": SN + NN: a SN basis mapped by ``W -> d 1 1^T + c W`` so that its minimum is 0.
"ino": inverted normalization ``W -> (W - 1 m^T) / (1 - sum m)``, m = column minima: every
    column reaches 0 (every facet of the simplex touches a point).
"rno": relaxed normalization: INO, then the smallest homothety of the simplex that makes all
    column maxima equal (closed form), keeping SN and NN.
"cno": close to normal: from INO, push every column maximum towards 1 (first the smallest,
    then their sum) by alternating between fixing each vertex's nearest point and linear
    programs in the weighting functions; deterministic, monotone, converges.
"mvs": minimal-volume enclosing simplex (Kuti, Galambos & Baranyi 2014): from INO, sequential
    linear programming on the barycentric coordinate functions with a trust region, taking
    only steps that reduce the volume, to a stationary point of the non-convex problem (a
    local optimum); deterministic.
"""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np
from scipy import sparse
from scipy.linalg import null_space, orth, qr
from scipy.optimize import linprog

HULLS: tuple[str, ...] = ("hosvd", "snnn", "ino", "rno", "cno", "mvs")

ONES_TOL = 1e-8
"""The ones vector is in span(U) when its relative distance from the span is below this."""


def spans_ones(U: np.ndarray, tol: float = ONES_TOL) -> bool:
    """True when the constant vector lies in the column space of ``U``."""
    Q = orth(U)
    ones = np.ones(U.shape[0])
    return bool(np.linalg.norm(ones - Q @ (Q.T @ ones)) <= tol * np.linalg.norm(ones))


def _barycentric_frame(U: np.ndarray) -> np.ndarray:
    """[1, V] (I x r): V an orthonormal basis of span(U) orthogonal to the ones vector."""
    Q = orth(U)
    ones = np.ones(U.shape[0]) / np.sqrt(U.shape[0])
    complement = null_space((Q.T @ ones)[None, :])
    return np.hstack([np.ones((U.shape[0], 1)), Q @ complement])


def sum_normalized(U: np.ndarray) -> np.ndarray:
    """The SN basis of span(U) (which must contain the ones vector) that is 1 at vertex j and
    0 at the other vertices in grid point K_j: ``W = Q Q[K]^-1`` (so ``W[K] = I``), Q an
    orthonormal basis of the span and K the r grid points picked by QR with column pivoting
    of Q^T (each the point farthest from the span of those before: a greedy largest simplex
    with vertices at grid points).

    Any basis of the span gives the same W (``Q -> Q T`` cancels, and the pivots depend on
    Q's row norms only), so W and the hulls made from it depend on the span, not on the signs
    and rotations an SVD returns on a given machine; the vertices are ordered by K."""
    Q = orth(U)
    _, _, pivots = qr(Q.T, mode="economic", pivoting=True)
    K = np.sort(pivots[:Q.shape[1]])
    return np.linalg.solve(Q[K].T, Q.T).T


def snnn(W: np.ndarray) -> np.ndarray:
    """SN + NN from a SN ``W``: ``d + c W`` with m = min(W), c = 1/(1 - r m), d = -c m, so the
    smallest entry becomes 0 (a uniform scaling of the simplex about its centroid)."""
    m = W.min()
    if 1.0 - W.shape[1] * m <= 1e-12:  # every entry is 1/r: a single point
        return W
    return (W - m) / (1.0 - W.shape[1] * m)


def ino(W: np.ndarray) -> np.ndarray:
    """Inverted normalization of a SN ``W``: every column minimum becomes 0."""
    if W.shape[1] == 1:  # a single vertex: the weight is 1 everywhere
        return W
    m = W.min(axis=0)
    return (W - m) / (1.0 - m.sum())


def rno(W: np.ndarray) -> np.ndarray:
    """Relaxed normalization of an INO ``W``: equal column maxima.

    The simplex is scaled by s about the point with barycentric coordinates g:
    ``W -> g + (W - g) / s`` with h = column maxima, s = 1 + r max(h) - sum(h),
    g = (max(h) - h) / (s - 1); every column maximum becomes max(h) / s, minima stay >= 0.
    """
    h = W.max(axis=0)
    s = 1.0 + W.shape[1] * h.max() - h.sum()
    if s - 1.0 <= 1e-12:
        return W
    g = (h.max() - h) / (s - 1.0)
    return g + (W - g) / s


def _log_volume(frame: np.ndarray, W: np.ndarray) -> float:
    """log of the simplex volume (up to a constant) of W = frame G: -log|det G|."""
    return -float(np.linalg.slogdet(np.linalg.lstsq(frame, W, rcond=None)[0])[1])


def _maxima(W: np.ndarray) -> tuple[float, float]:
    """(smallest column maximum, sum of column maxima): the CNO score, compared in order."""
    maxima = W.max(axis=0)
    return float(maxima.min()), float(maxima.sum())


def cno(W: np.ndarray, max_iter: int = 200, step: float = 0.5,
        tol: float = 1e-9) -> np.ndarray:
    """Close to normal from a SN ``W`` (see module doc).

    Each iteration picks, per vertex j, the point k_j where column j is largest and takes a
    step ``W -> W (I + Y)`` with ``|Y_ab| <= step / r`` (so I + Y stays invertible: the span
    and the vertex count are kept) and ``Y 1 = 0`` (SN): first a linear program maximizing t
    subject to ``W(I + Y)[k_j, j] >= t`` and NN, then one maximizing ``sum_j W(I + Y)[k_j, j]``
    keeping that t. The result is re-tightened with INO and accepted while (smallest column
    maximum, sum of column maxima) increases lexicographically and the simplex stays no larger
    than the INO one (a CNO hull is at least as tight as INO).
    """
    W = ino(W)
    I, r = W.shape
    if r <= 2:
        return W  # INO is already normal
    frame = _barycentric_frame(W)
    volume_limit = _log_volume(frame, W) + 1e-9
    normalized = sparse.hstack([sparse.eye(r)] * r, format="csr")  # on Y flattened by columns
    bounds = [(-step / r, step / r)] * (r * r)
    score = _maxima(W)
    for _ in range(max_iter):
        nonnegative = -sparse.block_diag([W] * r, format="csr")
        chosen_rows = W.argmax(axis=0)
        chosen = sparse.block_diag(list(W[chosen_rows][:, None, :]), format="csr")
        current = W[chosen_rows, np.arange(r)]
        # 1) max t  s.t.  W(I + Y) >= 0, Y 1 = 0, t <= W(I + Y)[k_j, j]; variables [vec(Y), t]
        first = linprog(np.r_[np.zeros(r * r), -1.0],
                        A_ub=sparse.vstack([sparse.hstack([nonnegative, np.zeros((I * r, 1))]),
                                            sparse.hstack([-chosen, np.ones((r, 1))])],
                                           format="csr"),
                        b_ub=np.concatenate([W.ravel(order="F"), current]),
                        A_eq=sparse.hstack([normalized, np.zeros((r, 1))], format="csr"),
                        b_eq=np.zeros(r), bounds=bounds + [(None, None)], method="highs")
        if first.status != 0:
            break
        # 2) max sum_j W(I + Y)[k_j, j]  keeping every chosen weight >= t
        second = linprog(-np.asarray(chosen.sum(axis=0)).ravel(),
                         A_ub=sparse.vstack([nonnegative, -chosen], format="csr"),
                         b_ub=np.concatenate([W.ravel(order="F"),
                                              current - (first.x[-1] - tol)]),
                         A_eq=normalized, b_eq=np.zeros(r), bounds=bounds, method="highs")
        if second.status != 0:
            break
        Y = _least_step(W, chosen_rows, first.x[-1] - tol,
                        float(current.sum() - second.fun) - tol, step / r)
        if Y is None:
            break
        candidate = ino(W + W @ Y)
        candidate_score = _maxima(candidate)
        better = (candidate_score[0] > score[0] + tol or
                  (candidate_score[0] >= score[0] - tol and candidate_score[1] > score[1] + tol))
        if not better or _log_volume(frame, candidate) > volume_limit:
            break
        W, score = candidate, candidate_score
    return W


def _least_step(W: np.ndarray, rows: np.ndarray, floor: float, total: float,
                bound: float) -> np.ndarray | None:
    """The smallest (Frobenius norm) step Y with ``W(I + Y) >= 0``, ``Y 1 = 0``,
    ``|Y_ab| <= bound``, every chosen weight ``W(I + Y)[rows_j, j] >= floor`` and their sum
    ``>= total``: the unique point of the (near) optimal face of the two linear programs.

    A linear program returns some vertex of a degenerate optimal face, and rounding (another
    BLAS, another CPU) can make it return another one; the strictly convex step cannot jump.
    None when the solver fails."""
    r = W.shape[1]
    Y = cp.Variable((r, r))
    chosen = cp.hstack([W[rows[j]] @ (np.eye(r)[:, j] + Y[:, j]) for j in range(r)])
    problem = cp.Problem(cp.Minimize(cp.sum_squares(Y)),
                         [W + W @ Y >= 0, Y @ np.ones(r) == 0, cp.abs(Y) <= bound,
                          chosen >= floor, cp.sum(chosen) >= total])
    try:
        problem.solve(solver="CLARABEL", tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                      tol_feas=1e-12, max_iter=200, direct_solve_method="qdldl", max_threads=1)
    except cp.error.SolverError:
        return None
    return Y.value if problem.status == cp.OPTIMAL else None


def mvs(W: np.ndarray, max_iter: int = 1000, tol: float = 1e-12) -> np.ndarray:
    """Minimal-volume enclosing simplex from a SN ``W`` (see module doc).

    W = F G with F = [1, V] fixed; the simplex volume is proportional to 1/|det G|.
    Sequential linear programming with a trust region on the weights: maximize the linearized
    ``log|det(G + dG)| ~ log|det G| + <G^-T, dG>`` subject to NN (``F (G + dG) >= 0``), SN
    (``dG 1 = 0``) and ``|F dG| <= rho``; a step is taken only if the true volume decreases.
    Stops at a first-order stationary point (no ascent direction in the trust region).
    """
    W = ino(W)
    I, r = W.shape
    if r <= 2:
        return W  # the INO segment [min, max] is already minimal
    F = _barycentric_frame(W)
    G = np.linalg.lstsq(F, W, rcond=None)[0]
    blocks = sparse.block_diag([F] * r, format="csr")  # acts on dG flattened column by column
    A_ub = sparse.vstack([-blocks, blocks, -blocks], format="csr")
    A_eq = sparse.hstack([sparse.eye(r)] * r, format="csr")  # rows of dG sum to 0
    log_det, rho = np.linalg.slogdet(G)[1], 0.25
    for _ in range(max_iter):
        if rho < 1e-10:
            break
        gradient = np.linalg.inv(G).T.ravel(order="F")
        b_ub = np.concatenate([(F @ G).ravel(order="F"), np.full(2 * I * r, rho)])
        result = linprog(-gradient, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.zeros(r),
                         bounds=(None, None), method="highs")
        if result.status != 0:
            rho /= 4.0
            continue
        if gradient @ result.x < tol:
            break
        step = result.x.reshape((r, r), order="F")
        candidate = np.linalg.slogdet(G + step)[1]
        if candidate > log_det:
            G, log_det, rho = G + step, candidate, min(2.0 * rho, 1.0)
        else:
            rho /= 4.0
    else:
        warnings.warn(f"mvs: not converged after {max_iter} iterations", stacklevel=2)
    return ino(F @ G)


def weighting_matrix(U: np.ndarray, hull: str) -> tuple[np.ndarray, bool]:
    """Weighting matrix of type ``hull`` spanning span(U), and whether a vertex was added.

    For the convex types, when the ones vector is not in span(U) the column ``1 - U 1`` is
    appended first (one more weighting function, i.e. one more vertex along this dimension).
    """
    if hull not in HULLS:
        raise ValueError(f"hull must be one of {HULLS}, got {hull!r}")
    if hull == "hosvd":
        return U, False
    added = not spans_ones(U)
    if added:
        U = np.column_stack([U, 1.0 - U.sum(axis=1)])
    W = snnn(sum_normalized(U))
    if hull == "snnn":
        return W, added
    transform = {"ino": ino, "rno": lambda X: rno(ino(X)), "cno": cno, "mvs": mvs}[hull]
    return transform(W), added
