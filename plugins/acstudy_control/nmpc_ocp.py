"""The NMPC's optimal control problem and its two solvers.

Over N intervals of h s (inputs u_k held over interval k, nodes x_0 = the estimate, ...,
x_N), with the output-disturbance estimates d_hat added to the model's outputs:

    min  sum_(k=1..N) sum_i ((y_i(x_k, u_(k-1)) + d_hat_i - r_i,k) / s_i)^2
       + sum_(k=0..N-1) sum_j ((u_j,k - u_j,k-1) / m_j)^2 + sum_(k=1..N-1) sum_b rho_b eps_b,k
    s.t. the Radau IIA collocation equations of every interval (``nmpc_model``),
         lower <= u_k <= upper, |u_0 - u_prev| <= rate Ts, |u_k - u_(k-1)| <= rate h,
         y_b(x_k, u_(k-1)) + d_hat_b >= lower_b - eps_b,k, eps_b,k >= 0 (k = 1..N-1),

u_(-1) = u_prev the input applied last. Both solvers start from a guess, the previous plan
shifted by one sample (``shifted``):

- ``rti_step``: a real-time iteration: the problem linearized at the guess (one Newton step on
  the collocation stages per interval, ``Discretization.linearize``), the states eliminated
  (condensing), one Gauss-Newton QP in the inputs and slacks solved by qpOASES or OSQP.
- ``IpoptSolver``: the whole NLP (nodes, stages, inputs, slacks) by IPOPT.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from acstudy_control.nmpc_model import Discretization, radau_tableau


@dataclass
class Problem:
    """The OCP's data fixed at design: sizes, weights, bounds (indices into the model's
    outputs and inputs) and the disturbances held over the horizon."""

    intervals: int
    interval: float
    sample_time: float
    stages: int
    tracked: np.ndarray
    tracking_scales: np.ndarray
    move_scales: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    rates: np.ndarray
    bounded: np.ndarray
    bound_lower: np.ndarray
    penalties: np.ndarray
    disturbances: np.ndarray


@dataclass
class Plan:
    """Nodes X (N+1 x nx), stage derivatives V (N x s x nx), inputs U (N x nu), slacks
    E (N-1 x nb)."""

    X: np.ndarray
    V: np.ndarray
    U: np.ndarray
    E: np.ndarray

    @classmethod
    def steady(cls, problem: Problem, x: np.ndarray, u: np.ndarray) -> "Plan":
        N, s = problem.intervals, problem.stages
        return cls(np.tile(x, (N + 1, 1)), np.zeros((N, s, len(x))), np.tile(u, (N, 1)),
                   np.zeros((N - 1, len(problem.bounded))))


def shifted(plan: Plan, fraction: float) -> Plan:
    """The plan ``fraction`` of an interval later: each node, stage and input moved that far
    towards the next one (one sample: Ts / h; the last ones held)."""
    def move(a):
        nxt = np.concatenate([a[1:], a[-1:]])
        return (1 - fraction) * a + fraction * nxt
    return Plan(move(plan.X), move(plan.V), move(plan.U), move(plan.E) if len(plan.E) else
                plan.E)


@dataclass
class Outcome:
    """A solve: the plan, solver iterations, success, the QP or NLP objective."""

    plan: Plan
    iterations: int
    success: bool


@contextmanager
def _no_c_stdout() -> Iterator[None]:
    """The C library's standard output discarded inside (qpOASES prints its licence banner there
    whenever a solver is made, into a study's progress output)."""
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            try:
                yield
            finally:
                libc.fflush(None)  # what was buffered goes to /dev/null too
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class RtiSolver:
    """One Gauss-Newton QP per call (module docstring), on ``qp_solver``'s conic."""

    def __init__(self, problem: Problem, disc: Discretization, qp_solver: str):
        self.problem, self.disc = problem, disc
        N, nu, nb = problem.intervals, len(problem.lower), len(problem.bounded)
        self.n_u, self.n_e = N * nu, (N - 1) * nb
        n = self.n_u + self.n_e
        rates = np.isfinite(problem.rates)
        self.rate_inputs = np.flatnonzero(rates)
        n_con = N * len(self.rate_inputs) + self.n_e
        options = {"error_on_fail": False}
        if qp_solver == "qpoases":
            options.update(printLevel="none", sparse=False)
        else:
            options.update(osqp={"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7,
                                 "polishing": True, "max_iter": 4000})
        self._conic = (qp_solver, {"h": ca.Sparsity.dense(n, n),
                                   "a": ca.Sparsity.dense(n_con, n)}, options)
        self.reset()

    def reset(self) -> None:
        """A fresh QP solver (qpOASES hot-starts from its last active set)."""
        with _no_c_stdout():
            self.solver = ca.conic("nmpc_qp", *self._conic)

    def step(self, guess: Plan, x0, u_prev, references, d_hat) -> Outcome:
        """The plan after one QP from ``guess`` (its first node replaced by x0). references:
        N x n_tracked at the nodes 1..N; d_hat: per model output (0 where not estimated)."""
        pb, disc = self.problem, self.disc
        N, h, nu, nx = pb.intervals, pb.interval, len(pb.lower), disc.nx
        d = pb.disturbances
        X = guess.X.copy()
        X[0] = x0
        P = np.zeros((nx, self.n_u))
        q = np.zeros(nx)
        Ps, qs, lins = [P], [q], []
        for k in range(N):
            lin = disc.linearize(X[k], guess.V[k], guess.U[k], d, h)
            lins.append(lin)
            P = lin.Ax @ P
            P[:, k * nu:(k + 1) * nu] += lin.Bu
            q = lin.Ax @ q + (lin.x_end - X[k + 1])
            Ps.append(P)
            qs.append(q)
        T, B = pb.tracked, pb.bounded
        rows_J, rows_r, cons_A, cons_lb = [], [], [], []
        for k in range(1, N + 1):
            y, Jy = disc.outputs(X[k], guess.U[k - 1], d)
            Cx, Du = Jy[:, :nx], Jy[:, nx:]
            G = Cx @ Ps[k]
            G[:, (k - 1) * nu:k * nu] += Du
            c = y + d_hat + Cx @ qs[k]
            rows_J.append(G[T] / pb.tracking_scales[:, None])
            rows_r.append((c[T] - references[k - 1]) / pb.tracking_scales)
            if k < N and len(B):
                cons_A.append(G[B])
                cons_lb.append(pb.bound_lower - c[B])
        for k in range(N):
            J = np.zeros((nu, self.n_u))
            J[:, k * nu:(k + 1) * nu] = np.diag(1 / pb.move_scales)
            before = u_prev if k == 0 else guess.U[k - 1]
            if k:
                J[:, (k - 1) * nu:k * nu] -= np.diag(1 / pb.move_scales)
            rows_J.append(J)
            rows_r.append((guess.U[k] - before) / pb.move_scales)
        J, r = np.vstack(rows_J), np.concatenate(rows_r)
        n = self.n_u + self.n_e
        H = np.zeros((n, n))
        H[:self.n_u, :self.n_u] = 2 * J.T @ J
        H[self.n_u:, self.n_u:] = 1e-9 * np.eye(self.n_e)
        g = np.concatenate([2 * J.T @ r, np.tile(pb.penalties, N - 1)])
        lbx = np.concatenate([(pb.lower - guess.U).ravel(), np.zeros(self.n_e)])
        ubx = np.concatenate([(pb.upper - guess.U).ravel(), np.full(self.n_e, np.inf)])
        A_rows, lba, uba = [], [], []
        for k in range(N):
            for j in self.rate_inputs:
                row = np.zeros(n)
                row[k * nu + j] = 1.0
                if k == 0:
                    move, limit = guess.U[0, j] - u_prev[j], pb.rates[j] * pb.sample_time
                else:
                    row[(k - 1) * nu + j] = -1.0
                    move, limit = guess.U[k, j] - guess.U[k - 1, j], pb.rates[j] * h
                A_rows.append(row)
                lba.append(-limit - move)
                uba.append(limit - move)
        nb = len(B)
        for m, (A_b, lb_b) in enumerate(zip(cons_A, cons_lb)):
            block = np.zeros((nb, n))
            block[:, :self.n_u] = A_b
            block[:, self.n_u + m * nb:self.n_u + (m + 1) * nb] = np.eye(nb)
            A_rows.extend(block)
            lba.extend(lb_b)
            uba.extend(np.full(nb, np.inf))
        sol = self.solver(h=H, g=g, a=np.array(A_rows).reshape(-1, n), lbx=lbx, ubx=ubx,
                          lba=np.array(lba), uba=np.array(uba))
        stats = self.solver.stats()
        z = np.asarray(sol["x"], dtype=float).ravel()
        dU = z[:self.n_u].reshape(N, nu)
        U = np.clip(guess.U + dU, pb.lower, pb.upper)
        Xn = np.array([X[k] + Ps[k] @ z[:self.n_u] + qs[k] for k in range(N + 1)])
        V = np.array([lins[k].V + (lins[k].SVx @ (Xn[k] - X[k])
                                   + lins[k].SVu @ dU[k]).reshape(pb.stages, nx)
                      for k in range(N)])
        E = z[self.n_u:].reshape(N - 1, nb)
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(z))
        return Outcome(Plan(Xn, V, U, E), int(stats.get("iter_count", 1) or 1), ok)


class IpoptSolver:
    """The NLP of the module docstring for IPOPT, built once; ``residual`` and ``outputs``
    the model's CasADi functions (compiled externals or symbolic), theta fixed."""

    def __init__(self, problem: Problem, residual: ca.Function, outputs: ca.Function,
                 theta: np.ndarray, state_scales: np.ndarray, options: dict):
        pb = self.problem = problem
        N, s, h = pb.intervals, pb.stages, pb.interval
        nu = len(pb.lower)
        nx = len(state_scales)
        nt, nb = len(pb.tracked), len(pb.bounded)
        ny = outputs.numel_out(0)
        A = radau_tableau(s)
        sx = ca.DM(state_scales)
        su = ca.DM(np.maximum(pb.upper - pb.lower, 1.0))
        Xs = ca.MX.sym("X", nx, N + 1)
        Vs = ca.MX.sym("V", nx, N * s)
        Us = ca.MX.sym("U", nu, N)
        Es = ca.MX.sym("E", max(nb, 1), max(N - 1, 1)) if nb else ca.MX.sym("E", 0, 0)
        x0, u_prev = ca.MX.sym("x0", nx), ca.MX.sym("u_prev", nu)
        refs, d_hat = ca.MX.sym("refs", nt, N), ca.MX.sym("d_hat", ny)
        d, th = ca.DM(pb.disturbances), ca.DM(theta)
        X = [sx * Xs[:, k] for k in range(N + 1)]
        V = [[sx * Vs[:, k * s + j] for j in range(s)] for k in range(N)]
        U = [su * Us[:, k] for k in range(N)]
        g, lbg, ubg, J = [X[0] - x0], [np.zeros(nx)], [np.zeros(nx)], 0
        g[0] = g[0] / sx
        ts, ms = ca.DM(pb.tracking_scales), ca.DM(pb.move_scales)
        for k in range(N):
            for j in range(s):
                Xj = X[k] + h * sum(A[j, l] * V[k][l] for l in range(s))
                g.append(residual(Xj, V[k][j], U[k], d, th))
                lbg.append(np.zeros(nx))
                ubg.append(np.zeros(nx))
            g.append((X[k] + h * sum(A[-1, l] * V[k][l] for l in range(s)) - X[k + 1]) / sx)
            lbg.append(np.zeros(nx))
            ubg.append(np.zeros(nx))
            y = outputs(X[k + 1], U[k], d, th) + d_hat
            J += ca.sumsqr((y[list(pb.tracked)] - refs[:, k]) / ts)
            before = u_prev if k == 0 else U[k - 1]
            J += ca.sumsqr((U[k] - before) / ms)
            limit = pb.rates * (pb.sample_time if k == 0 else h)
            finite = np.isfinite(limit)
            if finite.any():
                g.append((U[k] - before)[list(np.flatnonzero(finite))])
                lbg.append(-limit[finite])
                ubg.append(limit[finite])
            if nb and k < N - 1:
                g.append(y[list(pb.bounded)] + Es[:, k])
                lbg.append(pb.bound_lower)
                ubg.append(np.full(nb, np.inf))
                J += ca.dot(ca.DM(pb.penalties), Es[:, k])
        w = ca.vertcat(ca.vec(Xs), ca.vec(Vs), ca.vec(Us), ca.vec(Es))
        p = ca.vertcat(x0, u_prev, ca.vec(refs), d_hat)
        self._sizes = (nx * (N + 1), nx * N * s, nu * N)
        self._scales = (np.asarray(state_scales), np.asarray(su).ravel())
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        n_e = Es.numel()
        self.lbw = np.concatenate([np.full(self._sizes[0] + self._sizes[1], -np.inf),
                                   np.tile(pb.lower / self._scales[1], N), np.zeros(n_e)])
        self.ubw = np.concatenate([np.full(self._sizes[0] + self._sizes[1], np.inf),
                                   np.tile(pb.upper / self._scales[1], N),
                                   np.full(n_e, np.inf)])
        opts = {"print_time": False, "ipopt": {"print_level": 0, "sb": "yes", **options}}
        self.solver = ca.nlpsol("nmpc_nlp", "ipopt", {"x": w, "p": p, "f": J, "g": ca.vertcat(*g)},
                                opts)
        self.reset()

    def reset(self) -> None:
        """Forget the last multipliers (the next solve starts without a dual warm start)."""
        self._lam = None

    def _pack(self, plan: Plan) -> np.ndarray:
        sx, su = self._scales
        return np.concatenate([(plan.X / sx).ravel(), (plan.V.reshape(-1, len(sx)) / sx).ravel(),
                               (plan.U / su).ravel(), plan.E.ravel()])

    def _unpack(self, w: np.ndarray, like: Plan) -> Plan:
        sx, su = self._scales
        a, b, c = np.cumsum(self._sizes)
        return Plan(w[:a].reshape(like.X.shape) * sx,
                    (w[a:b].reshape(-1, len(sx)) * sx).reshape(like.V.shape),
                    w[b:c].reshape(like.U.shape) * su, w[c:].reshape(like.E.shape))

    def step(self, guess: Plan, x0, u_prev, references, d_hat) -> Outcome:
        """The NLP solved from ``guess`` (previous multipliers as the dual warm start)."""
        p = np.concatenate([x0, u_prev, np.asarray(references).ravel(), d_hat])
        guess = replace(guess, X=np.vstack([x0, guess.X[1:]]))
        args = dict(x0=self._pack(guess), p=p, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg,
                    ubg=self.ubg)
        if self._lam is not None:
            args.update(lam_x0=self._lam[0], lam_g0=self._lam[1])
        sol = self.solver(**args)
        stats = self.solver.stats()
        w = np.asarray(sol["x"], dtype=float).ravel()
        self._lam = (sol["lam_x"], sol["lam_g"])
        ok = bool(stats.get("success", False)) and np.all(np.isfinite(w))
        return Outcome(self._unpack(w, guess), int(stats.get("iter_count", 0)), ok)
